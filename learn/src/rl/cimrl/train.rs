//! CIMRL training (Algorithm 1 of the paper, at our scale): iterations of
//! parallel closed-loop collection with the combined policy, whole
//! episodes into a FIFO buffer, then gradient updates on batches of whole
//! episodes whose Tree Backup targets are computed from a Polyak-averaged
//! target network (`targets::episode_targets`), a held-out evaluation
//! every `eval_every` iterations, and resumable checkpoints.
//!
//! Determinism: collection runs in fixed chunks of 8 episodes on rayon
//! with every RNG stream derived from (seed, scene id, iteration), results
//! are kept in chunk order, and updates run on one thread in a fixed
//! order, so a run is byte-identical at any thread count and across runs.
//!
//! Losses per batch (rows = stored transitions of the sampled episodes):
//! - task critic: `((Q_task(s, a) - G_task) / R_max)^2` over D_task rows
//!   (the task policy acted);
//! - risk critic: `(Q_risk(s, a) - G_risk)^2` over every row (or D_recov
//!   only, `risk_data: recovery`);
//! - policies (discrete SAC): `sum_a pi (alpha log pi - Q_task_down)` and
//!   `sum_a pi_recov (alpha_recov log pi_recov + Q_risk)`, critics
//!   detached, over every stored state; each temperature tuned toward
//!   `target_entropy_ratio * ln |A(s)|`.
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

use super::model::CimrlNet;
use super::{CimrlAgent, CimrlConfig, CimrlPolicy, RiskData, Scored, candidate_tensor};
use crate::LearnError;
use crate::bc::model::BcInput;
use crate::encoding::Encoded;
use crate::rl::candidates::{CAND_DIM, Priors};
use crate::rl::env::Env;
use crate::rl::nn::{Curve, PartialFiles, load_module, module_bytes, polyak, scalar, values};
use crate::rl::scenes::SceneSet;
use crate::rl::targets::{Acting, EpisodeEnd, StepValues, episode_targets, suppressed};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use harness_core::rng::{HarnessRng, derive_rng, mix, rng_from_seed};
use harness_core::{Scene, SceneGeometry, SimConfig};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Bumped when training semantics change (part of the key).
pub const CODE_VERSION: &str = "cimrl-4";

