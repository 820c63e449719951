//! The progress bar of every long command: one style, on stderr, hidden when not wanted.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps counting `unit`s ("frames", "splits") with their rate, the time
/// left and whatever message the caller sets (the running accuracy, say); hidden unless
/// `show`.
pub fn progress_bar(len: usize, unit: &str, show: bool) -> ProgressBar {
    let bar = if show { ProgressBar::new(len as u64) } else { ProgressBar::hidden() };
    let template = format!("{{bar:40}} {{pos}}/{{len}} {unit}, {{per_sec}}, eta {{eta}} {{msg}}");
    bar.set_style(ProgressStyle::with_template(&template).expect("progress template is valid"));
    bar
}
