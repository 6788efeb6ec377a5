//! The simulator seen as an RL environment at decision granularity: one
//! `Env` wraps one closed-loop `Simulation` (log-playback traffic, the
//! suite's action repeat) and turns each executed decision into a reward
//! and a risk cost read from the step records the decision added. SAC and
//! CIMRL both train on it; evaluation uses the same simulator through the
//! ordinary runner, so training and reported metrics cannot disagree on
//! what a collision is.
//!
//! # Reward and cost (documented weights)
//! - Task reward of a decision (the default, `log_anchored: true`): the
//!   route progress gained over the decision's steps, capped by the
//!   logged ego's route progress over the same steps plus
//!   `progress_slack` m, times `exp(-d / log_divergence_scale)` where `d`
//!   is the distance to the logged ego at the decision's last step, all
//!   over `delta* = speed_limit * repeat * DT` (the most progress a
//!   decision can make at the reference speed limit), clipped to [0, 1].
//!   So `R_max = 1 / (1 - gamma_task)` still bounds the return and the
//!   suppression stays valid. Why anchored: against non-reactive log
//!   playback, progress beyond the log's buys rear-end collisions with
//!   the logged leader, and a reward that pays for progress at any
//!   distance from the log lets a policy drift metres off it at no cost
//!   (the paper's SAC log ADE of 0.58 m implies a log-anchored reward).
//!   Where the log is invalid at the decision's end the cap and the decay
//!   are dropped (plain progress).
//! - `anchor: path` measures `d` differently: the ego's lateral offset
//!   from the route (the logged path) plus how far it is ahead of the
//!   logged ego along the route; lagging behind the log costs nothing
//!   beyond the progress it forgoes. Why: with the pose anchor, an ego
//!   that fell a few metres behind the log (a slow ego behind a stalled
//!   car while the log pulls away through the next lane) is paid almost
//!   nothing whatever it does, so passing and waiting look alike and a
//!   learner never finds the pass; the path anchor keeps paying progress
//!   along the logged path.
//! - The earlier linear form (`log_anchored: false`): progress minus
//!   `log_divergence_weight` times the divergence, both over delta*,
//!   clipped to [0, 1] (kept for ablations).
//! - Risk cost `C`: 1 on a decision during which the ego overlaps an
//!   object (the overlap metric) or leaves the road (the offroad metric),
//!   else 0. Binary, so `Q_risk` reads as a discounted probability of a
//!   violation, which is the scale Recovery RL's eps_risk (0.1-0.35) is
//!   stated in. A violation ends the training episode (the state is
//!   absorbing for the risk critic).
//! - SAC's scalar reward is `progress - violation_penalty * C`
//!   (`violation_penalty` 5 by default: a violation costs five decisions
//!   of full-speed progress).

use crate::LearnError;
use harness_core::rng::{HarnessRng, derive_rng};
use harness_core::sim::run_lockstep;
use harness_core::{Action, Agent, DT, Observation, Scene, SceneGeometry, SimConfig, Simulation};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Reward settings (part of every RL checkpoint key).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// The reference speed limit that normalizes progress, m/s.
    pub speed_limit: f64,
    /// End the episode at the first violation.
    pub terminate_on_violation: bool,
    /// SAC only: reward subtracted per unit of risk cost.
    pub violation_penalty: f64,
    /// Weight of the distance to the log in the linear task reward
    /// (`log_anchored: false`).
    pub log_divergence_weight: f64,
    /// The log-anchored task reward (module doc); false = the linear form.
    pub log_anchored: bool,
    /// Distance to the log at which the anchored reward falls to 1/e, m.
    pub log_divergence_scale: f64,
    /// Progress beyond the log's that the anchored reward still pays, m.
    pub progress_slack: f64,
    /// What the anchored reward's distance measures (module doc). Not
    /// serialized at its default, so existing checkpoint keys stay.
    #[serde(skip_serializing_if = "LogAnchor::is_pose")]
    pub anchor: LogAnchor,
}

/// The distance the log-anchored task reward decays with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LogAnchor {
    /// To the logged ego's pose at the same step.
    #[default]
    Pose,
    /// Lateral offset from the logged path plus the lead over the logged
    /// ego along it (lagging is free).
    Path,
}

impl LogAnchor {
    fn is_pose(&self) -> bool {
        *self == LogAnchor::Pose
    }
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            speed_limit: 25.0,
            terminate_on_violation: true,
            violation_penalty: 5.0,
            log_divergence_weight: 0.3,
            log_anchored: true,
            log_divergence_scale: 2.5,
            progress_slack: 0.5,
            anchor: LogAnchor::Pose,
        }
    }
}