/// One stored decision.
#[derive(Clone, Debug)]
pub struct StoredStep {
    pub state: Encoded,
    pub features: Vec<f32>,
    pub action: usize,
    pub reward: f32,
    pub cost: f32,
    pub acting: Acting,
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

fn sample(p: &[f64], rng: &mut HarnessRng) -> usize {
    crate::bc::pick_by_probability(p, harness_core::rng::unit_f64(rng))
}

/// Episodes of the combined policy (sampling) on `scenes`, one per scene,
/// in lock-step batches. `uniform` replaces the policy by a uniform draw
/// over the candidates (warm-up).
pub fn collect(
    policy: &CimrlPolicy,
    scenes: &[Scene],
    rngs: &mut [HarnessRng],
    sim: SimConfig,
    uniform: bool,
) -> Result<Vec<StoredEpisode>, LearnError> {
    let cfg = &policy.cfg;
    let geos: Vec<SceneGeometry> = scenes.iter().map(SceneGeometry::new).collect();
    let mut envs: Vec<Env> = scenes
        .iter()
        .zip(&geos)
        .map(|(s, g)| Env::new(s, g, sim, cfg.reward.clone()))
        .collect();
    let mut eps: Vec<StoredEpisode> = (0..envs.len())
        .map(|_| StoredEpisode {
            steps: Vec::new(),
            end: EpisodeEnd::TimeLimit,
            collided: false,
            offroad: false,
            progress_m: 0.0,
            reward: 0.0,
        })
        .collect();
    let mut finished = vec![false; envs.len()];
    loop {
        let live: Vec<usize> = (0..envs.len()).filter(|&k| !finished[k]).collect();
        if live.is_empty() {
            break;
        }
        let scored: Vec<Scored> = {
            let obs: Vec<_> = live.iter().map(|&k| envs[k].observation()).collect();
            policy.score(&obs).map_err(|e| LearnError::Config(e.to_string()))?
        };
        for (s, &k) in scored.into_iter().zip(&live) {
            let n = s.candidates.len();
            let (acting, pi) = s.policy(cfg.eps_risk, cfg.recovery);
            let a = if n == 0 {
                0
            } else if uniform {
                (rngs[k].next_u64() % n as u64) as usize
            } else {
                sample(&pi, &mut rngs[k])
            };
            let bootstrap = envs[k].done();
            let (reward, cost) = if bootstrap || n == 0 {
                (0.0, 0.0)
            } else {
                let o = envs[k].step(&s.candidates[a].to_action());
                eps[k].collided |= o.collided;
                eps[k].offroad |= o.offroad;
                eps[k].progress_m += o.progress_m;
                eps[k].reward += o.progress;
                if o.violation_end {
                    eps[k].end = EpisodeEnd::Violation;
                }
                (o.progress, o.cost)
            };
            if n > 0 {
                eps[k].steps.push(StoredStep {
                    state: s.state,
                    features: s.features,
                    action: a,
                    reward: reward as f32,
                    cost: cost as f32,
                    acting,
                });
            }
            if bootstrap || n == 0 || eps[k].end == EpisodeEnd::Violation {
                finished[k] = true;
            }
        }
    }
    // An episode that ended without a bootstrap row (no candidates at the
    // end) has nothing to bootstrap from: treat its end as terminal.
    for e in &mut eps {
        if e.end == EpisodeEnd::TimeLimit && e.steps.len() < 2 {
            e.end = EpisodeEnd::Violation;
        }
    }
    Ok(eps)
}

pub use crate::rl::env::evaluate;

/// Episodes per collection chunk: one lock-step batch of the policy's
/// forward passes. Chunks are independent (own scenes, own RNG streams),
/// which is what lets any chunk run on any machine.
pub const CHUNK: usize = 8;

/// Collection chunks of one iteration (the last may be short).
pub fn chunks_per_iteration(cfg: &CimrlConfig) -> usize {
    cfg.episodes_per_iteration.div_ceil(CHUNK)
}

/// The episode indices of chunk `c` of an iteration.
pub fn chunk_episodes(cfg: &CimrlConfig, c: usize) -> std::ops::Range<usize> {
    (c * CHUNK).min(cfg.episodes_per_iteration)..((c + 1) * CHUNK).min(cfg.episodes_per_iteration)
}

/// The training scene of an iteration's episode.
pub fn train_scene(cfg: &CimrlConfig, scenes: &SceneSet, iteration: usize, e: usize) -> Scene {
    scenes.train_scene((iteration * cfg.episodes_per_iteration + e) as u64)
}

/// The episodes of `chunks` (chunk indices, see `chunk_episodes`) of
/// iteration `iteration`, collected with `policy` (the online weights of
/// that iteration), in the order of `chunks`. Every chunk is one lock-step
/// batch with RNG streams `derive_rng(seed, scene id, iteration,
/// "cimrl-collect")`, so a chunk gives the same episodes, bit for bit,
/// whether it is collected alone, with others or in another process.
pub fn collect_chunks(
    policy: &CimrlPolicy,
    scenes: &SceneSet,
    iteration: usize,
    chunks: &[usize],
) -> Result<Vec<StoredEpisode>, LearnError> {
    let cfg = &policy.cfg;
    let uniform = iteration < cfg.warmup_iterations;
    let seed = cfg.seed;
    let sim = SimConfig::default();
    let per_chunk: Result<Vec<Vec<StoredEpisode>>, LearnError> = chunks
        .par_iter()
        .map(|&c| {
            let scenes: Vec<Scene> = chunk_episodes(cfg, c)
                .map(|e| train_scene(cfg, scenes, iteration, e))
                .collect();
            let mut rngs: Vec<HarnessRng> = scenes
                .iter()
                .map(|s| derive_rng(seed, &s.id, iteration as u64, "cimrl-collect"))
                .collect();
            collect(policy, &scenes, &mut rngs, sim, uniform)
        })
        .collect();
    Ok(per_chunk?.into_iter().flatten().collect())
}

/// Losses of one update, for the curve.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpdateStats {
    pub task: f64,
    pub risk: f64,
    pub pi_task: f64,
    pub pi_recov: f64,
    pub entropy_task: f64,
    pub entropy_recov: f64,
    /// Mean Q_risk of the taken action on rows that violated / did not.
    pub risk_violations: f64,
    pub risk_others: f64,
}

struct Batch {
    n_max: usize,
    state: BcInput,
    cands: Tensor<3>,
    mask: Vec<f32>,
}

fn batch_tensors(rows: &[&StoredStep], cfg: &CimrlConfig, device: &Device) -> Batch {
    let refs: Vec<&Encoded> = rows.iter().map(|r| &r.state).collect();
    let state = BcInput::from_encoded(&cfg.encoder, &refs, device);
    let frefs: Vec<&[f32]> = rows.iter().map(|r| r.features.as_slice()).collect();
    let (cands, n_max) = candidate_tensor(&frefs, device);
    let mut mask = vec![0f32; rows.len() * n_max];
    for (r, row) in rows.iter().enumerate() {
        for a in 0..row.candidates() {
            mask[r * n_max + a] = 1.0;
        }
    }
    Batch {
        n_max,
        state,
        cands,
        mask,
    }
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
    pub env_steps: u64,
    pub updates: u64,
    pub collect_secs: f64,
    pub update_secs: f64,
    pub scenes: std::sync::Arc<SceneSet>,
    device: Device,
}

/// The resumable part of a trainer.
#[derive(Serialize, Deserialize)]
struct PartialMeta {
    iteration: usize,
    log_alpha_task: f64,
    log_alpha_recov: f64,
    curve: Curve,
    env_steps: u64,
    updates: u64,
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
    "risk_on_violations",
    "risk_on_others",
];

