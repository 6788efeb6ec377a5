//! CIMRL (the seed paper): recovery RL over the candidate trajectories of
//! motion priors. At each decision the priors propose a candidate set; the
//! network scores every candidate with a task critic, a risk critic and
//! two policies; the combined policy acts (`targets::combined_policy`):
//! in a safe state the task policy restricted to candidates whose risk is
//! within `eps_risk`, otherwise the recovery policy. This module owns the
//! configuration (`CimrlConfig`), the batched policy used both to collect
//! training episodes and to act in suites (`CimrlPolicy`), and the suite
//! agent (`CimrlAgent`, kind `cimrl`); training is in `train`, the
//! network in `model`, the equations in `super::targets`.

pub mod calibration;
pub mod model;
pub mod train;

use super::candidates::{CAND_DIM, PriorKind, Priors, set_features};
use super::env::RewardConfig;
use super::targets::{Acting, combined_policy};
use crate::bc::model::EncodedBatch;
use crate::encoding::{Encoded, EncoderConfig, encode_observation, with_pinned_maps};
use crate::error::ConfigError;
use burn::prelude::*;
use harness_agents::Candidate;
use harness_agents::lattice::LatticeParams;
use harness_core::{Action, Agent, AgentError, BicycleAction, Decision, Observation};
use harness_scenarios::ProceduralParams;
use model::{CimrlNet, CimrlNetConfig, FusedCimrl};
use serde::{Deserialize, Serialize};

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

/// Which data each critic regresses on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RiskData {
    /// Every stored transition (default: a safe-looking state whose task
    /// action led to a crash must teach the risk critic too).
    #[default]
    All,
    /// Only D_recov, the transitions the recovery policy chose (the
    /// literal reading of SPEC's losses).
    Recovery,
}

