//! One registry for every agent kind harness can build, learned or not,
//! and the explicit context a build runs in. Suites, `harness train`,
//! `harness check` and the distributed CIMRL commands all build through
//! `build_agent(kind, name, params, &BuildContext)`; nothing here reads a
//! process-wide switch. The non-learned kinds come from harness-agents'
//! table; the learned kinds (BC, CIMRL, SAC) share one train-or-load
//! (`trained_model` over the `Learned` trait) with the artifact convention
//! of `crate::artifacts`, and report what they did through the context's
//! `ProgressSink` instead of printing.

use crate::artifacts::{Artifacts, cache_dir, cached_checkpoint};
use crate::bc::train::TrainConfig;
use crate::bc::train::{DataContext, TrainData, resolve_data, train_or_load};
use crate::bc::{BcAgent, BcGenerator, ModeChoice};
use crate::error::LearnError;
pub use crate::progress::{ProgressSink, Silent};
use crate::rl;
use crate::{BcAgentParams, CimrlAgentParams, LearnedParams, SacAgentParams};
use burn::prelude::Device;
use harness_core::Agent;
use harness_scenarios::ScenarioSource;
use serde::de::DeserializeOwned;
use std::any::Any;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// What a learned agent does about its checkpoint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BuildMode {
    /// Load the checkpoint; a missing one is an error (`NotTrained`).
    Load,
    /// Load the checkpoint, training it first when it is missing
    /// (`harness run`, `harness train`).
    #[default]
    Train,
    /// Train even when the checkpoint exists (`harness train --retrain`).
    Retrain,
    /// Load the checkpoint when it exists, else untrained weights, never
    /// written (`harness check`, the suite tests).
    Check,
}

/// Everything an agent build may need from its caller.
pub struct BuildContext {
    /// Relative training-data paths resolve against this folder (the suite
    /// file's), like the suite's sources.
    pub suite_dir: PathBuf,
    /// Replaces every training `data_root` (the CLI's `--data-root`).
    pub data_root: Option<PathBuf>,
    /// Where checkpoints without an explicit `checkpoint:` live.
    pub cache: PathBuf,
    pub mode: BuildMode,
    pub progress: Arc<dyn ProgressSink>,
    /// Models trained or loaded in this context, by checkpoint path: two
    /// agents of one config (or CIMRL's BC prior and a BC agent) train or
    /// load once, even with `Retrain`, and even when they are built at the
    /// same time (a suite builds its agents concurrently): the first build
    /// of a path holds its slot while it trains, later ones wait for it.
    models: Mutex<BTreeMap<PathBuf, Arc<ModelSlot>>>,
}

/// One checkpoint path's model, once trained or loaded.
type ModelSlot = Mutex<Option<Arc<dyn Any + Send + Sync>>>;

impl BuildContext {
    /// A context over `$HARNESS_CACHE` (see `artifacts::cache_dir`).
    pub fn new(
        suite_dir: PathBuf,
        data_root: Option<PathBuf>,
        mode: BuildMode,
        progress: Arc<dyn ProgressSink>,
    ) -> Self {
        Self {
            suite_dir,
            data_root,
            cache: cache_dir(),
            mode,
            progress,
            models: Mutex::new(BTreeMap::new()),
        }
    }

    /// Paths relative to the current directory, no override, silent.
    pub fn standalone(mode: BuildMode) -> Self {
        Self::new(PathBuf::new(), None, mode, Arc::new(Silent))
    }

    pub fn with_cache(mut self, cache: PathBuf) -> Self {
        self.cache = cache;
        self
    }

    pub fn data_context(&self) -> DataContext {
        DataContext {
            suite_dir: self.suite_dir.clone(),
            data_root: self.data_root.clone(),
        }
    }

    /// `params` with their training data (`train.data`, a CIMRL prior's
    /// too) resolving in this context; every build and key goes through
    /// this, so relative data paths never depend on the working directory.
    pub fn bind<L: Learned>(&self, params: &LearnedParams<L::Config>) -> LearnedParams<L::Config>
    where
        L::Config: Clone,
    {
        let mut bound = params.clone();
        L::set_data_context(&mut bound.train, &self.data_context());
        bound
    }

    /// The slot of `path` (created empty on first use).
    fn slot(&self, path: &Path) -> Arc<ModelSlot> {
        let mut models = self.models.lock().unwrap_or_else(|e| e.into_inner());
        Arc::clone(models.entry(path.to_path_buf()).or_default())
    }
}

/// Why an agent could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error("unknown agent kind `{kind}`; known kinds: {known}")]
    UnknownKind { kind: String, known: String },
    #[error("bad params for agent kind `{kind}`: {message}")]
    BadParams { kind: String, message: String },
    #[error("bad params for agent kind `{kind}`: {source}")]
    Learn {
        kind: String,
        #[source]
        source: LearnError,
    },
}

