//! Continuous SAC (the paper's Waymax baseline row), behaviour-regularised
//! (BC-SAC, Lu et al. 2022): a Gaussian tanh policy over the immediate
//! bicycle action (acceleration, curvature), held for the decision
//! (`Action::Bicycle` for `action_repeat` steps), twin Q critics with a
//! Polyak target and automatic entropy tuning, plus a behaviour-cloning
//! term toward the expert's inverse-dynamics labels (`labels`), all small
//! MLPs over the compact route-relative features of `rl::route_features`.
//! Trained inside harness on procedural scenes against log-playback
//! traffic. This module owns the configuration (`SacConfig`, suite
//! `params.train:` of kind `sac`), the batched policy (`SacPolicy`, used to
//! collect and to act) and the suite agent (`SacAgent`, which acts with the
//! mean action `tanh(mean)`); the networks are in `model`, the labels in
//! `labels`, training in `train`.
//!
//! # Reward (weights as in `rl::env`)
//! `Env::scalar_reward = task - violation_penalty * C`: the log-anchored
//! task reward (the decision's route progress capped by the log's, times
//! `exp(-distance to the log / 4 m)`, over `delta* = 12.5 m`, in [0, 1]);
//! `C` is 1 on a decision with an overlap or an offroad step;
//! `violation_penalty` is 5, and a violation ends the training episode (no
//! bootstrap from it). No SAC-specific reward change.
//!
//! # Why BC-SAC on compact features (measured on 96 held-out scenes of the
//! training distribution; collision / offroad / log ADE)
//! The PointNet-encoder SAC learned nothing in its budget (suite: 45% /
//! 50% / 6.95 m, worse than constant velocity): its curvature noise at
//! the target entropy turned the car ~9 degrees per decision and 2.5k
//! updates could not shape a 64-wide set encoder. Here:
//! - Demonstrations + BC pre-training alone (2000 Adam steps, 1-2 s):
//!   3-5% / 0-4% / 2.1-3.1 m (actor 128 / 64 wide; the curve's iteration 0).
//! - The SAC term then makes it 0% / 0% / 1.4-1.6 m by iteration 40-60;
//!   without it (`rl_weight` 0) the DAgger BC drifts to 19% / 27% / 2.2 m.
//! - `dagger: full` (the BC term also on the visited states' labels) ended
//!   best in every pairing (1.5-1.65 m, 0% / 0%, three runs) against
//!   `lateral` (2.2-2.5 m, 3-7% collision) and `off`, demonstrations only
//!   (1.9-3.0 m, 3-5% collision): it holds the actor near the log where
//!   the SAC term would follow the critics' extrapolation.
//! - Every variant dips for ~20-30 iterations after the SAC term starts
//!   (the critics have seen only near-expert actions; the std goes to its
//!   cap, the mean follows the critics' extrapolation) and recovers once
//!   the buffer holds those wider actions. Neither a later start (2000
//!   updates), a linear ramp of the SAC term, noisy demonstrations (worse:
//!   2.4-3.0 m), a lower log-std cap (-2: worse), nor a lower temperature
//!   removed it; a longer label horizon (10-15 steps) softens it but ends
//!   at 1.7-1.8 m. Hence 80 iterations and `select_best`: the trained
//!   network is the best of the evaluations on those held-out scenes
//!   (never the suite's scenes).
//! - Curvature box: +-0.15 1/m (0.1: 1.6 m but 1% / 2% and the BC stage at
//!   7% / 5%, right turns of radius < 10 m clip; 0.3: the dip goes to 50%
//!   collisions, ends 3% / 3%).
//!
//! # Choices for our short budgets (documented departures from SAC's defaults)
//! - `gamma` 0.9 instead of 0.99: episodes are 16 decisions (8 s), so a
//!   horizon of ~10 decisions covers them. The time limit is not terminal
//!   (the last state is bootstrapped).
//! - Polyak `tau` 0.01 instead of 0.005; batch 256 and lr 3e-4 are SAC's.
//! - Target entropy -4 (std ~0.03 of the box per dimension: ~1 degree of
//!   heading per decision at 10 m/s) from `alpha = 0.01`, the log std
//!   capped at -1 (`model::LOG_STD_MAX`); alpha is frozen during the
//!   actor delay (nothing can change the entropy then).
//! - The SAC actor term is divided by the batch's mean |min Q| (TD3+BC) so
//!   `bc_weight` / `rl_weight` (1 / 0.5) hold whatever the Q scale.
//! - Budget: 80 iterations x 16 episodes, one update per collected
//!   decision (~18k updates, ~23k decisions with the 5.1k
//!   demonstrations), critics 96 wide, actor 64 (128 / 128 learned no
//!   better: 1.4-1.6 m, 0% / 0% either way): about 60 s cold on the
//!   2-core machine (270-320 updates/s at batch 256 against 26-30 for the
//!   PointNet version measured beside it, 9.5-12x; ~12-20k decisions/s
//!   collecting), inside the ~3 minutes the waymax suite gives it. On
//!   suites/waymax.yaml: 1.64 m [1.47, 1.82], collision 1.25% [0.5, 2.9],
//!   offroad 0% (bc-highest 5.02 m, 30.0%, 5.25%).