impl Trainer {
    pub fn new(cfg: CimrlConfig) -> Result<Self, LearnError> {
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
            env_steps: 0,
            updates: 0,
            collect_secs: 0.0,
            update_secs: 0.0,
            scenes,
            device,
        })
    }

    fn sim(&self) -> SimConfig {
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
    fn online_for_inference(&self) -> CimrlNet {
        self.online.valid()
    }

    /// One gradient update on `episodes` (whole episodes).
    pub fn update(
        &mut self,
        episodes: &[&StoredEpisode],
        optim: &mut ModuleOptimizer,
    ) -> Result<UpdateStats, LearnError> {
        let started = Instant::now();
        let cfg = self.cfg.clone();
        let rows: Vec<&StoredStep> = episodes.iter().flat_map(|e| e.steps.iter()).collect();
        let inner = Device::flex();
        // The target network's pass (for the targets) and the online
        // forward with gradients are independent: on two cores they run
        // side by side. Each is the same computation on its own thread as
        // it would be alone, so the bytes do not depend on the pool size.
        let d = &self.device;
        let (target_side, ob) = rayon::join(
            || -> Result<_, LearnError> {
                let tb = batch_tensors(&rows, &cfg, &inner);
                let t_out = self.target.forward(&tb.state, tb.cands);
                Ok((
                    values(t_out.q_task)?,
                    values(t_out.q_risk)?,
                    values(t_out.task_logits)?,
                    values(t_out.recov_logits)?,
                ))
            },
            || {
                let ob = batch_tensors(&rows, &cfg, d);
                let out = self.online.forward(&ob.state, ob.cands.clone());
                (ob, out)
            },
        );
        let (qt, qr, lt, lr) = target_side?;
        let (ob, out) = ob;
        let n_max = ob.n_max;
        let mut g_task = vec![0f32; rows.len()];
        let mut g_risk = vec![0f32; rows.len()];
        let mut w_task = vec![0f32; rows.len()];
        let mut w_risk = vec![0f32; rows.len()];
        let mut violation_rows = vec![false; rows.len()];
        let mut r0 = 0;
        let backup = cfg.backup();
        for e in episodes {
            let steps: Vec<StepValues> = e
                .steps
                .iter()
                .enumerate()
                .map(|(k, s)| {
                    let r = r0 + k;
                    let n = s.candidates();
                    let row = |v: &[f32]| {
                        v[r * n_max..r * n_max + n]
                            .iter()
                            .map(|x| *x as f64)
                            .collect::<Vec<f64>>()
                    };
                    StepValues {
                        q_task: row(&qt),
                        q_risk: row(&qr),
                        task_logits: row(&lt),
                        recov_logits: row(&lr),
                        action: s.action,
                        reward: s.reward as f64,
                        cost: s.cost as f64,
                    }
                })
                .collect();
            let g = episode_targets(&steps, e.end, &backup);
            for (k, (gt, gr)) in g.iter().enumerate() {
                let r = r0 + k;
                g_task[r] = *gt as f32;
                g_risk[r] = *gr as f32;
                let s = &e.steps[k];
                w_task[r] = (s.acting == Acting::Task) as u8 as f32;
                let weight = if s.cost > 0.0 { cfg.violation_weight as f32 } else { 1.0 };
                w_risk[r] = weight
                    * match cfg.risk_data {
                        RiskData::All => 1.0,
                        RiskData::Recovery => (s.acting == Acting::Recovery) as u8 as f32,
                    };
                violation_rows[r] = s.cost > 0.0;
            }
            r0 += e.steps.len();
        }

        let b = rows.len();
        let mut onehot = vec![0f32; b * n_max];
        for (r, s) in rows.iter().enumerate() {
            onehot[r * n_max + s.action] = 1.0;
        }
        let t2 = |v: Vec<f32>, c: usize| Tensor::<2>::from_data(TensorData::new(v, [b, c]), d);
        let onehot = t2(onehot, n_max);
        let mask = t2(ob.mask.clone(), n_max);
        let r_max = cfg.r_max();
        let q_sel = (out.q_task.clone() * onehot.clone()).sum_dim(1);
        let risk_sel = (out.q_risk.clone() * onehot).sum_dim(1);
        let wt_sum = w_task.iter().sum::<f32>().max(1.0) as f64;
        let wr_sum = w_risk.iter().sum::<f32>().max(1.0) as f64;
        let task_err = (q_sel - t2(g_task, 1)).div_scalar(r_max);
        let loss_task = (task_err.clone() * task_err * t2(w_task, 1)).sum().div_scalar(wt_sum);
        let risk_err = risk_sel - t2(g_risk, 1);
        let loss_risk = (risk_err.clone() * risk_err * t2(w_risk, 1)).sum().div_scalar(wr_sum);

        // Policy targets from the online critics, detached.
        let oqt = values(out.q_task.clone().detach())?;
        let oqr = values(out.q_risk.clone().detach())?;
        // How the risk critic separates the taken actions that violated
        // from the rest (a learning-curve diagnostic).
        let (mut risk_v, mut n_v, mut risk_o, mut n_o) = (0.0, 0usize, 0.0, 0usize);
        for (r, s) in rows.iter().enumerate() {
            let q = oqr[r * n_max + s.action] as f64;
            if violation_rows[r] {
                (risk_v, n_v) = (risk_v + q, n_v + 1);
            } else {
                (risk_o, n_o) = (risk_o + q, n_o + 1);
            }
        }
        let qd: Vec<f32> = oqt
            .iter()
            .zip(&oqr)
            .map(|(t, r)| suppressed(*t as f64, *r as f64, cfg.suppress_tau, cfg.suppress_rho) as f32)
            .collect();
        let qd = t2(qd, n_max);
        let q_risk_detached = out.q_risk.clone().detach();
        let neg = (mask.clone() - 1.0).mul_scalar(1e9);
        let logp_task = log_softmax(out.task_logits + neg.clone(), 1);
        let logp_recov = log_softmax(out.recov_logits + neg, 1);
        let p_task = logp_task.clone().exp() * mask.clone();
        let p_recov = logp_recov.clone().exp() * mask.clone();
        let alpha_t = self.log_alpha_task.exp();
        let alpha_r = self.log_alpha_recov.exp();
        let loss_pi_task = (p_task.clone() * (logp_task.clone().mul_scalar(alpha_t) - qd.div_scalar(r_max)))
            .sum()
            .div_scalar(b as f64);
        let loss_pi_recov = (p_recov.clone() * (logp_recov.clone().mul_scalar(alpha_r) + q_risk_detached))
            .sum()
            .div_scalar(b as f64);
        let total = loss_task.clone() + loss_risk.clone() + loss_pi_task.clone() + loss_pi_recov.clone();
        let stats_task = scalar(loss_task.detach())?;
        let stats_risk = scalar(loss_risk.detach())?;
        let stats_pt = scalar(loss_pi_task.detach())?;
        let stats_pr = scalar(loss_pi_recov.detach())?;
        if !(stats_task.is_finite() && stats_risk.is_finite() && stats_pt.is_finite() && stats_pr.is_finite()) {
            return Err(LearnError::NonFiniteLoss {
                step: self.updates as usize,
            });
        }
        // Entropies and the temperature updates.
        let ent = |logp: Tensor<2>, p: Tensor<2>| -> Result<Vec<f32>, LearnError> {
            values((p * logp.clamp_min(-1e4)).sum_dim(1).neg())
        };
        let h_task = ent(logp_task.detach(), p_task.detach())?;
        let h_recov = ent(logp_recov.detach(), p_recov.detach())?;
        let mut gap_t = 0.0;
        let mut gap_r = 0.0;
        for (r, row) in rows.iter().enumerate() {
            let target = cfg.target_entropy_ratio * (row.candidates().max(1) as f64).ln();
            gap_t += h_task[r] as f64 - target;
            gap_r += h_recov[r] as f64 - target;
        }
        gap_t /= b as f64;
        gap_r /= b as f64;
        // dJ/dlog(alpha) = alpha * (H - H_target): too random -> cooler.
        // The step on log(alpha) drops the factor alpha so small
        // temperatures still move.
        self.log_alpha_task = (self.log_alpha_task - cfg.alpha_lr * gap_t).clamp(-12.0, 3.0);
        self.log_alpha_recov = (self.log_alpha_recov - cfg.alpha_lr * gap_r).clamp(-12.0, 3.0);

        let grads = GradientsParams::from_grads(total.backward(), &self.online);
        let online = std::mem::replace(&mut self.online, cfg.net().init(0, d));
        self.online = optim.step(cfg.lr, online, grads);
        let target = std::mem::replace(&mut self.target, cfg.net().init(0, &inner));
        self.target = polyak(target, &self.online.valid(), cfg.polyak);
        self.updates += 1;
        self.update_secs += started.elapsed().as_secs_f64();
        Ok(UpdateStats {
            task: stats_task,
            risk: stats_risk,
            pi_task: stats_pt,
            pi_recov: stats_pr,
            entropy_task: h_task.iter().map(|v| *v as f64).sum::<f64>() / b as f64,
            entropy_recov: h_recov.iter().map(|v| *v as f64).sum::<f64>() / b as f64,
            risk_violations: if n_v > 0 { risk_v / n_v as f64 } else { f64::NAN },
            risk_others: risk_o / n_o.max(1) as f64,
        })
    }

    fn partial_files(final_path: &Path) -> PartialFiles {
        PartialFiles::beside(final_path, "online")
    }

    fn save_partial(&self, final_path: &Path) -> Result<(), LearnError> {
        let m = PartialMeta {
            iteration: self.iteration,
            log_alpha_task: self.log_alpha_task,
            log_alpha_recov: self.log_alpha_recov,
            curve: self.curve.clone(),
            env_steps: self.env_steps,
            updates: self.updates,
        };
        Self::partial_files(final_path).save(&self.online.valid(), &self.target, &m)
    }

    /// Continues from a partial checkpoint of the same key, if one exists.
    fn try_resume(&mut self, final_path: &Path) -> Result<bool, LearnError> {
        let Some((on_b, tg_b, m)) = Self::partial_files(final_path).load::<PartialMeta>()? else {
            return Ok(false);
        };
        let net = self.cfg.net();
        self.online = load_module(net.init(0, &self.device), on_b)?;
        self.target = load_module(net.init(0, &Device::flex()), tg_b)?;
        self.iteration = m.iteration;
        self.log_alpha_task = m.log_alpha_task;
        self.log_alpha_recov = m.log_alpha_recov;
        self.curve = m.curve;
        self.env_steps = m.env_steps;
        self.updates = m.updates;
        Ok(true)
    }
}

