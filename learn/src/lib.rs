//! harness-learn: the learned policies and everything they need that the
//! sim core must not carry (burn, training loops, checkpoints). It owns
//! the observation encoding shared by BC, SAC and CIMRL (`encoding`), the
//! BC motion generator with its training and checkpoint cache (`bc`), and
//! the registry of learned agent kinds, which the suite resolver consults
//! after `harness_agents::build_agent` (`build_agent`). burn lives only
//! here; harness-core and harness-agents stay free of it.

pub mod bc;
pub mod encoding;
pub mod error;
pub mod rl;

use bc::train::{TrainConfig, train_or_load};
use bc::{BcAgent, BcGenerator, ModeChoice};
use harness_core::Agent;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, OnceLock};

pub use error::LearnError;

/// The learned agent kinds: (kind, summary), in a fixed order.
pub const KINDS: &[(&str, &str)] = &[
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

/// Suite `params:` of `bc_highest` / `bc_sample`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcAgentParams {
    pub train: TrainConfig,
    /// Use (and write when missing) this checkpoint instead of the cache.
    pub checkpoint: Option<PathBuf>,
    /// Train even when the checkpoint exists.
    pub retrain: bool,
}

static FORCE_RETRAIN: AtomicBool = AtomicBool::new(false);

/// Makes every learned agent built afterwards in this process train even
/// when its checkpoint exists (`harness train --retrain`).
pub fn set_force_retrain(on: bool) {
    FORCE_RETRAIN.store(on, Ordering::SeqCst);
}

thread_local! {
    /// Set while `build_agent_with(.., train: false)` runs on this thread.
    static CHECK_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// True while building agents only to check a suite: a missing checkpoint
/// then means untrained weights (never cached) instead of training.
fn check_only() -> bool {
    CHECK_ONLY.with(|c| c.get())
}

fn untrained_notice(what: &str, path: &std::path::Path) {
    eprintln!(
        "{what}: {} is not trained yet; checking with untrained weights",
        path.display()
    );
}

/// `build_agent`, or with `train = false` a check-only build: learned
/// agents whose checkpoint is missing get untrained weights instead of
/// training (`harness check`, suite tests). Existing checkpoints load.
pub fn build_agent_with(
    kind: &str,
    name: &str,
    params: &serde_json::Value,
    train: bool,
) -> Result<Option<Box<dyn Agent>>, String> {
    CHECK_ONLY.with(|c| c.set(!train));
    let built = build_agent(kind, name, params);
    CHECK_ONLY.with(|c| c.set(false));
    built
}

/// Models trained or loaded in this process, by checkpoint path: two
/// agents with one config train once, even with `retrain`.
fn memo() -> &'static Mutex<BTreeMap<PathBuf, bc::model::BcModel>> {
    static MEMO: OnceLock<Mutex<BTreeMap<PathBuf, bc::model::BcModel>>> = OnceLock::new();
    MEMO.get_or_init(|| Mutex::new(BTreeMap::new()))
}

/// Trains or loads the BC model of `params` (see `train_or_load`); prints
/// one line on stderr saying which, with the validation metrics.
pub fn bc_model(params: &BcAgentParams) -> Result<bc::model::BcModel, LearnError> {
    let cfg = &params.train;
    cfg.validate().map_err(LearnError::Config)?;
    let path = params
        .checkpoint
        .clone()
        .unwrap_or_else(|| bc::train::cache_dir().join(format!("bc-{}.bpk", &cfg.key()[..16])));
    let mut memo = memo().lock().unwrap_or_else(|e| e.into_inner());
    if let Some(m) = memo.get(&path) {
        return Ok(m.clone());
    }
    if check_only() && !path.exists() {
        untrained_notice("bc", &path);
        return Ok(cfg.model.init(cfg.seed, &burn::prelude::Device::flex()));
    }
    let retrain = params.retrain || FORCE_RETRAIN.load(Ordering::SeqCst);
    let loaded = train_or_load(cfg, Some(&path), retrain, true)?;
    let v = &loaded.report.validation;
    eprintln!(
        "bc: {} {} (validation: {} examples, minADE {:.2} m, minFDE {:.2} m, miss rate {:.1}%)",
        if loaded.reused { "reused" } else { "trained" },
        loaded.path.display(),
        v.examples,
        v.min_ade,
        v.min_fde,
        100.0 * v.miss_rate
    );
    memo.insert(path, loaded.model.clone());
    Ok(loaded.model)
}

