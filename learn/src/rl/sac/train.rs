//! BC-regularised SAC training at our scale (BC-SAC, Lu et al. 2022):
//! 1. demonstrations: one episode per training scene driven by the expert
//!    labels (`labels::log_tracking_action`, the log-tracking action), its
//!    transitions (with rewards) into the replay buffer;
//! 2. behaviour-cloning pre-training of the actor's mean on those labels;
//! 3. iterations of parallel closed-loop collection with the stochastic
//!    policy (the tanh-Gaussian sample held for each decision), every
//!    transition stored with the expert label at its state, then about one
//!    gradient update per collected decision on uniformly drawn batches;
//!    a held-out evaluation of the mean action every `eval_every`
//!    iterations (and after pre-training) into the learning curve (and,
//!    with `select_best`, the choice of the network to keep); resumable
//!    checkpoints.
//!
//! One update (Haarnoja et al. 2018 on the compact features of
//! `rl::route_features`, plus the BC term):
//! - target `y = r + gamma (1 - terminal) (min(Q'_1, Q'_2)(s', a') - alpha
//!   log pi(a'|s'))`, `a' ~ pi(.|s')` from the online actor, `Q'` the
//!   Polyak-averaged target critics; `terminal` only on a violation end
//!   (the time limit bootstraps);
//! - critics: `0.5 (MSE(Q_1, y) + MSE(Q_2, y))`;
//! - actor: `rl_weight (alpha log pi(a|s) - min(Q_1, Q_2)(s, a)) / mean|min
//!   Q| + bc_weight |tanh(mean(s)) - label(s)|^2 / 2` with the
//!   reparameterised `a`; the labels of visited states make the BC term
//!   DAgger-like (it says how to get back onto the log from where the
//!   policy went); for the first `actor_delay` updates the actor learns the
//!   BC term only while the critics catch up;
//! - temperature: `J = -log(alpha) (log pi + target_entropy)`, Adam on
//!   `log(alpha)`;
//! - `target <- (1 - tau) target + tau online`.
//! - One backward pass for both losses: the actor term goes through a
//!   `no_grad` copy of the critics and the detached state part of their
//!   first layers, so it reaches the actions only.
//!
//! Memory: a transition holds its state and next state as shared
//! `Arc<Vec<f32>>` features (consecutive transitions share one), under 1 KB
//! each.
//!
//! Determinism: collection runs in fixed chunks of 8 episodes on rayon,
//! each episode's exploration noise from `derive_rng(seed, scene id,
//! iteration, "sac-collect")`; transitions are appended in chunk and
//! episode order; batches and update noise come from seeded streams,
//! drawn before an update's two independent halves (bootstrap values and
//! online forward passes) run on `rayon::join`. So a run is
//! byte-identical across runs and thread counts (checked at 1, 2 and 3).
//!
//! Resume: every `checkpoint_every` iterations the networks, the target,
//! the best network so far, the temperature (with its Adam moments), the
//! iteration and the curve are written atomically to `<key>.partial.*`; a restart with the same
//! key collects the demonstrations again (deterministic), skips the
//! pre-training and continues there. The rest of the replay buffer and the
//! networks' Adam moments are not saved, so a resumed run is a valid
//! continuation, not a byte-identical one.

use super::labels::log_tracking_action;
use super::model::{ACTION_DIM, Critic, SacNet, from_bicycle, squash, to_bicycle};
use super::{DaggerLabels, SacAgent, SacConfig, SacPolicy};
use crate::LearnError;
use crate::rl::env::Env;
use crate::rl::nn::{Curve, PartialFiles, load_module, polyak, scalar, values};
use crate::rl::route_features::{FEATURE_DIM, route_features};
use crate::rl::scenes::{PreparedScene, SceneSet};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use harness_core::rng::{HarnessRng, derive_rng, mix, rng_from_seed};
use harness_core::{Action, BicycleAction, Scene, SimConfig};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::VecDeque;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// Bumped when training semantics or bytes change (part of the key).
/// sac-4: gemm's AVX-512 kernels (issue 15) sum some of SAC's products
/// in another order, so the same config trains to other weights.
pub const CODE_VERSION: &str = "sac-4";

/// The checkpoint key: SHA-256 of (config, code version).
pub fn key(cfg: &SacConfig) -> String {
    // Recorded training data enters by content (`rl::scenes::data_key`),
    // not by where it lives.
    let json = match crate::rl::scenes::data_key(&cfg.data) {
        None => serde_json::to_string(&(cfg, CODE_VERSION)),
        Some(data) => {
            let bare = SacConfig {
                data: None,
                ..cfg.clone()
            };
            serde_json::to_string(&(bare, CODE_VERSION, data))
        }
    }
    .unwrap_or_default();
    harness_core::fsio::hex(&Sha256::digest(json.as_bytes()))
}

/// One state's features, shared between the transitions that hold it.
pub type Features = Arc<Vec<f32>>;

/// Rows of features as a `[B, FEATURE_DIM]` tensor (rows of another length
/// are cut or zero-padded; `route_features` always gives the right one).
pub fn feature_tensor(rows: &[&[f32]], device: &Device) -> Tensor<2> {
    let mut data = Vec::with_capacity(rows.len() * FEATURE_DIM);
    for r in rows {
        data.extend(r.iter().copied().chain(std::iter::repeat(0.0)).take(FEATURE_DIM));
    }
    Tensor::from_data(TensorData::new(data, [rows.len(), FEATURE_DIM]), device)
}

/// One stored decision.
#[derive(Clone, Debug)]
pub struct Transition {
    pub state: Features,
    /// The state after the decision (the same features as `state` when
    /// `terminal`, where it is never read).
    pub next: Features,
    /// The executed action in the normalized box.
    pub action: [f32; ACTION_DIM],
    pub reward: f32,
    /// Ended by a violation: no bootstrap.
    pub terminal: bool,
    /// The expert label at `state` in the normalized box (None where the
    /// log has ended).
    pub label: Option<[f32; ACTION_DIM]>,
    /// Collected by the expert (a demonstration).
    pub demo: bool,
}