/// What a finished training produced.
pub type Trained = crate::rl::nn::Trained<CimrlNet>;

/// The CIMRL learning-curve picture.
pub const CURVE_PLOT: crate::rl::nn::CurvePlot = crate::rl::nn::CurvePlot {
    title: "CIMRL learning curve (rates per episode; eval on held-out scenes)",
    columns: &["train_collision", "eval_collision", "eval_offroad", "recovery_share"],
};

/// What one learner iteration reports (the progress line).
#[derive(Clone, Copy, Debug)]
pub struct IterationReport {
    /// Iterations done after this one.
    pub iteration: usize,
    pub train_reward: f64,
    pub train_collision: f64,
    pub recovery_share: f64,
    /// NaN when the iteration had no evaluation.
    pub eval_collision: f64,
}

/// The learner half of training: everything of an iteration except the
/// collection. `train` drives it with local collection; `harness learn`
/// publishes `weights_for_iteration` to actor processes and ingests the
/// episodes they send back. Both go through `ingest_and_update`, so given
/// the same episodes the two produce the same bytes.
pub struct Learner {
    tr: Trainer,
    optim: ModuleOptimizer,
    batch_rng: HarnessRng,
    eval_scenes: Vec<Scene>,
    checkpoint: Option<PathBuf>,
    resumed_from: Option<usize>,
}

