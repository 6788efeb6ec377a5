//! harness-learn: the learned policies and everything they need that the
//! sim core must not carry (burn, training loops, checkpoints). It owns
//! the observation encoding shared by BC, SAC and CIMRL (`encoding`), the
//! BC motion generator with its training (`bc`), the RL learners (`rl`),
//! the artifact convention of every checkpoint (`artifacts`) and the one
//! registry of agent kinds, learned or not, with its explicit
//! `BuildContext` and generic train-or-load (`registry`). burn lives only
//! here; harness-core and harness-agents stay free of it.

pub mod allocator;
pub mod artifacts;
pub mod bc;
pub mod encoding;
pub mod error;
pub mod infer;
pub mod pools;
pub mod progress;
pub mod registry;
pub mod rl;

use bc::train::TrainConfig;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

pub use error::LearnError;
pub use progress::ProgressSink;
pub use registry::{BuildContext, BuildError, BuildMode};

/// The learned agent kinds: (kind, summary), in a fixed order (the
/// registry's `kinds()` lists them after the non-learned ones).
pub const KINDS: &[(&str, &str)] = registry::LEARNED_KINDS;

/// The learned agent of `kind` built in the standalone context, `Ok(None)`
/// for other kinds: the entry point of the learners' own tests; suites
/// build through `registry::build_agent` with their context.
pub fn build_agent(
    kind: &str,
    name: &str,
    params: &serde_json::Value,
) -> Result<Option<Box<dyn harness_core::Agent>>, registry::BuildError> {
    if !registry::is_learned(kind) {
        return Ok(None);
    }
    registry::build_agent(kind, name, params, standalone()).map(Some)
}

/// Suite `params:` of a learned kind: its training config (part of the
/// checkpoint key), an explicit checkpoint, and whether to retrain.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnedParams<C> {
    pub train: C,
    /// Use (and write when missing) this checkpoint instead of the cache.
    pub checkpoint: Option<PathBuf>,
    /// Train even when the checkpoint exists.
    pub retrain: bool,
}

/// Suite `params:` of `bc_highest` / `bc_sample`.
pub type BcAgentParams = LearnedParams<TrainConfig>;
/// Suite `params:` of `cimrl`.
pub type CimrlAgentParams = LearnedParams<rl::cimrl::CimrlConfig>;
/// Suite `params:` of `sac`.
pub type SacAgentParams = LearnedParams<rl::sac::SacConfig>;

/// The context of callers that have none (examples, benches): paths
/// relative to the current directory, training when missing, silent. One
/// per process, so its remembered models are shared between calls (a
/// CIMRL trainer asks for its priors many times).
fn standalone() -> &'static BuildContext {
    static CONTEXT: std::sync::OnceLock<BuildContext> = std::sync::OnceLock::new();
    CONTEXT.get_or_init(|| BuildContext::standalone(BuildMode::Train))
}

/// The BC model of `params` in the standalone context; builds for a suite
/// go through `registry::bc_model` with theirs.
pub fn bc_model(params: &BcAgentParams) -> Result<bc::model::BcModel, LearnError> {
    registry::bc_model(params, standalone())
}

/// The CIMRL priors of `cfg` in the standalone context (see `bc_model`).
pub fn cimrl_priors(cfg: &rl::cimrl::CimrlConfig) -> Result<rl::candidates::Priors, LearnError> {
    registry::cimrl_priors(cfg, standalone())
}
