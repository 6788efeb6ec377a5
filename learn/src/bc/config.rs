//! How BC trains: `TrainConfig` (suite `params.train:` of the BC agents),
//! the recorded-data selection `TrainData`, and the checkpoint key, which
//! hashes the config with the code version, the burn version and (for
//! recorded data) the selected files' content.

use super::data::*;
use crate::bc::model::BcModelConfig;
use crate::error::ConfigError;
use harness_scenarios::ProceduralParams;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Bump when a change to the encoding, model or training changes what a
/// config produces: it is part of every checkpoint key.
pub const CODE_VERSION: &str = "bc-1";

/// A miss: the best mode's final error above this, m.
pub const MISS_THRESHOLD: f64 = 2.0;

/// How to train (suite `params.train:` of the BC agents).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Procedural scenes generated for training and validation.
    pub scenes: u64,
    /// Seed of the training scenes, the weights and the batch order. Keep
    /// it different from the evaluation suite's seed.
    pub seed: u64,
    /// Optimiser steps.
    pub steps: usize,
    /// Examples per step.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Decision steps of the examples: every `step_stride` steps from the
    /// scene's current index.
    pub step_stride: usize,
    /// Scene `i` is validation iff `i % validation_every == validation_every - 1`.
    pub validation_every: u64,
    /// Steps between validation points of the learning curve.
    pub eval_every: usize,
    /// The generator's parameters for the training scenes.
    pub procedural: ProceduralParams,
    pub model: BcModelConfig,
    /// Train on recorded logs instead of the procedural corpus (`scenes`
    /// and `procedural` are then unused). Absent by default, and then not
    /// serialized, so the default config keeps its checkpoint key.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub data: Option<TrainData>,
    /// Groups each batch is split into, each with its own forward and
    /// backward (on its own core where there is one), gradients summed in
    /// group order before one Adam step. 1 (the default) is the single
    /// pass; more gives the same loss with another float summation order,
    /// so other weights. Left out of the serialised form while 1, so
    /// existing checkpoint keys stay.
    #[serde(skip_serializing_if = "crate::pools::is_one_pass")]
    pub shards: usize,
    /// Perturbed copies of the procedural training examples (`Perturb`);
    /// absent by default, and then not serialized, so existing keys stay.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub perturb: Option<Perturb>,
}

/// DART-style noise on the training examples (procedural corpus,
/// training scenes only; validation stays clean): each example gets
/// `copies` more in which the centre vehicle's pose is displaced sideways
/// by up to `lateral_m` (its history with it), its heading turned by up to
/// `yaw_rad` and its speed scaled by up to `1 +- speed_frac` (uniform
/// draws from an RNG derived from (seed, scene, vehicle, step, copy)).
/// The label is the logged future with the sideways displacement fading
/// to 0 over `return_s`, seen from the displaced pose: a way back to the
/// log. Open-loop examples come only from the log, so BC's modes never
/// show how to recover from the drift closed loop produces; CIMRL (BC)
/// can only pick among those modes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Perturb {
    pub copies: usize,
    pub lateral_m: f64,
    pub yaw_rad: f64,
    pub speed_frac: f64,
    pub return_s: f64,
}

impl Default for Perturb {
    fn default() -> Self {
        Self {
            copies: 1,
            lateral_m: 1.0,
            yaw_rad: 0.1,
            speed_frac: 0.2,
            return_s: 2.0,
        }
    }
}

/// Recorded training data (`train.data:`): the recordings a scenario
/// source of real logs selects.
///
/// ```yaml
/// data:
///   kind: log_replay           # the only kind so far
///   params:                    # a log_replay source's params, every filter
///     format: commonroad
///     data_root: ../shared/data/commonroad
///     files: [ngsim/USA_US101-1*]
///     ego: every_vehicle
///     min_length: 40
///     limit: 500
///   examples: every_vehicle    # or source_egos
/// ```
///
/// Relative `data_root`s resolve against the suite folder of the
/// selection's `context` (which the build context sets, see
/// `registry::BuildContext::bind`), else the current directory; its
/// override (the CLI's `--data-root`), else `HARNESS_DATA_ROOT` from the
/// environment, replaces `data_root` as for sources.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainData {
    pub kind: String,
    pub params: serde_json::Value,
    #[serde(default)]
    pub examples: ExampleVehicles,
    /// Where this selection resolves. Not a suite key and never
    /// serialized (so not part of checkpoint keys or sidecars); the
    /// default is the current directory without an override.
    #[serde(skip)]
    pub context: DataContext,
}