pub mod labels;
pub mod model;
pub mod train;

use super::env::RewardConfig;
use super::route_features::{FEATURE_DIM, route_features};
use crate::error::ConfigError;
use burn::prelude::*;
use harness_core::dynamics::MAX_CURVATURE;
use harness_core::{Action, Agent, AgentError, Decision};
use harness_scenarios::ProceduralParams;
use model::{SacNet, SacNetConfig, to_bicycle};
use serde::{Deserialize, Serialize};

/// Labels of visited states in the BC term (DAgger with the log-tracking
/// expert of `labels`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DaggerLabels {
    /// Demonstrations only (BC-SAC): a separate batch of them per update.
    Off,
    /// The curvature label of visited states too (the route shows where
    /// the log's path is, so steering back onto it is learnable).
    Lateral,
    /// Both labels of visited states (the acceleration label also chases
    /// the log's position along the path, which the features do not show).
    Full,
}

/// Everything that defines a SAC training run; part of the checkpoint key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Seed of the weights, the collection noise and the batches.
    pub seed: u64,
    /// Procedural training scenes (indices 0..scenes of `scene_seed`).
    pub scenes: u64,
    /// Held-out evaluation scenes (the indices after the training ones).
    pub eval_scenes: u64,
    /// Seed of the procedural scenes (away from the suites' seeds).
    pub scene_seed: u64,
    pub procedural: ProceduralParams,
    /// Train on recorded logs instead of the procedural corpus (the same
    /// selection as BC's `train.data`; `rl::scenes` has the split). Absent
    /// by default, and then not serialized, so default keys stay.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub data: Option<crate::bc::train::TrainData>,
    /// Width of the critics' hidden layers.
    pub hidden: usize,
    /// Width of the actor's hidden layers.
    pub actor_hidden: usize,
    /// Curvature at the edge of the normalized action box, 1/m (at most
    /// the dynamics' 0.3).
    pub max_curvature: f64,
    /// Collect / update iterations.
    pub iterations: usize,
    pub episodes_per_iteration: usize,
    /// Gradient updates per collected decision (rounded per iteration).
    pub updates_per_decision: f64,
    /// Transitions per gradient batch.
    pub batch: usize,
    /// Transitions kept in the replay buffer (oldest dropped first); under
    /// 1 KB each.
    pub buffer_transitions: usize,
    /// Collection iterations before updates start.
    pub warmup_iterations: usize,
    /// Adam learning rate of the actor and the critics.
    pub lr: f64,
    pub gamma: f64,
    /// Polyak rate of the target critics per update.
    pub tau: f64,
    pub initial_alpha: f64,
    /// Adam learning rate of log(alpha).
    pub alpha_lr: f64,
    /// Target entropy of the squashed policy (in the normalized box).
    pub target_entropy: f64,
    /// Before SAC, one episode per training scene driven by the expert
    /// labels (the log-tracking action of `labels`) goes into the replay
    /// buffer: demonstrations with rewards, for the critics and the BC term.
    pub demonstrations: bool,
    /// Rounds of the expert with `demo_noise` over the training scenes
    /// after the clean one (replay data for the critics, not BC targets).
    pub noisy_demonstrations: usize,
    /// Std of the noise on the noisy demonstrations' actions, normalized box.
    pub demo_noise: f64,
    /// Adam steps of behaviour cloning (the actor's mean on the labels)
    /// on the demonstrations before SAC starts.
    pub pretrain_steps: usize,
    /// Weight of the behaviour-cloning term (squared error of `tanh(mean)`
    /// to the label, in the normalized box) in the actor loss.
    pub bc_weight: f64,
    /// Weight of SAC's actor term, `(alpha log pi - min Q) / mean |min Q|`
    /// (normalized by the batch's Q scale, as TD3+BC does, so `bc_weight`
    /// means the same whatever the reward scale).
    pub rl_weight: f64,
    /// Which labels of the policy's own (visited) states the BC term uses
    /// besides the demonstrations'.
    pub dagger: DaggerLabels,
    /// Updates at the start of SAC during which the actor learns only the
    /// BC term, so the critics catch up with the pre-trained actor first.
    pub actor_delay: usize,
    /// Steps of the log the expert label reaches for (`labels`): the
    /// decision's 5 or more, for a calmer tracker.
    pub label_horizon: usize,
    /// Iterations between held-out evaluations (learning-curve points).
    pub eval_every: usize,
    /// The trained network is the evaluated one (after pre-training or at
    /// an evaluation) with the best `train::validation_score` on the
    /// held-out training-distribution scenes, not necessarily the last.
    pub select_best: bool,
    /// Iterations between resumable checkpoints.
    pub checkpoint_every: usize,
    pub reward: RewardConfig,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            seed: 13,
            scenes: 320,
            eval_scenes: 96,
            scene_seed: 9101,
            procedural: ProceduralParams::default(),
            data: None,
            hidden: 96,
            actor_hidden: 64,
            max_curvature: 0.15,
            iterations: 80,
            episodes_per_iteration: 16,
            updates_per_decision: 1.0,
            batch: 256,
            buffer_transitions: 40_000,
            warmup_iterations: 0,
            lr: 3e-4,
            gamma: 0.9,
            tau: 0.01,
            initial_alpha: 0.01,
            alpha_lr: 1e-3,
            target_entropy: -4.0,
            demonstrations: true,
            noisy_demonstrations: 0,
            demo_noise: 0.15,
            pretrain_steps: 2000,
            bc_weight: 1.0,
            rl_weight: 0.5,
            actor_delay: 500,
            dagger: DaggerLabels::Full,
            label_horizon: 5,
            eval_every: 5,
            select_best: true,
            checkpoint_every: 5,
            reward: RewardConfig::default(),
        }
    }
}