impl Learner {
    /// A fresh learner, or one continued from the partial checkpoint
    /// beside `checkpoint` (same key) when there is one.
    pub fn new(cfg: &CimrlConfig, checkpoint: Option<&Path>) -> Result<Self, LearnError> {
        cfg.validate().map_err(LearnError::Config)?;
        let mut tr = Trainer::new(cfg.clone())?;
        let resumed_from = match checkpoint {
            Some(p) if tr.try_resume(p)? => Some(tr.iteration),
            _ => None,
        };
        let eval_scenes = tr.eval_scenes();
        let batch_rng = rng_from_seed(mix(&[cfg.seed, 0xC1A1, tr.iteration as u64]));
        Ok(Self {
            tr,
            optim: AdamConfig::new().init(),
            batch_rng,
            eval_scenes,
            checkpoint: checkpoint.map(Path::to_path_buf),
            resumed_from,
        })
    }

    pub fn cfg(&self) -> &CimrlConfig {
        &self.tr.cfg
    }

    /// The next iteration to collect (iterations done so far).
    pub fn iteration(&self) -> usize {
        self.tr.iteration
    }

    pub fn done(&self) -> bool {
        self.tr.iteration >= self.tr.cfg.iterations
    }

    pub fn resumed_from(&self) -> Option<usize> {
        self.resumed_from
    }

    /// The weights that collect iteration `it` (burnpack bytes of the online
    /// network on the inference device; `load_module` into `cfg.net()`
    /// gives back the collection policy's network exactly). Only the
    /// current iteration's weights exist.
    pub fn weights_for_iteration(&self, it: usize) -> Result<Vec<u8>, LearnError> {
        if it != self.tr.iteration {
            return Err(LearnError::Config(format!(
                "weights of iteration {it} asked for; the learner is at iteration {}",
                self.tr.iteration
            )));
        }
        module_bytes(&self.tr.online_for_inference())
    }

    /// Collects the current iteration in this process (what `train` does).
    pub fn collect_local(&mut self, priors_for: &dyn Fn() -> Priors) -> Result<Vec<StoredEpisode>, LearnError> {
        self.tr.collect_iteration(priors_for)
    }

    /// Adds time spent waiting for remote collection to the collection
    /// clock (the env-steps-per-second figure).
    pub fn add_collect_secs(&mut self, secs: f64) {
        self.tr.collect_secs += secs;
    }