/// One registered agent kind.
#[derive(Clone, Copy, Debug)]
pub struct AgentKind {
    pub kind: &'static str,
    pub summary: &'static str,
    /// Trains (or loads) a checkpoint when built.
    pub learned: bool,
}

type LearnedBuild = fn(&str, &serde_json::Value, &BuildContext) -> Result<Box<dyn Agent>, LearnError>;

/// The learned kinds: (kind, summary), in a fixed order.
pub const LEARNED_KINDS: &[(&str, &str)] = &[
    (
        "bc_highest",
        "learned multimodal BC trajectory generator (burn), executes the most probable of 6 modes",
    ),
    (
        "bc_sample",
        "learned multimodal BC trajectory generator (burn), samples a mode by probability (seeded)",
    ),
    (
        "cimrl",
        "CIMRL: recovery RL over BC (or BC + lane-lattice) candidate trajectories, trained in harness",
    ),
    (
        "sac",
        "continuous SAC: tanh-Gaussian policy over (acceleration, curvature), twin critics, trained in harness",
    ),
];

/// The build of each of `LEARNED_KINDS`, in its order.
const LEARNED_BUILDS: [LearnedBuild; 4] = [
    |name, p, ctx| build_bc(name, p, ctx, ModeChoice::Highest),
    |name, p, ctx| build_bc(name, p, ctx, ModeChoice::Sample),
    build_cimrl,
    build_sac,
];

fn learned_build(kind: &str) -> Option<LearnedBuild> {
    let i = LEARNED_KINDS.iter().position(|(k, _)| *k == kind)?;
    Some(LEARNED_BUILDS[i])
}

/// Every agent kind harness knows: the non-learned ones, then the learned.
pub fn kinds() -> Vec<AgentKind> {
    let plain = harness_agents::registry().iter().map(|k| AgentKind {
        kind: k.kind,
        summary: k.summary,
        learned: false,
    });
    let learned = LEARNED_KINDS.iter().map(|(kind, summary)| AgentKind {
        kind,
        summary,
        learned: true,
    });
    plain.chain(learned).collect()
}

/// True when `kind` is a learned kind.
pub fn is_learned(kind: &str) -> bool {
    learned_build(kind).is_some()
}

/// Builds the agent of `kind`, named `name` (its row in reports); learned
/// kinds train or load their checkpoint as `ctx.mode` says.
pub fn build_agent(
    kind: &str,
    name: &str,
    params: &serde_json::Value,
    ctx: &BuildContext,
) -> Result<Box<dyn Agent>, BuildError> {
    if let Some(build) = learned_build(kind) {
        return build(name, params, ctx).map_err(|e| match e {
            LearnError::Params(message) => BuildError::BadParams {
                kind: kind.to_string(),
                message,
            },
            source => BuildError::Learn {
                kind: kind.to_string(),
                source,
            },
        });
    }
    harness_agents::build_agent(kind, name, params).map_err(|e| match e {
        harness_agents::RegistryError::UnknownKind { kind, .. } => BuildError::UnknownKind {
            kind,
            known: kinds().iter().map(|k| k.kind).collect::<Vec<_>>().join(", "),
        },
        // The message stays a string here: the suite resolver finds the
        // offending key's position in it.
        harness_agents::RegistryError::BadParams { kind, source } => BuildError::BadParams {
            kind,
            message: source.to_string(),
        },
    })
}

/// The most training replicates one suite row may ask for.
pub const MAX_REPLICATES: u32 = 64;

/// The seed replicate `k` trains with in place of a configured `seed`:
/// replicate 0 keeps it, replicate k > 0 derives a new one from (seed, k),
/// so adding replicates never changes the ones already trained.
pub fn replicate_seed(seed: u64, k: u32) -> u64 {
    if k == 0 {
        seed
    } else {
        harness_core::rng::mix(&[seed, k as u64, harness_core::rng::stable_hash("replicate")])
    }
}

