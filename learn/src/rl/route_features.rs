//! Compact route-relative state features for small MLP policies (SAC):
//! one flat vector of ~90 numbers per decision instead of the PointNet
//! encoding of `crate::encoding`. Why: what a continuous (acceleration,
//! curvature) controller needs at 2 Hz is where the route goes relative to
//! the car (lateral offset and heading error now and at several lookaheads,
//! the curvature ahead), what limits its speed (speed limit, the leader's
//! gap and closing speed, a red light's stop line, the follower) and how
//! close the road edges are. Hand-made features make that explicit, so a
//! policy learns it from minutes of CPU data; and an MLP over them costs a
//! few matrix products, against the set encoders that took ~90% of a SAC
//! update. Everything is in the ego frame or along the route, so a rigid
//! transform of the scene changes nothing (up to rounding); neighbours are
//! ordered by distance (1 mm) then object id, never by scene index.
//!
//! The route is the ego's logged path (SPEC "Route"); the remaining route
//! length is capped at `ROUTE_END_REACH` m, about the reach of the PointNet
//! encoder's route points (16 x 4 m), so these features see no more of the
//! route's end than the other learned agents do.
//!
//! # Layout (`FEATURE_DIM` values, scales in brackets, all clamped)
//! - ego: speed [/10 m/s]; acceleration over the last 0.5 s and the last
//!   step [/3 m/s^2]; curvature of the last step [x10 1/m]; speed limit of
//!   the ego lane [/30 m/s] and whether there is one; time left [/8 s];
//! - route now: lateral offset (left positive) [/2 m], heading error
//!   [x3 rad]; the route's end within `ROUTE_END_REACH` [/reach];
//! - lookaheads at `LOOKAHEAD_M` metres and `LOOKAHEAD_S` seconds of the
//!   current speed: the route point's lateral position in the ego frame
//!   [/3 m] and the route heading relative to the ego [x2 rad];
//! - route curvature over three windows ahead [x10 1/m];
//! - leader in the route corridor (vehicles, `harness_agents::motion::
//!   path_leader`): present, bumper gap [/30 m], speed [/10], closing speed
//!   [/10], closing speed over gap [1/s];
//! - the nearest traffic light on the route ahead: stop, caution, go
//!   one-hot, distance to its stop point from the front bumper [/30 m];
//! - follower in the corridor behind: present, gap [/30 m], speed
//!   difference (follower minus ego) [/10];
//! - signed road-edge distance (positive = off the road) at the four
//!   corners and at 10 m and 20 m ahead along the heading [/3 m];
//! - the `NEIGHBOURS` nearest objects within `NEIGHBOUR_RADIUS`: position
//!   [/30 m, /10 m], velocity relative to the ego [/10], relative heading
//!   (cos, sin), present.

use harness_agents::motion::path_leader;
use harness_core::geometry::{OrientedBox, wrap_angle};
use harness_core::{DT, Observation, SignalState};

/// Fixed lookahead distances along the route, m.
pub const LOOKAHEAD_M: [f64; 6] = [2.0, 5.0, 10.0, 15.0, 25.0, 40.0];
/// Lookaheads in seconds at the current speed (pure-pursuit style).
pub const LOOKAHEAD_S: [f64; 3] = [0.5, 1.0, 2.0];
/// Nearest objects described individually.
pub const NEIGHBOURS: usize = 6;
/// Objects beyond this distance are left out of the neighbour list, m.
pub const NEIGHBOUR_RADIUS: f64 = 50.0;
/// How far ahead the end of the route is visible, m.
pub const ROUTE_END_REACH: f64 = 60.0;
/// Lateral corridor margin of the leader and follower search, m.
const CORRIDOR_MARGIN: f64 = 0.5;
/// Traffic lights farther along the route are ignored, m.
const LIGHT_REACH: f64 = 90.0;
/// Stop points farther than this from the route do not control it, m.
const LIGHT_LATERAL: f64 = 2.5;
/// Leader and follower gaps are capped at this, m (also the "none" value).
const GAP_CAP: f64 = 60.0;
const NEIGHBOUR_DIM: usize = 7;

const EGO: usize = 7;
const ROUTE_NOW: usize = 3;
const LOOKAHEADS: usize = 2 * (LOOKAHEAD_M.len() + LOOKAHEAD_S.len());
const CURVATURE: usize = 3;
const LEADER: usize = 5;
const LIGHT: usize = 4;
const FOLLOWER: usize = 3;
const EDGES: usize = 6;

