//! The expert: log playback through the dynamics. At each decision it
//! returns the logged ego poses of the next steps as a trajectory action,
//! which the simulator executes with the waypoint tracker (inverse bicycle
//! model), so the expert obeys the same kinematic limits as every other
//! agent. On bicycle-consistent logs it reproduces the log to rounding; on
//! real logs each waypoint's yaw is the direction from where the ego will
//! be to its next logged position, so sideways errors are taken back.

use harness_core::dynamics::{bicycle_step, track_waypoint};
use harness_core::geometry::wrap_angle;
use harness_core::{Action, Agent, AgentError, BicycleAction, DT, Decision, Observation};

/// Below this logged step length the direction of travel is noise and the
/// logged heading is used instead, m.
const MIN_TRAVEL_STEP_M: f64 = 0.05;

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
        // The simulator executes each waypoint with `track_waypoint` from the
        // state the previous one reached; predicting those states lets each
        // waypoint's yaw aim from where the ego will really be.
        let mut predicted = now;
        for t in obs.step + 1..(obs.step + 1 + obs.action_repeat).min(log.num_steps) {
            if !log.is_valid(ego, t) {
                // Where the log has a hole the ego coasts (constant velocity).
                break;
            }
            let k = log.idx(ego, t);
            let target = [log.x[k], log.y[k]];
            // The acceleration (hence where this step ends) does not depend
            // on the waypoint yaw; the yaw only shapes the steps after it.
            let accel = track_waypoint(&predicted, [target[0], target[1], predicted.yaw], DT);
            let reached = bicycle_step(&predicted, BicycleAction::new(accel.accel, 0.0), DT);
            let yaw = Self::travel_yaw(log, ego, t, [reached.x, reached.y]);
            let p = obs.to_ego_frame(target);
            wps.push([p[0], p[1], wrap_angle(yaw - now.yaw)]);
            predicted = bicycle_step(
                &predicted,
                track_waypoint(&predicted, [target[0], target[1], yaw], DT),
                DT,
            );
        }
        if wps.is_empty() {
            Action::Bicycle(BicycleAction::default())
        } else {
            Action::Trajectory(wps)
        }
    }

    /// The yaw the ego must have after reaching `from` at step `t` to move
    /// to its logged position at `t + 1`: the bicycle step moves along the
    /// current yaw. Aiming at the logged heading instead would drift
    /// sideways on real logs, whose box heading differs from the direction
    /// of travel by sensor noise and side slip, and would never take back a
    /// sideways error left by a clipped step. On bicycle-consistent logs
    /// both aims are the logged yaw. Where the log barely moves, the logged
    /// heading is kept.
    fn travel_yaw(log: &harness_core::Trajectories, ego: usize, t: usize, from: [f64; 2]) -> f64 {
        let k = log.idx(ego, t);
        if log.is_valid(ego, t + 1) {
            let n = log.idx(ego, t + 1);
            let logged_step = (log.x[n] - log.x[k]).hypot(log.y[n] - log.y[k]);
            if logged_step >= MIN_TRAVEL_STEP_M {
                let aim = (log.y[n] - from[1]).atan2(log.x[n] - from[0]);
                // Equal up to rounding on bicycle logs: keep the logged yaw
                // bit for bit there, so those replays stay exact.
                return if wrap_angle(aim - log.yaw[k]).abs() < 1e-9 {
                    log.yaw[k]
                } else {
                    aim
                };
            }
        }
        log.yaw[k]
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