impl SacConfig {
    /// Makes relative training-data paths resolve in `ctx`.
    pub fn set_data_context(&mut self, ctx: &crate::bc::train::DataContext) {
        if let Some(data) = &mut self.data {
            data.context = ctx.clone();
        }
    }

    /// The training and held-out scenes (recorded ones are read here).
    pub fn scene_set(&self) -> Result<crate::rl::scenes::SceneSet, crate::LearnError> {
        crate::rl::scenes::SceneSet::new(
            &self.procedural,
            self.scene_seed,
            self.scenes,
            self.eval_scenes,
            self.data.as_ref(),
        )
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        self.reward.validate()?;
        self.procedural.validate().map_err(|source| ConfigError::Procedural {
            at: "procedural",
            source,
        })?;
        let unit = |v: f64| v.is_finite() && v > 0.0 && v < 1.0;
        if !unit(self.gamma) {
            return Err(ConfigError::Rule("gamma must be in (0, 1)"));
        }
        if !(unit(self.lr) && (0.0..1.0).contains(&self.alpha_lr)) {
            return Err(ConfigError::Rule("lr in (0, 1), alpha_lr in [0, 1)"));
        }
        if !(self.tau.is_finite() && self.tau > 0.0 && self.tau <= 1.0) {
            return Err(ConfigError::Rule("tau must be in (0, 1]"));
        }
        if !(self.initial_alpha.is_finite() && self.initial_alpha > 0.0) || !self.target_entropy.is_finite() {
            return Err(ConfigError::Rule("initial_alpha > 0 and a finite target_entropy"));
        }
        if !(self.max_curvature.is_finite() && self.max_curvature > 0.0 && self.max_curvature <= MAX_CURVATURE) {
            return Err(ConfigError::MaxCurvature { max: MAX_CURVATURE });
        }
        let weight = |v: f64| v.is_finite() && v >= 0.0;
        if !(weight(self.bc_weight)
            && weight(self.rl_weight)
            && weight(self.updates_per_decision)
            && weight(self.demo_noise))
        {
            return Err(ConfigError::Rule(
                "bc_weight, rl_weight, updates_per_decision and demo_noise must be finite and >= 0",
            ));
        }
        if self.updates_per_decision > 64.0 || self.noisy_demonstrations > 8 || !(1..=30).contains(&self.label_horizon)
        {
            return Err(ConfigError::Rule(
                "updates_per_decision <= 64, noisy_demonstrations <= 8, label_horizon in 1..=30",
            ));
        }
        if self.scenes == 0
            || self.episodes_per_iteration == 0
            || self.batch == 0
            || self.buffer_transitions < self.batch
            || !(8..=512).contains(&self.hidden)
            || !(8..=512).contains(&self.actor_hidden)
            || self.eval_every == 0
            || self.checkpoint_every == 0
        {
            return Err(ConfigError::Rule(
                "scenes, episodes_per_iteration, batch, eval_every, checkpoint_every > 0; \
                 buffer_transitions >= batch; hidden and actor_hidden in 8..=512",
            ));
        }
        Ok(())
    }

