//! The learned BC motion generator and its two agents. `BcGenerator`
//! encodes a whole batch of observations, runs one forward pass and turns
//! each of the M modes into a kinematically feasible candidate: the mode's
//! (x, y) points get a yaw from their direction of motion and are rolled
//! out from the current ego state through the waypoint tracker and the
//! bicycle model, so what a consumer executes is what it was shown. The
//! probability of a candidate is the softmax of the mode logits.
//! `bc_highest` executes the most probable mode, `bc_sample` draws one by
//! probability from the decision's own RNG; both replan every decision.
//! Inference runs the model's fused form (`crate::infer`), whose outputs
//! are those of its burn forward, bit for bit.

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod eval;
pub mod model;
pub mod partial;
pub mod train;

use crate::encoding::{Encoded, encode_observation};
use harness_agents::motion::to_ego_waypoints;
use harness_agents::{Candidate, MotionGenerator};
use harness_core::{Action, Agent, AgentError, DT, Decision, ObjectState, Observation};
use model::{BcModel, BcModelConfig, BcRows, EncodedBatch, FusedBc};

/// The BC network as a motion generator.
pub struct BcGenerator {
    name: String,
    /// The model's inference form (`crate::infer`): same outputs as its
    /// `forward`, bit for bit.
    fused: FusedBc,
    cfg: BcModelConfig,
}

impl BcGenerator {
    /// `model` must live on `Device::flex()` (not autodiff).
    pub fn new(name: &str, model: BcModel, cfg: BcModelConfig) -> Self {
        crate::allocator::tune_allocator();
        Self {
            name: name.to_string(),
            fused: model.fused(),
            cfg,
        }
    }

    /// Raw network output for a batch: per observation, the M modes as
    /// `T * 2` points (ego frame) and the M probabilities.
    pub fn raw(&self, batch: &[Observation<'_>]) -> Result<Vec<(Vec<Vec<[f64; 2]>>, Vec<f64>)>, AgentError> {
        if batch.is_empty() {
            return Ok(Vec::new());
        }
        let enc: Vec<Encoded> = batch.iter().map(|o| encode_observation(&self.cfg.encoder, o)).collect();
        let refs: Vec<&Encoded> = enc.iter().collect();
        let BcRows { traj, logits } = self.fused.forward(&EncodedBatch::new(&self.cfg.encoder, &refs));
        let (m, t) = (self.cfg.modes, self.cfg.horizon);
        let b = batch.len();
        Ok((0..b)
            .map(|r| {
                let modes = (0..m)
                    .map(|k| {
                        (0..t)
                            .map(|s| {
                                let i = ((r * m + k) * t + s) * 2;
                                [traj[i] as f64, traj[i + 1] as f64]
                            })
                            .collect()
                    })
                    .collect();
                (modes, softmax(&logits[r * m..(r + 1) * m]))
            })
            .collect())
    }
}

/// Softmax in f64; non-finite logits get probability 0 (uniform when none
/// is finite).
pub fn softmax(logits: &[f32]) -> Vec<f64> {
    let max = logits
        .iter()
        .filter(|v| v.is_finite())
        .fold(f64::NEG_INFINITY, |a, &v| a.max(v as f64));
    if !max.is_finite() {
        return vec![1.0 / logits.len().max(1) as f64; logits.len()];
    }
    let e: Vec<f64> = logits
        .iter()
        .map(|&v| if v.is_finite() { (v as f64 - max).exp() } else { 0.0 })
        .collect();
    let z: f64 = e.iter().sum();
    e.iter().map(|v| v / z).collect()
}

/// Turns the points of a mode into a smooth feasible trajectory from
/// `start`: the ego follows the mode's path (the points, from its current
/// position) with pure pursuit and the mode's speed profile (finite
/// differences over +-2 steps) with a 0.5 s speed controller, every step a
/// clipped bicycle step. Tracking the raw points one by one would turn a
/// few centimetres of prediction noise into full-scale acceleration
/// (a = 2 e / dt^2), so the executed motion would jerk between +-6 m/s^2.
/// Returned as waypoints in the frame of `start`.
pub fn feasible_waypoints(start: &ObjectState, points: &[[f64; 2]]) -> Vec<[f64; 3]> {
    const SPEED_TIME_CONSTANT: f64 = 0.5;
    if points.is_empty() {
        return Vec::new();
    }
    let (sy, cy) = start.yaw.sin_cos();
    let mut local: Vec<[f64; 2]> = Vec::with_capacity(points.len() + 1);
    local.push([0.0, 0.0]);
    for p in points {
        let last = *local.last().unwrap_or(&[0.0, 0.0]);
        local.push(if p[0].is_finite() && p[1].is_finite() { *p } else { last });
    }
    // Speed of the mode at each step (point k + 1 of `local` is step k).
    let n = points.len();
    let speed = |k: usize| {
        let (a, b) = (k.saturating_sub(2), (k + 2).min(n));
        let d = (local[b][0] - local[a][0]).hypot(local[b][1] - local[a][1]);
        if b > a { d / ((b - a) as f64 * DT) } else { 0.0 }
    };
    let world: Vec<[f64; 2]> = local
        .iter()
        .map(|p| [start.x + cy * p[0] - sy * p[1], start.y + sy * p[0] + cy * p[1]])
        .collect();
    // Extend straight on so the pursuit target never runs off the end.
    let mut path_pts = world.clone();
    if let [.., a, b] = world.as_slice() {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        let (ux, uy) = if len > 1e-6 { (dx / len, dy / len) } else { (cy, sy) };
        path_pts.push([b[0] + 30.0 * ux, b[1] + 30.0 * uy]);
    }
    let path = harness_core::roadgraph::ArcPolyline::new(&path_pts);
    let states = harness_agents::motion::rollout_on_path(*start, &path, n, |k, st, _| {
        (speed(k) - st.speed()) / SPEED_TIME_CONSTANT
    });
    to_ego_waypoints(start, &states)
}

impl MotionGenerator for BcGenerator {
    fn name(&self) -> &str {
        &self.name
    }