/// The suite `params:` of replicate `k` of a learned row of `kind`: every
/// training seed of its config replaced by its replicate's (`own_seed`,
/// from the row's `seeds:`, names the kind's own `train.seed` instead);
/// CIMRL's BC prior becomes BC replicate k (its seed derived the same way),
/// so a CIMRL replicate is paired with the BC replicate of the same k. Only
/// the seeds change, so everything else keeps its key. A row with an
/// explicit `checkpoint:` cannot be replicated (its runs would share one file).
pub fn replicate_params(
    kind: &str,
    params: &serde_json::Value,
    k: u32,
    own_seed: Option<u64>,
) -> Result<serde_json::Value, BuildError> {
    let bad = |message: String| BuildError::BadParams {
        kind: kind.to_string(),
        message,
    };
    // (the effective seed, the prior's seed where there is one), and the checkpoint.
    let (seed, prior_seed, checkpoint) = match parse_learned(kind, params) {
        None => return Err(bad(format!("`replicates` is for learned kinds, not `{kind}`"))),
        Some(Err(e)) => return Err(bad(e.to_string())),
        Some(Ok(LearnedSuiteParams::Bc(p))) => (p.train.seed, None, p.checkpoint),
        Some(Ok(LearnedSuiteParams::Cimrl(p))) => {
            if p.train.bc.checkpoint.is_some() {
                return Err(bad(
                    "`replicates` needs cached checkpoints: the BC prior's `checkpoint` names one file".into(),
                ));
            }
            (p.train.seed, Some(p.train.bc.train.seed), p.checkpoint)
        }
        Some(Ok(LearnedSuiteParams::Sac(p))) => (p.train.seed, None, p.checkpoint),
    };
    if checkpoint.is_some() {
        return Err(bad(
            "`replicates` needs cached checkpoints: `checkpoint` names one file for every run".into(),
        ));
    }
    let mut out = if params.is_null() {
        serde_json::json!({})
    } else {
        params.clone()
    };
    let set_seed = |v: &mut serde_json::Value, path: &[&str], seed: u64| {
        let mut at = v;
        for key in path {
            if !at.get(*key).is_some_and(serde_json::Value::is_object) {
                at[*key] = serde_json::json!({});
            }
            at = &mut at[*key];
        }
        at["seed"] = serde_json::json!(seed);
    };
    set_seed(
        &mut out,
        &["train"],
        own_seed.unwrap_or_else(|| replicate_seed(seed, k)),
    );
    if let Some(prior) = prior_seed {
        set_seed(&mut out, &["train", "bc", "train"], replicate_seed(prior, k));
    }
    Ok(out)
}

/// A kind's suite `params:` (defaults when absent); unknown keys are errors.
pub fn parse_params<T: DeserializeOwned + Default>(params: &serde_json::Value) -> Result<T, LearnError> {
    if params.is_null() {
        Ok(T::default())
    } else {
        serde_json::from_value(params.clone()).map_err(|e| LearnError::Params(e.to_string()))
    }
}

fn build_bc(
    name: &str,
    params: &serde_json::Value,
    ctx: &BuildContext,
    choice: ModeChoice,
) -> Result<Box<dyn Agent>, LearnError> {
    let params = ctx.bind::<Bc>(&parse_params(params)?);
    let model = trained_model::<Bc>(&params, ctx)?;
    let generator = BcGenerator::new(name, model, params.train.model.clone());
    Ok(Box::new(BcAgent::new(name, generator, choice)))
}

fn build_cimrl(name: &str, params: &serde_json::Value, ctx: &BuildContext) -> Result<Box<dyn Agent>, LearnError> {
    let params = ctx.bind::<Cimrl>(&parse_params(params)?);
    let net = trained_model::<Cimrl>(&params, ctx)?;
    let priors = cimrl_priors(&params.train, ctx)?;
    let policy = rl::cimrl::CimrlPolicy::new(net, params.train.clone(), priors);
    Ok(Box::new(rl::cimrl::CimrlAgent::new(name, policy)))
}

fn build_sac(name: &str, params: &serde_json::Value, ctx: &BuildContext) -> Result<Box<dyn Agent>, LearnError> {
    let params = ctx.bind::<Sac>(&parse_params(params)?);
    let net = trained_model::<Sac>(&params, ctx)?;
    let policy = rl::sac::SacPolicy::new(net, params.train.clone());
    Ok(Box::new(rl::sac::SacAgent::new(name, policy)))
}

/// A learned kind, as the generic train-or-load sees it. Its suite
/// `params:` are a `LearnedParams` of its training config.
pub trait Learned {
    /// The training config (`params.train:`), part of the checkpoint key.
    type Config;
    type Model: Clone + Send + Sync + 'static;
    /// The checkpoint file name's prefix (`bc`, `cimrl`, `sac`).
    const PREFIX: &'static str;
    /// Makes the config's relative training-data paths resolve in `ctx`.
    fn set_data_context(cfg: &mut Self::Config, ctx: &DataContext);
    /// The config's own recorded training data, if any.
    fn data(cfg: &Self::Config) -> Option<&TrainData>;
    fn validate(cfg: &Self::Config) -> Result<(), LearnError>;
    /// The checkpoint key (SHA-256 hex of config, code version, data).
    fn key(cfg: &Self::Config) -> String;
    /// Weights of the config's shape, never trained (check builds).
    fn untrained(cfg: &Self::Config) -> Self::Model;
    /// Loads the checkpoint at `path`; returns the model and a report line.
    fn load(cfg: &Self::Config, path: &Path, ctx: &BuildContext) -> Result<(Self::Model, String), LearnError>;
    /// Trains (resuming a partial of the same key unless `retrain`) and
    /// writes the artifacts at `path`; returns the model and a report line.
    fn train(
        cfg: &Self::Config,
        path: &Path,
        retrain: bool,
        ctx: &BuildContext,
    ) -> Result<(Self::Model, String), LearnError>;
}