    pub fn net(&self) -> SacNetConfig {
        SacNetConfig {
            features: FEATURE_DIM,
            hidden: self.hidden,
            actor_hidden: self.actor_hidden,
        }
    }
}

/// The network on the inference device, for batched acting.
pub struct SacPolicy {
    pub net: SacNet,
    pub cfg: SacConfig,
    device: Device,
}

impl SacPolicy {
    /// `net` must live on `Device::flex()` (not autodiff).
    pub fn new(net: SacNet, cfg: SacConfig) -> Self {
        Self {
            net,
            cfg,
            device: Device::flex(),
        }
    }

    /// The Gaussian (pre-tanh) of each decision's features, one forward
    /// pass for the batch.
    pub fn gaussians(&self, states: &[&[f32]]) -> Result<Vec<([f32; 2], [f32; 2])>, crate::LearnError> {
        if states.is_empty() {
            return Ok(Vec::new());
        }
        let x = train::feature_tensor(states, &self.device);
        let out = self.net.actor.forward(x);
        let mean = super::nn::values(out.mean)?;
        let log_std = super::nn::values(out.log_std)?;
        Ok((0..states.len())
            .map(|r| ([mean[2 * r], mean[2 * r + 1]], [log_std[2 * r], log_std[2 * r + 1]]))
            .collect())
    }
}

/// Suite agent `sac`: the mean action `tanh(mean)` of the policy, scaled
/// to the bicycle limits (deterministic; the RNG is not used).
pub struct SacAgent {
    name: String,
    policy: SacPolicy,
}

impl SacAgent {
    pub fn new(name: &str, policy: SacPolicy) -> Self {
        Self {
            name: name.to_string(),
            policy,
        }
    }
}

impl Agent for SacAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        let states: Vec<Vec<f32>> = batch.iter().map(|d| route_features(&d.obs)).collect();
        let refs: Vec<&[f32]> = states.iter().map(|s| s.as_slice()).collect();
        let g = self.policy.gaussians(&refs).map_err(|e| AgentError::Failed {
            agent: self.name.clone(),
            message: e.to_string(),
        })?;
        Ok(g.iter()
            .map(|(m, _)| Action::Bicycle(to_bicycle([m[0].tanh(), m[1].tanh()], self.policy.cfg.max_curvature)))
            .collect())
    }
}

#[cfg(test)]
mod tests {

    use super::*;
    use harness_core::contract::check_agent;
    use harness_scenarios::generate_scene;

    #[test]
    fn the_default_config_is_valid_and_strict() {
        SacConfig::default().validate().unwrap();
        let bad = SacConfig {
            gamma: 1.0,
            ..SacConfig::default()
        };
        assert!(bad.validate().is_err());
        let err = serde_json::from_str::<SacConfig>(r#"{"gama": 0.9}"#).err().unwrap();
        assert!(err.to_string().contains("gama"), "{err}");
        // The suite kind is registered and its params are strict too.
        assert!(crate::KINDS.iter().any(|(k, _)| *k == "sac"));
        let err = crate::build_agent("sac", "x", &serde_json::json!({"train": {"batchh": 3}}))
            .err()
            .unwrap();
        assert!(err.to_string().contains("batchh"), "{err}");
    }

    #[test]
    fn the_agent_passes_the_contract() {
        let cfg = SacConfig {
            hidden: 16,
            actor_hidden: 16,
            ..SacConfig::default()
        };
        let net = cfg.net().init(3, &Device::flex());
        let agent = SacAgent::new("sac", SacPolicy::new(net, cfg.clone()));
        let scenes: Vec<_> = (0..3).map(|i| generate_scene(&cfg.procedural, 77, i)).collect();
        check_agent(&agent, &scenes).unwrap();
    }
}
