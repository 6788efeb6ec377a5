//! SAC training at our scale: iterations of parallel closed-loop
//! collection with the stochastic policy (the tanh-Gaussian sample held
//! for each decision), one-step transitions into a bounded FIFO replay
//! buffer, then gradient updates on uniformly drawn batches, a held-out
//! evaluation of the mean action every `eval_every` iterations (collision,
//! offroad, progress ratio into the learning curve), and resumable
//! checkpoints.
//!
//! One update (Haarnoja et al. 2018, with the shared encoder of `model`):
//! - target `y = r + gamma (1 - terminal) (min(Q'_1, Q'_2)(s', a') - alpha
//!   log pi(a'|s'))`, `a' ~ pi(.|s')` from the online actor, `Q'` the
//!   Polyak-averaged target critics; `terminal` only on a violation end
//!   (the time limit bootstraps);
//! - critics: `0.5 (MSE(Q_1, y) + MSE(Q_2, y))`, through the encoder;
//! - actor: `mean(alpha log pi(a|s) - min(Q_1, Q_2)(s, a))` with the
//!   reparameterised `a`, on the detached state embedding (only the
//!   actor's parameters step on it);
//! - temperature: `J = -log(alpha) (log pi + target_entropy)`, Adam on
//!   `log(alpha)`;
//! - `target <- (1 - tau) target + tau online` (critics and encoder).
//!
//! Memory: a transition holds its state and next state as shared
//! `Arc<Encoded>` (consecutive transitions share one encoding), so the
//! buffer costs about one encoding per transition and is capped at
//! `buffer_transitions`.
//!
//! Determinism: collection runs in fixed chunks of 8 episodes on rayon,
//! each episode's exploration noise from `derive_rng(seed, scene id,
//! iteration, "sac-collect")`; transitions are appended in chunk and
//! episode order; batches and update noise come from one seeded stream;
//! updates run on one thread. So a run is byte-identical across runs and
//! thread counts.
//!
//! Resume: every `checkpoint_every` iterations the networks, the target,
//! the temperature (with its Adam moments), the iteration and the curve
//! are written atomically to `<key>.partial.*`; a restart with the same
//! key continues there. The replay buffer and the networks' Adam moments
//! are not saved (hundreds of MB), so a resumed run is a valid
//! continuation, not a byte-identical one.

use super::model::{ACTION_DIM, Critic, SacNet, squash, to_bicycle};
use super::{SacAgent, SacConfig, SacPolicy};
use crate::LearnError;
use crate::bc::model::BcInput;
use crate::encoding::{Encoded, encode_observation};
use crate::rl::env::Env;
use crate::rl::nn::{Curve, PartialFiles, load_module, polyak, scalar, values};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use harness_core::rng::{HarnessRng, derive_rng, mix, rng_from_seed};
use harness_core::{Action, Scene, SceneGeometry, SimConfig};
use harness_scenarios::generate_scene;
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::VecDeque;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// Bumped when training semantics change (part of the key).
pub const CODE_VERSION: &str = "sac-2";