/// Everything that defines a CIMRL training run (suite `params.train:` of
/// `cimrl`); part of the checkpoint key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CimrlConfig {
    /// Seed of the weights, the collection RNG streams and the batches.
    pub seed: u64,
    /// Procedural training scenes (scene indices 0..scenes of `scene_seed`).
    pub scenes: u64,
    /// Held-out evaluation scenes (indices after the training ones): the
    /// learning curve and, with `select_best`, the network kept.
    pub eval_scenes: u64,
    /// Held-out scenes of the risk calibration written beside the
    /// checkpoint (procedural indices after the evaluation ones; recorded
    /// data uses its evaluation scenes). 0 skips it.
    pub calib_scenes: u64,
    /// Seed of the procedural scenes (keep it away from the suites' seeds).
    pub scene_seed: u64,
    pub procedural: ProceduralParams,
    /// Train on recorded logs instead of the procedural corpus (the same
    /// selection as BC's `train.data`; `rl::scenes` has the split). Absent
    /// by default, and then not serialized, so default keys stay.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub data: Option<crate::bc::train::TrainData>,
    pub priors: PriorKind,
    pub max_candidates: usize,
    pub lattice: LatticeParams,
    /// The BC prior (trained or loaded like the BC agents).
    pub bc: crate::BcAgentParams,
    pub encoder: EncoderConfig,
    pub hidden: usize,
    /// Collect / update iterations.
    pub iterations: usize,
    pub episodes_per_iteration: usize,
    pub updates_per_iteration: usize,
    /// Whole episodes per gradient batch (Tree Backup needs them whole).
    pub batch_episodes: usize,
    /// Episodes kept in the buffer (oldest dropped first).
    pub buffer_episodes: usize,
    /// Random-policy collection iterations before learning starts.
    pub warmup_iterations: usize,
    /// After the warm-up, the probability that a collection decision takes
    /// a uniformly drawn candidate instead of the combined policy's: every
    /// candidate family (the lattice ones the policy rarely takes too)
    /// stays in the buffer for the whole run, so Q_risk does not drift on
    /// them once the warm-up episodes have left it. Tree Backup targets
    /// are off-policy, so these decisions train both critics.
    pub explore_rate: f64,
    pub lr: f64,
    pub gamma_task: f64,
    pub gamma_risk: f64,
    pub eps_risk: f64,
    /// Suppression tau; 0 disables suppression (ablation).
    pub suppress_tau: f64,
    pub suppress_rho: f64,
    /// Polyak rate of the target network per update.
    pub polyak: f64,
    pub q_risk_init: f64,
    /// Weight of the prior's log-probability in the task logits (the
    /// task policy starts at the motion prior's choice; 0 = uniform start).
    pub prior_weight: f64,
    /// Probability standing for candidates the prior gives none (lattice).
    pub prior_floor: f64,
    /// Weight of the rule's cost in the task logits (`model::Heads::
    /// prior_logits`): with w > 0 the task policy starts at heuristic-best's
    /// choice over the whole candidate set; 0 (the default) leaves it out.
    pub rule_prior_weight: f64,
    /// Weight of the imitation term of the task policy: cross-entropy of
    /// pi_task toward the imitation label of every stored state (the
    /// candidate nearest the logged ego, `candidates::nearest_to_log`),
    /// the states the policy itself visited included. It is the label
    /// access SAC has (its behaviour-cloning term on DAgger labels); 0
    /// (the default) leaves it out and is not serialized, so existing
    /// checkpoint keys stay.
    #[serde(skip_serializing_if = "is_zero")]
    pub imitation_weight: f64,
    /// Factor on the learned part of the task logits (`model::
    /// CimrlNetConfig::task_logit_scale`). The policy head is one linear
    /// layer on the critic's detached features, started near 0 and moved
    /// about `lr` per Adam step, so in a few hundred updates it cannot
    /// outweigh the priors' logits (2 ln 0.005 = -10.6 for a lattice
    /// candidate): the imitation term's cross-entropy stayed at 8.1. 1
    /// (the default) is not serialized, so existing keys stay.
    #[serde(skip_serializing_if = "is_one")]
    pub task_logit_scale: f64,
    /// Target entropy of both policies = ratio * ln |A(s)|.
    pub target_entropy_ratio: f64,
    pub initial_alpha: f64,
    pub alpha_lr: f64,
    /// Tree Backup targets; false = one-step targets (ablation).
    pub tree_backup: bool,
    /// Use the recovery policy in unsafe states; false = the task policy
    /// alone over every candidate (ablation).
    pub recovery: bool,
    pub risk_data: RiskData,
    /// Weight of the violating rows in the risk loss. 1 (the default)
    /// keeps Q_risk a discounted violation probability that eps_risk is
    /// read against; w > 1 learns the rare violations faster but biases
    /// Q_risk up (for a binary target the weighted least-squares value is
    /// w p / (w p + 1 - p), about w times p at low risk): cimrl-6 used 10.
    pub violation_weight: f64,
    /// Iterations between held-out evaluations (learning-curve points).
    pub eval_every: usize,
    /// Keep the evaluated network with the best held-out
    /// `rl::env::validation_score` (SAC's rule), not the last one.
    pub select_best: bool,
    /// Iterations between resumable checkpoints.
    pub checkpoint_every: usize,
    /// Groups of whole episodes an update's batch is split into, each
    /// with its own forward and backward (on its own core where there is
    /// one), gradients summed before one Adam step. 1 (the default) keeps
    /// the single pass; more gives the same loss with another float
    /// summation order, so other weights (see `train::update`). Left out
    /// of the serialised form while 1, so existing checkpoint keys stay.
    #[serde(skip_serializing_if = "crate::pools::is_one_pass")]
    pub update_shards: usize,
    pub reward: RewardConfig,
}