/// Suite `params:` of `cimrl`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CimrlAgentParams {
    pub train: rl::cimrl::CimrlConfig,
    /// Use (and write when missing) this checkpoint instead of the cache.
    pub checkpoint: Option<PathBuf>,
    /// Train even when the checkpoint exists.
    pub retrain: bool,
}

fn cimrl_memo() -> &'static Mutex<BTreeMap<PathBuf, rl::cimrl::model::CimrlNet>> {
    static MEMO: OnceLock<Mutex<BTreeMap<PathBuf, rl::cimrl::model::CimrlNet>>> = OnceLock::new();
    MEMO.get_or_init(|| Mutex::new(BTreeMap::new()))
}

/// The priors of a CIMRL config (its BC generator trained or loaded).
pub fn cimrl_priors(cfg: &rl::cimrl::CimrlConfig) -> Result<rl::candidates::Priors, LearnError> {
    let bc = bc_model(&cfg.bc)?;
    Ok(rl::candidates::Priors::new(
        cfg.priors,
        BcGenerator::new("bc", bc, cfg.bc.train.model.clone()),
        cfg.lattice.clone(),
        cfg.max_candidates,
    ))
}

/// Where the CIMRL network of `params` lives: its `checkpoint`, or the
/// cache file named by its key (what `harness learn` writes, so a later
/// suite run reuses a distributed training).
pub fn cimrl_checkpoint_path(params: &CimrlAgentParams) -> PathBuf {
    let key = rl::cimrl::train::key(&params.train);
    params
        .checkpoint
        .clone()
        .unwrap_or_else(|| bc::train::cache_dir().join(format!("cimrl-{}.bpk", &key[..16])))
}

/// Trains or loads the CIMRL network of `params`: the checkpoint is keyed
/// by (config, code version, BC key); a partial checkpoint of the same key
/// is resumed. Writes the learning curve (CSV) beside the checkpoint and
/// prints one line on stderr.
pub fn cimrl_model(params: &CimrlAgentParams) -> Result<rl::cimrl::model::CimrlNet, LearnError> {
    use rl::cimrl::train;
    let cfg = &params.train;
    cfg.validate().map_err(LearnError::Config)?;
    let path = cimrl_checkpoint_path(params);
    let mut memo = cimrl_memo().lock().unwrap_or_else(|e| e.into_inner());
    if let Some(m) = memo.get(&path) {
        return Ok(m.clone());
    }
    if check_only() && !path.exists() {
        untrained_notice("cimrl", &path);
        return Ok(cfg.net().init(cfg.seed, &burn::prelude::Device::flex()));
    }
    let retrain = params.retrain || FORCE_RETRAIN.load(Ordering::SeqCst);
    let net_cfg = cfg.net();
    let device = burn::prelude::Device::flex();
    if !retrain && let Ok(bytes) = std::fs::read(&path) {
        let net = rl::nn::load_module(net_cfg.init(0, &device), bytes)?;
        eprintln!("cimrl: reused {}", path.display());
        memo.insert(path, net.clone());
        return Ok(net);
    }
    // The BC prior trains (or loads) first, outside the CIMRL timer.
    let priors = cimrl_priors(cfg)?;
    drop(priors);
    let started = std::time::Instant::now();
    let trained = train::train(
        cfg,
        &|| cimrl_priors(cfg).expect("BC prior loaded above"),
        Some(&path),
        true,
        None,
    )?;
    let curve_path = trained.write(&path, &train::CURVE_PLOT)?;
    eprintln!(
        "{}",
        trained.summary("cimrl", &path, started.elapsed().as_secs_f64(), &curve_path)
    );
    memo.insert(path, trained.net.clone());
    Ok(trained.net)
}

/// Suite `params:` of `sac`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacAgentParams {
    pub train: rl::sac::SacConfig,
    /// Use (and write when missing) this checkpoint instead of the cache.
    pub checkpoint: Option<PathBuf>,
    /// Train even when the checkpoint exists.
    pub retrain: bool,
}

fn sac_memo() -> &'static Mutex<BTreeMap<PathBuf, rl::sac::model::SacNet>> {
    static MEMO: OnceLock<Mutex<BTreeMap<PathBuf, rl::sac::model::SacNet>>> = OnceLock::new();
    MEMO.get_or_init(|| Mutex::new(BTreeMap::new()))
}

