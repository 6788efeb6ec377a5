//! The full trace of one episode, as plain serializable data: what the
//! recordings and pictures are made of. The runner keeps only metrics and
//! step records; a trace is made by re-simulating one (scene, agent,
//! episode), which is exact because runs are deterministic. `replay`
//! re-runs an episode from its scene and executed actions alone (no agent),
//! which is how a recording proves what it shows.

use harness_core::dynamics::BicycleAction;
use harness_core::sim::OtherAgents;
use harness_core::{Action, EpisodeMetrics, Scene, SceneGeometry, SimConfig, Simulation, StepRecord, Trajectories};
use serde::{Deserialize, Serialize};

/// An `Action` in serializable form (core's `Action` stays serde-free).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordedAction {
    Bicycle {
        accel: f64,
        curvature: f64,
    },
    /// Ego-frame (x forward, y left, yaw) waypoints at 0.1 s spacing.
    Trajectory {
        waypoints: Vec<[f64; 3]>,
    },
}

impl From<&Action> for RecordedAction {
    fn from(a: &Action) -> Self {
        match a {
            Action::Bicycle(b) => RecordedAction::Bicycle {
                accel: b.accel,
                curvature: b.curvature,
            },
            Action::Trajectory(w) => RecordedAction::Trajectory { waypoints: w.clone() },
        }
    }
}

impl RecordedAction {
    pub fn to_action(&self) -> Action {
        match self {
            RecordedAction::Bicycle { accel, curvature } => Action::Bicycle(BicycleAction {
                accel: *accel,
                curvature: *curvature,
            }),
            RecordedAction::Trajectory { waypoints } => Action::Trajectory(waypoints.clone()),
        }
    }

    /// The planned waypoints, if this is a trajectory action.
    pub fn waypoints(&self) -> Option<&[[f64; 3]]> {
        match self {
            RecordedAction::Trajectory { waypoints } => Some(waypoints),
            RecordedAction::Bicycle { .. } => None,
        }
    }
}

/// One decision: the scene step it was made at, the action the agent
/// returned (executed as is: the sim sanitizes it) and the candidate set
/// the agent chose among (empty for agents without one).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DecisionTrace {
    pub step: u32,
    pub action: RecordedAction,
    pub candidates: Vec<Vec<[f64; 3]>>,
}

/// What identifies an episode and how it was simulated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    pub suite: String,
    pub agent: String,
    pub scenario_index: u32,
    pub scenario_id: String,
    pub episode: u32,
    pub seed: u64,
    pub action_repeat: usize,
    pub other_agents: OtherAgents,
    /// The metrics of the simulated episode (replay must reproduce them).
    pub metrics: EpisodeMetrics,
}

impl EpisodeMeta {
    /// The sim settings of the episode (always with step records).
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            action_repeat: self.action_repeat,
            other_agents: self.other_agents,
            record_steps: true,
            ..SimConfig::default()
        }
    }
}

/// Everything about one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeTrace {
    pub meta: EpisodeMeta,
    pub scene: Scene,
    /// Simulated states of every object, shape (objects, scene steps).
    pub states: Trajectories,
    pub decisions: Vec<DecisionTrace>,
    pub steps: Vec<StepRecord>,
}

impl EpisodeTrace {
    /// Whether the episode failed (collision, offroad or stuck): what
    /// `--record failures` keeps.
    pub fn failed(&self) -> bool {
        failed(&self.meta.metrics)
    }

    /// The decision in force at scene step `t` (the last one made at or before it).
    pub fn decision_at(&self, t: usize) -> Option<&DecisionTrace> {
        self.decisions.iter().rev().find(|d| d.step as usize <= t)
    }
}

/// Collision, offroad or stuck.
pub fn failed(m: &EpisodeMetrics) -> bool {
    m.collision || m.offroad || m.stuck == Some(true)
}

/// Why a recording does not replay: its scene is invalid, or its
/// decisions do not line up with the simulated steps.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    #[error("scene {id}: {message}")]
    InvalidScene { id: String, message: String },
    #[error("decision {decision} comes after the end of the episode")]
    AfterTheEnd { decision: usize },
    #[error("decision {decision} is for step {step}, the sim is at step {sim_step}")]
    WrongStep {
        decision: usize,
        step: u32,
        sim_step: usize,
    },
    #[error("{decisions} decisions end at step {sim_step}, before the end of the episode")]
    EndsEarly { decisions: usize, sim_step: usize },
}

/// Re-runs an episode from its scene and executed actions alone and returns
/// the trace (the candidate sets are not re-made: they are copied from
/// `decisions`). Errors when the actions do not fit the episode.
pub fn replay(meta: &EpisodeMeta, scene: &Scene, decisions: &[DecisionTrace]) -> Result<EpisodeTrace, ReplayError> {
    scene.validate().map_err(|e| ReplayError::InvalidScene {
        id: scene.id.clone(),
        message: e.to_string(),
    })?;
    let geo = SceneGeometry::new(scene);
    let mut sim = Simulation::new(scene, &geo, meta.sim_config());
    for (k, d) in decisions.iter().enumerate() {
        if sim.done() {
            return Err(ReplayError::AfterTheEnd { decision: k });
        }
        if sim.step() != d.step as usize {
            return Err(ReplayError::WrongStep {
                decision: k,
                step: d.step,
                sim_step: sim.step(),
            });
        }
        sim.apply(&d.action.to_action());
    }
    if !sim.done() {
        return Err(ReplayError::EndsEarly {
            decisions: decisions.len(),
            sim_step: sim.step(),
        });
    }
    let states = sim.trajectories().clone();
    let (metrics, steps) = sim.finish();
    Ok(EpisodeTrace {
        meta: EpisodeMeta {
            metrics,
            ..meta.clone()
        },
        scene: scene.clone(),
        states,
        decisions: decisions.to_vec(),
        steps,
    })
}

/// World pose of ego-frame waypoints planned at a state.
pub fn waypoints_to_world(origin: &harness_core::ObjectState, wps: &[[f64; 3]]) -> Vec<[f64; 2]> {
    let (sy, cy) = origin.yaw.sin_cos();
    wps.iter()
        .map(|w| [origin.x + cy * w[0] - sy * w[1], origin.y + sy * w[0] + cy * w[1]])
        .collect()
}
