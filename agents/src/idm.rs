//! The IDM route follower (Waymax's IDMRoutePolicy role): the ego follows
//! its route laterally with pure pursuit and sets its speed with the
//! Intelligent Driver Model behind the nearest object in its corridor and
//! in front of red lights. The plan is rolled out through the bicycle model
//! and handed to the simulator as waypoints, so it is feasible by
//! construction. The desired speed defaults to the speed limit of the
//! nearest lane (30 m/s, Waymax's v0, where the map has none).

use harness_core::dynamics::{BicycleAction, MAX_CURVATURE, ObjectState, bicycle_step};
use harness_core::geometry::wrap_angle;
use harness_core::idm::{IdmParams, Leader, idm_accel};
use harness_core::roadgraph::ArcPolyline;
use harness_core::{Action, Agent, AgentError, DT, Decision, Observation, SignalState};
use serde::{Deserialize, Serialize};

/// Settings of the IDM agent (suite `params:`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdmAgentParams {
    /// Desired speed v0 in m/s; null = the speed limit of the nearest lane.
    pub desired_speed: Option<f64>,
    /// Minimum gap s0, m.
    pub min_gap: f64,
    /// Time headway T, s.
    pub headway: f64,
    /// Maximum acceleration, m/s^2.
    pub max_accel: f64,
    /// Comfortable deceleration, m/s^2.
    pub comfort_decel: f64,
    /// Half-width added to the ego's half-width for the leader corridor, m.
    pub corridor_margin: f64,
    /// Stop for red (and, when stopping is comfortable, yellow) lights.
    pub obey_traffic_lights: bool,
}

impl Default for IdmAgentParams {
    fn default() -> Self {
        let d = IdmParams::default();
        Self {
            desired_speed: None,
            min_gap: d.min_gap,
            headway: d.headway,
            max_accel: d.max_accel,
            comfort_decel: d.comfort_decel,
            corridor_margin: 0.6,
            obey_traffic_lights: true,
        }
    }
}

pub struct IdmAgent {
    name: String,
    params: IdmAgentParams,
}

/// The leader seen at decision time, moving at constant speed over the plan.
#[derive(Clone, Copy)]
struct RouteLeader {
    /// Route arc length of the leader's rear bumper, m.
    rear_s: f64,
    speed: f64,
}

impl IdmAgent {
    pub fn new(name: &str, params: IdmAgentParams) -> Self {
        Self {
            name: name.to_string(),
            params,
        }
    }

    fn desired_speed(&self, obs: &Observation<'_>, ego: &ObjectState) -> f64 {
        if let Some(v) = self.params.desired_speed {
            return v;
        }
        let mut best: Option<(f64, f64)> = None;
        for lane in obs.scene.map.iter().filter(|p| p.kind.is_lane()) {
            let Some(limit) = lane.speed_limit else { continue };
            for w in lane.points.windows(2) {
                let d = point_segment_distance([ego.x, ego.y], w[0], w[1]);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, limit));
                }
            }
        }
        best.map_or(IdmParams::default().desired_speed, |(_, v)| v)
    }

    fn leader(&self, obs: &Observation<'_>, route: &ArcPolyline, ego_s: f64, ego_front_s: f64) -> Option<RouteLeader> {
        let scene = obs.scene;
        let ego_obj = &scene.objects[scene.sdc];
        let mut best: Option<RouteLeader> = None;
        let mut consider = |rear_s: f64, speed: f64| {
            if rear_s > ego_front_s - 0.5 && best.is_none_or(|b| rear_s < b.rear_s) {
                best = Some(RouteLeader { rear_s, speed });
            }
        };
        for j in 0..scene.num_objects() {
            if j == scene.sdc {
                continue;
            }
            let Some(o) = obs.object(j) else { continue };
            if (o.x - obs.ego().x).hypot(o.y - obs.ego().y) > 120.0 {
                continue;
            }
            let Some(p) = route.project([o.x, o.y]) else { continue };
            let oj = &scene.objects[j];
            if p.s <= ego_s || p.lateral.abs() > 0.5 * (ego_obj.width + oj.width) + self.params.corridor_margin {
                continue;
            }
            let (_, h) = route.at(p.s);
            consider(p.s - 0.5 * oj.length, (o.vx * h.cos() + o.vy * h.sin()).max(0.0));
        }
        if self.params.obey_traffic_lights {
            for light in &scene.traffic_lights {
                let state = light.states.get(obs.step).copied().unwrap_or(SignalState::Unknown);
                let Some(p) = route.project(light.stop_point) else {
                    continue;
                };
                if p.lateral.abs() > 2.5 || p.s < ego_front_s - 0.5 {
                    continue;
                }
                let v = obs.ego().speed();
                let stop_distance = v * v / (2.0 * self.params.comfort_decel);
                let must_stop = match state {
                    SignalState::Stop => true,
                    SignalState::Caution => p.s - ego_front_s > stop_distance,
                    _ => false,
                };
                if must_stop {
                    consider(p.s, 0.0);
                }
            }
        }
        best
    }

    fn plan(&self, obs: &Observation<'_>) -> Action {
        let route = &obs.geometry.route;
        let ego = obs.ego();
        let Some(proj) = route.project([ego.x, ego.y]) else {
            return Action::Bicycle(BicycleAction::default());
        };
        let ego_obj = &obs.scene.objects[obs.scene.sdc];
        let idm = IdmParams {
            desired_speed: self.desired_speed(obs, &ego),
            min_gap: self.params.min_gap,
            headway: self.params.headway,
            max_accel: self.params.max_accel,
            comfort_decel: self.params.comfort_decel,
            ..IdmParams::default()
        };
        let leader = self.leader(obs, route, proj.s, proj.s + 0.5 * ego_obj.length);
        let (sy, cy) = ego.yaw.sin_cos();
        let mut state = ego;
        let mut s = proj.s;
        let mut wps = Vec::with_capacity(obs.action_repeat);
        for k in 1..=obs.action_repeat {
            let v = state.speed();
            let lead = leader.map(|l| Leader {
                gap: l.rear_s + l.speed * (k - 1) as f64 * DT - (s + 0.5 * ego_obj.length),
                speed: l.speed,
            });
            let accel = idm_accel(&idm, v, lead);
            // Pure pursuit towards a point on the route ahead.
            let lookahead = (0.8 * v + 4.0).max(4.0);
            let (target, _) = route.at(s + lookahead);
            let alpha = wrap_angle((target[1] - state.y).atan2(target[0] - state.x) - state.yaw);
            let dist = (target[0] - state.x).hypot(target[1] - state.y).max(1.0);
            let curvature = (2.0 * alpha.sin() / dist).clamp(-MAX_CURVATURE, MAX_CURVATURE);
            let (action, _) = BicycleAction::new(accel, curvature).sanitize();
            let next = bicycle_step(&state, action, DT);
            s += (next.x - state.x).hypot(next.y - state.y);
            state = next;
            let (dx, dy) = (state.x - ego.x, state.y - ego.y);
            wps.push([cy * dx + sy * dy, -sy * dx + cy * dy, wrap_angle(state.yaw - ego.yaw)]);
        }
        Action::Trajectory(wps)
    }
}

fn point_segment_distance(q: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((q[0] - a[0]) * d[0] + (q[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (q[0] - a[0] - t * d[0]).hypot(q[1] - a[1] - t * d[1])
}

impl Agent for IdmAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        Ok(batch.iter().map(|d| self.plan(&d.obs)).collect())
    }
}