/// Trains or loads the SAC network of `params`: the checkpoint is keyed by
/// SHA-256 of (config, code version); a partial checkpoint of the same key
/// is resumed. Writes the learning curve (CSV) beside the checkpoint and
/// prints one line on stderr.
pub fn sac_model(params: &SacAgentParams) -> Result<rl::sac::model::SacNet, LearnError> {
    use rl::sac::train;
    let cfg = &params.train;
    cfg.validate().map_err(LearnError::Config)?;
    let key = train::key(cfg);
    let path = params
        .checkpoint
        .clone()
        .unwrap_or_else(|| bc::train::cache_dir().join(format!("sac-{}.bpk", &key[..16])));
    let mut memo = sac_memo().lock().unwrap_or_else(|e| e.into_inner());
    if let Some(m) = memo.get(&path) {
        return Ok(m.clone());
    }
    if check_only() && !path.exists() {
        untrained_notice("sac", &path);
        return Ok(cfg.net().init(cfg.seed, &burn::prelude::Device::flex()));
    }
    let retrain = params.retrain || FORCE_RETRAIN.load(Ordering::SeqCst);
    let device = burn::prelude::Device::flex();
    if !retrain && let Ok(bytes) = std::fs::read(&path) {
        let net = rl::nn::load_module(cfg.net().init(0, &device), bytes)?;
        eprintln!("sac: reused {}", path.display());
        memo.insert(path, net.clone());
        return Ok(net);
    }
    let started = std::time::Instant::now();
    let trained = train::train(cfg, Some(&path), true, None)?;
    let curve_path = trained.write(&path, &train::CURVE_PLOT)?;
    eprintln!(
        "{}",
        trained.summary("sac", &path, started.elapsed().as_secs_f64(), &curve_path)
    );
    memo.insert(path, trained.net.clone());
    Ok(trained.net)
}

/// Builds a learned agent of `kind`; `Ok(None)` for kinds this crate does
/// not know (the caller falls back to its own registry's error).
pub fn build_agent(kind: &str, name: &str, params: &serde_json::Value) -> Result<Option<Box<dyn Agent>>, String> {
    if kind == "cimrl" {
        let params: CimrlAgentParams = if params.is_null() {
            CimrlAgentParams::default()
        } else {
            serde_json::from_value(params.clone()).map_err(|e| e.to_string())?
        };
        let net = cimrl_model(&params).map_err(|e| e.to_string())?;
        let priors = cimrl_priors(&params.train).map_err(|e| e.to_string())?;
        let policy = rl::cimrl::CimrlPolicy::new(net, params.train.clone(), priors);
        return Ok(Some(Box::new(rl::cimrl::CimrlAgent::new(name, policy))));
    }
    if kind == "sac" {
        let params: SacAgentParams = if params.is_null() {
            SacAgentParams::default()
        } else {
            serde_json::from_value(params.clone()).map_err(|e| e.to_string())?
        };
        let net = sac_model(&params).map_err(|e| e.to_string())?;
        let policy = rl::sac::SacPolicy::new(net, params.train.clone());
        return Ok(Some(Box::new(rl::sac::SacAgent::new(name, policy))));
    }
    let choice = match kind {
        "bc_highest" => ModeChoice::Highest,
        "bc_sample" => ModeChoice::Sample,
        _ => return Ok(None),
    };
    let params: BcAgentParams = if params.is_null() {
        BcAgentParams::default()
    } else {
        serde_json::from_value(params.clone()).map_err(|e| e.to_string())?
    };
    let model = bc_model(&params).map_err(|e| e.to_string())?;
    let generator = BcGenerator::new(name, model, params.train.model.clone());
    Ok(Some(Box::new(BcAgent::new(name, generator, choice))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_kinds_are_none_and_params_are_strict() {
        assert!(build_agent("idm", "x", &serde_json::Value::Null).unwrap().is_none());
        let err = build_agent("bc_highest", "x", &serde_json::json!({"trian": {}}))
            .err()
            .unwrap();
        assert!(err.contains("trian"), "{err}");
        let err = build_agent("bc_sample", "x", &serde_json::json!({"train": {"stpes": 3}}))
            .err()
            .unwrap();
        assert!(err.contains("stpes"), "{err}");
    }
}
