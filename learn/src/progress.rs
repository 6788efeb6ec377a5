//! Where the library's progress lines go. Training and checkpoint loading
//! report what they did (reused, trained, resumed, a partial checkpoint
//! ignored) through a `ProgressSink`; the CLI renders the lines, tests and
//! tools drop or collect them. Nothing in this crate prints.

/// Receives one line of progress at a time.
pub trait ProgressSink: Send + Sync {
    fn line(&self, line: &str);
}

/// Drops every line.
pub struct Silent;

impl ProgressSink for Silent {
    fn line(&self, _: &str) {}
}
