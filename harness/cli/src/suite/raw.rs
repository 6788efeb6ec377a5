//! The suite YAML exactly as written (`RawSuite` and its parts), parsed
//! strictly: unknown keys are errors, every value keeps its position
//! (`Spanned`) for the resolver's file:line:column messages.

use super::*;

/// The suite as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSuite {
    /// Suite name (output folder, report titles): one safe file name.
    pub name: Spanned<String>,
    #[serde(default)]
    pub description: Option<String>,
    /// Root seed every RNG stream of the run derives from.
    #[serde(default)]
    pub seed: u64,
    /// Episodes per (scene, agent); more than 1 only matters for stochastic agents.
    #[serde(default)]
    pub episodes: Option<Spanned<u32>>,
    #[serde(default)]
    pub sim: RawSim,
    pub scenarios: Spanned<Vec<Spanned<RawSource>>>,
    pub agents: Spanned<Vec<RawAgent>>,
    #[serde(default)]
    pub tables: Vec<Spanned<TableSpec>>,
    #[serde(default)]
    pub gates: Vec<Spanned<GateSpec>>,
    #[serde(default)]
    pub output: RawOutput,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawSim {
    /// Steps between decisions (5 = 2 Hz decisions; default).
    pub action_repeat: Option<Spanned<usize>>,
    /// `log_playback` (default) or `{idm: {...}}` for reactive objects.
    pub other_agents: OtherAgents,
}

impl Default for RawSim {
    fn default() -> Self {
        Self {
            action_repeat: None,
            other_agents: OtherAgents::LogPlayback,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawOutput {
    /// Also write steps.parquet with the ego state of every simulated step.
    pub steps: bool,
}

/// One scenario source as written: a source (`kind:`), a mix of sources
/// (`kind: mix` with `mix:`) or an include (`include:` instead of `kind:`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSource {
    /// Source name (reports break results down by it); defaults to the kind.
    #[serde(default)]
    pub name: Option<Spanned<String>>,
    /// Source kind (`procedural`; see `harness_scenarios::source::SOURCE_KINDS`,
    /// plus `mix` and `mined`, resolved here).
    #[serde(default)]
    pub kind: Option<Spanned<String>>,
    /// Number of scenes (for dataset kinds: at most this many).
    #[serde(default)]
    pub count: Option<Spanned<u64>>,
    /// Seed of the source; defaults to the seed of the file declaring it.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Kind-specific parameters.
    #[serde(default)]
    pub params: Option<Spanned<Value>>,
    /// A sweep. Grid: parameter path (dots into `params`, e.g.
    /// `initial_gap` or `base.params.lanes`) -> values; every combination
    /// becomes a source named `name[path=value,...]`. Random: `{random: N,
    /// params: {path: {min, max} | [values]}}`, N points drawn from the
    /// source seed, named the same way.
    #[serde(default)]
    pub sweep: Option<Spanned<Value>>,
    /// Another suite file (relative to this one) whose sources to include.
    #[serde(default)]
    pub include: Option<Spanned<String>>,
    /// With `include:`, only the sources of these entry names.
    #[serde(default)]
    pub sources: Option<Spanned<Vec<String>>>,
    /// The components of a `kind: mix`.
    #[serde(default)]
    pub mix: Option<Spanned<Vec<Spanned<RawSource>>>>,
    /// A component's share of its mix's `count`.
    #[serde(default)]
    pub weight: Option<Spanned<f64>>,
}

/// A suite file read for its sources only (`include:`): the other keys are
/// not this suite's business (they are checked when that suite runs).
#[derive(Debug, Deserialize)]
pub(super) struct RawSourceFile {
    #[serde(default)]
    pub(super) seed: u64,
    pub(super) scenarios: Vec<Spanned<RawSource>>,
}

/// One agent as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAgent {
    /// Row name in reports; defaults to the kind. Unique within the suite,
    /// one safe file name (recordings/<agent>/).
    #[serde(default)]
    pub name: Option<Spanned<String>>,
    /// Registry kind (`harness agents` lists them).
    pub kind: Spanned<String>,
    #[serde(default)]
    pub params: Option<Spanned<serde_json::Value>>,
    /// Learned kinds: train the row this many times (1..=64, default 1),
    /// each run its own cached checkpoint, all evaluated on the same scenes
    /// and episodes; reports show the spread over runs.
    #[serde(default)]
    pub replicates: Option<Spanned<i64>>,
    /// Learned kinds: the `train.seed` of each replicate, in order (the
    /// default: replicate 0 keeps the configured seed, replicate k derives
    /// one from (seed, k)). Without `replicates`, one replicate per seed.
    #[serde(default)]
    pub seeds: Option<Spanned<Vec<u64>>>,
}
