//! BC checkpoints and their cache: the burnpack bytes, the sidecar report
//! (`TrainReport`), the learning curve (CSV, PNG) and `train_or_load`,
//! which reuses a cached checkpoint or trains (resuming a partial of the
//! same key) and writes the artifacts as `crate::artifacts` says: sidecars
//! first, the checkpoint last, each atomically.

use super::{config::*, eval::*, train::*};
use crate::artifacts::{Artifacts, cached_checkpoint};
use crate::bc::model::{BcModel, BcModelConfig};
use crate::error::LearnError;
use crate::progress::ProgressSink;
use burn::prelude::*;
use burn::store::{BurnpackStore, ModuleSnapshot};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The checkpoint as bytes (burnpack).
pub fn checkpoint_bytes(model: &BcModel) -> Result<Vec<u8>, LearnError> {
    let mut store = BurnpackStore::from_bytes(None);
    model
        .save_into(&mut store)
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    let bytes = store.get_bytes().map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    Ok(bytes.to_vec())
}

/// A model of `cfg`'s shape with the weights of a checkpoint.
pub fn load_checkpoint(cfg: &BcModelConfig, bytes: Vec<u8>, device: &Device) -> Result<BcModel, LearnError> {
    let mut model = cfg.init(0, device);
    let mut store = BurnpackStore::from_bytes(Some(burn::tensor::Bytes::from_bytes_vec(bytes)));
    model
        .load_from(&mut store)
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    Ok(model)
}

/// What `train_or_load` returns.
pub struct Loaded {
    pub model: BcModel,
    pub path: PathBuf,
    /// The validation metrics recorded when it was trained.
    pub report: TrainReport,
    /// True when the checkpoint came from the cache.
    pub reused: bool,
}

/// The sidecar JSON beside a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    pub key: String,
    pub config: TrainConfig,
    pub validation: OpenLoopMetrics,
    pub train_examples: usize,
    pub samples_per_second: f64,
    pub code_version: String,
}

pub(crate) fn curve_csv(curve: &[CurvePoint]) -> String {
    let mut s = String::from("step,train_loss,val_min_ade\n");
    for p in curve {
        let v = p.val_min_ade.map_or(String::new(), |v| format!("{v:.6}"));
        s.push_str(&format!("{},{:.6},{}\n", p.step, p.train_loss, v));
    }
    s
}

/// The learning curve as PNG (training loss and validation minADE against
/// the step), beside the CSV.
pub fn curve_png(path: &Path, curve: &[CurvePoint]) -> Result<(), LearnError> {
    let loss = harness_plots::Series::new(
        "train loss (WTA smooth L1 + CE)",
        curve.iter().map(|p| (p.step as f64, p.train_loss)).collect(),
    );
    let ade = harness_plots::Series::new(
        "validation minADE (m)",
        curve
            .iter()
            .filter_map(|p| p.val_min_ade.map(|v| (p.step as f64, v)))
            .collect(),
    );
    harness_plots::learning_curve_png(path, "BC learning curve", &[loss, ade]).map_err(|e| match e {
        harness_plots::PlotError::Io { path, source } => LearnError::Io { path, source },
        other => LearnError::Checkpoint(format!("learning curve plot: {other}")),
    })
}

/// Loads the cached checkpoint of `cfg` (at `checkpoint` or under the
/// cache dir by key) or trains and writes it (checkpoint, `.json` report,
/// `.curve.csv`, `.curve.png`), resuming from `<checkpoint>.partial` when
/// an interrupted run of the same key left one. `retrain` forces training
/// from scratch.
pub fn train_or_load(
    cfg: &TrainConfig,
    checkpoint: Option<&Path>,
    retrain: bool,
    progress: Option<&dyn ProgressSink>,
) -> Result<Loaded, LearnError> {
    cfg.validate()?;
    let key = cfg.key();
    let path = checkpoint
        .map(Path::to_path_buf)
        .unwrap_or_else(|| cached_checkpoint(&cache_dir(), "bc", &key));
    let report_path = path.with_extension("json");
    let device = Device::flex();
    if !retrain && path.exists() {
        let bytes = harness_core::fsio::read_bounded(&path, harness_core::fsio::MAX_CHECKPOINT_BYTES).map_err(|e| {
            LearnError::Io {
                path: path.clone(),
                source: e,
            }
        })?;
        let model = load_checkpoint(&cfg.model, bytes, &device)?;
        let report = std::fs::read_to_string(&report_path)
            .ok()
            .and_then(|s| serde_json::from_str::<TrainReport>(&s).ok())
            .filter(|r| r.key == key || checkpoint.is_some())
            .unwrap_or(TrainReport {
                key: key.clone(),
                config: cfg.clone(),
                validation: OpenLoopMetrics::default(),
                train_examples: 0,
                samples_per_second: 0.0,
                code_version: CODE_VERSION.into(),
            });
        return Ok(Loaded {
            model,
            path,
            report,
            reused: true,
        });
    }
    let partial = partial_path(&path);
    if retrain {
        // `retrain` is the escape hatch for a cache that should not be
        // trusted, so it does not trust an interrupted run either.
        let _ = std::fs::remove_file(&partial);
    }
    let trained = match train_resumable(cfg, progress, Some(&partial), None)? {
        TrainOutcome::Done(t) => t,
        TrainOutcome::Stopped { step } => {
            return Err(LearnError::Checkpoint(format!("training stopped at step {step}")));
        }
    };
    let report = TrainReport {
        key,
        config: cfg.clone(),
        validation: trained.validation.clone(),
        train_examples: trained.train_examples,
        samples_per_second: trained.samples_per_second,
        code_version: CODE_VERSION.into(),
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    curve_png(&path.with_extension("curve.png"), &trained.curve)?;
    Artifacts {
        checkpoint: &path,
        sidecars: vec![
            (report_path, json.into_bytes()),
            (path.with_extension("curve.csv"), curve_csv(&trained.curve).into_bytes()),
        ],
        checkpoint_bytes: checkpoint_bytes(&trained.model)?,
    }
    .write()?;
    Ok(Loaded {
        model: trained.model,
        path,
        report,
        reused: false,
    })
}