/// Where the checkpoint of `params` lives: its `checkpoint:`, or the cache
/// file named by its key.
pub fn checkpoint_path<L: Learned>(params: &LearnedParams<L::Config>, ctx: &BuildContext) -> PathBuf
where
    L::Config: Clone,
{
    match &params.checkpoint {
        Some(p) => p.clone(),
        None => cached_checkpoint(&ctx.cache, L::PREFIX, &L::key(&ctx.bind::<L>(params).train)),
    }
}

/// The checkpoint file a learned agent of `kind` with suite `params` trains
/// or loads in `ctx` (`None` for a kind that does not learn, or params
/// that do not parse); its learning curve sits beside it (`.curve.csv`).
pub fn agent_checkpoint(kind: &str, params: &serde_json::Value, ctx: &BuildContext) -> Option<PathBuf> {
    Some(match parse_learned(kind, params)?.ok()? {
        LearnedSuiteParams::Bc(p) => checkpoint_path::<Bc>(&p, ctx),
        LearnedSuiteParams::Cimrl(p) => checkpoint_path::<Cimrl>(&p, ctx),
        LearnedSuiteParams::Sac(p) => checkpoint_path::<Sac>(&p, ctx),
    })
}

/// A learned kind's suite `params:`, parsed into its own type.
enum LearnedSuiteParams {
    Bc(BcAgentParams),
    Cimrl(CimrlAgentParams),
    Sac(SacAgentParams),
}

/// `params` of `kind` parsed (`None` for a kind that does not learn).
fn parse_learned(kind: &str, params: &serde_json::Value) -> Option<Result<LearnedSuiteParams, LearnError>> {
    Some(match kind {
        "bc_highest" | "bc_sample" => parse_params(params).map(LearnedSuiteParams::Bc),
        "cimrl" => parse_params(params).map(LearnedSuiteParams::Cimrl),
        "sac" => parse_params(params).map(LearnedSuiteParams::Sac),
        _ => return None,
    })
}

/// The one train-or-load of every learned kind: remembered in `ctx`, else
/// loaded, trained or left untrained as `ctx.mode` (and the agent's own
/// `retrain:`) says; one line on the progress sink says which.
pub fn trained_model<L: Learned>(params: &LearnedParams<L::Config>, ctx: &BuildContext) -> Result<L::Model, LearnError>
where
    L::Config: Clone,
{
    let params = &ctx.bind::<L>(params);
    {
        let cfg = &params.train;
        L::validate(cfg)?;
        let path = checkpoint_path::<L>(params, ctx);
        // Held until the model is in the slot: a concurrent build of the
        // same checkpoint waits here instead of training it a second time.
        // (Builds only ever wait on a prior's slot while holding their
        // own, CIMRL on BC, so the waits cannot form a cycle.)
        let slot = ctx.slot(&path);
        let mut slot = slot.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(model) = slot.as_ref().and_then(|m| m.downcast_ref::<L::Model>()) {
            return Ok(model.clone());
        }
        // The data source's notices (files skipped as unsupported).
        if let Some(Ok(resolved)) = L::data(cfg).map(resolve_data) {
            for w in resolved.source.warnings() {
                ctx.progress.line(&w);
            }
        }
        let exists = path.exists();
        match ctx.mode {
            BuildMode::Check if !exists => {
                ctx.progress.line(&format!(
                    "{}: {} is not trained yet; checking with untrained weights",
                    L::PREFIX,
                    path.display()
                ));
                return Ok(L::untrained(cfg));
            }
            BuildMode::Load if !exists => return Err(LearnError::NotTrained { path }),
            _ => {}
        }
        let retrain = params.retrain || ctx.mode == BuildMode::Retrain;
        let in_cache = params.checkpoint.is_none();
        // A cached checkpoint that fails its digest is trained again with a
        // notice; a user's `checkpoint:` file that fails it is an error.
        let verified = |path: &Path| -> Result<bool, LearnError> {
            match crate::artifacts::verify_checkpoint(path, in_cache) {
                Ok(()) => Ok(true),
                Err(e) if in_cache => {
                    ctx.progress.line(&format!("notice: {e}; training it again"));
                    Ok(false)
                }
                Err(e) => Err(e),
            }
        };
        let (model, line) = if exists && !retrain && verified(&path)? {
            L::load(cfg, &path, ctx)?
        } else {
            // One trainer per checkpoint across processes: a second one
            // waits, then loads what the first wrote.
            let (_lock, waited) = crate::artifacts::TrainLock::acquire(&path)?;
            if waited && path.exists() && !retrain && verified(&path)? {
                L::load(cfg, &path, ctx)?
            } else {
                L::train(cfg, &path, retrain, ctx)?
            }
        };
        ctx.progress.line(&line);
        *slot = Some(Arc::new(model.clone()));
        Ok(model)
    }
}

/// The behaviour-cloned motion generator (`bc_highest`, `bc_sample`, and
/// CIMRL's prior).
pub struct Bc;