/// What one collected episode did (for the curve).
#[derive(Clone, Copy, Debug, Default)]
pub struct EpisodeStats {
    pub reward: f64,
    pub collided: bool,
    pub offroad: bool,
    pub progress_m: f64,
    /// Mean distance to the logged ego at the decisions' ends, m.
    pub log_divergence_m: f64,
    pub decisions: usize,
}

/// Who acts during a collection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Behaviour {
    /// The policy's tanh-Gaussian sample.
    Policy,
    /// The expert label plus Gaussian noise of this std in the normalized
    /// box (demonstrations when 0); constant velocity where there is none.
    Expert { noise: f64 },
}

/// A standard normal draw (Box-Muller on our own stream, so the values are
/// fixed by the seed alone).
pub fn normal(rng: &mut HarnessRng) -> f64 {
    let u1 = ((rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
    let u2 = harness_core::rng::unit_f64(rng);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn normals(rng: &mut HarnessRng, n: usize) -> Vec<f32> {
    (0..n).map(|_| normal(rng) as f32).collect()
}

/// The features and the expert label of an environment's current state.
fn observe(env: &Env<'_>, max_curvature: f64, horizon: usize) -> (Features, Option<[f32; ACTION_DIM]>) {
    let obs = env.observation();
    let label = log_tracking_action(obs.scene, &obs.ego(), obs.step, horizon, max_curvature)
        .map(|a| from_bicycle(a, max_curvature));
    (Arc::new(route_features(&obs)), label)
}

/// Episodes on `scenes`, one per scene, in lock-step batches: the
/// transitions (in episode order) and each episode's stats.
pub fn collect(
    policy: &SacPolicy,
    scenes: &[Arc<PreparedScene>],
    rngs: &mut [HarnessRng],
    sim: SimConfig,
    behaviour: Behaviour,
) -> Result<(Vec<Transition>, Vec<EpisodeStats>), LearnError> {
    let cfg = &policy.cfg;
    let (kmax, horizon) = (cfg.max_curvature, cfg.label_horizon);
    let mut envs: Vec<Env> = scenes
        .iter()
        .map(|p| Env::new(&p.scene, &p.geometry, sim, cfg.reward.clone()))
        .collect();
    let mut current: Vec<(Features, Option<[f32; ACTION_DIM]>)> =
        envs.iter().map(|e| observe(e, kmax, horizon)).collect();
    let mut per_episode: Vec<Vec<Transition>> = vec![Vec::new(); envs.len()];
    let mut stats = vec![EpisodeStats::default(); envs.len()];
    loop {
        let live: Vec<usize> = (0..envs.len()).filter(|&k| !envs[k].done()).collect();
        if live.is_empty() {
            break;
        }
        let actions: Vec<[f32; ACTION_DIM]> = match behaviour {
            Behaviour::Expert { noise } => live
                .iter()
                .map(|&k| {
                    let mut a = current[k].1.unwrap_or([0.0; 2]);
                    if noise > 0.0 {
                        for v in &mut a {
                            *v = (*v as f64 + noise * normal(&mut rngs[k])).clamp(-0.999, 0.999) as f32;
                        }
                    }
                    a
                })
                .collect(),
            Behaviour::Policy => {
                let refs: Vec<&[f32]> = live.iter().map(|&k| current[k].0.as_slice()).collect();
                let gaussians = policy.gaussians(&refs)?;
                live.iter()
                    .zip(gaussians)
                    .map(|(&k, (mean, log_std))| {
                        let mut a = [0f32; ACTION_DIM];
                        for (i, v) in a.iter_mut().enumerate() {
                            let u = mean[i] as f64 + (log_std[i] as f64).exp() * normal(&mut rngs[k]);
                            *v = u.tanh() as f32;
                        }
                        a
                    })
                    .collect()
            }
        };
        for (&k, a) in live.iter().zip(actions) {
            let bicycle = match (behaviour, current[k].1) {
                (Behaviour::Expert { .. }, None) => BicycleAction::default(),
                _ => to_bicycle(a, kmax),
            };
            let o = envs[k].step(&Action::Bicycle(bicycle));
            let reward = envs[k].scalar_reward(&o);
            let next = if o.violation_end {
                (current[k].0.clone(), None)
            } else {
                observe(&envs[k], kmax, horizon)
            };
            per_episode[k].push(Transition {
                state: current[k].0.clone(),
                next: next.0.clone(),
                action: a,
                reward: reward as f32,
                terminal: o.violation_end,
                label: current[k].1,
                demo: behaviour == Behaviour::Expert { noise: 0.0 },
            });
            let s = &mut stats[k];
            s.reward += reward;
            s.collided |= o.collided;
            s.offroad |= o.offroad;
            s.progress_m += o.progress_m;
            s.log_divergence_m += (o.divergence_m - s.log_divergence_m) / (s.decisions + 1) as f64;
            s.decisions += 1;
            current[k] = next;
        }
    }
    Ok((per_episode.into_iter().flatten().collect(), stats))
}

pub use crate::rl::env::{EvalStats, evaluate, validation_score};

/// Adam on one scalar (the log temperature); its state is small enough to
/// live in the partial checkpoint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScalarAdam {
    m: f64,
    v: f64,
    t: u64,
}

impl ScalarAdam {
    /// `x -= lr * m_hat / (sqrt(v_hat) + 1e-8)` for gradient `g`.
    pub fn step(&mut self, x: f64, g: f64, lr: f64) -> f64 {
        let (b1, b2) = (0.9, 0.999);
        self.t += 1;
        self.m = b1 * self.m + (1.0 - b1) * g;
        self.v = b2 * self.v + (1.0 - b2) * g * g;
        let mh = self.m / (1.0 - b1.powi(self.t.min(1 << 20) as i32));
        let vh = self.v / (1.0 - b2.powi(self.t.min(1 << 20) as i32));
        x - lr * mh / (vh.sqrt() + 1e-8)
    }
}

/// The online networks (autodiff device) and the target critics (Flex),
/// moved through each update by value.
pub struct Nets {
    pub net: SacNet,
    pub target: Critic,
}

/// Losses of one update, for the curve.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpdateStats {
    pub critic: f64,
    /// The SAC actor term (before its weight; NaN while delayed).
    pub actor: f64,
    /// The behaviour-cloning term (before its weight).
    pub bc: f64,
    /// `-mean log pi` of the batch's sampled actions.
    pub entropy: f64,
}

/// The state of a training run besides the networks.
pub struct Trainer {
    pub cfg: SacConfig,
    pub log_alpha: f64,
    pub alpha_adam: ScalarAdam,
    pub iteration: usize,
    pub curve: Curve,
    pub buffer: VecDeque<Transition>,
    /// The demonstrations (also in `buffer`, but never dropped from here).
    pub demos: Vec<Transition>,
    pub env_steps: u64,
    pub updates: u64,
    pub collect_secs: f64,
    pub update_secs: f64,
    /// The best evaluated network so far: (score, iteration, weights).
    pub best: Option<(f64, usize, SacNet)>,
    /// The training and held-out scenes (procedural or recorded).
    pub scenes: Arc<SceneSet>,
    device: Device,
}

/// The resumable part of a trainer.
#[derive(Serialize, Deserialize)]
struct PartialMeta {
    iteration: usize,
    log_alpha: f64,
    alpha_adam: ScalarAdam,
    curve: Curve,
    env_steps: u64,
    updates: u64,
    /// Validation score and iteration of the best evaluated network (its
    /// weights in `<stem>.partial.best.bpk`).
    best: Option<(f64, usize)>,
}

pub const CURVE_COLUMNS: &[&str] = &[
    "iteration",
    "env_steps",
    "updates",
    "train_reward",
    "train_collision",
    "train_offroad",
    "train_progress_m",
    "loss_critic",
    "loss_actor",
    "loss_bc",
    "alpha",
    "entropy",
    "eval_collision",
    "eval_offroad",
    "eval_progress",
    "eval_log_ade",
];

/// `(tanh(mean) - label)^2 / 2` averaged over the label components the
/// rows contribute under `dagger` (`[1]`), or None when there are none.
fn bc_loss(mean: Tensor<2>, rows: &[&Transition], dagger: DaggerLabels, device: &Device) -> Option<Tensor<1>> {
    let b = rows.len();
    let mut target = Vec::with_capacity(b * ACTION_DIM);
    let mut mask = Vec::with_capacity(b * ACTION_DIM);
    for t in rows {
        let label = t.label.unwrap_or([0.0; ACTION_DIM]);
        let used = match (t.label.is_some(), t.demo, dagger) {
            (false, _, _) | (true, false, DaggerLabels::Off) => [false, false],
            (true, true, _) | (true, false, DaggerLabels::Full) => [true, true],
            (true, false, DaggerLabels::Lateral) => [false, true],
        };
        target.extend_from_slice(&label);
        mask.extend(used.map(|u| u as u8 as f32));
    }
    let n = mask.iter().sum::<f32>();
    if n == 0.0 {
        return None;
    }
    let target = Tensor::<2>::from_data(TensorData::new(target, [b, ACTION_DIM]), device);
    let mask = Tensor::<2>::from_data(TensorData::new(mask, [b, ACTION_DIM]), device);
    Some(
        ((mean.tanh() - target).square() * mask)
            .sum()
            .mul_scalar(1.0 / n as f64),
    )
}

impl Trainer {
    pub fn new(cfg: SacConfig) -> Result<(Self, Nets), LearnError> {
        crate::allocator::tune_allocator();
        let scenes = Arc::new(cfg.scene_set()?);
        let device = Device::flex().autodiff();
        let net = cfg.net().init(cfg.seed, &device);
        let target = cfg.net().init(cfg.seed, &Device::flex()).critic;
        let log_alpha = cfg.initial_alpha.ln();
        Ok((
            Self {
                cfg,
                log_alpha,
                alpha_adam: ScalarAdam::default(),
                iteration: 0,
                curve: Curve::new(CURVE_COLUMNS),
                buffer: VecDeque::new(),
                demos: Vec::new(),
                env_steps: 0,
                updates: 0,
                collect_secs: 0.0,
                update_secs: 0.0,
                best: None,
                scenes,
                device,
            },
            Nets { net, target },
        ))
    }

    fn sim(&self) -> SimConfig {
        SimConfig::default()
    }

    fn train_scene(&self, iteration: usize, e: usize) -> Arc<PreparedScene> {
        self.scenes
            .train_scene((iteration * self.cfg.episodes_per_iteration + e) as u64)
    }

    pub fn eval_scenes(&self) -> Vec<Scene> {
        self.scenes.eval_scenes()
    }

    fn push(&mut self, transitions: Vec<Transition>) {
        self.env_steps += transitions.len() as u64;
        for t in transitions {
            if self.buffer.len() >= self.cfg.buffer_transitions {
                self.buffer.pop_front();
            }
            self.buffer.push_back(t);
        }
    }

    /// Episodes on `scenes` in chunks of 8 on rayon (noise stream per
    /// scene and `salt`); the transitions go into the buffer in order.
    fn collect_into_buffer(
        &mut self,
        net: &SacNet,
        scenes: &[Arc<PreparedScene>],
        salt: u64,
        behaviour: Behaviour,
    ) -> Result<(Vec<EpisodeStats>, usize), LearnError> {
        let started = Instant::now();
        let policy = SacPolicy::new(net.valid(), self.cfg.clone());
        let (seed, sim) = (self.cfg.seed, self.sim());
        let chunks: Result<Vec<(Vec<Transition>, Vec<EpisodeStats>)>, LearnError> = scenes
            .par_chunks(8)
            .map(|chunk| {
                let mut rngs: Vec<HarnessRng> = chunk
                    .iter()
                    .map(|p| derive_rng(seed, &p.scene.id, salt, "sac-collect"))
                    .collect();
                collect(&policy, chunk, &mut rngs, sim, behaviour)
            })
            .collect();
        let mut stats = Vec::new();
        let mut added = 0;
        for (transitions, s) in chunks? {
            added += transitions.len();
            if behaviour == (Behaviour::Expert { noise: 0.0 }) {
                self.demos.extend(transitions.iter().cloned());
            }
            self.push(transitions);
            stats.extend(s);
        }
        self.collect_secs += started.elapsed().as_secs_f64();
        Ok((stats, added))
    }

    /// One collection phase: `episodes_per_iteration` episodes of the
    /// stochastic policy; returns their stats and the transitions added.
    pub fn collect_iteration(&mut self, net: &SacNet) -> Result<(Vec<EpisodeStats>, usize), LearnError> {
        let it = self.iteration;
        let scenes: Vec<Arc<PreparedScene>> = (0..self.cfg.episodes_per_iteration)
            .map(|e| self.train_scene(it, e))
            .collect();
        self.collect_into_buffer(net, &scenes, it as u64, Behaviour::Policy)
    }

    /// The demonstrations: one expert episode per training scene, then
    /// `noisy_demonstrations` rounds of the expert with `demo_noise` (critic
    /// data: actions around the expert's and what they cost). Returns the
    /// clean round's stats and the transitions added.
    pub fn collect_demonstrations(&mut self, net: &SacNet) -> Result<(Vec<EpisodeStats>, usize), LearnError> {
        let scenes: Vec<Arc<PreparedScene>> = (0..self.scenes.len()).map(|i| self.scenes.train_scene(i)).collect();
        let (stats, mut added) = self.collect_into_buffer(net, &scenes, u64::MAX, Behaviour::Expert { noise: 0.0 })?;
        for r in 0..self.cfg.noisy_demonstrations {
            let noise = Behaviour::Expert {
                noise: self.cfg.demo_noise,
            };
            added += self
                .collect_into_buffer(net, &scenes, u64::MAX - 1 - r as u64, noise)?
                .1;
        }
        Ok((stats, added))
    }

    /// Behaviour cloning of the actor's mean on the demonstrations
    /// (`pretrain_steps` Adam steps of `batch` rows); returns the last loss.
    pub fn pretrain(
        &mut self,
        mut nets: Nets,
        rng: &mut HarnessRng,
        optim_actor: &mut ModuleOptimizer,
    ) -> Result<(Nets, f64), LearnError> {
        let mut last = f64::NAN;
        if self.demos.is_empty() {
            return Ok((nets, last));
        }
        let d = self.device.clone();
        for step in 0..self.cfg.pretrain_steps {
            let rows = self.demo_batch(rng);
            let refs: Vec<&[f32]> = rows.iter().map(|t| t.state.as_slice()).collect();
            let pol = nets.net.actor.forward(feature_tensor(&refs, &d));
            let Some(loss) = bc_loss(pol.mean, &rows, DaggerLabels::Off, &d) else {
                break;
            };
            last = scalar(loss.clone().detach())?;
            if !last.is_finite() {
                return Err(LearnError::NonFiniteLoss { step });
            }
            let grads = GradientsParams::from_grads(loss.backward(), &nets.net.actor);
            let SacNet { critic, actor } = nets.net;
            let actor = optim_actor.step(self.cfg.lr, actor, grads);
            nets.net = SacNet { critic, actor };
        }
        Ok((nets, last))
    }

    /// `batch` demonstrations drawn uniformly.
    fn demo_batch(&self, rng: &mut HarnessRng) -> Vec<&Transition> {
        let n = self.demos.len() as u64;
        if n == 0 {
            return Vec::new();
        }
        (0..self.cfg.batch)
            .map(|_| &self.demos[(rng.next_u64() % n) as usize])
            .collect()
    }

    /// One gradient update on the buffer rows `picks`; `rng` supplies the
    /// reparameterisation noise.
    pub fn update(
        &mut self,
        nets: Nets,
        picks: &[usize],
        rng: &mut HarnessRng,
        optim_critic: &mut ModuleOptimizer,
        optim_actor: &mut ModuleOptimizer,
    ) -> Result<(Nets, UpdateStats), LearnError> {
        let started = Instant::now();
        let cfg = &self.cfg;
        let rows: Vec<&Transition> = picks.iter().filter_map(|&i| self.buffer.get(i)).collect();
        let b = rows.len();
        if b == 0 {
            return Ok((nets, UpdateStats::default()));
        }
        let alpha = self.log_alpha.exp();
        let inner = Device::flex();

        // The noise first, in a fixed order (then the two halves below can
        // run at once without touching the stream).
        let eps_next = normals(rng, b * ACTION_DIM);
        let eps = normals(rng, b * ACTION_DIM);
        let demo_rows = if cfg.bc_weight > 0.0 && cfg.dagger == DaggerLabels::Off {
            self.demo_batch(rng)
        } else {
            Vec::new()
        };
        let rl_on = cfg.rl_weight > 0.0 && self.updates >= cfg.actor_delay as u64;
        let d = &self.device;
        let (online, target) = (&nets.net, &nets.target);

        // Two independent halves on two threads (the result does not
        // depend on which runs first): the bootstrap values, without
        // gradients, and the online forward passes that build the graph.
        let bootstrap = || -> Result<Vec<f32>, LearnError> {
            let next_refs: Vec<&[f32]> = rows.iter().map(|t| t.next.as_slice()).collect();
            let next_x = feature_tensor(&next_refs, &inner);
            let pol_next = online.actor.valid().forward(next_x.clone());
            let eps_next = Tensor::<2>::from_data(TensorData::new(eps_next, [b, ACTION_DIM]), &inner);
            let (a_next, logp_next) = squash(&pol_next, eps_next);
            let (t1, t2) = target.q(next_x, a_next);
            let v_next = values(t1.min_pair(t2) - logp_next.mul_scalar(alpha))?;
            Ok(rows
                .iter()
                .zip(&v_next)
                .map(|(t, v)| {
                    let boot = if t.terminal { 0.0 } else { cfg.gamma as f32 * v };
                    t.reward + boot
                })
                .collect())
        };
        let forward = || -> Result<_, LearnError> {
            let state_refs: Vec<&[f32]> = rows.iter().map(|t| t.state.as_slice()).collect();
            let x = feature_tensor(&state_refs, d);
            let actions: Vec<f32> = rows.iter().flat_map(|t| t.action).collect();
            let actions = Tensor::<2>::from_data(TensorData::new(actions, [b, ACTION_DIM]), d);
            let part = online.critic.state_part(x.clone());
            let (q1, q2) = online.critic.q_from(&part, actions);
            let pol = online.actor.forward(x);
            let eps = Tensor::<2>::from_data(TensorData::new(eps, [b, ACTION_DIM]), d);
            let (a_pi, logp) = squash(&pol, eps);
            // The BC term: on a batch of demonstrations, or (DAgger) on
            // the batch's own rows with the labels of the visited states.
            let bc = if cfg.bc_weight <= 0.0 {
                None
            } else if cfg.dagger == DaggerLabels::Off {
                let refs: Vec<&[f32]> = demo_rows.iter().map(|t| t.state.as_slice()).collect();
                let mean = online.actor.forward(feature_tensor(&refs, d)).mean;
                bc_loss(mean, &demo_rows, DaggerLabels::Off, d)
            } else {
                bc_loss(pol.mean.clone(), &rows, cfg.dagger, d)
            };
            // The SAC term, once the delay is over, through a copy of the
            // critics that tracks no weight gradients (and the detached
            // state part): it reaches the actions only, so one backward
            // pass serves both losses and skips the critics' weight
            // gradients of this path.
            let rl = if rl_on {
                let (p1, p2) = online.critic.clone().no_grad().q_from(&part.detach(), a_pi);
                let min_q = p1.min_pair(p2);
                let q_scale = scalar(min_q.clone().detach().abs().mean())?.max(0.1);
                Some(((logp.clone().mul_scalar(alpha) - min_q).mean(), q_scale))
            } else {
                None
            };
            Ok((q1, q2, logp, bc, rl))
        };
        let (y, fwd) = rayon::join(bootstrap, forward);
        let (q1, q2, logp, bc, rl) = fwd?;
        let y = Tensor::<2>::from_data(TensorData::new(y?, [b, 1]), d);
        let loss_critic = ((q1 - y.clone()).square().mean() + (q2 - y).square().mean()).mul_scalar(0.5);
        let lb = match &bc {
            Some(t) => scalar(t.clone().detach())?,
            None => f64::NAN,
        };
        let mut la = f64::NAN;
        let rl = match rl {
            Some((term, q_scale)) => {
                la = scalar(term.clone().detach())?;
                Some(term.mul_scalar(cfg.rl_weight / q_scale))
            }
            None => None,
        };
        let loss_actor = match (bc, rl) {
            (Some(b), Some(r)) => Some(b.mul_scalar(cfg.bc_weight) + r),
            (Some(b), None) => Some(b.mul_scalar(cfg.bc_weight)),
            (None, r) => r,
        };

        let lc = scalar(loss_critic.clone().detach())?;
        let mean_logp = scalar(logp.detach().mean())?;
        if !(lc.is_finite() && mean_logp.is_finite() && (la.is_finite() || !rl_on) && (lb.is_finite() || lb.is_nan())) {
            return Err(LearnError::NonFiniteLoss {
                step: self.updates as usize,
            });
        }
        // One backward pass of the sum: the critics' gradients come from
        // their loss only (see above), the actor's from its own.
        let has_actor_loss = loss_actor.is_some();
        let total = match loss_actor {
            Some(l) => loss_critic + l,
            None => loss_critic,
        };
        let mut grads = total.backward();
        let g_critic = GradientsParams::from_module(&mut grads, &nets.net.critic);
        let g_actor = has_actor_loss.then(|| GradientsParams::from_module(&mut grads, &nets.net.actor));
        let SacNet { critic, actor } = nets.net;
        let critic = optim_critic.step(cfg.lr, critic, g_critic);
        let actor = match g_actor {
            Some(g) => optim_actor.step(cfg.lr, actor, g),
            None => actor,
        };
        let target = polyak(nets.target, &critic, cfg.tau);

        // dJ/dlog(alpha) = -(log pi + target entropy): too random -> cooler.
        // Not while the actor ignores the entropy term (the delay): alpha
        // would drift for an entropy nothing can change.
        if rl_on {
            let g = -(mean_logp + cfg.target_entropy);
            self.log_alpha = self.alpha_adam.step(self.log_alpha, g, cfg.alpha_lr).clamp(-12.0, 2.0);
        }
        self.updates += 1;
        self.update_secs += started.elapsed().as_secs_f64();
        Ok((
            Nets {
                net: SacNet { critic, actor },
                target,
            },
            UpdateStats {
                critic: lc,
                actor: la,
                bc: lb,
                entropy: -mean_logp,
            },
        ))
    }

    fn partial_files(final_path: &Path) -> PartialFiles {
        PartialFiles::beside(final_path, "net")
    }

    fn best_file(final_path: &Path) -> std::path::PathBuf {
        let base = final_path.with_extension("").to_string_lossy().to_string();
        format!("{base}.partial.best.bpk").into()
    }

    fn save_partial(&self, nets: &Nets, final_path: &Path) -> Result<(), LearnError> {
        // The best network first: the metadata that points at it is the
        // last file written, so a crash in between leaves the older pair.
        if let Some((_, _, net)) = &self.best {
            crate::bc::train::write_atomic(&Self::best_file(final_path), &crate::rl::nn::module_bytes(net)?)?;
        }
        let m = PartialMeta {
            iteration: self.iteration,
            log_alpha: self.log_alpha,
            alpha_adam: self.alpha_adam,
            curve: self.curve.clone(),
            env_steps: self.env_steps,
            updates: self.updates,
            best: self.best.as_ref().map(|(s, i, _)| (*s, *i)),
        };
        Self::partial_files(final_path).save(&nets.net.valid(), &nets.target, &m)
    }

    /// Keeps `nets` as the best network when its evaluation scores lower.
    fn consider_best(&mut self, nets: &Nets, e: &EvalStats) {
        let score = validation_score(e);
        if score.is_finite() && self.best.as_ref().is_none_or(|(b, _, _)| score < *b) {
            self.best = Some((score, self.iteration, nets.net.valid()));
        }
    }

    /// Continues from a partial checkpoint of the same key, if one exists.
    fn try_resume(&mut self, final_path: &Path) -> Result<Option<Nets>, LearnError> {
        let Some((net_b, tg_b, m)) = Self::partial_files(final_path).load::<PartialMeta>()? else {
            return Ok(None);
        };
        let cfg = self.cfg.net();
        let net = load_module(cfg.init(0, &self.device), net_b)?;
        let target = load_module(cfg.init(0, &Device::flex()).critic, tg_b)?;
        self.iteration = m.iteration;
        self.log_alpha = m.log_alpha;
        self.alpha_adam = m.alpha_adam;
        self.curve = m.curve;
        self.env_steps = m.env_steps;
        self.updates = m.updates;
        if let Some((score, iteration)) = m.best {
            let bytes = harness_core::fsio::read_bounded(
                &Self::best_file(final_path),
                harness_core::fsio::MAX_CHECKPOINT_BYTES,
            )
            .map_err(|e| LearnError::Io {
                path: Self::best_file(final_path),
                source: e,
            })?;
            self.best = Some((score, iteration, load_module(cfg.init(0, &Device::flex()), bytes)?));
        }
        Ok(Some(Nets { net, target }))
    }

    fn evaluate_now(&self, nets: &Nets, scenes: &[Scene]) -> Result<EvalStats, LearnError> {
        let agent = SacAgent::new("sac", SacPolicy::new(nets.net.valid(), self.cfg.clone()));
        evaluate(&agent, scenes, self.sim(), self.cfg.seed)
    }
}

/// What a finished training produced.
pub type Trained = crate::rl::nn::Trained<SacNet>;

/// The SAC learning-curve picture.
pub const CURVE_PLOT: crate::rl::nn::CurvePlot = crate::rl::nn::CurvePlot {
    title: "BC-SAC learning curve (held-out eval; log ADE in m; iteration 0 = BC)",
    columns: &[
        "train_collision",
        "train_offroad",
        "eval_collision",
        "eval_offroad",
        "eval_log_ade",
    ],
};

fn mean_stats(stats: &[EpisodeStats]) -> [f64; 4] {
    let n = stats.len().max(1) as f64;
    [
        stats.iter().map(|s| s.reward).sum::<f64>() / n,
        stats.iter().filter(|s| s.collided).count() as f64 / n,
        stats.iter().filter(|s| s.offroad).count() as f64 / n,
        stats.iter().map(|s| s.progress_m).sum::<f64>() / n,
    ]
}

/// Trains SAC. With `checkpoint`, resumable partial checkpoints are
/// written beside it (and picked up on restart); `stop_after` ends early
/// after that many iterations of this call (tests of resumption), leaving
/// the partial checkpoint in place.
pub fn train(
    cfg: &SacConfig,
    checkpoint: Option<&Path>,
    progress: Option<&dyn crate::progress::ProgressSink>,
    stop_after: Option<usize>,
) -> Result<Trained, LearnError> {
    cfg.validate()?;
    let started = Instant::now();
    let (mut tr, mut nets) = Trainer::new(cfg.clone())?;
    let mut resumed_from = None;
    if let Some(p) = checkpoint
        && let Some(n) = tr.try_resume(p)?
    {
        nets = n;
        resumed_from = Some(tr.iteration);
    }
    let mut optim_critic: ModuleOptimizer = AdamConfig::new().init();
    let mut optim_actor: ModuleOptimizer = AdamConfig::new().init();
    let bar = progress.map_or_else(indicatif::ProgressBar::hidden, |p| p.bar(cfg.iterations as u64));
    bar.set_style(
        indicatif::ProgressStyle::with_template("training sac {bar:30} {pos}/{len} iterations {msg} [{elapsed}<{eta}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(tr.iteration as u64);
    let eval_scenes = tr.eval_scenes();

    // Demonstrations (again on resume: they are deterministic and cheap).
    let env_steps_before = tr.env_steps;
    let mut demo = [f64::NAN; 4];
    if cfg.demonstrations {
        bar.set_message("demonstrations");
        let (stats, _) = tr.collect_demonstrations(&nets.net)?;
        demo = mean_stats(&stats);
        if resumed_from.is_some() {
            tr.env_steps = env_steps_before;
        }
    }
    let demo_transitions = tr.buffer.len();
    let demo_secs = started.elapsed().as_secs_f64();
    // Pre-training, then the curve's iteration-0 point (the BC policy).
    let mut pretrain_secs = 0.0;
    if resumed_from.is_none() {
        bar.set_message("behaviour cloning");
        let t = Instant::now();
        let mut rng = rng_from_seed(mix(&[cfg.seed, 0xBC]));
        let (n, loss_bc) = tr.pretrain(nets, &mut rng, &mut optim_actor)?;
        nets = n;
        pretrain_secs = t.elapsed().as_secs_f64();
        let e = tr.evaluate_now(&nets, &eval_scenes)?;
        tr.consider_best(&nets, &e);
        tr.curve.push(vec![
            0.0,
            tr.env_steps as f64,
            0.0,
            demo[0],
            demo[1],
            demo[2],
            demo[3],
            f64::NAN,
            f64::NAN,
            loss_bc,
            tr.log_alpha.exp(),
            f64::NAN,
            e.collision,
            e.offroad,
            e.progress,
            e.log_ade,
        ]);
        bar.set_message(format!(
            "BC: eval collision {:.1}% offroad {:.1}% log ADE {:.2} m",
            100.0 * e.collision,
            100.0 * e.offroad,
            e.log_ade
        ));
    }
    let sac_started = Instant::now();
    let (collect0, update0) = (tr.collect_secs, tr.update_secs);
    let updates0 = tr.updates;
    let mut rng = rng_from_seed(mix(&[cfg.seed, 0x5AC, tr.iteration as u64]));
    let mut ran = 0;
    while tr.iteration < cfg.iterations {
        let (stats, added) = tr.collect_iteration(&nets.net)?;
        let [train_reward, train_collision, train_offroad, train_progress] = mean_stats(&stats);
        let mut last = UpdateStats {
            critic: f64::NAN,
            actor: f64::NAN,
            bc: f64::NAN,
            entropy: f64::NAN,
        };
        if tr.iteration + 1 > cfg.warmup_iterations && !tr.buffer.is_empty() {
            let n_updates = (cfg.updates_per_decision * added as f64).round() as usize;
            for _ in 0..n_updates {
                let len = tr.buffer.len() as u64;
                let picks: Vec<usize> = (0..cfg.batch).map(|_| (rng.next_u64() % len) as usize).collect();
                let (n, s) = tr.update(nets, &picks, &mut rng, &mut optim_critic, &mut optim_actor)?;
                nets = n;
                last = s;
            }
        }
        tr.iteration += 1;
        let e = if tr.iteration % cfg.eval_every == 0 || tr.iteration == cfg.iterations {
            let e = tr.evaluate_now(&nets, &eval_scenes)?;
            tr.consider_best(&nets, &e);
            e
        } else {
            EvalStats::NONE
        };
        tr.curve.push(vec![
            tr.iteration as f64,
            tr.env_steps as f64,
            tr.updates as f64,
            train_reward,
            train_collision,
            train_offroad,
            train_progress,
            last.critic,
            last.actor,
            last.bc,
            tr.log_alpha.exp(),
            last.entropy,
            e.collision,
            e.offroad,
            e.progress,
            e.log_ade,
        ]);
        bar.set_position(tr.iteration as u64);
        bar.set_message(format!(
            "return {train_reward:.2} collision {:.0}% offroad {:.0}%{}",
            100.0 * train_collision,
            100.0 * train_offroad,
            if e.collision.is_finite() {
                format!(
                    " | eval collision {:.1}% offroad {:.1}% log ADE {:.2} m",
                    100.0 * e.collision,
                    100.0 * e.offroad,
                    e.log_ade
                )
            } else {
                String::new()
            }
        ));
        ran += 1;
        if let Some(p) = checkpoint
            && (tr.iteration % cfg.checkpoint_every == 0 || stop_after == Some(ran))
            && tr.iteration < cfg.iterations
        {
            tr.save_partial(&nets, p)?;
        }
        if stop_after == Some(ran) && tr.iteration < cfg.iterations {
            break;
        }
    }
    bar.finish_and_clear();
    if let Some(sink) = progress {
        let sac_updates = tr.updates - updates0;
        sink.line(&format!(
            "sac: {demo_transitions} demonstration transitions in {demo_secs:.1} s, {} BC steps in {pretrain_secs:.1} s, \
             SAC {sac_updates} updates ({:.0}/s) + collection {:.1} s in {:.1} s",
            if resumed_from.is_none() { cfg.pretrain_steps } else { 0 },
            sac_updates as f64 / (tr.update_secs - update0).max(1e-9),
            tr.collect_secs - collect0,
            sac_started.elapsed().as_secs_f64()
        ));
    }
    if let Some(p) = checkpoint
        && tr.iteration >= cfg.iterations
    {
        Trainer::partial_files(p).remove();
        let _ = std::fs::remove_file(Trainer::best_file(p));
    }
    let net = match tr.best.take() {
        Some((score, iteration, net)) if cfg.select_best => {
            if let Some(sink) = progress {
                sink.line(&format!(
                    "sac: keeping the network of iteration {iteration} (validation score {score:.3})"
                ));
            }
            net
        }
        _ => nets.net.valid(),
    };
    Ok(Trained {
        net,
        curve: tr.curve,
        env_steps: tr.env_steps,
        updates: tr.updates,
        env_steps_per_second: tr.env_steps as f64 / tr.collect_secs.max(1e-9),
        updates_per_second: tr.updates as f64 / tr.update_secs.max(1e-9),
        resumed_from,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::nn::module_bytes;
    use harness_scenarios::generate_scene;

    fn tiny() -> SacConfig {
        SacConfig {
            scenes: 6,
            eval_scenes: 4,
            hidden: 16,
            actor_hidden: 16,
            iterations: 3,
            episodes_per_iteration: 6,
            updates_per_decision: 0.1,
            batch: 32,
            buffer_transitions: 64,
            pretrain_steps: 5,
            actor_delay: 3,
            eval_every: 3,
            checkpoint_every: 100,
            ..SacConfig::default()
        }
    }

    fn digest(net: &SacNet) -> String {
        let bytes = module_bytes(net).unwrap();
        harness_core::fsio::hex(&Sha256::digest(&bytes))
    }

    fn col(name: &str) -> usize {
        CURVE_COLUMNS.iter().position(|c| *c == name).unwrap()
    }

    #[test]
    fn a_short_training_is_byte_identical_twice() {
        let cfg = tiny();
        let a = train(&cfg, None, None, None).unwrap();
        let b = train(&cfg, None, None, None).unwrap();
        assert_eq!(digest(&a.net), digest(&b.net));
        assert_eq!(a.curve, b.curve);
        assert!(a.env_steps > 0);
        // The BC point, then one row per iteration; evaluations after BC
        // and at the end only.
        assert_eq!(a.curve.rows.len(), 4);
        assert_eq!(a.curve.columns.len(), CURVE_COLUMNS.len());
        let rows = &a.curve.rows;
        assert!(rows[0][col("eval_log_ade")].is_some() && rows[0][col("loss_bc")].is_some());
        assert!(rows[2][col("eval_collision")].is_none());
        // About one update per 10 decisions (the tiny config), counted per
        // iteration from the decisions it collected.
        let steps: Vec<f64> = rows.iter().map(|r| r[col("env_steps")].unwrap()).collect();
        let expected: u64 = (1..4).map(|i| ((steps[i] - steps[i - 1]) * 0.1).round() as u64).sum();
        assert_eq!(a.updates, expected);
        assert!(a.updates > 0);
        let last = &rows[3];
        for c in ["eval_collision", "eval_offroad"] {
            let v = last[col(c)].unwrap();
            assert!((0.0..=1.0).contains(&v), "{c} {v}");
        }
        assert!(last[col("eval_log_ade")].unwrap() >= 0.0);
        assert!(last[col("eval_progress")].is_some() && last[col("loss_critic")].is_some());
        assert!(last[col("alpha")].unwrap() > 0.0);
        // The network changed from its initialisation.
        let init = tiny().net().init(cfg.seed, &Device::flex());
        assert_ne!(digest(&init), digest(&a.net));
        // Different seed, different weights.
        let other = SacConfig { seed: 14, ..cfg };
        let c = train(&other, None, None, None).unwrap();
        assert_ne!(digest(&a.net), digest(&c.net));
    }

    #[test]
    fn collected_transitions_are_well_formed_and_the_buffer_is_bounded() {
        let cfg = tiny();
        let policy = SacPolicy::new(cfg.net().init(1, &Device::flex()), cfg.clone());
        let scenes: Vec<Arc<PreparedScene>> = (0..4)
            .map(|i| Arc::new(PreparedScene::new(generate_scene(&cfg.procedural, 3, i))))
            .collect();
        let mut rngs: Vec<HarnessRng> = scenes.iter().map(|p| derive_rng(1, &p.scene.id, 0, "t")).collect();
        let (ts, stats) = collect(&policy, &scenes, &mut rngs, SimConfig::default(), Behaviour::Policy).unwrap();
        assert_eq!(stats.len(), 4);
        assert!(!ts.is_empty() && ts.len() <= 4 * 16);
        // Consecutive transitions of an episode share the features: only
        // the 3 episode boundaries break the chain.
        let shared = ts.windows(2).filter(|w| Arc::ptr_eq(&w[0].next, &w[1].state)).count();
        assert_eq!(shared, ts.len() - 4);
        for t in &ts {
            assert!(t.action.iter().all(|v| v.abs() <= 1.0));
            assert!(t.reward.is_finite());
            assert_eq!(t.state.len(), FEATURE_DIM);
            let l = t.label.expect("the procedural log covers every decision");
            assert!(l.iter().all(|v| v.abs() <= 1.0));
            if t.terminal {
                // A violation: the penalty is in the reward.
                assert!(t.reward <= -4.0);
            }
        }
        // The expert (the labels) tracks the log far closer than the
        // untrained policy drifts from it, and is mostly violation-free.
        let mut rngs: Vec<HarnessRng> = scenes.iter().map(|p| derive_rng(1, &p.scene.id, 0, "t")).collect();
        let (demo, dstats) = collect(
            &policy,
            &scenes,
            &mut rngs,
            SimConfig::default(),
            Behaviour::Expert { noise: 0.0 },
        )
        .unwrap();
        assert_eq!(demo.len(), 4 * 16, "no violation ends an expert episode here");
        for (d, p) in dstats.iter().zip(&stats) {
            assert!(d.log_divergence_m < 0.3, "{d:?}");
            assert!(
                d.log_divergence_m < p.log_divergence_m || p.log_divergence_m < 0.3,
                "{d:?} {p:?}"
            );
        }
        assert!(demo.iter().all(|t| t.reward >= 0.0));
        let small = SacConfig {
            buffer_transitions: 20,
            batch: 8,
            ..cfg.clone()
        };
        let (mut tr, _) = Trainer::new(small.clone()).unwrap();
        let net = small.net().init(1, &tr.device);
        for _ in 0..3 {
            tr.collect_iteration(&net).unwrap();
            tr.iteration += 1;
        }
        assert!(tr.env_steps > 20);
        assert_eq!(tr.buffer.len(), small.buffer_transitions);
    }

    #[test]
    fn behaviour_cloning_fits_the_labels() {
        let cfg = SacConfig {
            pretrain_steps: 300,
            hidden: 32,
            actor_hidden: 32,
            batch: 64,
            lr: 1e-3,
            ..tiny()
        };
        let (mut tr, nets) = Trainer::new(cfg.clone()).unwrap();
        tr.collect_demonstrations(&nets.net).unwrap();
        assert_eq!(tr.buffer.len(), cfg.buffer_transitions.min(tr.env_steps as usize));
        let mut rng = rng_from_seed(3);
        let mut optim: ModuleOptimizer = AdamConfig::new().init();
        let first = {
            let rows: Vec<&Transition> = tr.buffer.iter().collect();
            let refs: Vec<&[f32]> = rows.iter().map(|t| t.state.as_slice()).collect();
            let pol = nets.net.actor.forward(feature_tensor(&refs, &tr.device));
            scalar(bc_loss(pol.mean, &rows, DaggerLabels::Off, &tr.device).unwrap()).unwrap()
        };
        let (_, last) = tr.pretrain(nets, &mut rng, &mut optim).unwrap();
        assert!(last < 0.5 * first, "BC loss {first} -> {last}");
    }

    #[test]
    fn a_stopped_training_resumes_from_its_partial_checkpoint() {
        let dir = std::env::temp_dir().join(format!("harness-sac-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sac.bpk");
        let cfg = tiny();
        let first = train(&cfg, Some(&path), None, Some(2)).unwrap();
        assert_eq!(first.curve.rows.len(), 3);
        assert!(dir.join("sac.partial.json").exists());
        assert!(
            dir.join("sac.partial.best.bpk").exists(),
            "the best evaluated network (after BC) is saved with the partial"
        );
        let resumed = train(&cfg, Some(&path), None, None).unwrap();
        assert_eq!(resumed.resumed_from, Some(2));
        assert_eq!(resumed.curve.rows.len(), 4);
        // (Compared as CSV: the JSON of the partial may round the last bit.)
        let head = |c: &Curve| c.csv().lines().take(4).collect::<Vec<_>>().join("\n");
        assert_eq!(head(&resumed.curve), head(&first.curve));
        // The resumed run collects what the uninterrupted one does (same
        // weights at the resume point), so it counts the same updates.
        let whole = train(&cfg, None, None, None).unwrap();
        assert_eq!(resumed.updates, whole.updates);
        assert_eq!(resumed.env_steps, whole.env_steps);
        assert!(!dir.join("sac.partial.json").exists(), "partials removed when done");
        assert!(!dir.join("sac.partial.best.bpk").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn scalar_adam_moves_against_the_gradient() {
        let mut a = ScalarAdam::default();
        let x = a.step(0.0, 2.0, 0.1);
        // The first Adam step is lr * sign(g).
        assert!((x + 0.1).abs() < 1e-6, "{x}");
    }
}
