//! Resolves the `#import NAME` lines of `shaders/*.wgsl` into `$OUT_DIR/shaders/`, each line
//! replaced by the text of `shaders/shared/NAME.wgsl`, and lists every shader in
//! `$OUT_DIR/shaders.rs`. Code that several shaders need (float bit tests, the nearest-atom
//! distance) then lives in one file, as vello's `shared/` modules do; WGSL declarations are
//! order-independent, so an import may stand anywhere at the top level.
//!
//! Shared files import nothing themselves: a dependency between them would be a second
//! order to keep. An unknown or repeated import fails the build with the shader's name.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::{env, fs};

fn main() {
    let root =
        PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let shaders = root.join("shaders");
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    println!("cargo::rerun-if-changed=shaders");
    let out_shaders = out.join("shaders");
    fs::create_dir_all(&out_shaders).unwrap_or_else(|e| fail(&out_shaders, &e.to_string()));

    let mut names: Vec<String> = wgsl_files(&shaders)
        .iter()
        .map(|p| p.file_stem().and_then(|s| s.to_str()).expect("UTF-8 shader names").to_owned())
        .collect();
    names.sort();
    let mut list = String::from("/// Every shader of `shaders/`, its imports resolved.\n");
    list.push_str("pub const ALL_SHADERS: &[Shader] = &[\n");
    for name in &names {
        let path = shaders.join(format!("{name}.wgsl"));
        let text = read(&path);
        let resolved = resolve_imports(&path, &text, &shaders.join("shared"));
        let target = out_shaders.join(format!("{name}.wgsl"));
        write_if_changed(&target, &resolved);
        writeln!(
            list,
            "    Shader {{ name: {name:?}, source: include_str!({:?}) }},",
            target.display()
        )
        .expect("writing to a String");
    }
    list.push_str("];\n");
    write_if_changed(&out.join("shaders.rs"), &list);
}

/// `text` with each `#import NAME` line replaced by `shared/NAME.wgsl`, between markers that
/// say where it came from (naga's error messages quote the resolved text).
fn resolve_imports(path: &Path, text: &str, shared: &Path) -> String {
    let mut seen = BTreeSet::new();
    let mut resolved = String::with_capacity(text.len());
    for line in text.lines() {
        let Some(name) = line.trim().strip_prefix("#import ") else {
            resolved.push_str(line);
            resolved.push('\n');
            continue;
        };
        let name = name.trim();
        if !seen.insert(name.to_owned()) {
            fail(path, &format!("imports {name} twice"));
        }
        let module = shared.join(format!("{name}.wgsl"));
        if !module.is_file() {
            fail(path, &format!("imports {name}, but there is no {}", module.display()));
        }
        let body = read(&module);
        if body.lines().any(|l| l.trim().starts_with("#import ")) {
            fail(&module, "a shared module imports nothing itself");
        }
        writeln!(resolved, "// ---- shaders/shared/{name}.wgsl").expect("writing to a String");
        resolved.push_str(&body);
        writeln!(resolved, "// ---- end of shaders/shared/{name}.wgsl")
            .expect("writing to a String");
    }
    resolved
}

fn wgsl_files(dir: &Path) -> Vec<PathBuf> {
    let entries = fs::read_dir(dir).unwrap_or_else(|e| fail(dir, &e.to_string()));
    entries
        .map(|entry| entry.unwrap_or_else(|e| fail(dir, &e.to_string())).path())
        .filter(|path| path.is_file() && path.extension().is_some_and(|ext| ext == "wgsl"))
        .collect()
}

fn read(path: &Path) -> String {
    fs::read_to_string(path).unwrap_or_else(|e| fail(path, &e.to_string()))
}

/// Rewriting an unchanged file would make cargo rebuild the crate every time.
fn write_if_changed(path: &Path, text: &str) {
    if fs::read_to_string(path).is_ok_and(|old| old == text) {
        return;
    }
    fs::write(path, text).unwrap_or_else(|e| fail(path, &e.to_string()));
}

fn fail(path: &Path, why: &str) -> ! {
    panic!("{}: {why}", path.display())
}