impl Default for CimrlConfig {
    fn default() -> Self {
        Self {
            seed: 11,
            scenes: 320,
            eval_scenes: 96,
            calib_scenes: 96,
            scene_seed: 9001,
            procedural: ProceduralParams::default(),
            data: None,
            priors: PriorKind::Bc,
            max_candidates: 32,
            lattice: LatticeParams::default(),
            bc: crate::BcAgentParams::default(),
            encoder: EncoderConfig {
                max_agents: 8,
                max_polylines: 24,
                map_radius: 45.0,
                ..EncoderConfig::default()
            },
            hidden: 64,
            iterations: 30,
            episodes_per_iteration: 32,
            updates_per_iteration: 24,
            batch_episodes: 12,
            buffer_episodes: 1500,
            warmup_iterations: 2,
            explore_rate: 0.1,
            lr: 1e-3,
            gamma_task: 0.9,
            gamma_risk: 0.8,
            eps_risk: 0.1,
            suppress_tau: 1.0,
            suppress_rho: 0.05,
            polyak: 0.05,
            q_risk_init: 0.02,
            prior_weight: 2.0,
            prior_floor: 0.005,
            rule_prior_weight: 0.0,
            imitation_weight: 0.0,
            task_logit_scale: 1.0,
            target_entropy_ratio: 0.4,
            initial_alpha: 0.05,
            alpha_lr: 0.01,
            tree_backup: true,
            recovery: true,
            risk_data: RiskData::All,
            violation_weight: 1.0,
            eval_every: 5,
            select_best: true,
            checkpoint_every: 5,
            update_shards: 1,
            reward: RewardConfig::default(),
        }
    }
}

impl CimrlConfig {
    /// Makes relative training-data paths (its own and its BC prior's)
    /// resolve in `ctx`.
    pub fn set_data_context(&mut self, ctx: &crate::bc::train::DataContext) {
        if let Some(data) = &mut self.data {
            data.context = ctx.clone();
        }
        self.bc.train.set_data_context(ctx);
    }

    /// Checks every rule of the config; the first broken one is returned.
    pub fn check(&self) -> Result<(), ConfigError> {
        self.encoder.validate()?;
        self.lattice.validate()?;
        self.reward.validate()?;
        self.procedural.validate().map_err(|source| ConfigError::Procedural {
            at: "procedural",
            source,
        })?;
        let unit = |v: f64| v.is_finite() && v > 0.0 && v < 1.0;
        if !(unit(self.gamma_task) && unit(self.gamma_risk)) {
            return Err(ConfigError::Rule("gamma_task and gamma_risk must be in (0, 1)"));
        }
        if !(self.eps_risk.is_finite() && self.eps_risk >= 0.0) {
            return Err(ConfigError::Rule("eps_risk must be >= 0"));
        }
        if !(0.0..=1.0).contains(&self.explore_rate) {
            return Err(ConfigError::Rule("explore_rate must be in [0, 1]"));
        }
        if !(unit(self.lr) && unit(self.polyak.min(0.999)) && self.polyak > 0.0 && self.polyak <= 1.0) {
            return Err(ConfigError::Rule("lr in (0, 1), polyak in (0, 1]"));
        }
        if !(self.violation_weight.is_finite() && self.violation_weight >= 1.0) {
            return Err(ConfigError::Rule("violation_weight must be >= 1"));
        }
        if !(self.prior_weight.is_finite()
            && self.prior_weight >= 0.0
            && self.rule_prior_weight.is_finite()
            && self.rule_prior_weight >= 0.0
            && self.prior_floor > 0.0
            && self.prior_floor < 1.0)
        {
            return Err(ConfigError::Rule(
                "prior_weight >= 0, rule_prior_weight >= 0, prior_floor in (0, 1)",
            ));
        }
        if !(self.imitation_weight.is_finite() && self.imitation_weight >= 0.0) {
            return Err(ConfigError::Rule("imitation_weight must be >= 0"));
        }
        if !(self.task_logit_scale.is_finite() && self.task_logit_scale > 0.0 && self.task_logit_scale <= 1000.0) {
            return Err(ConfigError::Rule("task_logit_scale must be in (0, 1000]"));
        }
        if !(self.suppress_tau >= 0.0 && self.suppress_rho > 0.0 && self.q_risk_init > 0.0) {
            return Err(ConfigError::Rule(
                "suppress_tau >= 0, suppress_rho > 0, q_risk_init > 0",
            ));
        }
        if !(0.0..=1.0).contains(&self.target_entropy_ratio) || !(self.initial_alpha > 0.0 && self.alpha_lr >= 0.0) {
            return Err(ConfigError::Rule(
                "target_entropy_ratio in [0, 1], initial_alpha > 0, alpha_lr >= 0",
            ));
        }
        if self.scenes == 0
            || self.episodes_per_iteration == 0
            || self.batch_episodes == 0
            || self.buffer_episodes < self.batch_episodes
            || !(8..=512).contains(&self.hidden)
            || self.eval_every == 0
            || self.checkpoint_every == 0
            || self.max_candidates == 0
            || !(1..=16).contains(&self.update_shards)
        {
            return Err(ConfigError::Rule(
                "scenes, episodes_per_iteration, batch_episodes, eval_every, checkpoint_every, max_candidates > 0; \
                 buffer_episodes >= batch_episodes; hidden in 8..=512; update_shards in 1..=16",
            ));
        }
        Ok(())
    }

