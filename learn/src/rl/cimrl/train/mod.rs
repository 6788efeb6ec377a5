//! CIMRL training (Algorithm 1 of the paper, at our scale): iterations of
//! parallel closed-loop collection with the combined policy, whole
//! episodes into a FIFO buffer, then gradient updates on batches of whole
//! episodes whose Tree Backup targets are computed from a Polyak-averaged
//! target network (`targets::episode_targets`), a held-out evaluation
//! every `eval_every` iterations, and resumable checkpoints.
//!
//! Determinism: collection runs in fixed chunks of 8 episodes on rayon
//! with every RNG stream derived from (seed, scene id, iteration), results
//! are kept in chunk order, and updates run in a fixed order (one pass,
//! or `update_shards` fixed groups of episodes whose gradients are summed
//! in group order), so a run is byte-identical at any thread count and
//! across runs.
//!
//! Losses per batch (rows = stored transitions of the sampled episodes):
//! - task critic: `((Q_task(s, a) - G_task) / R_max)^2` over D_task rows
//!   (the task policy acted);
//! - risk critic: `(Q_risk(s, a) - G_risk)^2` over every row (or D_recov
//!   only, `risk_data: recovery`);
//! - policies (discrete SAC): `sum_a pi (alpha log pi - Q_task_down)` and
//!   `sum_a pi_recov (alpha_recov log pi_recov + Q_risk)`, critics
//!   detached, over every stored state; each temperature tuned toward
//!   `target_entropy_ratio * ln |A(s)|`;
//! - imitation (with `imitation_weight` > 0): `-log pi_task(label | s)`
//!   over every stored state with a label (`candidates::nearest_to_log`,
//!   the visited states included, as SAC's DAgger labels).
//!
//! Resume: every `checkpoint_every` iterations the online and target
//! networks, temperatures, iteration and curve are written atomically to
//! `<key>.partial.*`; a restarted run with the same key continues from
//! there. The buffer and Adam's moments are not saved (hundreds of MB),
//! so a resumed run is a valid continuation but not byte-identical to an
//! uninterrupted one.
//!
//! Distribution: an iteration's collection depends only on (online
//! weights, scene, RNG stream), so `Learner` splits the loop at that seam:
//! `weights_for_iteration` hands the weights out, any process collects any
//! chunk (`collect_chunks`), and `ingest_and_update` takes the episodes
//! back. `train` runs the same two halves in one process, which is why a
//! distributed run (`harness learn` + `harness collect`, see
//! docs/sharding.md) gives the same bytes.

mod collect;
mod learner;
mod resume;
mod update;

pub use collect::{CHUNK, chunk_episodes, chunks_per_iteration, collect, collect_chunks, evaluate, train_scene};
pub use learner::{IterationReport, Learner, policy_from_weights, progress_message};
pub use update::UpdateStats;

use super::model::CimrlNet;
use super::{CimrlConfig, CimrlPolicy};
use crate::LearnError;
use crate::encoding::Encoded;
use crate::rl::candidates::{CAND_DIM, Priors};
use crate::rl::nn::Curve;
use crate::rl::scenes::SceneSet;
use crate::rl::targets::{Acting, EpisodeEnd};
use burn::prelude::*;
use harness_core::{Scene, SimConfig};
use sha2::{Digest, Sha256};
use std::path::Path;
use std::time::Instant;

/// Bumped when training semantics change (part of the key). cimrl-5: the
/// throughput changes of issue 15 (the joint layer's candidate half as one
/// folded matmul, trimmed set padding) keep the bytes of the BC + lattice
/// configs but not of every config (CIMRL (BC) of suites/inhouse.yaml, 6
/// candidates per decision, trains to different weights), so checkpoints
/// of the older code are not reused.
///
/// cimrl-6: the candidate features gain the 8 terms heuristic-best scores
/// (`candidates::rule_features`, width 25 -> 33).
///
/// cimrl-7: exploration after the warm-up (`explore_rate`), the best
/// held-out network kept (`select_best`, 96 evaluation scenes), the risk
/// loss unweighted by default (`violation_weight` 1) and the calibration
/// rollouts.
pub const CODE_VERSION: &str = "cimrl-7";

/// One stored decision.
#[derive(Clone, Debug)]
pub struct StoredStep {
    pub state: Encoded,
    pub features: Vec<f32>,
    pub action: usize,
    pub reward: f32,
    pub cost: f32,
    pub acting: Acting,
    /// The imitation label: the candidate nearest the logged ego
    /// (`candidates::nearest_to_log`), None where the log has no future.
    pub label: Option<usize>,
}

impl StoredStep {
    pub fn candidates(&self) -> usize {
        self.features.len() / CAND_DIM
    }
}

/// One whole episode (the last step is the bootstrap state when `end` is
/// `TimeLimit`).
#[derive(Clone, Debug)]
pub struct StoredEpisode {
    pub steps: Vec<StoredStep>,
    pub end: EpisodeEnd,
    pub collided: bool,
    pub offroad: bool,
    pub progress_m: f64,
    pub reward: f64,
}

/// The checkpoint key: SHA-256 of (config, code version, BC key).
pub fn key(cfg: &CimrlConfig) -> String {
    let json = match crate::rl::scenes::data_key(&cfg.data) {
        None => serde_json::to_string(&(cfg, CODE_VERSION, cfg.bc.train.key())),
        Some(data) => {
            let bare = CimrlConfig {
                data: None,
                ..cfg.clone()
            };
            serde_json::to_string(&(bare, CODE_VERSION, cfg.bc.train.key(), data))
        }
    }
    .unwrap_or_default();
    harness_core::fsio::hex(&Sha256::digest(json.as_bytes()))
}

