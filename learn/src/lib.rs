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

/// Builds a learned agent of `kind`; `Ok(None)` for kinds this crate does
/// not know (the caller falls back to its own registry's error).
pub fn build_agent(kind: &str, name: &str, params: &serde_json::Value) -> Result<Option<Box<dyn Agent>>, String> {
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