impl Learned for Bc {
    type Config = TrainConfig;
    type Model = crate::bc::model::BcModel;
    const PREFIX: &'static str = "bc";

    fn data(cfg: &Self::Config) -> Option<&TrainData> {
        cfg.data.as_ref()
    }
    fn set_data_context(cfg: &mut TrainConfig, ctx: &DataContext) {
        cfg.set_data_context(ctx);
    }
    fn validate(cfg: &TrainConfig) -> Result<(), LearnError> {
        Ok(cfg.validate()?)
    }
    fn key(cfg: &TrainConfig) -> String {
        cfg.key()
    }
    fn untrained(cfg: &TrainConfig) -> Self::Model {
        cfg.model.init(cfg.seed, &Device::flex())
    }
    fn load(cfg: &TrainConfig, path: &Path, ctx: &BuildContext) -> Result<(Self::Model, String), LearnError> {
        bc_train_or_load(cfg, path, false, ctx)
    }
    fn train(
        cfg: &TrainConfig,
        path: &Path,
        retrain: bool,
        ctx: &BuildContext,
    ) -> Result<(Self::Model, String), LearnError> {
        bc_train_or_load(cfg, path, retrain, ctx)
    }
}

/// BC's loading and training are one function (`bc::train::train_or_load`
/// loads an existing checkpoint with its sidecar's validation metrics,
/// which the report line shows).
fn bc_train_or_load(
    cfg: &TrainConfig,
    path: &Path,
    retrain: bool,
    ctx: &BuildContext,
) -> Result<(crate::bc::model::BcModel, String), LearnError> {
    let loaded = train_or_load(cfg, Some(path), retrain, Some(ctx.progress.as_ref()))?;
    let v = &loaded.report.validation;
    let line = format!(
        "bc: {} {} (validation: {} examples, minADE {:.2} m, minFDE {:.2} m, miss rate {:.1}%)",
        if loaded.reused { "reused" } else { "trained" },
        loaded.path.display(),
        v.examples,
        v.min_ade,
        v.min_fde,
        100.0 * v.miss_rate
    );
    Ok((loaded.model, line))
}

/// The CIMRL network (its BC prior is a `Bc` model of `train.bc`).
pub struct Cimrl;

impl Learned for Cimrl {
    type Config = rl::cimrl::CimrlConfig;
    type Model = rl::cimrl::model::CimrlNet;
    const PREFIX: &'static str = "cimrl";

    fn data(cfg: &Self::Config) -> Option<&TrainData> {
        cfg.data.as_ref()
    }
    fn set_data_context(cfg: &mut Self::Config, ctx: &DataContext) {
        cfg.set_data_context(ctx);
    }
    fn validate(cfg: &Self::Config) -> Result<(), LearnError> {
        Ok(cfg.check()?)
    }
    fn key(cfg: &Self::Config) -> String {
        rl::cimrl::train::key(cfg)
    }
    fn untrained(cfg: &Self::Config) -> Self::Model {
        cfg.net().init(cfg.seed, &Device::flex())
    }
    fn load(cfg: &Self::Config, path: &Path, _: &BuildContext) -> Result<(Self::Model, String), LearnError> {
        load_rl(cfg.net().init(0, &Device::flex()), path, Self::PREFIX)
    }
    fn train(
        cfg: &Self::Config,
        path: &Path,
        _retrain: bool,
        ctx: &BuildContext,
    ) -> Result<(Self::Model, String), LearnError> {
        // The BC prior trains (or loads) first, outside the CIMRL timer;
        // the trainer's later calls find it remembered in `ctx`.
        drop(cimrl_priors(cfg, ctx)?);
        let started = Instant::now();
        let priors_for = || cimrl_priors(cfg, ctx).expect("BC prior loaded above");
        let trained = again_if_partial_damaged(ctx, || {
            rl::cimrl::train::train(cfg, &priors_for, Some(path), Some(ctx.progress.as_ref()), None)
        })?;
        let sidecars = cimrl_calibration_sidecar(cfg, &trained.net, path, priors_for(), ctx.progress.as_ref())?;
        let curve = write_rl_artifacts(
            path,
            &trained,
            &rl::cimrl::train::CURVE_PLOT,
            cfg,
            &Self::key(cfg),
            sidecars,
        )?;
        let line = trained.summary(Self::PREFIX, path, started.elapsed().as_secs_f64(), &curve);
        Ok((trained.net, line))
    }
}

/// Runs an RL training; when it refused a damaged partial checkpoint
/// (`LearnError::DamagedPartial`: the trainer removed it), says so and
/// trains once more, from scratch.
fn again_if_partial_damaged<T>(ctx: &BuildContext, train: impl Fn() -> Result<T, LearnError>) -> Result<T, LearnError> {
    match train() {
        Err(LearnError::DamagedPartial(notice)) => {
            ctx.progress.line(&format!("notice: {notice}"));
            train()
        }
        other => other,
    }
}

/// The continuous SAC policy.
pub struct Sac;

