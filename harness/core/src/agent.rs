//! The inference interface every policy implements, from the expert to the
//! learned CIMRL policy: an agent acts on a batch of decisions at once (so
//! neural agents can run one forward pass for many scenes), each decision
//! carrying a read-only observation, the episode's own RNG stream and the
//! agent's per-episode memory. Output for one decision must not depend on
//! the other members of the batch; `contract::check_agent` verifies that.

use crate::dynamics::{BicycleAction, ObjectState};
use crate::geometry::OrientedBox;
use crate::rng::HarnessRng;
use crate::scene::{Scene, Trajectories};
use crate::scene_geometry::SceneGeometry;
use std::any::Any;

/// What an agent asks the ego to do until its next decision.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// A bicycle action held for the whole action-repeat period.
    Bicycle(BicycleAction),
    /// Future waypoints (x forward, y left, yaw) at 0.1 s spacing in the ego
    /// frame at decision time; the first is 0.1 s ahead. Executed through the
    /// waypoint tracker; when it runs out, the ego keeps constant velocity.
    Trajectory(Vec<[f64; 3]>),
}

/// Per-episode state an agent keeps between decisions.
pub type AgentMemory = Option<Box<dyn Any + Send>>;

/// Errors an agent can report instead of acting.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("agent {agent}: {message}")]
    Failed { agent: String, message: String },
    #[error("agent {agent} returned {got} actions for {expected} decisions")]
    WrongCount { agent: String, expected: usize, got: usize },
}

/// Read-only view of one episode at a decision point.
#[derive(Clone, Copy)]
pub struct Observation<'a> {
    pub scene: &'a Scene,
    pub geometry: &'a SceneGeometry,
    /// Simulated states of every object; valid up to and including `step`.
    pub sim: &'a Trajectories,
    /// Current scene step index.
    pub step: usize,
    /// Steps until the next decision.
    pub action_repeat: usize,
}

impl<'a> Observation<'a> {
    pub fn ego_index(&self) -> usize {
        self.scene.sdc
    }

    pub fn ego(&self) -> ObjectState {
        self.sim.state(self.scene.sdc, self.step)
    }

    /// Current state of object `i` if it is valid now.
    pub fn object(&self, i: usize) -> Option<ObjectState> {
        self.sim.is_valid(i, self.step).then(|| self.sim.state(i, self.step))
    }

    /// Current box of object `i` if it is valid now.
    pub fn object_box(&self, i: usize) -> Option<OrientedBox> {
        let s = self.object(i)?;
        let o = &self.scene.objects[i];
        Some(OrientedBox::new(s.x, s.y, o.length, o.width, s.yaw))
    }

    /// Converts a global point into the ego frame (x forward, y left).
    pub fn to_ego_frame(&self, p: [f64; 2]) -> [f64; 2] {
        let e = self.ego();
        let (s, c) = e.yaw.sin_cos();
        let (dx, dy) = (p[0] - e.x, p[1] - e.y);
        [c * dx + s * dy, -s * dx + c * dy]
    }
}

/// One decision to make: observation, the episode's RNG, the agent's memory.
pub struct Decision<'a> {
    pub obs: Observation<'a>,
    pub rng: &'a mut HarnessRng,
    pub memory: &'a mut AgentMemory,
}

/// A driving policy.
pub trait Agent: Send + Sync {
    /// The registry name (a suite's `agents:` entry).
    fn name(&self) -> &str;

    /// Called once per episode before the first decision.
    fn begin_episode(&self, _obs: &Observation<'_>) -> AgentMemory {
        None
    }

    /// One action per decision, in order.
    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError>;

    /// For visualisation only (harness-viz traces): the candidate
    /// trajectories the agent chooses among at `obs`, as ego-frame waypoints
    /// like `Action::Trajectory`. Must be pure (no RNG, no memory) so a trace
    /// can ask after the episode; empty for agents without a candidate set.
    fn candidates(&self, _obs: &Observation<'_>) -> Result<Vec<Vec<[f64; 3]>>, AgentError> {
        Ok(Vec::new())
    }
}