    /// Iteration `it`'s episodes (all `episodes_per_iteration` of them, in
    /// episode order) into the FIFO buffer, then the updates, the
    /// evaluation when due and the partial checkpoint when due.
    pub fn ingest_and_update(
        &mut self,
        it: usize,
        eps: Vec<StoredEpisode>,
        priors_for: &dyn Fn() -> Priors,
    ) -> Result<IterationReport, LearnError> {
        let cfg = self.tr.cfg.clone();
        if it != self.tr.iteration || self.done() {
            return Err(LearnError::Config(format!(
                "episodes of iteration {it} offered; the learner is at iteration {} of {}",
                self.tr.iteration, cfg.iterations
            )));
        }
        if eps.len() != cfg.episodes_per_iteration {
            return Err(LearnError::Config(format!(
                "iteration {it}: {} episodes offered, an iteration has {}",
                eps.len(),
                cfg.episodes_per_iteration
            )));
        }
        let tr = &mut self.tr;
        tr.env_steps += eps
            .iter()
            .map(|e| e.steps.len() as u64 - (e.end == EpisodeEnd::TimeLimit) as u64)
            .sum::<u64>();
        let n = eps.len().max(1) as f64;
        let train_reward = eps.iter().map(|e| e.reward).sum::<f64>() / n;
        let train_collision = eps.iter().filter(|e| e.collided).count() as f64 / n;
        let train_offroad = eps.iter().filter(|e| e.offroad).count() as f64 / n;
        let steps: usize = eps.iter().map(|e| e.steps.len()).sum();
        let recov = eps
            .iter()
            .flat_map(|e| e.steps.iter())
            .filter(|s| s.acting == Acting::Recovery)
            .count() as f64
            / steps.max(1) as f64;
        for e in eps {
            if tr.buffer.len() == cfg.buffer_episodes {
                tr.buffer.pop_front();
            }
            tr.buffer.push_back(e);
        }
        let mut last = UpdateStats {
            risk_violations: f64::NAN,
            risk_others: f64::NAN,
            ..UpdateStats::default()
        };
        let (mut seen_v, mut seen_o) = (Vec::new(), Vec::new());
        if tr.iteration + 1 >= cfg.warmup_iterations {
            for _ in 0..cfg.updates_per_iteration {
                let picks: Vec<usize> = (0..cfg.batch_episodes.min(tr.buffer.len()))
                    .map(|_| (self.batch_rng.next_u64() % tr.buffer.len() as u64) as usize)
                    .collect();
                let buffer = std::mem::take(&mut tr.buffer);
                let chosen: Vec<&StoredEpisode> = picks.iter().map(|&i| &buffer[i]).collect();
                let r = tr.update(&chosen, &mut self.optim);
                tr.buffer = buffer;
                last = r?;
                if last.risk_violations.is_finite() {
                    seen_v.push(last.risk_violations);
                }
                seen_o.push(last.risk_others);
            }
            let mean = |v: &[f64]| {
                if v.is_empty() {
                    f64::NAN
                } else {
                    v.iter().sum::<f64>() / v.len() as f64
                }
            };
            last.risk_violations = mean(&seen_v);
            last.risk_others = mean(&seen_o);
        }
        tr.iteration += 1;
        let (ec, eo, ep) = if tr.iteration % cfg.eval_every == 0 || tr.iteration == cfg.iterations {
            let agent = CimrlAgent::new("cimrl", CimrlPolicy::new(tr.online.valid(), cfg.clone(), priors_for()));
            evaluate(&agent, &self.eval_scenes, tr.sim(), cfg.seed)?
        } else {
            (f64::NAN, f64::NAN, f64::NAN)
        };
        tr.curve.push(vec![
            tr.iteration as f64,
            tr.env_steps as f64,
            tr.updates as f64,
            train_reward,
            train_collision,
            train_offroad,
            recov,
            last.task,
            last.risk,
            tr.log_alpha_task.exp(),
            tr.log_alpha_recov.exp(),
            ec,
            eo,
            ep,
            last.risk_violations,
            last.risk_others,
        ]);
        if tr.iteration % cfg.checkpoint_every == 0 && tr.iteration < cfg.iterations {
            self.save_partial()?;
        }
        Ok(IterationReport {
            iteration: self.tr.iteration,
            train_reward,
            train_collision,
            recovery_share: recov,
            eval_collision: ec,
        })
    }

    /// Writes the resumable partial checkpoint now (no-op without a
    /// checkpoint path or once training is done).
    pub fn save_partial(&self) -> Result<(), LearnError> {
        match &self.checkpoint {
            Some(p) if !self.done() => self.tr.save_partial(p),
            _ => Ok(()),
        }
    }

    /// The result; removes the partial checkpoint when training is done.
    pub fn finish(self) -> Trained {
        let tr = self.tr;
        if let Some(p) = &self.checkpoint
            && tr.iteration >= tr.cfg.iterations
        {
            Trainer::partial_files(p).remove();
        }
        Trained {
            net: tr.online.valid(),
            curve: tr.curve,
            env_steps: tr.env_steps,
            updates: tr.updates,
            env_steps_per_second: tr.env_steps as f64 / tr.collect_secs.max(1e-9),
            updates_per_second: tr.updates as f64 / tr.update_secs.max(1e-9),
            resumed_from: self.resumed_from,
        }
    }
}

/// The collection policy of published weights (the bytes of
/// `Learner::weights_for_iteration`): the same network, bit for bit, as the
/// learner's own collection would use.
pub fn policy_from_weights(cfg: &CimrlConfig, bytes: Vec<u8>, priors: Priors) -> Result<CimrlPolicy, LearnError> {
    let net = load_module(cfg.net().init(0, &Device::flex()), bytes)?;
    Ok(CimrlPolicy::new(net, cfg.clone(), priors))
}