/// Length of the feature vector.
pub const FEATURE_DIM: usize =
    EGO + ROUTE_NOW + LOOKAHEADS + CURVATURE + LEADER + LIGHT + FOLLOWER + EDGES + NEIGHBOURS * NEIGHBOUR_DIM;

/// The value clamped to `[lo, hi]`, non-finite as 0: the features go
/// straight into an MLP, so one bad number must not become NaN weights.
fn c(v: f64, lo: f64, hi: f64) -> f32 {
    if v.is_finite() { v.clamp(lo, hi) as f32 } else { 0.0 }
}

/// The features of the SDC at an observation (see the module doc).
pub fn route_features(obs: &Observation<'_>) -> Vec<f32> {
    let mut out = Vec::with_capacity(FEATURE_DIM);
    let scene = obs.scene;
    let sdc = scene.sdc;
    let ego = obs.ego();
    let ego_obj = &scene.objects[sdc];
    let v = ego.speed();
    let (sy, cy) = ego.yaw.sin_cos();
    let to_ego = |p: [f64; 2]| {
        let (dx, dy) = (p[0] - ego.x, p[1] - ego.y);
        [cy * dx + sy * dy, -sy * dx + cy * dy]
    };
    let past = |back: usize| {
        obs.step
            .checked_sub(back)
            .filter(|&t| obs.sim.is_valid(sdc, t))
            .map(|t| obs.sim.state(sdc, t))
    };

    // Ego.
    out.push(c(v / 10.0, 0.0, 5.0));
    let accel = |back: usize| past(back).map_or(0.0, |p| (v - p.speed()) / (back as f64 * DT));
    out.push(c(accel(5) / 3.0, -3.0, 3.0));
    out.push(c(accel(1) / 3.0, -3.0, 3.0));
    let curvature = past(1).map_or(0.0, |p| {
        let travel = (ego.x - p.x).hypot(ego.y - p.y);
        if travel > 0.05 {
            wrap_angle(ego.yaw - p.yaw) / travel
        } else {
            0.0
        }
    });
    out.push(c(curvature * 10.0, -3.0, 3.0));
    let limit = crate::encoding::ego_lane_speed_limit(&scene.map, ego.x, ego.y, ego.yaw);
    out.push(c(limit.unwrap_or(0.0) / 30.0, 0.0, 2.0));
    out.push(if limit.is_some() { 1.0 } else { 0.0 });
    let steps_left = scene.num_steps().saturating_sub(obs.step + 1) as f64;
    out.push(c(steps_left * DT / 8.0, 0.0, 2.0));

    // Route now, ahead, curvature.
    let route = &obs.geometry.route;
    let proj = route.project([ego.x, ego.y]);
    let s0 = proj.map_or(0.0, |p| p.s);
    let heading_at = |s: f64| route.at(s).1;
    match proj {
        Some(p) => {
            out.push(c(p.lateral / 2.0, -3.0, 3.0));
            out.push(c(3.0 * wrap_angle(ego.yaw - heading_at(s0)), -3.0, 3.0));
            out.push(c(
                (route.length() - s0).max(0.0).min(ROUTE_END_REACH) / ROUTE_END_REACH,
                0.0,
                1.0,
            ));
        }
        None => out.extend_from_slice(&[0.0, 0.0, 1.0]),
    }
    let ahead = LOOKAHEAD_M
        .iter()
        .copied()
        .chain(LOOKAHEAD_S.iter().map(|t| (t * v).max(1.0)));
    for d in ahead {
        if proj.is_some() {
            let (q, h) = route.at(s0 + d);
            out.push(c(to_ego(q)[1] / 3.0, -5.0, 5.0));
            out.push(c(2.0 * wrap_angle(h - ego.yaw), -3.0, 3.0));
        } else {
            out.extend_from_slice(&[0.0, 0.0]);
        }
    }
    for (a, b) in [(0.0, 15.0), (15.0, 40.0), (40.0, 80.0)] {
        let k = if proj.is_some() {
            wrap_angle(heading_at(s0 + b) - heading_at(s0 + a)) / (b - a)
        } else {
            0.0
        };
        out.push(c(10.0 * k, -3.0, 3.0));
    }

    // Leader (vehicles and other objects only; lights below).
    let front_s = s0 + 0.5 * ego_obj.length;
    match proj.and_then(|_| path_leader(obs, route, s0, CORRIDOR_MARGIN, false, 4.0)) {
        Some(l) => {
            let gap = (l.rear_s - front_s).min(GAP_CAP);
            let closing = v - l.speed;
            out.extend_from_slice(&[
                1.0,
                c(gap / 30.0, -1.0, 2.0),
                c(l.speed / 10.0, 0.0, 5.0),
                c(closing / 10.0, -3.0, 3.0),
                c(closing.max(0.0) / gap.max(1.0), 0.0, 3.0),
            ]);
        }
        None => out.extend_from_slice(&[0.0, (GAP_CAP / 30.0) as f32, 0.0, 0.0, 0.0]),
    }

    // The nearest traffic light ahead on the route.
    let mut light: Option<(f64, SignalState)> = None;
    if proj.is_some() {
        for l in &scene.traffic_lights {
            let Some(p) = route.project(l.stop_point) else { continue };
            let d = p.s - front_s;
            if p.lateral.abs() > LIGHT_LATERAL || d < -0.5 || d > LIGHT_REACH {
                continue;
            }
            let state = l.states.get(obs.step).copied().unwrap_or(SignalState::Unknown);
            if light.is_none_or(|(bd, _)| d < bd) {
                light = Some((d, state));
            }
        }
    }
    let (ld, ls) = light.unwrap_or((LIGHT_REACH, SignalState::Unknown));
    out.push((ls == SignalState::Stop) as u8 as f32);
    out.push((ls == SignalState::Caution) as u8 as f32);
    out.push((ls == SignalState::Go) as u8 as f32);
    out.push(c(ld / 30.0, -0.1, 3.0));

    // Follower in the corridor behind.
    let mut follower: Option<(f64, f64)> = None;
    if proj.is_some() {
        let rear_s = s0 - 0.5 * ego_obj.length;
        for j in 0..scene.num_objects() {
            if j == sdc {
                continue;
            }
            let Some(o) = obs.object(j) else { continue };
            if (o.x - ego.x).hypot(o.y - ego.y) > GAP_CAP + 20.0 {
                continue;
            }
            let Some(p) = route.project([o.x, o.y]) else { continue };
            let oj = &scene.objects[j];
            if p.s >= s0 || p.lateral.abs() > 0.5 * (ego_obj.width + oj.width) + CORRIDOR_MARGIN {
                continue;
            }
            let gap = rear_s - (p.s + 0.5 * oj.length);
            let h = heading_at(p.s);
            let speed = o.vx * h.cos() + o.vy * h.sin();
            if follower.is_none_or(|(bg, _)| gap < bg) {
                follower = Some((gap, speed));
            }
        }
    }
    match follower {
        Some((gap, speed)) => out.extend_from_slice(&[
            1.0,
            c(gap.min(GAP_CAP) / 30.0, -1.0, 2.0),
            c((speed - v) / 10.0, -3.0, 3.0),
        ]),
        None => out.extend_from_slice(&[0.0, (GAP_CAP / 30.0) as f32, 0.0]),
    }

    // Road edges.
    let bx = OrientedBox::new(ego.x, ego.y, ego_obj.length, ego_obj.width, ego.yaw);
    let probes = bx
        .corners()
        .into_iter()
        .chain([10.0, 20.0].map(|d| [ego.x + d * cy, ego.y + d * sy]));
    for q in probes {
        let d = obs.geometry.edges.signed_distance(q).unwrap_or(-6.0);
        out.push(c(d / 3.0, -2.0, 1.0));
    }

    // Nearest neighbours.
    let mut near: Vec<(i64, i64, usize)> = (0..scene.num_objects())
        .filter(|&j| j != sdc)
        .filter_map(|j| {
            let o = obs.object(j)?;
            let d = (o.x - ego.x).hypot(o.y - ego.y);
            (d <= NEIGHBOUR_RADIUS).then(|| ((d * 1000.0).round() as i64, scene.objects[j].id, j))
        })
        .collect();
    near.sort_unstable();
    for k in 0..NEIGHBOURS {
        match near.get(k).and_then(|&(_, _, j)| obs.object(j)) {
            Some(o) => {
                let p = to_ego([o.x, o.y]);
                let dv = [o.vx - ego.vx, o.vy - ego.vy];
                let rv = [cy * dv[0] + sy * dv[1], -sy * dv[0] + cy * dv[1]];
                let dyaw = wrap_angle(o.yaw - ego.yaw);
                out.extend_from_slice(&[
                    c(p[0] / 30.0, -2.0, 2.0),
                    c(p[1] / 10.0, -5.0, 5.0),
                    c(rv[0] / 10.0, -4.0, 4.0),
                    c(rv[1] / 10.0, -4.0, 4.0),
                    c(dyaw.cos(), -1.0, 1.0),
                    c(dyaw.sin(), -1.0, 1.0),
                    1.0,
                ]);
            }
            None => out.extend_from_slice(&[0.0; NEIGHBOUR_DIM]),
        }
    }
    debug_assert_eq!(out.len(), FEATURE_DIM);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};
    use harness_core::{SceneGeometry, SimConfig, Simulation};

    fn scene() -> harness_core::Scene {
        let ego = SyntheticVehicle {
            lane: 0,
            x: 0.0,
            speed: 10.0,
            accel: 0.0,
        };
        let lead = SyntheticVehicle {
            lane: 0,
            // 30 m ahead of the ego at the current step (1 s in).
            x: 32.0,
            speed: 8.0,
            accel: 0.0,
        };
        straight_road_scene(2, 400.0, 1.0, &[ego, lead])
    }

    #[test]
    fn features_are_finite_sized_and_read_the_leader() {
        let scene = scene();
        let geo = SceneGeometry::new(&scene);
        let sim = Simulation::new(&scene, &geo, SimConfig::default());
        let f = route_features(&sim.observation());
        assert_eq!(f.len(), FEATURE_DIM);
        assert!(f.iter().all(|v| v.is_finite()));
        assert!((f[0] - 1.0).abs() < 1e-6, "speed 10 m/s reads 1.0");
        // On the route, aligned with it.
        assert!(f[EGO].abs() < 1e-3 && f[EGO + 1].abs() < 1e-3);
        let lead = EGO + ROUTE_NOW + LOOKAHEADS + CURVATURE;
        assert_eq!(
            f[lead], 1.0,
            "the car 30 m ahead in the lane (at the current step) is the leader"
        );
        assert!((f[lead + 3] - 0.2).abs() < 1e-3, "closing at 2 m/s");
        // The first neighbour is the leader, 30 m ahead on the centre line.
        let n0 = FEATURE_DIM - NEIGHBOURS * NEIGHBOUR_DIM;
        assert!((f[n0] - 1.0).abs() < 1e-3 && f[n0 + 1].abs() < 1e-3 && f[n0 + 6] == 1.0);
        assert_eq!(f[n0 + NEIGHBOUR_DIM + 6], 0.0, "only one other object");
    }

    #[test]
    fn a_rigid_transform_of_the_scene_changes_nothing() {
        let scene = scene();
        let (th, tx, ty) = (0.7f64, 120.0, -45.0);
        let (s, co) = th.sin_cos();
        let rot = |p: [f64; 2]| [co * p[0] - s * p[1] + tx, s * p[0] + co * p[1] + ty];
        let mut moved = scene.clone();
        for k in 0..moved.log.x.len() {
            let p = rot([moved.log.x[k], moved.log.y[k]]);
            let v = [
                co * moved.log.vx[k] - s * moved.log.vy[k],
                s * moved.log.vx[k] + co * moved.log.vy[k],
            ];
            (moved.log.x[k], moved.log.y[k]) = (p[0], p[1]);
            (moved.log.vx[k], moved.log.vy[k]) = (v[0], v[1]);
            moved.log.yaw[k] = wrap_angle(moved.log.yaw[k] + th);
        }
        for pl in &mut moved.map {
            for p in &mut pl.points {
                *p = rot(*p);
            }
        }
        for p in &mut moved.route {
            *p = rot(*p);
        }
        let (ga, gb) = (SceneGeometry::new(&scene), SceneGeometry::new(&moved));
        let a = route_features(&Simulation::new(&scene, &ga, SimConfig::default()).observation());
        let b = route_features(&Simulation::new(&moved, &gb, SimConfig::default()).observation());
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!((x - y).abs() < 1e-4, "feature {k}: {x} vs {y}");
        }
    }
}
