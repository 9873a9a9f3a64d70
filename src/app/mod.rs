//! The commands: clap definitions, training, evaluation and plots. The only
//! layer that knows all the others.

pub mod cli;
mod demos;
pub mod eval;
mod fly;
mod lab;
pub mod oracle_cache;
pub mod plot;
pub mod summary;
pub mod train;

/// A progress bar for long work (hidden when `show` is false, e.g. without
/// a terminal, where the commands log instead).
pub fn progress_bar(
    show: bool,
    len: usize,
    template: &str,
    prefix: String,
) -> indicatif::ProgressBar {
    let bar = if show {
        indicatif::ProgressBar::new(len as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(prefix);
    bar
}