    /// `R_max = delta* / (1 - gamma)` in units of delta* (the normalized
    /// progress reward is at most 1).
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

    pub fn r_max(&self) -> f64 {
        1.0 / (1.0 - self.gamma_task)
    }

    pub fn net(&self) -> CimrlNetConfig {
        CimrlNetConfig {
            encoder: self.encoder.clone(),
            hidden: self.hidden,
            r_max: self.r_max(),
            q_risk_init: self.q_risk_init,
            prior_weight: self.prior_weight,
            prior_floor: self.prior_floor,
            rule_weight: self.rule_prior_weight,
            task_logit_scale: self.task_logit_scale,
        }
    }

    pub fn backup(&self) -> super::targets::BackupParams {
        super::targets::BackupParams {
            gamma_task: self.gamma_task,
            gamma_risk: self.gamma_risk,
            eps_risk: self.eps_risk,
            suppress_tau: self.suppress_tau,
            suppress_rho: self.suppress_rho,
            tree_backup: self.tree_backup,
        }
    }
}

/// One scored decision.
#[derive(Clone, Debug)]
pub struct Scored {
    pub candidates: Vec<Candidate>,
    /// `n * CAND_DIM` features.
    pub features: Vec<f32>,
    pub state: Encoded,
    pub q_task: Vec<f64>,
    pub q_risk: Vec<f64>,
    pub task_logits: Vec<f64>,
    pub recov_logits: Vec<f64>,
}

impl Scored {
    /// The combined policy's (who acts, distribution).
    pub fn policy(&self, eps_risk: f64, recovery: bool) -> (Acting, Vec<f64>) {
        combined_policy(&self.task_logits, &self.recov_logits, &self.q_risk, eps_risk, recovery)
    }
}

/// Stacks candidate features into `B x N_max x CAND_DIM` host rows (zero
/// padding), with `N_max`.
pub fn candidate_rows(sets: &[&[f32]]) -> (Vec<f32>, usize) {
    let n_max = sets.iter().map(|f| f.len() / CAND_DIM).max().unwrap_or(1).max(1);
    let mut v = vec![0f32; sets.len() * n_max * CAND_DIM];
    for (r, f) in sets.iter().enumerate() {
        v[r * n_max * CAND_DIM..r * n_max * CAND_DIM + f.len()].copy_from_slice(f);
    }
    (v, n_max)
}

/// Stacks candidate features into `[B, N_max, CAND_DIM]` (zero padding).
pub fn candidate_tensor(sets: &[&[f32]], device: &Device) -> (Tensor<3>, usize) {
    let (v, n_max) = candidate_rows(sets);
    (
        Tensor::<3>::from_data(TensorData::new(v, [sets.len(), n_max, CAND_DIM]), device),
        n_max,
    )
}

/// The network with its priors, for batched inference.
pub struct CimrlPolicy {
    /// The network's inference form (`crate::infer`): the outputs of its
    /// `forward`, bit for bit.
    net: FusedCimrl,
    pub cfg: CimrlConfig,
    pub priors: Priors,
}

impl CimrlPolicy {
    /// `net` must live on `Device::flex()` (not autodiff).
    pub fn new(net: CimrlNet, cfg: CimrlConfig, priors: Priors) -> Self {
        crate::allocator::tune_allocator();
        Self {
            net: net.fused(),
            cfg,
            priors,
        }
    }