/// The checkpoint key: SHA-256 of (config, code version).
pub fn key(cfg: &SacConfig) -> String {
    let json = serde_json::to_string(&(cfg, CODE_VERSION)).unwrap_or_default();
    Sha256::digest(json.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// One stored decision.
#[derive(Clone, Debug)]
pub struct Transition {
    pub state: Arc<Encoded>,
    /// The state after the decision (the same encoding as `state` when
    /// `terminal`, where it is never read).
    pub next: Arc<Encoded>,
    /// The executed action in the normalized box.
    pub action: [f32; ACTION_DIM],
    pub reward: f32,
    /// Ended by a violation: no bootstrap.
    pub terminal: bool,
}

/// What one collected episode did (for the curve).
#[derive(Clone, Copy, Debug, Default)]
pub struct EpisodeStats {
    pub reward: f64,
    pub collided: bool,
    pub offroad: bool,
    pub progress_m: f64,
}

/// A standard normal draw (Box-Muller on our own stream, so the values are
/// fixed by the seed alone).
pub fn normal(rng: &mut HarnessRng) -> f64 {
    let u1 = ((rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
    let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn normals(rng: &mut HarnessRng, n: usize) -> Vec<f32> {
    (0..n).map(|_| normal(rng) as f32).collect()
}

/// Episodes of the stochastic policy on `scenes`, one per scene, in
/// lock-step batches: the transitions (in episode order) and each
/// episode's stats.
pub fn collect(
    policy: &SacPolicy,
    scenes: &[Scene],
    rngs: &mut [HarnessRng],
    sim: SimConfig,
) -> Result<(Vec<Transition>, Vec<EpisodeStats>), LearnError> {
    let cfg = &policy.cfg;
    let geos: Vec<SceneGeometry> = scenes.iter().map(SceneGeometry::new).collect();
    let mut envs: Vec<Env> = scenes
        .iter()
        .zip(&geos)
        .map(|(s, g)| Env::new(s, g, sim, cfg.reward.clone()))
        .collect();
    let mut current: Vec<Arc<Encoded>> = envs
        .iter()
        .map(|e| Arc::new(encode_observation(&cfg.encoder, &e.observation())))
        .collect();
    let mut per_episode: Vec<Vec<Transition>> = vec![Vec::new(); envs.len()];
    let mut stats = vec![EpisodeStats::default(); envs.len()];
    loop {
        let live: Vec<usize> = (0..envs.len()).filter(|&k| !envs[k].done()).collect();
        if live.is_empty() {
            break;
        }
        let refs: Vec<&Encoded> = live.iter().map(|&k| current[k].as_ref()).collect();
        let gaussians = policy.gaussians(&refs)?;
        for (&k, (mean, log_std)) in live.iter().zip(gaussians) {
            let mut a = [0f32; ACTION_DIM];
            for (i, v) in a.iter_mut().enumerate() {
                let u = mean[i] as f64 + (log_std[i] as f64).exp() * normal(&mut rngs[k]);
                *v = u.tanh() as f32;
            }
            let o = envs[k].step(&Action::Bicycle(to_bicycle(a)));
            let reward = envs[k].scalar_reward(&o);
            let next = if o.violation_end {
                current[k].clone()
            } else {
                Arc::new(encode_observation(&cfg.encoder, &envs[k].observation()))
            };
            per_episode[k].push(Transition {
                state: current[k].clone(),
                next: next.clone(),
                action: a,
                reward: reward as f32,
                terminal: o.violation_end,
            });
            let s = &mut stats[k];
            s.reward += reward;
            s.collided |= o.collided;
            s.offroad |= o.offroad;
            s.progress_m += o.progress_m;
            current[k] = next;
        }
    }
    Ok((per_episode.into_iter().flatten().collect(), stats))
}

pub use crate::rl::env::evaluate;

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
    pub actor: f64,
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
    pub env_steps: u64,
    pub updates: u64,
    pub collect_secs: f64,
    pub update_secs: f64,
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
    "alpha",
    "entropy",
    "eval_collision",
    "eval_offroad",
    "eval_progress",
];

impl Trainer {
    pub fn new(cfg: SacConfig) -> (Self, Nets) {
        let device = Device::flex().autodiff();
        let net = cfg.net().init(cfg.seed, &device);
        let target = cfg.net().init(cfg.seed, &Device::flex()).critic;
        let log_alpha = cfg.initial_alpha.ln();
        (
            Self {
                cfg,
                log_alpha,
                alpha_adam: ScalarAdam::default(),
                iteration: 0,
                curve: Curve::new(CURVE_COLUMNS),
                buffer: VecDeque::new(),
                env_steps: 0,
                updates: 0,
                collect_secs: 0.0,
                update_secs: 0.0,
                device,
            },
            Nets { net, target },
        )
    }

    fn sim(&self) -> SimConfig {
        SimConfig::default()
    }

    fn train_scene(&self, iteration: usize, e: usize) -> Scene {
        let index = (iteration * self.cfg.episodes_per_iteration + e) as u64 % self.cfg.scenes;
        generate_scene(&self.cfg.procedural, self.cfg.scene_seed, index)
    }

    pub fn eval_scenes(&self) -> Vec<Scene> {
        (0..self.cfg.eval_scenes)
            .map(|i| generate_scene(&self.cfg.procedural, self.cfg.scene_seed, self.cfg.scenes + i))
            .collect()
    }

    /// One collection phase: `episodes_per_iteration` episodes in chunks of
    /// 8; the transitions go into the buffer, the stats are returned.
    pub fn collect_iteration(&mut self, net: &SacNet) -> Result<Vec<EpisodeStats>, LearnError> {
        let started = Instant::now();
        let it = self.iteration;
        let scenes: Vec<Scene> = (0..self.cfg.episodes_per_iteration)
            .map(|e| self.train_scene(it, e))
            .collect();
        let policy = SacPolicy::new(net.valid(), self.cfg.clone());
        let (seed, sim) = (self.cfg.seed, self.sim());
        let chunks: Result<Vec<(Vec<Transition>, Vec<EpisodeStats>)>, LearnError> = scenes
            .par_chunks(8)
            .map(|chunk| {
                let mut rngs: Vec<HarnessRng> = chunk
                    .iter()
                    .map(|s| derive_rng(seed, &s.id, it as u64, "sac-collect"))
                    .collect();
                collect(&policy, chunk, &mut rngs, sim)
            })
            .collect();
        let mut stats = Vec::new();
        for (transitions, s) in chunks? {
            self.env_steps += transitions.len() as u64;
            for t in transitions {
                if self.buffer.len() >= self.cfg.buffer_transitions {
                    self.buffer.pop_front();
                }
                self.buffer.push_back(t);
            }
            stats.extend(s);
        }
        self.collect_secs += started.elapsed().as_secs_f64();
        Ok(stats)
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

        // Bootstrap targets, without gradients.
        let next_refs: Vec<&Encoded> = rows.iter().map(|t| t.next.as_ref()).collect();
        let next_in = BcInput::from_encoded(&cfg.encoder, &next_refs, &inner);
        let online = nets.net.valid();
        let pol_next = online.actor.forward(online.critic.encode(&next_in));
        let eps_next = Tensor::<2>::from_data(TensorData::new(normals(rng, b * ACTION_DIM), [b, ACTION_DIM]), &inner);
        let (a_next, logp_next) = squash(&pol_next, eps_next);
        let (t1, t2) = nets.target.q(nets.target.encode(&next_in), a_next);
        let v_next = values(t1.min_pair(t2) - logp_next.mul_scalar(alpha))?;
        let y: Vec<f32> = rows
            .iter()
            .zip(&v_next)
            .map(|(t, v)| {
                let boot = if t.terminal { 0.0 } else { cfg.gamma as f32 * v };
                t.reward + boot
            })
            .collect();

        // Critic loss through the encoder.
        let d = &self.device;
        let state_refs: Vec<&Encoded> = rows.iter().map(|t| t.state.as_ref()).collect();
        let state_in = BcInput::from_encoded(&cfg.encoder, &state_refs, d);
        let actions: Vec<f32> = rows.iter().flat_map(|t| t.action).collect();
        let actions = Tensor::<2>::from_data(TensorData::new(actions, [b, ACTION_DIM]), d);
        let y = Tensor::<2>::from_data(TensorData::new(y, [b, 1]), d);
        let emb = nets.net.critic.encode(&state_in);
        let (q1, q2) = nets.net.critic.q(emb.clone(), actions);
        let loss_critic = ((q1 - y.clone()).square().mean() + (q2 - y).square().mean()).mul_scalar(0.5);

        // Actor loss on the detached embedding.
        let emb = emb.detach();
        let pol = nets.net.actor.forward(emb.clone());
        let eps = Tensor::<2>::from_data(TensorData::new(normals(rng, b * ACTION_DIM), [b, ACTION_DIM]), d);
        let (a_pi, logp) = squash(&pol, eps);
        let (p1, p2) = nets.net.critic.q(emb, a_pi);
        let loss_actor = (logp.clone().mul_scalar(alpha) - p1.min_pair(p2)).mean();

        let lc = scalar(loss_critic.clone().detach())?;
        let la = scalar(loss_actor.clone().detach())?;
        let mean_logp = scalar(logp.detach().mean())?;
        if !(lc.is_finite() && la.is_finite() && mean_logp.is_finite()) {
            return Err(LearnError::NonFiniteLoss {
                step: self.updates as usize,
            });
        }
        // Two backward passes: each optimizer sees only its own loss (the
        // critic heads' gradients from the actor loss are dropped); they
        // share only parameter leaves, which burn allows.
        let g_critic = GradientsParams::from_grads(loss_critic.backward(), &nets.net.critic);
        let g_actor = GradientsParams::from_grads(loss_actor.backward(), &nets.net.actor);
        let SacNet { critic, actor } = nets.net;
        let critic = optim_critic.step(cfg.lr, critic, g_critic);
        let actor = optim_actor.step(cfg.lr, actor, g_actor);
        let target = polyak(nets.target, &critic, cfg.tau);

        // dJ/dlog(alpha) = -(log pi + target entropy): too random -> cooler.
        let g = -(mean_logp + cfg.target_entropy);
        self.log_alpha = self.alpha_adam.step(self.log_alpha, g, cfg.alpha_lr).clamp(-12.0, 2.0);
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
                entropy: -mean_logp,
            },
        ))
    }

    fn partial_files(final_path: &Path) -> PartialFiles {
        PartialFiles::beside(final_path, "net")
    }

    fn save_partial(&self, nets: &Nets, final_path: &Path) -> Result<(), LearnError> {
        let m = PartialMeta {
            iteration: self.iteration,
            log_alpha: self.log_alpha,
            alpha_adam: self.alpha_adam,
            curve: self.curve.clone(),
            env_steps: self.env_steps,
            updates: self.updates,
        };
        Self::partial_files(final_path).save(&nets.net.valid(), &nets.target, &m)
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
        Ok(Some(Nets { net, target }))
    }
}

/// What a finished training produced.
pub type Trained = crate::rl::nn::Trained<SacNet>;

/// The SAC learning-curve picture.
pub const CURVE_PLOT: crate::rl::nn::CurvePlot = crate::rl::nn::CurvePlot {
    title: "SAC learning curve (rates per episode; eval on held-out scenes)",
    columns: &["train_collision", "train_offroad", "eval_collision", "eval_offroad"],
};

/// Trains SAC. With `checkpoint`, resumable partial checkpoints are
/// written beside it (and picked up on restart); `stop_after` ends early
/// after that many iterations of this call (tests of resumption), leaving
/// the partial checkpoint in place.
pub fn train(
    cfg: &SacConfig,
    checkpoint: Option<&Path>,
    progress: bool,
    stop_after: Option<usize>,
) -> Result<Trained, LearnError> {
    cfg.validate().map_err(LearnError::Config)?;
    let (mut tr, mut nets) = Trainer::new(cfg.clone());
    let mut resumed_from = None;
    if let Some(p) = checkpoint
        && let Some(n) = tr.try_resume(p)?
    {
        nets = n;
        resumed_from = Some(tr.iteration);
    }
    let mut optim_critic: ModuleOptimizer = AdamConfig::new().init();
    let mut optim_actor: ModuleOptimizer = AdamConfig::new().init();
    let bar = if progress {
        indicatif::ProgressBar::new(cfg.iterations as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("training sac {bar:30} {pos}/{len} iterations {msg} [{elapsed}<{eta}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(tr.iteration as u64);
    let eval_scenes = tr.eval_scenes();
    let mut rng = rng_from_seed(mix(&[cfg.seed, 0x5AC, tr.iteration as u64]));
    let mut ran = 0;
    while tr.iteration < cfg.iterations {
        let stats = tr.collect_iteration(&nets.net)?;
        let n = stats.len().max(1) as f64;
        let train_reward = stats.iter().map(|s| s.reward).sum::<f64>() / n;
        let train_collision = stats.iter().filter(|s| s.collided).count() as f64 / n;
        let train_offroad = stats.iter().filter(|s| s.offroad).count() as f64 / n;
        let train_progress = stats.iter().map(|s| s.progress_m).sum::<f64>() / n;
        let mut last = UpdateStats::default();
        if tr.iteration + 1 >= cfg.warmup_iterations && !tr.buffer.is_empty() {
            for _ in 0..cfg.updates_per_iteration {
                let len = tr.buffer.len() as u64;
                let picks: Vec<usize> = (0..cfg.batch).map(|_| (rng.next_u64() % len) as usize).collect();
                let (n, s) = tr.update(nets, &picks, &mut rng, &mut optim_critic, &mut optim_actor)?;
                nets = n;
                last = s;
            }
        }
        tr.iteration += 1;
        let (ec, eo, ep) = if tr.iteration % cfg.eval_every == 0 || tr.iteration == cfg.iterations {
            let agent = SacAgent::new("sac", SacPolicy::new(nets.net.valid(), cfg.clone()));
            evaluate(&agent, &eval_scenes, tr.sim(), cfg.seed)?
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
            train_progress,
            last.critic,
            last.actor,
            tr.log_alpha.exp(),
            last.entropy,
            ec,
            eo,
            ep,
        ]);
        bar.set_position(tr.iteration as u64);
        bar.set_message(format!(
            "return {train_reward:.2} collision {:.0}% offroad {:.0}%{}",
            100.0 * train_collision,
            100.0 * train_offroad,
            if ec.is_finite() {
                format!(" | eval collision {:.1}% offroad {:.1}%", 100.0 * ec, 100.0 * eo)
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
    if let Some(p) = checkpoint
        && tr.iteration >= cfg.iterations
    {
        Trainer::partial_files(p).remove();
    }
    Ok(Trained {
        net: nets.net.valid(),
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
    use crate::encoding::EncoderConfig;
    use crate::rl::nn::module_bytes;

    fn tiny() -> SacConfig {
        SacConfig {
            scenes: 6,
            eval_scenes: 4,
            encoder: EncoderConfig {
                max_agents: 4,
                max_polylines: 8,
                ..EncoderConfig::default()
            },
            hidden: 16,
            iterations: 3,
            episodes_per_iteration: 6,
            updates_per_iteration: 3,
            batch: 32,
            buffer_transitions: 64,
            warmup_iterations: 1,
            eval_every: 3,
            checkpoint_every: 100,
            ..SacConfig::default()
        }
    }

    fn digest(net: &SacNet) -> String {
        let bytes = module_bytes(net).unwrap();
        Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect()
    }

    #[test]
    fn a_short_training_is_byte_identical_twice() {
        let cfg = tiny();
        let a = train(&cfg, None, false, None).unwrap();
        let b = train(&cfg, None, false, None).unwrap();
        assert_eq!(digest(&a.net), digest(&b.net));
        assert_eq!(a.curve, b.curve);
        assert_eq!(a.updates, 9, "3 updates per iteration from the end of the warm-up on");
        assert!(a.env_steps > 0);
        // One row per iteration, an evaluation at the end only.
        assert_eq!(a.curve.rows.len(), 3);
        assert_eq!(a.curve.columns.len(), CURVE_COLUMNS.len());
        let col = |name: &str| CURVE_COLUMNS.iter().position(|c| *c == name).unwrap();
        let last = &a.curve.rows[2];
        assert!(a.curve.rows[1][col("eval_collision")].is_none());
        for c in ["eval_collision", "eval_offroad"] {
            let v = last[col(c)].unwrap();
            assert!((0.0..=1.0).contains(&v), "{c} {v}");
        }
        assert!(last[col("eval_progress")].is_some() && last[col("loss_critic")].is_some());
        assert!(last[col("alpha")].unwrap() > 0.0);
        // The network changed from its initialisation.
        let init = tiny().net().init(cfg.seed, &Device::flex());
        assert_ne!(digest(&init), digest(&a.net));
        // Different seed, different weights.
        let other = SacConfig { seed: 14, ..cfg };
        let c = train(&other, None, false, None).unwrap();
        assert_ne!(digest(&a.net), digest(&c.net));
    }

    #[test]
    fn collected_transitions_are_well_formed_and_the_buffer_is_bounded() {
        let cfg = tiny();
        let policy = SacPolicy::new(cfg.net().init(1, &Device::flex()), cfg.clone());
        let scenes: Vec<Scene> = (0..4).map(|i| generate_scene(&cfg.procedural, 3, i)).collect();
        let mut rngs: Vec<HarnessRng> = scenes.iter().map(|s| derive_rng(1, &s.id, 0, "t")).collect();
        let (ts, stats) = collect(&policy, &scenes, &mut rngs, SimConfig::default()).unwrap();
        assert_eq!(stats.len(), 4);
        assert!(!ts.is_empty() && ts.len() <= 4 * 16);
        // Consecutive transitions of an episode share the encoding: only
        // the 3 episode boundaries break the chain.
        let shared = ts.windows(2).filter(|w| Arc::ptr_eq(&w[0].next, &w[1].state)).count();
        assert_eq!(shared, ts.len() - 4);
        for t in &ts {
            assert!(t.action.iter().all(|v| v.abs() <= 1.0));
            assert!(t.reward.is_finite());
            if t.terminal {
                // A violation: the penalty is in the reward.
                assert!(t.reward <= -4.0);
            }
        }
        let small = SacConfig {
            buffer_transitions: 20,
            batch: 8,
            ..cfg.clone()
        };
        let (mut tr, _) = Trainer::new(small.clone());
        let net = small.net().init(1, &tr.device);
        for _ in 0..3 {
            tr.collect_iteration(&net).unwrap();
            tr.iteration += 1;
        }
        assert!(tr.env_steps > 20);
        assert_eq!(tr.buffer.len(), small.buffer_transitions);
    }

    #[test]
    fn a_stopped_training_resumes_from_its_partial_checkpoint() {
        let dir = std::env::temp_dir().join(format!("harness-sac-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sac.bpk");
        let cfg = tiny();
        let first = train(&cfg, Some(&path), false, Some(2)).unwrap();
        assert_eq!(first.curve.rows.len(), 2);
        assert!(dir.join("sac.partial.json").exists());
        let resumed = train(&cfg, Some(&path), false, None).unwrap();
        assert_eq!(resumed.resumed_from, Some(2));
        assert_eq!(resumed.curve.rows.len(), 3);
        // (Compared as CSV: the JSON of the partial may round the last bit.)
        let head = |c: &Curve| c.csv().lines().take(3).collect::<Vec<_>>().join("\n");
        assert_eq!(head(&resumed.curve), head(&first.curve));
        assert_eq!(resumed.updates, 9);
        assert!(!dir.join("sac.partial.json").exists(), "partials removed when done");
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
