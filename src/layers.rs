//! The layers of the crate and the one direction they depend in, checked by a test that reads
//! every source file (`docs/ARCHITECTURE.md` draws the picture):
//!
//! 1. base: errors, readers and writers, stage parameters, cameras, progress, plots, the
//!    bundled frames, the generator;
//! 2. the GPU engine: the stages' shaders, buffers and recordings, one stage at a time;
//! 3. frame features: the stage list and its CPU and GPU executors, the backend that picks
//!    per frame, the GPU-against-CPU check, `extract` and the per-frame records;
//! 4. learning: encodings, classifiers, scaling and adaptation, fusion, evaluation, tuning,
//!    models, the recogniser, the experiments and robustness reports;
//! 5. sorting;
//! 6. the applications: `cli` and `serve` (the CLI starts the server; the server never uses
//!    the CLI).
//!
//! A module may use its own layer and those below. Two exceptions, both data types rather
//! than logic: the GPU engine runs the encodings' and the SVM's kernels on the device and so
//! takes `encoding` and `classifier` types; `dataset` reads feature tables into
//! `classifier::Samples`.

#[cfg(test)]
mod tests {
    use std::path::Path;

    /// Each top-level module (a file `src/<m>.rs` or a folder `src/<m>/`) and its layer.
    const LAYERS: &[(&str, u8)] = &[
        ("error", 1),
        ("io", 1),
        ("params", 1),
        ("camera", 1),
        ("progress", 1),
        ("plot", 1),
        ("viz", 1),
        ("bundled", 1),
        ("synth", 1),
        ("layers", 1),
        ("gpu", 2),
        ("features", 3),
        ("gpu_check", 3),
        ("extract", 3),
        ("report", 3),
        ("dataset", 3),
        ("encoding", 4),
        ("classifier", 4),
        ("scaler", 4),
        ("alignment", 4),
        ("fusion", 4),
        ("eval", 4),
        ("tune", 4),
        ("model", 4),
        ("recogniser", 4),
        ("experiments", 4),
        ("robustness", 4),
        ("sorting", 5),
        ("serve", 6),
        ("cli", 6),
    ];

    /// (importing module, imported module) pairs allowed against the layer order.
    const EXCEPTIONS: &[(&str, &str)] =
        &[("gpu", "encoding"), ("gpu", "classifier"), ("dataset", "classifier")];

    fn layer(module: &str) -> Option<u8> {
        LAYERS.iter().find(|(m, _)| *m == module).map(|(_, l)| *l)
    }

    /// The top-level modules `text` names as `crate::<m>` (also inside `crate::{a, b}`).
    fn imported(text: &str) -> Vec<String> {
        let mut out = Vec::new();
        for (at, _) in text.match_indices("crate::") {
            let rest = &text[at + "crate::".len()..];
            // Not `clothsort_crate::` or a longer identifier ending in `crate`.
            let before = text[..at].chars().last();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                continue;
            }
            if let Some(group) = rest.strip_prefix('{') {
                let group = &group[..group.find('}').unwrap_or(group.len())];
                for name in group.split(',') {
                    let name: String = name
                        .trim()
                        .chars()
                        .take_while(|c| c.is_alphanumeric() || *c == '_')
                        .collect();
                    out.push(name);
                }
            } else {
                out.push(rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect());
            }
        }
        out.retain(|m| !m.is_empty());
        out
    }

    /// Every import of `text` (a file of module `module`) that goes up a layer, or from the
    /// server to the CLI.
    fn violations(module: &str, text: &str) -> Vec<String> {
        let Some(own) = layer(module) else {
            return vec![format!("module `{module}` has no layer in LAYERS")];
        };
        imported(text)
            .into_iter()
            .filter(|m| m != module)
            .filter(|m| {
                let up = layer(m).is_some_and(|l| l > own);
                let sideways = module == "serve" && m == "cli";
                (up || sideways) && !EXCEPTIONS.contains(&(module, m.as_str()))
            })
            .map(|m| format!("{module} imports crate::{m}"))
            .collect()
    }

    fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                rust_files(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }

    #[test]
    fn no_module_imports_from_a_layer_above_it() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        let mut found = Vec::new();
        for file in &files {
            let relative = file.strip_prefix(&src).unwrap();
            let first = relative.components().next().unwrap().as_os_str().to_string_lossy();
            let module = first.trim_end_matches(".rs");
            // The crate roots, and this file, whose test strings name every layer.
            if matches!(module, "lib" | "main" | "layers") {
                continue;
            }
            let text = std::fs::read_to_string(file).unwrap();
            found.extend(
                violations(module, &text)
                    .into_iter()
                    .map(|v| format!("{}: {v}", relative.display())),
            );
        }
        assert!(files.len() > 100, "read the sources: {} files", files.len());
        assert!(found.is_empty(), "imports against the layers:\n{}", found.join("\n"));
    }

    #[test]
    fn the_check_catches_what_it_is_for() {
        assert_eq!(
            violations("features", "use crate::cli::LensArgs;"),
            ["features imports crate::cli"]
        );
        assert_eq!(
            violations("serve", "use crate::{error::Error, cli::classify};"),
            ["serve imports crate::cli"]
        );
        assert_eq!(
            violations("model", "let s = crate::sorting::sort_scene;"),
            ["model imports crate::sorting"]
        );
        assert!(
            violations("cli", "use crate::serve::run;").is_empty(),
            "the CLI starts the server"
        );
        assert!(violations("gpu", "use crate::encoding::Codebook;").is_empty(), "an exception");
        assert_eq!(
            violations("gpu", "use crate::features::FrameFeatures;"),
            ["gpu imports crate::features"],
            "the engine runs stages; the frame is the executor's"
        );
        assert!(violations("sorting", "use crate::recogniser::Recogniser;").is_empty());
        assert!(violations("io", "use clothsort_crate::cli;").is_empty(), "not this crate");
        assert_eq!(violations("nowhere", ""), ["module `nowhere` has no layer in LAYERS"]);
    }
}