    fn propose(&self, batch: &[Observation<'_>]) -> Result<Vec<Vec<Candidate>>, AgentError> {
        let raw = self.raw(batch)?;
        Ok(batch
            .iter()
            .zip(raw)
            .map(|(obs, (modes, probs))| {
                let start = obs.ego();
                modes
                    .iter()
                    .zip(&probs)
                    .enumerate()
                    .map(|(k, (pts, p))| Candidate {
                        waypoints: feasible_waypoints(&start, pts),
                        probability: Some(*p),
                        label: format!("bc/{k}"),
                    })
                    .collect()
            })
            .collect())
    }
}

/// How a BC agent picks among the modes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModeChoice {
    /// The most probable mode (the first on ties).
    Highest,
    /// A mode drawn by probability from the decision's RNG.
    Sample,
}

/// `bc_highest` / `bc_sample`.
pub struct BcAgent {
    name: String,
    generator: BcGenerator,
    choice: ModeChoice,
}

impl BcAgent {
    pub fn new(name: &str, generator: BcGenerator, choice: ModeChoice) -> Self {
        Self {
            name: name.to_string(),
            generator,
            choice,
        }
    }

    pub fn generator(&self) -> &BcGenerator {
        &self.generator
    }
}

/// The index drawn by `u` in [0, 1) from the cumulative probabilities.
pub fn pick_by_probability(probs: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    for (i, p) in probs.iter().enumerate() {
        acc += p;
        if u < acc {
            return i;
        }
    }
    probs.len().saturating_sub(1)
}

impl Agent for BcAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn candidates(&self, obs: &Observation<'_>) -> Result<Vec<Vec<[f64; 3]>>, AgentError> {
        let sets = self.generator.propose(std::slice::from_ref(obs))?;
        Ok(sets.into_iter().flatten().map(|c| c.waypoints).collect())
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        let obs: Vec<Observation> = batch.iter().map(|d| d.obs).collect();
        let sets = self.generator.propose(&obs)?;
        Ok(batch
            .iter_mut()
            .zip(sets)
            .map(|(d, set)| {
                let probs: Vec<f64> = set.iter().map(|c| c.probability.unwrap_or(0.0)).collect();
                let k = match self.choice {
                    ModeChoice::Highest => probs
                        .iter()
                        .enumerate()
                        .fold(0, |best, (i, p)| if *p > probs[best] { i } else { best }),
                    ModeChoice::Sample => {
                        let u = harness_core::rng::unit_f64(d.rng);
                        pick_by_probability(&probs, u)
                    }
                };
                set.get(k)
                    .map_or(Action::Bicycle(harness_core::BicycleAction::default()), |c| {
                        c.to_action()
                    })
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::Device;
    use harness_core::contract::check_agent;
    use harness_core::dynamics::{bicycle_step, track_waypoint};
    use harness_core::{Scene, SceneGeometry, SimConfig, Simulation};
    use harness_scenarios::{ProceduralParams, generate_scene};

    fn generator() -> BcGenerator {
        let cfg = BcModelConfig {
            hidden: 32,
            ..BcModelConfig::default()
        };
        BcGenerator::new("bc", cfg.init(5, &Device::flex()), cfg)
    }

    fn scenes(n: u64) -> Vec<Scene> {
        (0..n)
            .map(|i| generate_scene(&ProceduralParams::default(), 21, i))
            .collect()
    }

    #[test]
    fn batched_forward_matches_batch_of_one_bit_for_bit() {
        let g = generator();
        let scenes = scenes(9);
        let geos: Vec<SceneGeometry> = scenes.iter().map(SceneGeometry::new).collect();
        let sims: Vec<Simulation> = scenes
            .iter()
            .zip(&geos)
            .map(|(s, g)| Simulation::new(s, g, SimConfig::default()))
            .collect();
        let obs: Vec<Observation> = sims.iter().map(|s| s.observation()).collect();
        let batched = g.propose(&obs).unwrap();
        for (k, o) in obs.iter().enumerate() {
            let alone = g.propose(std::slice::from_ref(o)).unwrap();
            assert_eq!(alone[0], batched[k], "decision {k}");
        }
        for set in &batched {
            assert_eq!(set.len(), 6);
            let total: f64 = set.iter().map(|c| c.probability.unwrap()).sum();
            assert!((total - 1.0).abs() < 1e-9);
            assert!(set.iter().all(|c| c.waypoints.len() == 30));
        }
    }

    #[test]
    fn candidates_are_kinematically_feasible() {
        let start = ObjectState::along(3.0, -2.0, 0.4, 8.0);
        // A wild mode: a sideways jump and back.
        let pts: Vec<[f64; 2]> = (1..=30)
            .map(|k| [k as f64 * 0.8, if k % 2 == 0 { 5.0 } else { -5.0 }])
            .collect();
        let wps = feasible_waypoints(&start, &pts);
        let (sy, cy) = start.yaw.sin_cos();
        let mut prev = start;
        for w in &wps {
            let x = start.x + cy * w[0] - sy * w[1];
            let y = start.y + sy * w[0] + cy * w[1];
            let next = ObjectState {
                x,
                y,
                yaw: start.yaw + w[2],
                ..prev
            };
            let a = harness_core::dynamics::inverse_from_states(&prev, &next, DT);
            assert!(a.accel.abs() <= 6.0 + 1e-9 && a.curvature.abs() <= 0.3 + 1e-9);
            prev = bicycle_step(&prev, track_waypoint(&prev, [x, y, start.yaw + w[2]], DT), DT);
        }
    }

    #[test]
    fn sampling_follows_the_probabilities() {
        assert_eq!(pick_by_probability(&[0.2, 0.5, 0.3], 0.0), 0);
        assert_eq!(pick_by_probability(&[0.2, 0.5, 0.3], 0.69), 1);
        assert_eq!(pick_by_probability(&[0.2, 0.5, 0.3], 0.999_999), 2);
        assert_eq!(softmax(&[f32::NAN, f32::NAN]), vec![0.5, 0.5]);
    }

    #[test]
    fn bc_agents_pass_the_contract() {
        let scenes = scenes(3);
        for choice in [ModeChoice::Highest, ModeChoice::Sample] {
            let agent = BcAgent::new("bc", generator(), choice);
            check_agent(&agent, &scenes).unwrap();
        }
    }
}
