use clap::Parser;
use clothsort::cli::flags::SETTING_FLAGS;
use clothsort::cli::{run, Cli};

fn main() {
    ensure_runtime_dir();
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        // One line, no backtrace: the message says what to fix, naming flags.
        eprintln!("clothsort: error: {}", e.message_naming(SETTING_FLAGS));
        std::process::exit(e.exit_code());
    }
}

/// Mesa's Vulkan drivers print `error: XDG_RUNTIME_DIR is invalid or not set in the
/// environment.` each time an instance is made without that variable (systemd services, CI,
/// `sudo`), which reads as a failure of ours. Before any thread starts, point it at a private
/// folder of our own when it is unset or not a folder; when that cannot be made, leave it.
fn ensure_runtime_dir() {
    use std::os::unix::fs::PermissionsExt;
    let usable = std::env::var_os("XDG_RUNTIME_DIR")
        .map(std::path::PathBuf::from)
        .is_some_and(|p| p.is_absolute() && p.is_dir());
    if usable {
        return;
    }
    let dir = std::env::temp_dir().join("clothsort-runtime");
    let private = std::fs::create_dir_all(&dir)
        .and_then(|_| std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)));
    if private.is_ok() {
        std::env::set_var("XDG_RUNTIME_DIR", &dir);
    }
}
