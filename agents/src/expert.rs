//! The expert: log playback through the dynamics. At each decision it
//! returns the logged ego poses of the next steps as a trajectory action,
//! which the simulator executes with the waypoint tracker (inverse bicycle
//! model), so the expert obeys the same kinematic limits as every other
//! agent. On bicycle-consistent logs it reproduces the log to rounding.

use harness_core::{Action, Agent, AgentError, Decision, Observation};

pub struct ExpertAgent {
    name: String,
}

impl ExpertAgent {
    pub fn new(name: &str) -> Self {
        Self { name: name.to_string() }
    }

    fn plan(obs: &Observation<'_>) -> Action {
        let log = &obs.scene.log;
        let ego = obs.ego_index();
        let now = obs.ego();
        let mut wps = Vec::with_capacity(obs.action_repeat);
        for t in obs.step + 1..(obs.step + 1 + obs.action_repeat).min(log.num_steps) {
            if !log.is_valid(ego, t) {
                // Where the log has a hole the ego coasts (constant velocity).
                break;
            }
            let k = log.idx(ego, t);
            let p = obs.to_ego_frame([log.x[k], log.y[k]]);
            wps.push([p[0], p[1], harness_core::geometry::wrap_angle(log.yaw[k] - now.yaw)]);
        }
        if wps.is_empty() {
            Action::Bicycle(harness_core::BicycleAction::default())
        } else {
            Action::Trajectory(wps)
        }
    }
}

impl Agent for ExpertAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        Ok(batch.iter().map(|d| Self::plan(&d.obs)).collect())
    }
}