impl RewardConfig {
    pub fn validate(&self) -> Result<(), crate::error::ConfigError> {
        if !(self.speed_limit.is_finite() && self.speed_limit > 0.0) {
            return Err(crate::error::ConfigError::Rule("reward.speed_limit must be > 0"));
        }
        if !(self.violation_penalty.is_finite() && self.violation_penalty >= 0.0) {
            return Err(crate::error::ConfigError::Rule("reward.violation_penalty must be >= 0"));
        }
        if !(self.log_divergence_weight.is_finite() && self.log_divergence_weight >= 0.0) {
            return Err(crate::error::ConfigError::Rule(
                "reward.log_divergence_weight must be >= 0",
            ));
        }
        if !(self.log_divergence_scale.is_finite() && self.log_divergence_scale > 0.0) {
            return Err(crate::error::ConfigError::Rule(
                "reward.log_divergence_scale must be > 0",
            ));
        }
        if !(self.progress_slack.is_finite() && self.progress_slack >= 0.0) {
            return Err(crate::error::ConfigError::Rule("reward.progress_slack must be >= 0"));
        }
        Ok(())
    }
}

/// What one decision produced.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Outcome {
    /// The task reward in [0, 1] (see the module doc).
    pub progress: f64,
    /// Distance to the logged ego at the decision's last step, m (0 where
    /// the log is invalid).
    pub divergence_m: f64,
    /// Risk cost (0 or 1).
    pub cost: f64,
    pub collided: bool,
    pub offroad: bool,
    /// Route progress gained, m.
    pub progress_m: f64,
    /// The episode is over (violation with termination, or the time limit).
    pub done: bool,
    /// Over because of a violation (no bootstrap).
    pub violation_end: bool,
}

/// One training episode in the simulator.
pub struct Env<'a> {
    sim: Simulation<'a>,
    reward: RewardConfig,
    done: bool,
}

impl<'a> Env<'a> {
    pub fn new(scene: &'a Scene, geo: &'a SceneGeometry, sim: SimConfig, reward: RewardConfig) -> Self {
        let sim = Simulation::new(
            scene,
            geo,
            SimConfig {
                record_steps: true,
                ..sim
            },
        );
        let done = sim.done();
        Self { sim, reward, done }
    }

    pub fn done(&self) -> bool {
        self.done
    }

    pub fn observation(&self) -> Observation<'_> {
        self.sim.observation()
    }

    /// The most progress of one full decision, m.
    pub fn delta_star(&self) -> f64 {
        self.reward.speed_limit * self.sim.observation().action_repeat as f64 * DT
    }

    /// Executes one decision.
    pub fn step(&mut self, action: &Action) -> Outcome {
        if self.done {
            return Outcome {
                done: true,
                ..Outcome::default()
            };
        }
        let before = self.sim.records().len();
        let start_progress = self.sim.records().last().map_or(0.0, |r| r.progress);
        let delta_star = self.delta_star();
        let start_step = self.sim.step();
        self.sim.apply(action);
        let new = &self.sim.records()[before..];
        let collided = new.iter().any(|r| r.overlap);
        let offroad = new.iter().any(|r| r.offroad);
        let progress_m = new.last().map_or(0.0, |r| r.progress) - start_progress;
        let divergence_m = new.last().and_then(|r| r.log_divergence).unwrap_or(0.0);
        let violation = collided || offroad;
        let violation_end = violation && self.reward.terminate_on_violation;
        self.done = violation_end || self.sim.done();
        let task = if self.reward.log_anchored {
            match self.log_progress(start_step, self.sim.step()) {
                Some(log_m) => {
                    let capped = progress_m.min(log_m.max(0.0) + self.reward.progress_slack);
                    let d = match self.reward.anchor {
                        LogAnchor::Pose => divergence_m,
                        LogAnchor::Path => self.path_divergence().unwrap_or(divergence_m),
                    };
                    capped * (-d / self.reward.log_divergence_scale).exp()
                }
                None => progress_m,
            }
        } else {
            progress_m - self.reward.log_divergence_weight * divergence_m
        };
        Outcome {
            progress: (task / delta_star).clamp(0.0, 1.0),
            divergence_m,
            cost: if violation { 1.0 } else { 0.0 },
            collided,
            offroad,
            progress_m,
            done: self.done,
            violation_end,
        }
    }

    /// The path anchor's distance now: |lateral offset from the route| +
    /// the ego's lead over the logged ego along it (None without a route
    /// or a valid log).
    fn path_divergence(&self) -> Option<f64> {
        let obs = self.sim.observation();
        let (scene, route, t) = (obs.scene, &obs.geometry.route, obs.step);
        let log = &scene.log;
        if !log.is_valid(scene.sdc, t) {
            return None;
        }
        let ego = obs.sim.state(scene.sdc, t);
        let on = route.project([ego.x, ego.y])?;
        let i = log.idx(scene.sdc, t);
        let logged = route.project([log.x[i], log.y[i]])?;
        Some(on.lateral.abs() + (on.s - logged.s).max(0.0))
    }

    /// The logged ego's route progress from step `from` to step `to`
    /// (None when the log is invalid at either end).
    fn log_progress(&self, from: usize, to: usize) -> Option<f64> {
        let obs = self.sim.observation();
        let (scene, route) = (obs.scene, &obs.geometry.route);
        let log = &scene.log;
        let at = |t: usize| -> Option<f64> {
            if !log.is_valid(scene.sdc, t) {
                return None;
            }
            let i = log.idx(scene.sdc, t);
            route.project([log.x[i], log.y[i]]).map(|p| p.s)
        };
        Some(at(to)? - at(from)?)
    }

    /// SAC's scalar reward for an outcome.
    pub fn scalar_reward(&self, o: &Outcome) -> f64 {
        o.progress - self.reward.violation_penalty * o.cost
    }
}

