//! The flags of the library's settings: library messages name a setting as `name`
//! ([`crate::error::Error::message_naming`]); the CLI shows the flag that sets it.

/// (setting, flag) for every setting a library message names.
pub const SETTING_FLAGS: &[(&str, &str)] = &[
    ("backend", "--backend"),
    ("blocks_list", "--blocks-list"),
    ("camera", "--camera"),
    ("codebook_sample", "--codebook-sample"),
    ("codebook_size", "--codebook-size"),
    ("conditions", "--conditions"),
    ("configs_per_item", "--configs-per-item"),
    ("curve_atoms", "--curve-atoms"),
    ("depth_scale_mm", "--depth-scale"),
    ("depth_unit_mm", "--depth-unit-mm"),
    ("distance_mm", "--distance-mm"),
    ("finddd_codebook_sample", "--finddd-codebook-sample"),
    ("finddd_codebook_size", "--finddd-codebook-size"),
    ("folds", "--folds"),
    ("fov_deg", "--fov-deg"),
    ("garments", "--garments"),
    ("height", "--height"),
    ("item_offset", "--item-offset"),
    ("items_per_class", "--items-per-class"),
    ("jobs", "--jobs"),
    ("max_pixels", "--max-pixels"),
    ("noise_scale", "--noise-scale"),
    ("params", "--params"),
    ("piles", "--piles"),
    ("repeats", "--repeats"),
    ("trees", "--trees"),
    ("tune", "--tune"),
    ("tune_folds", "--tune-folds"),
    ("width", "--width"),
];

#[cfg(test)]
mod tests {
    use super::SETTING_FLAGS;
    use crate::error::Error;

    #[test]
    fn library_messages_show_the_flags_on_the_command_line() {
        let e = Error::parameter("`folds` 1 must be at least 2; `depth_scale_mm` got `x`");
        assert_eq!(
            e.message_naming(SETTING_FLAGS),
            "invalid parameter: --folds 1 must be at least 2; --depth-scale got `x`"
        );
    }

    #[test]
    fn every_flag_is_a_flag_of_this_command_line() {
        use clap::CommandFactory;
        let command = crate::cli::Cli::command();
        let mut known = std::collections::BTreeSet::new();
        for sub in command.get_subcommands() {
            for arg in sub.get_arguments() {
                if let Some(long) = arg.get_long() {
                    known.insert(format!("--{long}"));
                }
            }
        }
        for (setting, flag) in SETTING_FLAGS {
            assert!(known.contains(*flag), "{setting}: {flag} is no flag of any command");
        }
    }
}
