//! The IDM route follower (Waymax's IDMRoutePolicy role): the ego follows
//! its route laterally with pure pursuit and sets its speed with the
//! Intelligent Driver Model behind the nearest object in its corridor and
//! in front of red lights. The plan is rolled out through the bicycle model
//! and handed to the simulator as waypoints, so it is feasible by
//! construction. The desired speed defaults to the speed limit of the
//! nearest lane (30 m/s, Waymax's v0, where the map has none).

use crate::motion::{path_leader, rollout_on_path_from, to_ego_waypoints};
use harness_core::dynamics::{BicycleAction, ObjectState};
use harness_core::geometry::point_segment_distance;
use harness_core::idm::{IdmParams, Leader, idm_accel};
use harness_core::scene::MapPolyline;
use harness_core::{Action, Agent, AgentError, DT, Decision, Observation};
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

impl IdmAgentParams {
    /// Checks every parameter's physical meaning (harness-core's IDM bounds,
    /// and a corridor margin of at least 0).
    pub fn validate(&self) -> Result<(), harness_core::idm::IdmParamError> {
        use harness_core::idm::{Bound, check_idm_value};
        if let Some(v0) = self.desired_speed {
            check_idm_value("desired_speed", v0, Bound::Positive)?;
        }
        check_idm_value("min_gap", self.min_gap, Bound::NonNegative)?;
        check_idm_value("headway", self.headway, Bound::NonNegative)?;
        check_idm_value("max_accel", self.max_accel, Bound::Positive)?;
        check_idm_value("comfort_decel", self.comfort_decel, Bound::Positive)?;
        check_idm_value("corridor_margin", self.corridor_margin, Bound::NonNegative)
    }
}

/// The speed limit of the nearest lane segment that has one, at any
/// distance and heading: the IDM agent's desired speed. Not the limit of
/// the lane the ego is on (learn's `encoding::ego_lane_speed_limit`, within
/// 3 m and 60 degrees, none when off every lane).
pub fn nearest_posted_speed_limit(map: &[MapPolyline], p: [f64; 2]) -> Option<f64> {
    let mut best: Option<(f64, f64)> = None;
    for lane in map.iter().filter(|l| l.kind.is_lane()) {
        let Some(limit) = lane.speed_limit else { continue };
        for w in lane.points.windows(2) {
            let d = point_segment_distance(p, w[0], w[1]);
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, limit));
            }
        }
    }
    best.map(|(_, v)| v)
}

pub struct IdmAgent {
    name: String,
    params: IdmAgentParams,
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
        nearest_posted_speed_limit(&obs.scene.map, [ego.x, ego.y]).unwrap_or(IdmParams::default().desired_speed)
    }

    fn plan(&self, obs: &Observation<'_>) -> Action {
        let route = &obs.geometry.route;
        let ego = obs.ego();
        let Some(proj) = route.project([ego.x, ego.y]) else {
            return Action::Bicycle(BicycleAction::default());
        };
        let ego_len = obs.scene.objects[obs.scene.sdc].length;
        let idm = IdmParams {
            desired_speed: self.desired_speed(obs, &ego),
            min_gap: self.params.min_gap,
            headway: self.params.headway,
            max_accel: self.params.max_accel,
            comfort_decel: self.params.comfort_decel,
            ..IdmParams::default()
        };
        let p = &self.params;
        let leader = path_leader(
            obs,
            route,
            proj.s,
            p.corridor_margin,
            p.obey_traffic_lights,
            p.comfort_decel,
        );
        let states = rollout_on_path_from(ego, route, proj.s, obs.action_repeat, |k, st, s| {
            let lead = leader.map(|l| Leader {
                gap: l.rear_s + l.speed * k as f64 * DT - (s + 0.5 * ego_len),
                speed: l.speed,
            });
            idm_accel(&idm, st.speed(), lead)
        });
        Action::Trajectory(to_ego_waypoints(&ego, &states))
    }
}

impl Agent for IdmAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        Ok(batch.iter().map(|d| self.plan(&d.obs)).collect())
    }
}
