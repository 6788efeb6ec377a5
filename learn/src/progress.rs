//! Where the library's progress goes. Training and checkpoint loading
//! report what they did (reused, trained, resumed, a partial checkpoint
//! ignored) through a `ProgressSink`, and take their progress bars from it;
//! the CLI renders both (several trainings may run at once, so their bars
//! must share one display), tests and tools drop or collect them. Nothing
//! in this crate prints.

/// Receives one line of progress at a time, and hands out the bars of
/// long work.
pub trait ProgressSink: Send + Sync {
    fn line(&self, line: &str);

    /// A bar of `len` steps for one training; by default indicatif's own
    /// (drawn on stderr when it is a terminal).
    fn bar(&self, len: u64) -> indicatif::ProgressBar {
        indicatif::ProgressBar::new(len)
    }
}

/// Drops every line but draws the bars (the example tools, which print
/// their own results).
pub struct BarsOnly;

impl ProgressSink for BarsOnly {
    fn line(&self, _: &str) {}
}

/// Drops every line and draws no bar.
pub struct Silent;

impl ProgressSink for Silent {
    fn line(&self, _: &str) {}

    fn bar(&self, _: u64) -> indicatif::ProgressBar {
        indicatif::ProgressBar::hidden()
    }
}