/// The state of a training run (what a resumable checkpoint holds, plus
/// the buffer and optimiser).
pub struct Trainer {
    pub cfg: CimrlConfig,
    pub online: CimrlNet,
    pub target: CimrlNet,
    pub log_alpha_task: f64,
    pub log_alpha_recov: f64,
    pub iteration: usize,
    pub curve: Curve,
    pub buffer: std::collections::VecDeque<StoredEpisode>,
    /// The best evaluated network so far: (validation score, iteration
    /// after which it was evaluated, weights).
    pub best: Option<(f64, usize, CimrlNet)>,
    pub env_steps: u64,
    pub updates: u64,
    pub collect_secs: f64,
    pub update_secs: f64,
    pub scenes: std::sync::Arc<SceneSet>,
    device: Device,
}

pub const CURVE_COLUMNS: &[&str] = &[
    "iteration",
    "env_steps",
    "updates",
    "train_reward",
    "train_collision",
    "train_offroad",
    "recovery_share",
    "loss_task",
    "loss_risk",
    "alpha_task",
    "alpha_recov",
    "eval_collision",
    "eval_offroad",
    "eval_progress",
    "eval_log_ade",
    "eval_stuck",
    "eval_score",
    "risk_on_violations",
    "risk_on_others",
    "imitation",
    "label_agreement",
];

impl Trainer {
    pub fn new(cfg: CimrlConfig) -> Result<Self, LearnError> {
        crate::allocator::tune_allocator();
        let scenes = std::sync::Arc::new(cfg.scene_set()?);
        let device = Device::flex().autodiff();
        let net = cfg.net();
        let online = net.init(cfg.seed, &device);
        let target = net.init(cfg.seed, &Device::flex());
        let a = cfg.initial_alpha.ln();
        Ok(Self {
            cfg,
            online,
            target,
            log_alpha_task: a,
            log_alpha_recov: a,
            iteration: 0,
            curve: Curve::new(CURVE_COLUMNS),
            buffer: Default::default(),
            best: None,
            env_steps: 0,
            updates: 0,
            collect_secs: 0.0,
            update_secs: 0.0,
            scenes,
            device,
        })
    }

    pub(super) fn sim(&self) -> SimConfig {
        SimConfig::default()
    }

    pub fn eval_scenes(&self) -> Vec<Scene> {
        self.scenes.eval_scenes()
    }

    /// One collection phase: `episodes_per_iteration` episodes in chunks of
    /// 8, with the current online weights.
    pub fn collect_iteration(&mut self, priors_for: &dyn Fn() -> Priors) -> Result<Vec<StoredEpisode>, LearnError> {
        let started = Instant::now();
        let policy = CimrlPolicy::new(self.online_for_inference(), self.cfg.clone(), priors_for());
        let all: Vec<usize> = (0..chunks_per_iteration(&self.cfg)).collect();
        let eps = collect_chunks(&policy, &self.scenes, self.iteration, &all)?;
        self.collect_secs += started.elapsed().as_secs_f64();
        Ok(eps)
    }

    /// The online weights on the inference device.
    pub(super) fn online_for_inference(&self) -> CimrlNet {
        self.online.valid()
    }
}

/// What a finished training produced.
pub type Trained = crate::rl::nn::Trained<CimrlNet>;

/// The CIMRL learning-curve picture.
pub const CURVE_PLOT: crate::rl::nn::CurvePlot = crate::rl::nn::CurvePlot {
    title: "CIMRL learning curve (rates per episode; eval on held-out scenes)",
    columns: &["train_collision", "eval_collision", "eval_offroad", "recovery_share"],
};

/// Trains CIMRL with the given priors. With `checkpoint`, resumable
/// partial checkpoints are written beside it (and picked up on restart);
/// `stop_after` ends early after that many iterations of this call
/// (tests of resumption), leaving the partial checkpoint in place.
pub fn train(
    cfg: &CimrlConfig,
    priors_for: &dyn Fn() -> Priors,
    checkpoint: Option<&Path>,
    progress: Option<&dyn crate::progress::ProgressSink>,
    stop_after: Option<usize>,
) -> Result<Trained, LearnError> {
    let mut learner = Learner::new(cfg, checkpoint)?;
    let bar = progress.map_or_else(indicatif::ProgressBar::hidden, |p| p.bar(cfg.iterations as u64));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "training cimrl {bar:30} {pos}/{len} iterations {msg} [{elapsed}<{eta}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(learner.iteration() as u64);
    let mut ran = 0;
    while !learner.done() {
        let it = learner.iteration();
        let eps = learner.collect_local(priors_for)?;
        let r = learner.ingest_and_update(it, eps, priors_for)?;
        bar.set_position(r.iteration as u64);
        bar.set_message(progress_message(&r));
        ran += 1;
        if stop_after == Some(ran) && !learner.done() {
            learner.save_partial()?;
            break;
        }
    }
    bar.finish_and_clear();
    if let (Some(sink), Some((score, iteration))) = (progress, learner.kept())
        && learner.done()
    {
        sink.line(&format!(
            "cimrl: keeping the network of iteration {iteration} (validation score {score:.3})"
        ));
    }
    Ok(learner.finish())
}

#[cfg(test)]
mod tests;
