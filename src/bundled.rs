//! The three real CTU depth maps (ASUS Xtion, mm; BSD-3, see tests/data/LICENSE), embedded
//! so that `demo`, `check-gpu` and `serve`'s warm-up run from anywhere.

/// `(name, what it shows, 16-bit PNG bytes)`; the wrinkled polo first.
pub const CTU_FRAMES: [(&str, &str, &[u8]); 3] = [
    ("cloD01158", "polo, wrinkled", include_bytes!("../tests/data/cloD01158.png")),
    ("cloD00023", "trousers, flat", include_bytes!("../tests/data/cloD00023.png")),
    ("cloD02321", "trousers, folded", include_bytes!("../tests/data/cloD02321.png")),
];

/// Writes the frame `name` of [`CTU_FRAMES`] into `dir` as `<name>.png`: the pipeline reads
/// files.
pub fn write_ctu_frame(
    dir: &std::path::Path,
    name: &str,
) -> crate::error::Result<std::path::PathBuf> {
    let (_, _, bytes) = CTU_FRAMES
        .iter()
        .find(|(n, _, _)| *n == name)
        .ok_or_else(|| crate::error::Error::parameter(format!("no bundled frame {name}")))?;
    let path = dir.join(format!("{name}.png"));
    std::fs::write(&path, bytes).map_err(|e| crate::error::Error::io(&path, e))?;
    Ok(path)
}