    /// Proposes, featurizes and scores a batch of decisions in one forward pass.
    pub fn score(&self, batch: &[Observation<'_>]) -> Result<Vec<Scored>, AgentError> {
        if batch.is_empty() {
            return Ok(Vec::new());
        }
        // The BC prior and CIMRL encode each observation: its map is
        // compared with the index cache's copy once, not twice.
        let maps: Vec<&[harness_core::MapPolyline]> = batch.iter().map(|o| o.scene.map.as_slice()).collect();
        let (sets, features, states) = with_pinned_maps(&maps, || {
            let sets = self.priors.propose(batch)?;
            let mut features = Vec::with_capacity(batch.len());
            let mut states = Vec::with_capacity(batch.len());
            for (o, set) in batch.iter().zip(&sets) {
                features.push(set_features(o, set));
                states.push(encode_observation(&self.cfg.encoder, o));
            }
            Ok::<_, AgentError>((sets, features, states))
        })?;
        self.score_encoded(sets, features, states)
    }

    /// Scores already featurized decisions.
    pub fn score_encoded(
        &self,
        sets: Vec<Vec<Candidate>>,
        features: Vec<Vec<f32>>,
        states: Vec<Encoded>,
    ) -> Result<Vec<Scored>, AgentError> {
        let fail = |e: crate::LearnError| AgentError::Failed {
            agent: "cimrl".into(),
            message: e.to_string(),
        };
        let refs: Vec<&Encoded> = states.iter().collect();
        let input = EncodedBatch::new(&self.cfg.encoder, &refs);
        let frefs: Vec<&[f32]> = features.iter().map(|f| f.as_slice()).collect();
        let (out, n_max) = self.net.forward(&input, &frefs);
        let read = |t: Tensor<2>| super::nn::values(t).map_err(fail);
        let (qt, qr, lt, lr) = (
            read(out.q_task)?,
            read(out.q_risk)?,
            read(out.task_logits)?,
            read(out.recov_logits)?,
        );
        Ok(sets
            .into_iter()
            .zip(features)
            .zip(states)
            .enumerate()
            .map(|(r, ((candidates, features), state))| {
                let n = candidates.len();
                let row = |v: &[f32]| {
                    v[r * n_max..r * n_max + n]
                        .iter()
                        .map(|x| *x as f64)
                        .collect::<Vec<f64>>()
                };
                Scored {
                    q_task: row(&qt),
                    q_risk: row(&qr),
                    task_logits: row(&lt),
                    recov_logits: row(&lr),
                    candidates,
                    features,
                    state,
                }
            })
            .collect())
    }
}

/// The index of the largest probability (the first on ties).
pub fn argmax(p: &[f64]) -> usize {
    p.iter()
        .enumerate()
        .fold(0, |best, (i, v)| if *v > p[best] { i } else { best })
}

/// Suite agent `cimrl`: the combined policy, deterministic (most probable
/// candidate of the acting head), replanning every decision.
pub struct CimrlAgent {
    name: String,
    policy: CimrlPolicy,
}

impl CimrlAgent {
    pub fn new(name: &str, policy: CimrlPolicy) -> Self {
        Self {
            name: name.to_string(),
            policy,
        }
    }
}

impl Agent for CimrlAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn candidates(&self, obs: &Observation<'_>) -> Result<Vec<Vec<[f64; 3]>>, AgentError> {
        let sets = self.policy.priors.propose(std::slice::from_ref(obs))?;
        Ok(sets.into_iter().flatten().map(|c| c.waypoints).collect())
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        let obs: Vec<Observation> = batch.iter().map(|d| d.obs).collect();
        let scored = self.policy.score(&obs)?;
        let cfg = &self.policy.cfg;
        Ok(scored
            .iter()
            .map(|s| {
                if s.candidates.is_empty() {
                    return Action::Bicycle(BicycleAction::default());
                }
                let (_, pi) = s.policy(cfg.eps_risk, cfg.recovery);
                s.candidates[argmax(&pi)].to_action()
            })
            .collect())
    }
}
