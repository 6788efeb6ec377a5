//! Renders the libraries' progress on stderr: libraries report lines and
//! draw bars through `harness_learn::ProgressSink`, and the CLI, the one
//! layer that prints, decides where they go. A suite's learned agents may
//! train at the same time, so every bar joins one `MultiProgress` (each
//! on its own line) and lines print above the bars instead of through them.

/// Writes every line to stderr, above the bars of the trainings running.
#[derive(Default)]
pub struct Stderr {
    bars: indicatif::MultiProgress,
}

impl Stderr {
    pub fn new() -> Self {
        Self::default()
    }
}

impl harness_learn::ProgressSink for Stderr {
    fn line(&self, line: &str) {
        // `suspend`, not `println`: println drops the line when stderr is
        // not a terminal (CI logs), suspend just runs the print there.
        self.bars.suspend(|| eprintln!("{line}"));
    }

    fn bar(&self, len: u64) -> indicatif::ProgressBar {
        self.bars.add(indicatif::ProgressBar::new(len))
    }
}