/// Held-out evaluation of a deterministic policy, as SAC and CIMRL plot
/// it during training and choose the network they keep by.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EvalStats {
    pub collision: f64,
    pub offroad: f64,
    /// Mean progress ratio, capped at 2 (1 where there is none).
    pub progress: f64,
    /// Mean log ADE, m (the suite's table metric).
    pub log_ade: f64,
    /// Share of episodes that end stuck (the in-house table's metric;
    /// not part of `validation_score`).
    pub stuck: f64,
}

impl EvalStats {
    /// The stand-in of an iteration without an evaluation.
    pub const NONE: EvalStats = EvalStats {
        collision: f64::NAN,
        offroad: f64::NAN,
        progress: f64::NAN,
        log_ade: f64::NAN,
        stuck: f64::NAN,
    };
}

/// The held-out score both RL trainers minimise when they keep their best
/// evaluated network: collision rate + offroad rate + 0.05 per metre of
/// log ADE (1 m of ADE weighs as 5 points of collision), the three numbers
/// of the paper's Waymax table.
pub fn validation_score(e: &EvalStats) -> f64 {
    e.collision + e.offroad + 0.05 * e.log_ade
}

/// `evaluate_episodes` summarised: chunks of 8 scenes on rayon, agent RNG
/// streams as the suite runner derives them.
pub fn evaluate(agent: &dyn Agent, scenes: &[Scene], sim: SimConfig, seed: u64) -> Result<EvalStats, LearnError> {
    let all = evaluate_episodes(agent, scenes, sim, seed)?;
    let n = all.len().max(1) as f64;
    let ade: Vec<f64> = all.iter().filter_map(|m| m.log_ade).collect();
    Ok(EvalStats {
        collision: all.iter().filter(|m| m.collision).count() as f64 / n,
        offroad: all.iter().filter(|m| m.offroad).count() as f64 / n,
        progress: all
            .iter()
            .map(|m| m.progress_ratio.unwrap_or(1.0).min(2.0))
            .sum::<f64>()
            / n,
        log_ade: ade.iter().sum::<f64>() / ade.len().max(1) as f64,
        stuck: all.iter().filter(|m| m.stuck == Some(true)).count() as f64 / n,
    })
}