impl TrainData {
    /// A selection of `kind` with `params`, resolving in the current directory.
    pub fn new(kind: impl Into<String>, params: serde_json::Value, examples: ExampleVehicles) -> Self {
        Self {
            kind: kind.into(),
            params,
            examples,
            context: DataContext::default(),
        }
    }
}

/// Which vehicles of the selected recordings become training examples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExampleVehicles {
    /// Every recorded vehicle of every recording that has a source scene
    /// (as for procedural scenes), each with the route the log_replay
    /// reader would give it as the ego, over the whole recording.
    #[default]
    EveryVehicle,
    /// Only the source's egos (its `ego`, `object_types` and `min_length`
    /// filters pick them), each in its own scene.
    SourceEgos,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            scenes: 200,
            seed: 7,
            steps: 1500,
            batch: 64,
            lr: 1e-3,
            step_stride: 10,
            validation_every: 10,
            eval_every: 250,
            procedural: ProceduralParams::default(),
            model: BcModelConfig::default(),
            data: None,
            shards: 1,
            perturb: None,
        }
    }
}

impl TrainConfig {
    /// Makes relative training-data paths resolve in `ctx`.
    pub fn set_data_context(&mut self, ctx: &DataContext) {
        if let Some(data) = &mut self.data {
            data.context = ctx.clone();
        }
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        self.model.validate()?;
        self.procedural.validate().map_err(|source| ConfigError::Procedural {
            at: "train.procedural",
            source,
        })?;
        if self.scenes < 2 || self.scenes > 100_000 {
            return Err(ConfigError::Rule("train.scenes must be in 2..=100000"));
        }
        if self.batch == 0 || self.batch > 4096 || self.step_stride == 0 || self.eval_every == 0 {
            return Err(ConfigError::Rule(
                "train.batch in 1..=4096, train.step_stride and train.eval_every > 0",
            ));
        }
        if !(1..=16).contains(&self.shards) {
            return Err(ConfigError::Rule("train.shards must be in 1..=16"));
        }
        if self.validation_every < 2 {
            return Err(ConfigError::Rule("train.validation_every must be >= 2"));
        }
        if !(self.lr.is_finite() && self.lr > 0.0 && self.lr < 1.0) {
            return Err(ConfigError::Rule("train.lr must be in (0, 1)"));
        }
        if self.perturb.is_some() && self.data.is_some() {
            return Err(ConfigError::Rule(
                "train.perturb applies to the procedural corpus only, not to train.data",
            ));
        }
        if let Some(p) = &self.perturb {
            let ok = |v: f64, max: f64| v.is_finite() && (0.0..=max).contains(&v);
            if !((1..=8).contains(&p.copies)
                && ok(p.lateral_m, 5.0)
                && ok(p.yaw_rad, 1.0)
                && ok(p.speed_frac, 0.9)
                && p.return_s.is_finite()
                && p.return_s > 0.0)
            {
                return Err(ConfigError::Rule(
                    "train.perturb: copies in 1..=8, lateral_m in [0, 5], yaw_rad in [0, 1], speed_frac in [0, 0.9], return_s > 0",
                ));
            }
        }
        if let Some(data) = &self.data {
            resolve_data(data)?;
        }
        Ok(())
    }

    /// The checkpoint key: SHA-256 of (this config, the code version, the
    /// burn version), hex; with recorded `data`, also of the data's content
    /// (every selected file's relative path, size and bytes), so changed
    /// data retrains, while `data_root` itself is left out (the same files
    /// elsewhere, or through `--data-root`, share the checkpoint).
    pub fn key(&self) -> String {
        let json = match &self.data {
            None => serde_json::to_string(&(self, CODE_VERSION, "burn-0.22.1")),
            Some(data) => {
                let mut cfg = self.clone();
                if let Some(TrainData {
                    params: serde_json::Value::Object(m),
                    ..
                }) = &mut cfg.data
                {
                    m.remove("data_root");
                }
                let content = resolve_data(data).map_or_else(|e| format!("unresolved: {e}"), |r| r.fingerprint.clone());
                serde_json::to_string(&(cfg, CODE_VERSION, "burn-0.22.1", content))
            }
        }
        .unwrap_or_default();
        let digest = Sha256::digest(json.as_bytes());
        harness_core::fsio::hex(&digest)
    }

    pub(crate) fn is_validation(&self, index: u64) -> bool {
        index % self.validation_every == self.validation_every - 1
    }
}
