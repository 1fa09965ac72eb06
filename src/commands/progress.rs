//! The progress bar every long command shows on stderr (hidden with `--quiet`).

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `total` `unit`s led by `what`; hidden when `quiet`.
pub fn bar(total: u64, quiet: bool, unit: &str, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total);
    let template = format!("{{msg}} [{{bar:30}}] {{pos}}/{{len}} {unit}, {{elapsed}} elapsed, eta {{eta}}");
    bar.set_style(
        ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}