/// The episode metrics of `agent` on `scenes` in scene order (what
/// `evaluate` and SAC's evaluation summarise).
pub fn evaluate_episodes(
    agent: &dyn Agent,
    scenes: &[Scene],
    sim: SimConfig,
    seed: u64,
) -> Result<Vec<harness_core::EpisodeMetrics>, LearnError> {
    let per_chunk: Result<Vec<Vec<harness_core::EpisodeMetrics>>, LearnError> = scenes
        .par_chunks(8)
        .map(|chunk| {
            let geos: Vec<SceneGeometry> = chunk.iter().map(SceneGeometry::new).collect();
            let mut sims: Vec<Simulation> = chunk
                .iter()
                .zip(&geos)
                .map(|(s, g)| Simulation::new(s, g, sim))
                .collect();
            let mut rngs: Vec<HarnessRng> = chunk.iter().map(|s| derive_rng(seed, &s.id, 0, "agent")).collect();
            run_lockstep(agent, &mut sims, &mut rngs, |_, _| Ok(())).map_err(|e| LearnError::Config(e.to_string()))?;
            Ok(sims.into_iter().map(|s| s.finish().0).collect())
        })
        .collect();
    Ok(per_chunk?.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::BicycleAction;
    use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};

    /// One lane, the logged ego alone at a constant 10 m/s.
    fn lone_ego_at_10_m_s() -> Scene {
        let ego = SyntheticVehicle {
            lane: 0,
            x: 0.0,
            speed: 10.0,
            accel: 0.0,
        };
        straight_road_scene(1, 400.0, 1.0, &[ego])
    }

    #[test]
    fn progress_is_normalized_and_episodes_end() {
        let scene = lone_ego_at_10_m_s();
        let geo = SceneGeometry::new(&scene);
        let reward = RewardConfig {
            log_divergence_weight: 0.0,
            ..RewardConfig::default()
        };
        let mut env = Env::new(&scene, &geo, SimConfig::default(), reward);
        let mut decisions = 0;
        let mut total = 0.0;
        while !env.done() {
            let o = env.step(&Action::Bicycle(BicycleAction::default()));
            // 10 m/s for 0.5 s against 25 m/s * 0.5 s: 0.4 per decision.
            assert!((o.progress - 0.4).abs() < 1e-6, "{o:?}");
            assert_eq!(o.cost, 0.0);
            total += o.progress_m;
            decisions += 1;
        }
        assert_eq!(decisions, 16);
        assert!((total - 80.0).abs() < 1e-6);
        assert!(env.step(&Action::Bicycle(BicycleAction::default())).done);
    }

    #[test]
    fn the_anchored_reward_pays_no_more_than_the_log_and_decays_off_it() {
        let scene = lone_ego_at_10_m_s();
        let geo = SceneGeometry::new(&scene);
        let reward = RewardConfig::default();
        assert!(reward.log_anchored);
        // Flat out: the ego outruns the 10 m/s log, which pays at most the
        // log's 5 m (+ slack) per decision, less the further it gets ahead.
        let mut env = Env::new(&scene, &geo, SimConfig::default(), reward.clone());
        let fast = Action::Bicycle(BicycleAction {
            accel: 6.0,
            curvature: 0.0,
        });
        let mut last = f64::INFINITY;
        for _ in 0..4 {
            let o = env.step(&fast);
            assert!(o.progress_m > 5.0);
            assert!(o.progress <= (5.0 + reward.progress_slack) / 12.5 + 1e-9, "{o:?}");
            let expected = (5.0 + reward.progress_slack) * (-o.divergence_m / reward.log_divergence_scale).exp() / 12.5;
            assert!((o.progress - expected).abs() < 1e-6, "{o:?}");
            assert!(o.progress < last);
            last = o.progress;
        }
        // The path anchor: flat out on the logged path, the lead over the
        // log is what decays the pay (no lateral offset here).
        let path = RewardConfig {
            anchor: LogAnchor::Path,
            ..RewardConfig::default()
        };
        let mut env = Env::new(&scene, &geo, SimConfig::default(), path.clone());
        let o = env.step(&fast);
        let expected = (5.0 + path.progress_slack) * (-o.divergence_m / path.log_divergence_scale).exp() / 12.5;
        assert!((o.progress - expected).abs() < 1e-6, "{o:?}");
        // Lagging: a braking ego falls behind the log, which the pose
        // anchor punishes and the path anchor does not.
        let brake = Action::Bicycle(BicycleAction {
            accel: -2.0,
            curvature: 0.0,
        });
        let mut by_pose = Env::new(&scene, &geo, SimConfig::default(), reward.clone());
        let mut by_path = Env::new(&scene, &geo, SimConfig::default(), path);
        for _ in 0..3 {
            let (p, q) = (by_pose.step(&brake), by_path.step(&brake));
            assert_eq!(p.progress_m, q.progress_m);
            assert!(q.divergence_m > 0.2, "{q:?}");
            assert!(
                (q.progress - q.progress_m / 12.5).abs() < 1e-6,
                "lagging is free: {q:?}"
            );
            assert!(p.progress < q.progress, "{p:?} vs {q:?}");
        }
        // The linear form pays the extra progress minus 0.3 x divergence.
        let linear = RewardConfig {
            log_anchored: false,
            ..RewardConfig::default()
        };
        let mut env = Env::new(&scene, &geo, SimConfig::default(), linear);
        let o = env.step(&fast);
        let expected = (o.progress_m - 0.3 * o.divergence_m) / 12.5;
        assert!((o.progress - expected).abs() < 1e-6, "{o:?}");
    }
}