/// The progress line of an iteration.
pub fn progress_message(r: &IterationReport) -> String {
    format!(
        "return {:.2} collision {:.0}% recovery {:.0}%{}",
        r.train_reward,
        100.0 * r.train_collision,
        100.0 * r.recovery_share,
        if r.eval_collision.is_finite() {
            format!(" | eval collision {:.1}%", 100.0 * r.eval_collision)
        } else {
            String::new()
        }
    )
}

/// Trains CIMRL with the given priors. With `checkpoint`, resumable
/// partial checkpoints are written beside it (and picked up on restart);
/// `stop_after` ends early after that many iterations of this call
/// (tests of resumption), leaving the partial checkpoint in place.
pub fn train(
    cfg: &CimrlConfig,
    priors_for: &dyn Fn() -> Priors,
    checkpoint: Option<&Path>,
    progress: bool,
    stop_after: Option<usize>,
) -> Result<Trained, LearnError> {
    let mut learner = Learner::new(cfg, checkpoint)?;
    let bar = if progress {
        indicatif::ProgressBar::new(cfg.iterations as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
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
    Ok(learner.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bc::BcGenerator;
    use crate::bc::model::BcModelConfig;
    use crate::encoding::EncoderConfig;
    use crate::rl::candidates::PriorKind;
    use harness_scenarios::generate_scene;
    use sha2::{Digest, Sha256};

    fn tiny() -> CimrlConfig {
        CimrlConfig {
            scenes: 6,
            eval_scenes: 4,
            priors: PriorKind::BcHeuristic,
            max_candidates: 12,
            encoder: EncoderConfig {
                max_agents: 4,
                max_polylines: 8,
                ..EncoderConfig::default()
            },
            hidden: 16,
            iterations: 3,
            episodes_per_iteration: 6,
            updates_per_iteration: 3,
            batch_episodes: 4,
            buffer_episodes: 40,
            warmup_iterations: 1,
            eval_every: 3,
            checkpoint_every: 100,
            ..CimrlConfig::default()
        }
    }

    fn priors(cfg: &CimrlConfig) -> Priors {
        let bc = BcModelConfig {
            hidden: 16,
            ..BcModelConfig::default()
        };
        Priors::new(
            cfg.priors,
            BcGenerator::new("bc", bc.init(5, &Device::flex()), bc),
            cfg.lattice.clone(),
            cfg.max_candidates,
        )
    }

    fn digest(net: &CimrlNet) -> String {
        let bytes = module_bytes(net).unwrap();
        harness_core::fsio::hex(&Sha256::digest(&bytes))
    }

    #[test]
    fn a_short_training_is_byte_identical_twice() {
        let cfg = tiny();
        let a = train(&cfg, &|| priors(&cfg), None, false, None).unwrap();
        let b = train(&cfg, &|| priors(&cfg), None, false, None).unwrap();
        assert_eq!(digest(&a.net), digest(&b.net));
        assert_eq!(a.curve, b.curve);
        assert_eq!(
            a.updates, 9,
            "3 updates per iteration, from the end of the warm-up collection on"
        );
        assert!(a.env_steps > 0);
        // The curve has one row per iteration and an evaluation at the end.
        assert_eq!(a.curve.rows.len(), 3);
        assert!(a.curve.rows[2][11].is_some() && a.curve.rows[1][11].is_none());
        // Different seed, different weights.
        let other = CimrlConfig {
            seed: 12,
            ..cfg.clone()
        };
        let c = train(&other, &|| priors(&other), None, false, None).unwrap();
        assert_ne!(digest(&a.net), digest(&c.net));
    }

    #[test]
    fn collected_episodes_are_whole_and_well_formed() {
        let cfg = tiny();
        let policy = CimrlPolicy::new(cfg.net().init(1, &Device::flex()), cfg.clone(), priors(&cfg));
        let scenes: Vec<Scene> = (0..4).map(|i| generate_scene(&cfg.procedural, 3, i)).collect();
        let mut rngs: Vec<HarnessRng> = scenes.iter().map(|s| derive_rng(1, &s.id, 0, "t")).collect();
        let eps = collect(&policy, &scenes, &mut rngs, SimConfig::default(), false).unwrap();
        assert_eq!(eps.len(), 4);
        for e in &eps {
            match e.end {
                // 16 decisions + the bootstrap state.
                EpisodeEnd::TimeLimit => assert_eq!(e.steps.len(), 17),
                EpisodeEnd::Violation => {
                    assert!(e.collided || e.offroad);
                    assert_eq!(e.steps.last().unwrap().cost, 1.0);
                }
            }
            for s in &e.steps {
                assert!(s.action < s.candidates() && s.candidates() <= cfg.max_candidates);
                assert!(s.features.len() % CAND_DIM == 0);
            }
            let costs = e.steps.iter().filter(|s| s.cost > 0.0).count();
            assert!(costs <= 1, "a violation ends the episode");
        }
    }

    fn episode_bits(e: &StoredEpisode) -> Vec<u64> {
        let mut v = vec![
            e.end as u64,
            e.collided as u64,
            e.offroad as u64,
            e.progress_m.to_bits(),
            e.reward.to_bits(),
        ];
        for s in &e.steps {
            v.extend(s.state.flat().iter().map(|x| x.to_bits() as u64));
            v.extend(s.features.iter().map(|x| x.to_bits() as u64));
            v.extend([
                s.action as u64,
                s.reward.to_bits() as u64,
                s.cost.to_bits() as u64,
                s.acting as u64,
            ]);
        }
        v
    }

    #[test]
    fn a_chunk_collected_alone_matches_the_full_iteration() {
        let cfg = CimrlConfig {
            episodes_per_iteration: 20,
            ..tiny()
        };
        assert_eq!(chunks_per_iteration(&cfg), 3);
        let policy = CimrlPolicy::new(cfg.net().init(3, &Device::flex()), cfg.clone(), priors(&cfg));
        let scenes = cfg.scene_set().unwrap();
        for it in [0, 1] {
            let all = collect_chunks(&policy, &scenes, it, &[0, 1, 2]).unwrap();
            assert_eq!(all.len(), 20);
            let mut alone = collect_chunks(&policy, &scenes, it, &[2]).unwrap();
            let mut first = collect_chunks(&policy, &scenes, it, &[1, 0]).unwrap();
            // [1, 0] comes back in that order: chunk 1 (8..16), then chunk 0.
            let chunk0 = first.split_off(8);
            let pieced: Vec<StoredEpisode> = chunk0.into_iter().chain(first).chain(alone.drain(..)).collect();
            let a: Vec<_> = all.iter().map(episode_bits).collect();
            let b: Vec<_> = pieced.iter().map(episode_bits).collect();
            assert_eq!(a, b, "iteration {it}");
        }
    }

    #[test]
    fn a_distributed_training_is_byte_identical_to_train() {
        use crate::rl::episodes_io::{
            Expected, ShardHeader, assemble, check_shard, decode_shard, encode_shard, sha256, shard_chunks,
            shard_episodes,
        };
        let cfg = CimrlConfig {
            episodes_per_iteration: 20,
            ..tiny()
        };
        let local = train(&cfg, &|| priors(&cfg), None, false, None).unwrap();
        let key = key(&cfg);
        let mut learner = Learner::new(&cfg, None).unwrap();
        let scenes = cfg.scene_set().unwrap();
        while !learner.done() {
            let it = learner.iteration();
            let weights = learner.weights_for_iteration(it).unwrap();
            assert!(learner.weights_for_iteration(it + 1).is_err());
            let w = sha256(&weights);
            let n = 2;
            let shards: Vec<Vec<StoredEpisode>> = (0..n)
                .map(|k| {
                    // What an actor does: weights from bytes, its chunks, a file.
                    let policy = policy_from_weights(&cfg, weights.clone(), priors(&cfg)).unwrap();
                    let eps = collect_chunks(&policy, &scenes, it, &shard_chunks(&cfg, k, n)).unwrap();
                    let header = ShardHeader {
                        key: key.clone(),
                        iteration: it as u64,
                        shard_index: k,
                        shard_count: n,
                        episodes_per_iteration: cfg.episodes_per_iteration as u64,
                        weights_sha256: w,
                        indices: shard_episodes(&cfg, k, n),
                    };
                    let bytes = encode_shard(&header, &eps).unwrap();
                    let (h, back) = decode_shard(&bytes).unwrap();
                    let x = Expected {
                        cfg: &cfg,
                        key: &key,
                        iteration: it as u64,
                        shard_index: k,
                        shard_count: n,
                        weights_sha256: w,
                    };
                    check_shard(&h, &back, &x).unwrap();
                    back
                })
                .collect();
            let eps = assemble(&cfg, shards).unwrap();
            learner.ingest_and_update(it, eps, &|| priors(&cfg)).unwrap();
        }
        let dist = learner.finish();
        assert_eq!(digest(&dist.net), digest(&local.net));
        assert_eq!(dist.curve.csv(), local.curve.csv());
        assert_eq!((dist.env_steps, dist.updates), (local.env_steps, local.updates));
    }

    #[test]
    fn a_stopped_training_resumes_from_its_partial_checkpoint() {
        let dir = std::env::temp_dir().join(format!("harness-cimrl-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cimrl.bpk");
        let cfg = tiny();
        let first = train(&cfg, &|| priors(&cfg), Some(&path), false, Some(2)).unwrap();
        assert_eq!(first.curve.rows.len(), 2);
        assert!(dir.join("cimrl.partial.json").exists());
        let resumed = train(&cfg, &|| priors(&cfg), Some(&path), false, None).unwrap();
        assert_eq!(resumed.resumed_from, Some(2));
        assert_eq!(resumed.curve.rows.len(), 3);
        // (Compared as CSV: the JSON of the partial may round the last bit.)
        let head = |c: &Curve| c.csv().lines().take(3).collect::<Vec<_>>().join("\n");
        assert_eq!(head(&resumed.curve), head(&first.curve));
        assert_eq!(resumed.updates, 9);
        assert!(!dir.join("cimrl.partial.json").exists(), "partials removed when done");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
