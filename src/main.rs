use clap::Parser;
use clothsort::cli::{run, Cli};

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        // One line, no backtrace: the message says what to fix.
        eprintln!("clothsort: error: {e}");
        std::process::exit(e.exit_code());
    }
}