impl Learned for Sac {
    type Config = rl::sac::SacConfig;
    type Model = rl::sac::model::SacNet;
    const PREFIX: &'static str = "sac";

    fn data(cfg: &Self::Config) -> Option<&TrainData> {
        cfg.data.as_ref()
    }
    fn set_data_context(cfg: &mut Self::Config, ctx: &DataContext) {
        cfg.set_data_context(ctx);
    }
    fn validate(cfg: &Self::Config) -> Result<(), LearnError> {
        Ok(cfg.validate()?)
    }
    fn key(cfg: &Self::Config) -> String {
        rl::sac::train::key(cfg)
    }
    fn untrained(cfg: &Self::Config) -> Self::Model {
        cfg.net().init(cfg.seed, &Device::flex())
    }
    fn load(cfg: &Self::Config, path: &Path, _: &BuildContext) -> Result<(Self::Model, String), LearnError> {
        load_rl(cfg.net().init(0, &Device::flex()), path, Self::PREFIX)
    }
    fn train(
        cfg: &Self::Config,
        path: &Path,
        _retrain: bool,
        ctx: &BuildContext,
    ) -> Result<(Self::Model, String), LearnError> {
        let started = Instant::now();
        let trained = again_if_partial_damaged(ctx, || {
            rl::sac::train::train(cfg, Some(path), Some(ctx.progress.as_ref()), None)
        })?;
        let curve = write_rl_artifacts(
            path,
            &trained,
            &rl::sac::train::CURVE_PLOT,
            cfg,
            &Self::key(cfg),
            Vec::new(),
        )?;
        let line = trained.summary(Self::PREFIX, path, started.elapsed().as_secs_f64(), &curve);
        Ok((trained.net, line))
    }
}

