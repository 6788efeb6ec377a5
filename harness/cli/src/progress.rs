//! Renders the libraries' progress lines on stderr: libraries report
//! through `harness_learn::ProgressSink`, and the CLI, the one layer that
//! prints, decides where the lines go.

/// Writes every line to stderr.
pub struct Stderr;

impl harness_learn::ProgressSink for Stderr {
    fn line(&self, line: &str) {
        eprintln!("{line}");
    }
}
