//! The GPU stages against their CPU twins in `kernels_ref`, one module per shader.
//!
//! Shader validation needs no GPU. The stage tests need a wgpu adapter (lavapipe will do:
//! `apt-get install mesa-vulkan-drivers`); without one they fail, unless
//! `CLOTHSORT_SKIP_GPU_TESTS=1` says so on purpose (then they print a note and pass).

mod bof;
mod bsp;
mod bspline_surface;
mod contours;
mod distance_transform;
mod finddd;
mod height_map;
mod lbp;
mod llc;
mod majority_filter;
mod pyramid;
mod ridges;
mod shape_index;
mod support;
mod svm_kernel;
mod thinning;

use std::path::Path;

/// The shaders as the binary ships them (imports resolved), every file of `shaders/` among them.
#[test]
fn every_shader_parses_and_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|path| path.extension().is_some_and(|ext| ext == "wgsl"))
        .map(|path| path.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let shipped: Vec<&str> = clothsort::gpu::ALL_SHADERS.iter().map(|s| s.name).collect();
    assert!(!files.is_empty(), "no shaders in {}", dir.display());
    assert_eq!(shipped, files, "ALL_SHADERS against the files of {}", dir.display());
    for shader in clothsort::gpu::ALL_SHADERS {
        assert!(!shader.source.contains("#import"), "{}: an unresolved import", shader.name);
        let module = naga::front::wgsl::parse_str(shader.source)
            .unwrap_or_else(|e| panic!("{}: {}", shader.name, e.emit_to_string(shader.source)));
        // The engine requests no optional features, so the shaders may use none.
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}: {}", shader.name, e.emit_to_string(shader.source)));
    }
}

/// What a shared module declares is written once: a shader that needs it imports it.
#[test]
fn shared_modules_are_imported_not_copied() {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders/shared");
    for entry in std::fs::read_dir(&shared).unwrap() {
        let path = entry.unwrap().path();
        let module = path.file_stem().unwrap().to_string_lossy().into_owned();
        let text = std::fs::read_to_string(&path).unwrap();
        let declared: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("fn ").or_else(|| l.strip_prefix("const ")))
            .map(|rest| rest.split(['(', ':']).next().unwrap().trim())
            .collect();
        assert!(!declared.is_empty(), "{}: declares nothing", path.display());
        let marker = format!("// ---- shaders/shared/{module}.wgsl\n");
        for shader in clothsort::gpu::ALL_SHADERS.iter().filter(|s| !s.source.contains(&marker)) {
            for name in &declared {
                let copied = [format!("\nfn {name}("), format!("\nconst {name}:")]
                    .iter()
                    .any(|definition| shader.source.contains(definition.as_str()));
                assert!(!copied, "{} defines {name}: #import {module} instead", shader.name);
            }
        }
    }
}