/// An RL network of `shape`'s shape with the checkpoint's weights, and its
/// report line.
fn load_rl<N: burn::prelude::Module>(shape: N, path: &Path, prefix: &str) -> Result<(N, String), LearnError> {
    let bytes = harness_core::fsio::read_bounded(path, harness_core::fsio::MAX_CHECKPOINT_BYTES).map_err(|source| {
        LearnError::Io {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let net = rl::nn::load_module(shape, bytes)?;
    Ok((net, format!("{prefix}: reused {}", path.display())))
}

/// The risk calibration of a trained CIMRL network (`rl::cimrl::
/// calibration`) as the sidecar written beside `checkpoint` (none with
/// `calib_scenes: 0`), its summary on `progress`.
pub fn cimrl_calibration_sidecar(
    cfg: &rl::cimrl::CimrlConfig,
    net: &rl::cimrl::model::CimrlNet,
    checkpoint: &Path,
    priors: rl::candidates::Priors,
    progress: &dyn crate::progress::ProgressSink,
) -> Result<Vec<(PathBuf, Vec<u8>)>, LearnError> {
    if cfg.calib_scenes == 0 {
        return Ok(Vec::new());
    }
    let scenes = cfg.scene_set()?.calibration_scenes(cfg.calib_scenes);
    let policy = rl::cimrl::CimrlPolicy::new(net.clone(), cfg.clone(), priors);
    let calib = rl::cimrl::calibration::calibrate(&policy, &scenes, harness_core::SimConfig::default())?;
    progress.line(&format!(
        "cimrl: risk calibration on {} held-out scenes: ECE {:.3}, AUROC {}",
        calib.scenes,
        calib.ece,
        calib.auroc.map_or("n/a".into(), |a| format!("{a:.3}"))
    ));
    let json = serde_json::to_vec_pretty(&calib).map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    Ok(vec![(calibration_path(checkpoint), json)])
}

/// Where the risk calibration of a CIMRL checkpoint lives
/// (`cimrl-<key>.calib.json` beside `cimrl-<key>.bpk`).
pub fn calibration_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("calib.json")
}

/// An RL training's artifacts: the config sidecar (config and key), the
/// learning curve (CSV, PNG), `extra` sidecars (path, bytes), then the
/// checkpoint; returns the CSV path.
pub fn write_rl_artifacts<N: burn::prelude::Module>(
    path: &Path,
    trained: &rl::nn::Trained<N>,
    plot: &rl::nn::CurvePlot,
    config: &impl serde::Serialize,
    key: &str,
    extra: Vec<(PathBuf, Vec<u8>)>,
) -> Result<PathBuf, LearnError> {
    let csv = path.with_extension("curve.csv");
    trained
        .curve
        .write_png(&path.with_extension("curve.png"), plot.title, plot.columns)?;
    let json = serde_json::to_vec_pretty(&serde_json::json!({"key": key, "config": config}))
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    Artifacts {
        checkpoint: path,
        sidecars: vec![
            (path.with_extension("json"), json),
            (csv.clone(), trained.curve.csv().into_bytes()),
        ]
        .into_iter()
        .chain(extra)
        .collect(),
        checkpoint_bytes: rl::nn::module_bytes(&trained.net)?,
    }
    .write()?;
    Ok(csv)
}

/// The BC model of `params`, trained or loaded in `ctx`.
pub fn bc_model(params: &BcAgentParams, ctx: &BuildContext) -> Result<crate::bc::model::BcModel, LearnError> {
    trained_model::<Bc>(params, ctx)
}

/// The CIMRL network of `params`, trained or loaded in `ctx`.
pub fn cimrl_model(params: &CimrlAgentParams, ctx: &BuildContext) -> Result<rl::cimrl::model::CimrlNet, LearnError> {
    trained_model::<Cimrl>(params, ctx)
}

/// The SAC network of `params`, trained or loaded in `ctx`.
pub fn sac_model(params: &SacAgentParams, ctx: &BuildContext) -> Result<rl::sac::model::SacNet, LearnError> {
    trained_model::<Sac>(params, ctx)
}

/// The priors of a CIMRL config (its BC generator trained or loaded in `ctx`).
pub fn cimrl_priors(cfg: &rl::cimrl::CimrlConfig, ctx: &BuildContext) -> Result<rl::candidates::Priors, LearnError> {
    let bc = bc_model(&cfg.bc, ctx)?;
    Ok(rl::candidates::Priors::new(
        cfg.priors,
        BcGenerator::new("bc", bc, cfg.bc.train.model.clone()),
        cfg.lattice.clone(),
        cfg.max_candidates,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_registry_lists_every_kind_once_and_params_are_strict() {
        let names: Vec<&str> = kinds().iter().map(|k| k.kind).collect();
        assert_eq!(
            names,
            [
                "expert",
                "constant_velocity",
                "idm",
                "heuristic_best",
                "bc_highest",
                "bc_sample",
                "cimrl",
                "sac"
            ]
        );
        let ctx = BuildContext::standalone(BuildMode::Check);
        let err = build_agent("mtr", "x", &serde_json::Value::Null, &ctx)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("unknown agent kind `mtr`") && err.ends_with("bc_sample, cimrl, sac"),
            "{err}"
        );
        for (kind, params) in [
            ("bc_highest", serde_json::json!({"trian": {}})),
            ("bc_sample", serde_json::json!({"train": {"stpes": 3}})),
            ("cimrl", serde_json::json!({"train": {"iteratons": 3}})),
            ("sac", serde_json::json!({"chekpoint": "x"})),
            ("idm", serde_json::json!({"desired_sped": 3})),
        ] {
            let err = build_agent(kind, "x", &params, &ctx).err().unwrap();
            assert!(matches!(err, BuildError::BadParams { .. }), "{kind}: {err}");
        }
    }

    #[test]
    fn load_mode_refuses_a_missing_checkpoint_and_check_mode_writes_nothing() {
        let dir = std::env::temp_dir().join(format!("harness-registry-{}", std::process::id()));
        let load = BuildContext::standalone(BuildMode::Load).with_cache(dir.clone());
        let err = build_agent("sac", "sac", &serde_json::Value::Null, &load)
            .err()
            .unwrap();
        assert!(
            matches!(
                &err,
                BuildError::Learn {
                    source: LearnError::NotTrained { .. },
                    ..
                }
            ),
            "{err}"
        );
        let check = BuildContext::standalone(BuildMode::Check).with_cache(dir.clone());
        build_agent("sac", "sac", &serde_json::Value::Null, &check).unwrap();
        assert!(!dir.exists(), "a check build wrote into the cache");
    }

    /// Collects the progress lines.
    struct Lines(Mutex<Vec<String>>);

    impl ProgressSink for Lines {
        fn line(&self, line: &str) {
            self.0.lock().unwrap().push(line.to_string());
        }
    }

    #[test]
    fn agents_of_one_checkpoint_built_at_once_train_it_once() {
        let dir = std::env::temp_dir().join(format!("harness-registry-once-{}", std::process::id()));
        let lines = Arc::new(Lines(Mutex::new(Vec::new())));
        let ctx = BuildContext::new(PathBuf::new(), None, BuildMode::Train, lines.clone()).with_cache(dir.clone());
        let params = serde_json::json!({"train": {
            "scenes": 4, "steps": 6, "batch": 8, "eval_every": 3, "validation_every": 2,
            "step_stride": 30, "model": {"hidden": 16}
        }});
        // bc_highest and bc_sample of one config, three builds at once.
        let built: Vec<String> = std::thread::scope(|s| {
            let handles: Vec<_> = ["bc_highest", "bc_sample", "bc_highest"]
                .into_iter()
                .map(|kind| {
                    let (ctx, params) = (&ctx, &params);
                    s.spawn(move || build_agent(kind, kind, params, ctx).map(|a| a.name().to_string()))
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap().unwrap()).collect()
        });
        assert_eq!(built, ["bc_highest", "bc_sample", "bc_highest"]);
        let lines = lines.0.lock().unwrap().clone();
        let trained = lines.iter().filter(|l| l.starts_with("bc: trained")).count();
        assert_eq!(trained, 1, "one training for three builds of one checkpoint: {lines:?}");
        assert!(!lines.iter().any(|l| l.starts_with("bc: reused")), "{lines:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn replicates_keep_replicate_zero_and_pair_cimrl_with_its_bc_replicate() {
        let bc = serde_json::json!({"train": {"scenes": 4, "seed": 7}});
        // Replicate 0 keeps the configured seed; k > 0 derive from (seed, k).
        let r0 = replicate_params("bc_highest", &bc, 0, None).unwrap();
        assert_eq!(r0["train"]["seed"], 7);
        let r1 = replicate_params("bc_highest", &bc, 1, None).unwrap();
        assert_eq!(r1["train"]["seed"], replicate_seed(7, 1));
        assert_eq!(r1["train"]["scenes"], 4, "only the seed changes");
        assert_ne!(replicate_seed(7, 1), replicate_seed(7, 2));
        assert_ne!(replicate_seed(7, 1), 7);
        // A default seed (SAC's 13) is derived from too; a named seed wins.
        let sac = replicate_params("sac", &serde_json::Value::Null, 2, None).unwrap();
        assert_eq!(sac["train"]["seed"], replicate_seed(13, 2));
        let named = replicate_params("sac", &serde_json::Value::Null, 2, Some(99)).unwrap();
        assert_eq!(named["train"]["seed"], 99);
        // CIMRL replicate k: its own seed and its BC prior's, each derived.
        let c = replicate_params("cimrl", &serde_json::json!({"train": {"bc": bc}}), 3, None).unwrap();
        assert_eq!(c["train"]["seed"], replicate_seed(11, 3));
        assert_eq!(c["train"]["bc"]["train"]["seed"], replicate_seed(7, 3));
        assert_eq!(c["train"]["bc"]["train"]["scenes"], 4);
        // Whose BC replicate 3 has the same checkpoint as the BC row's.
        let ctx = BuildContext::standalone(BuildMode::Check);
        let bc3: BcAgentParams = parse_params(&replicate_params("bc_highest", &bc, 3, None).unwrap()).unwrap();
        let prior: CimrlAgentParams = parse_params(&c).unwrap();
        assert_eq!(
            checkpoint_path::<Bc>(&bc3, &ctx),
            checkpoint_path::<Bc>(&prior.train.bc, &ctx)
        );
        // Replicate 0 of a default row has the default row's checkpoint.
        let d: BcAgentParams =
            parse_params(&replicate_params("bc_highest", &serde_json::Value::Null, 0, None).unwrap()).unwrap();
        assert_eq!(
            checkpoint_path::<Bc>(&d, &ctx),
            checkpoint_path::<Bc>(&BcAgentParams::default(), &ctx)
        );
        for (kind, params) in [
            ("idm", serde_json::Value::Null),
            ("bc_highest", serde_json::json!({"checkpoint": "one.bpk"})),
            ("cimrl", serde_json::json!({"train": {"bc": {"checkpoint": "bc.bpk"}}})),
            ("bc_highest", serde_json::json!({"trian": {}})),
        ] {
            let err = replicate_params(kind, &params, 1, None).unwrap_err();
            assert!(matches!(err, BuildError::BadParams { .. }), "{kind}: {err}");
        }
    }

    #[test]
    fn a_replicate_is_trained_once_and_more_replicates_train_only_the_new_ones() {
        let dir = std::env::temp_dir().join(format!("harness-registry-reps-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let params = serde_json::json!({"train": {
            "scenes": 4, "steps": 4, "batch": 8, "eval_every": 2, "validation_every": 2,
            "step_stride": 30, "model": {"hidden": 16}
        }});
        let build = |n: u32| -> Vec<String> {
            let lines = Arc::new(Lines(Mutex::new(Vec::new())));
            let ctx = BuildContext::new(PathBuf::new(), None, BuildMode::Train, lines.clone()).with_cache(dir.clone());
            for k in 0..n {
                let p = replicate_params("bc_highest", &params, k, None).unwrap();
                build_agent("bc_highest", "bc", &p, &ctx).unwrap();
            }
            lines.0.lock().unwrap().clone()
        };
        let count = |lines: &[String], what: &str| lines.iter().filter(|l| l.starts_with(what)).count();
        let first = build(2);
        assert_eq!(count(&first, "bc: trained"), 2, "{first:?}");
        let checkpoints = || {
            std::fs::read_dir(&dir)
                .unwrap()
                .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "bpk"))
                .count()
        };
        assert_eq!(checkpoints(), 2, "each replicate its own checkpoint");
        let second = build(3);
        assert_eq!(
            count(&second, "bc: trained"),
            1,
            "only the new replicate trains: {second:?}"
        );
        assert_eq!(count(&second, "bc: reused"), 2, "{second:?}");
        assert_eq!(checkpoints(), 3);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
