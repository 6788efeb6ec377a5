//! The typed errors of harness-learn: training, checkpoints and agent
//! parameters. The CLI prints the chain; nothing here panics on bad input.

use std::path::PathBuf;

/// Why training, loading or building a learned agent failed.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("bad learning config: {0}")]
    Config(String),
    /// The agent's `params:` do not parse (unknown key, wrong type).
    #[error("{0}")]
    Params(String),
    #[error("{} is not trained yet; run `harness train` on the suite first", path.display())]
    NotTrained { path: PathBuf },
    #[error("no training example (no vehicle with a full valid future in the training scenes)")]
    NoExamples,
    #[error("training loss became non-finite at step {step}")]
    NonFiniteLoss { step: usize },
    #[error("tensor read failed: {0}")]
    Tensor(String),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}
