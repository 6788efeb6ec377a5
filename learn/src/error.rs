//! The typed errors of harness-learn: training, checkpoints and agent
//! parameters. The CLI prints the chain; nothing here panics on bad input.

use std::path::PathBuf;

/// Why training, loading or building a learned agent failed.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("bad learning config: {0}")]
    Config(String),
    /// A training config broke one of its rules (`validate`), or its
    /// recorded data did not resolve.
    #[error("bad learning config: {0}")]
    InvalidConfig(#[from] ConfigError),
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
    /// A resumable partial checkpoint that does not match its digests; its
    /// files were removed, so training again starts from scratch.
    #[error("{0}")]
    DamagedPartial(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Why a training config (`params.train:`) was rejected; every message
/// names the keys it is about.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A rule over the named keys, e.g. "gamma must be in (0, 1)".
    #[error("{0}")]
    Rule(&'static str),
    #[error("max_curvature must be in (0, {max}]")]
    MaxCurvature { max: f64 },
    /// The procedural generator's parameters, under `at` (e.g.
    /// `train.procedural`).
    #[error("{at}: {source}")]
    Procedural {
        at: &'static str,
        #[source]
        source: harness_scenarios::ParamError,
    },
    #[error("lattice: {0}")]
    Lattice(#[from] harness_agents::LatticeParamError),
    #[error("train.data: {0}")]
    Data(#[from] DataError),
    #[error("train.data selects {scenes} scenes; RL training needs at least one besides the held-out ones")]
    TooFewRecordedScenes { scenes: u64 },
}

/// Why recorded training data (`train.data:`) did not resolve.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("unknown data kind `{0}`; known kinds: log_replay")]
    UnknownKind(String),
    #[error("params: {0}")]
    Params(#[source] serde_json::Error),
    /// The `log_replay` source over the data refused (missing folder, no
    /// file, no ego) or could not read a scene.
    #[error(transparent)]
    Source(#[from] harness_scenarios::SourceError),
    /// A selected recording that does not read.
    #[error(transparent)]
    Recording(#[from] harness_scenarios::readers::ReadError),
    #[error("{}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}
