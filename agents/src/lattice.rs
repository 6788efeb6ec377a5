//! The heuristic lane-lattice motion generator (the paper's heuristic
//! priors): from the lane graph, the paths the ego can take (keep its lane
//! through every successor at forks and turns, change to the left or right
//! neighbour) crossed with speed profiles (stop, slow down, keep, speed up,
//! follow the leader by IDM). Every candidate is a bicycle-model rollout,
//! so all are kinematically feasible. Where the ego is on no lane the
//! route stands in for the lane.

use crate::motion::{Candidate, MotionGenerator, path_leader, rollout_on_path_from, to_ego_waypoints};
use harness_core::geometry::{beyond_segment_box, wrap_angle};
use harness_core::idm::{IdmParams, Leader, idm_accel};
use harness_core::roadgraph::ArcPolyline;
use harness_core::scene::MapPolyline;
use harness_core::{AgentError, DT, Observation};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Settings of the lattice (suite `params:` of agents that use it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatticeParams {
    /// Candidate length, s (at 0.1 s per waypoint).
    pub horizon: f64,
    /// Lane changes, off to leave them out.
    pub lane_changes: bool,
    /// Most successor branches followed at a fork.
    pub max_branches: usize,
    /// Speed added by the "speed up" profile, m/s.
    pub speed_up: f64,
    /// Target fraction of the current speed of the "slow" profile.
    pub slow_factor: f64,
    /// Deceleration of the "stop" profile, m/s^2.
    pub stop_decel: f64,
    /// Time over which a lane change moves across, s.
    pub lane_change_time: f64,
    /// Shortest distance over which a lane change moves across, m: the
    /// blend runs over max(speed x `lane_change_time`, this). The default
    /// (15 m) keeps the outputs of existing suites; a slow ego passing a
    /// blocker 10-20 m ahead needs less (suites/inhouse.yaml uses 8 m).
    /// Left out of the serialised form while default, so the checkpoint
    /// keys of configs that embed these parameters stay as they were.
    #[serde(skip_serializing_if = "is_default_min_distance")]
    pub min_lane_change_distance: f64,
}

/// Today's minimum lane-change blend distance, m.
const DEFAULT_MIN_LANE_CHANGE_DISTANCE: f64 = 15.0;

fn is_default_min_distance(v: &f64) -> bool {
    *v == DEFAULT_MIN_LANE_CHANGE_DISTANCE
}

impl Default for LatticeParams {
    fn default() -> Self {
        Self {
            horizon: 3.0,
            lane_changes: true,
            max_branches: 3,
            speed_up: 3.0,
            slow_factor: 0.5,
            stop_decel: 3.0,
            lane_change_time: 3.5,
            min_lane_change_distance: DEFAULT_MIN_LANE_CHANGE_DISTANCE,
        }
    }
}

/// Why lattice parameters were rejected; every message names the keys.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LatticeParamError {
    #[error("horizon must be in [0.5, 10] s, got {0}")]
    Horizon(f64),
    #[error("max_branches must be in 1..=8")]
    MaxBranches(usize),
    #[error("slow_factor in [0, 1], stop_decel > 0 and lane_change_time > 0")]
    Profiles,
    #[error("min_lane_change_distance must be in [1, 100] m, got {0}")]
    MinLaneChangeDistance(f64),
}

impl LatticeParams {
    pub fn validate(&self) -> Result<(), LatticeParamError> {
        if !(0.5..=10.0).contains(&self.horizon) {
            return Err(LatticeParamError::Horizon(self.horizon));
        }
        if self.max_branches == 0 || self.max_branches > 8 {
            return Err(LatticeParamError::MaxBranches(self.max_branches));
        }
        if !(0.0..=1.0).contains(&self.slow_factor) || self.stop_decel <= 0.0 || self.lane_change_time <= 0.0 {
            return Err(LatticeParamError::Profiles);
        }
        if !(1.0..=100.0).contains(&self.min_lane_change_distance) {
            return Err(LatticeParamError::MinLaneChangeDistance(self.min_lane_change_distance));
        }
        Ok(())
    }
}

/// The speed profiles, in candidate order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpeedProfile {
    Stop,
    Slow,
    Keep,
    SpeedUp,
    Follow,
}

impl SpeedProfile {
    pub const ALL: [SpeedProfile; 5] = [
        SpeedProfile::Stop,
        SpeedProfile::Slow,
        SpeedProfile::Keep,
        SpeedProfile::SpeedUp,
        SpeedProfile::Follow,
    ];

    pub fn name(self) -> &'static str {
        match self {
            SpeedProfile::Stop => "stop",
            SpeedProfile::Slow => "slow",
            SpeedProfile::Keep => "keep",
            SpeedProfile::SpeedUp => "speed_up",
            SpeedProfile::Follow => "follow",
        }
    }
}

/// The lane-lattice generator.
pub struct LaneLattice {
    pub params: LatticeParams,
}

/// A lateral option: its label and its path.
pub struct LanePath {
    pub label: String,
    pub path: ArcPolyline,
    pub speed_limit: Option<f64>,
}

fn lanes_by_id(map: &[MapPolyline]) -> BTreeMap<i64, &MapPolyline> {
    map.iter()
        .filter(|p| p.kind.is_lane() && p.points.len() >= 2)
        .map(|p| (p.id, p))
        .collect()
}

/// The lane the ego is on: nearest lane centre within 3 m whose direction
/// is within 60 degrees of the ego's heading.
fn ego_lane<'m>(lanes: &BTreeMap<i64, &'m MapPolyline>, x: f64, y: f64, yaw: f64) -> Option<&'m MapPolyline> {
    let mut best: Option<(f64, &MapPolyline)> = None;
    for lane in lanes.values() {
        for w in lane.points.windows(2) {
            // A segment whose bounding box is more than 3 m (and 1 mm, far
            // beyond rounding) away fails the squared test below too: it is
            // skipped before the division.
            if beyond_segment_box([x, y], w[0], w[1], 3.0 + 1e-3) {
                continue;
            }
            let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
            let len2 = d[0] * d[0] + d[1] * d[1];
            if len2 <= 0.0 {
                continue;
            }
            let t = (((x - w[0][0]) * d[0] + (y - w[0][1]) * d[1]) / len2).clamp(0.0, 1.0);
            let (ex, ey) = (x - w[0][0] - t * d[0], y - w[0][1] - t * d[1]);
            // Most segments of the map are far away: a squared-distance
            // test (with a margin for hypot's rounding) skips their hypot
            // and atan2 without changing which lane wins.
            if ex * ex + ey * ey > 9.0 * (1.0 + 1e-9) {
                continue;
            }
            let dist = ex.hypot(ey);
            if dist < 3.0
                && best.is_none_or(|(bd, _)| dist < bd)
                && wrap_angle(d[1].atan2(d[0]) - yaw).abs() < std::f64::consts::FRAC_PI_3
            {
                best = Some((dist, lane));
            }
        }
    }
    best.map(|(_, l)| l)
}

/// Lane chains from `start` (`start_line`: `ArcPolyline::new` of its
/// points), following exit lanes until `length` metres of lane lie ahead
/// of the point `(x, y)`, branching at forks (at most `max_branches`
/// chains).
fn chains<'m>(
    lanes: &BTreeMap<i64, &'m MapPolyline>,
    start: &'m MapPolyline,
    start_line: &ArcPolyline,
    from: [f64; 2],
    length: f64,
    max_branches: usize,
) -> Vec<Vec<&'m MapPolyline>> {
    let behind = start_line.project(from).map_or(0.0, |p| p.s.max(0.0));
    let length = length + behind;
    let lane_len = |l: &MapPolyline| {
        l.points
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum::<f64>()
    };
    // Where `new` kept every point, the line's length is the same sum of
    // the same hypots in the same order: the lane is not measured again.
    let start_len = if start_line.points.len() == start.points.len() {
        start_line.length()
    } else {
        lane_len(start)
    };
    let mut done = Vec::new();
    let mut open = vec![(vec![start], start_len)];
    while let Some((chain, len)) = open.pop() {
        let last = chain[chain.len() - 1];
        let next: Vec<&MapPolyline> = last
            .exit_lanes
            .iter()
            .filter_map(|id| lanes.get(id).copied())
            .filter(|l| !chain.iter().any(|c| c.id == l.id))
            .collect();
        if len >= length || next.is_empty() || chain.len() >= 8 {
            done.push(chain);
        } else {
            for n in next.into_iter().rev() {
                let mut c = chain.clone();
                c.push(n);
                let l = len + lane_len(n);
                open.push((c, l));
            }
        }
        if done.len() + open.len() > 4 * max_branches {
            done.extend(open.drain(..).map(|(c, _)| c));
        }
    }
    done.truncate(max_branches);
    done
}

/// The path along a chain from `chains` (`start_line`: its first lane's
/// line), continuing the first lane's measured line where it has one.
fn chain_path(start_line: &ArcPolyline, chain: &[&MapPolyline]) -> ArcPolyline {
    let rest: Vec<[f64; 2]> = chain[1..].iter().flat_map(|l| l.points.iter().copied()).collect();
    start_line.extended(&rest).unwrap_or_else(|| {
        let pts: Vec<[f64; 2]> = chain.iter().flat_map(|l| l.points.iter().copied()).collect();
        ArcPolyline::new(&pts)
    })
}

/// Blends from `from` (at the ego) into `to` over `distance` metres with a
/// smoothstep, then follows `to`.
fn blended_path(from: &ArcPolyline, to: &ArcPolyline, ego: [f64; 2], distance: f64, length: f64) -> ArcPolyline {
    let s0 = from.project(ego).map_or(0.0, |p| p.s);
    let t0 = to.project(ego).map_or(0.0, |p| p.s);
    let mut pts = Vec::new();
    let mut d = 0.0;
    while d <= length {
        let u = (d / distance).clamp(0.0, 1.0);
        let w = u * u * (3.0 - 2.0 * u);
        let a = from.point_at(s0 + d);
        let b = to.point_at(t0 + d);
        pts.push([(1.0 - w) * a[0] + w * b[0], (1.0 - w) * a[1] + w * b[1]]);
        d += 1.0;
    }
    ArcPolyline::new(&pts)
}

impl LaneLattice {
    pub fn new(params: LatticeParams) -> Self {
        Self { params }
    }

    fn steps(&self) -> usize {
        (self.params.horizon / DT).round() as usize
    }

    /// The lateral options at this observation.
    pub fn lane_paths(&self, obs: &Observation<'_>) -> Vec<LanePath> {
        let ego = obs.ego();
        let v = ego.speed();
        let length = (v + self.params.speed_up) * self.params.horizon + 40.0;
        let lanes = lanes_by_id(&obs.scene.map);
        let Some(lane) = ego_lane(&lanes, ego.x, ego.y, ego.yaw) else {
            return if obs.geometry.route.is_empty() {
                Vec::new()
            } else {
                vec![LanePath {
                    label: "route".into(),
                    path: obs.geometry.route.clone(),
                    speed_limit: None,
                }]
            };
        };
        let mut out = Vec::new();
        let lane_line = ArcPolyline::new(&lane.points);
        let keep: Vec<ArcPolyline> = chains(
            &lanes,
            lane,
            &lane_line,
            [ego.x, ego.y],
            length,
            self.params.max_branches,
        )
        .iter()
        .map(|c| chain_path(&lane_line, c))
        .collect();
        for (k, p) in keep.iter().enumerate() {
            if !p.is_empty() {
                out.push(LanePath {
                    label: format!("keep{k}"),
                    path: p.clone(),
                    speed_limit: lane.speed_limit,
                });
            }
        }
        if self.params.lane_changes && !keep.is_empty() && !keep[0].is_empty() {
            let distance = (v * self.params.lane_change_time).max(self.params.min_lane_change_distance);
            for (side, ids) in [("left", &lane.left_neighbors), ("right", &lane.right_neighbors)] {
                if let Some(nb) = ids.iter().filter_map(|id| lanes.get(id)).next() {
                    let nb_line = ArcPolyline::new(&nb.points);
                    let target = chains(&lanes, nb, &nb_line, [ego.x, ego.y], length, 1)
                        .first()
                        .map(|c| chain_path(&nb_line, c))
                        .unwrap_or_default();
                    if !target.is_empty() {
                        let path = blended_path(&keep[0], &target, [ego.x, ego.y], distance, length);
                        if !path.is_empty() {
                            out.push(LanePath {
                                label: side.into(),
                                path,
                                speed_limit: nb.speed_limit,
                            });
                        }
                    }
                }
            }
        }
        out
    }

    fn candidates(&self, obs: &Observation<'_>) -> Vec<Candidate> {
        let ego = obs.ego();
        let v = ego.speed();
        let ego_len = obs.scene.objects[obs.scene.sdc].length;
        let steps = self.steps();
        let p = &self.params;
        let mut out = Vec::new();
        for lp in self.lane_paths(obs) {
            let limit = lp.speed_limit.unwrap_or(v.max(10.0));
            let ego_s = lp.path.project([ego.x, ego.y]).map_or(0.0, |pr| pr.s);
            let leader = path_leader(obs, &lp.path, ego_s, 0.6, true, 3.0);
            for profile in SpeedProfile::ALL {
                let target = match profile {
                    SpeedProfile::Stop => 0.0,
                    SpeedProfile::Slow => p.slow_factor * v,
                    SpeedProfile::Keep => v,
                    SpeedProfile::SpeedUp => (v + p.speed_up).min(limit.max(v)),
                    SpeedProfile::Follow => limit,
                };
                let idm = IdmParams {
                    desired_speed: limit.max(1.0),
                    ..IdmParams::default()
                };
                let states = rollout_on_path_from(ego, &lp.path, ego_s, steps, |k, st, s| match profile {
                    SpeedProfile::Stop => -p.stop_decel,
                    SpeedProfile::Follow => {
                        let lead = leader.map(|l| Leader {
                            gap: l.rear_s + l.speed * k as f64 * DT - (s + 0.5 * ego_len),
                            speed: l.speed,
                        });
                        idm_accel(&idm, st.speed(), lead)
                    }
                    _ => ((target - st.speed()) / 1.0).clamp(-3.0, 2.0),
                });
                out.push(Candidate {
                    waypoints: to_ego_waypoints(&ego, &states),
                    probability: None,
                    label: format!("{}/{}", lp.label, profile.name()),
                });
            }
        }
        out
    }
}

impl MotionGenerator for LaneLattice {
    fn name(&self) -> &str {
        "lane_lattice"
    }

    fn propose(&self, batch: &[Observation<'_>]) -> Result<Vec<Vec<Candidate>>, AgentError> {
        Ok(batch.iter().map(|o| self.candidates(o)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::scene::MapFeatureKind;

    /// `ego_lane` as defined: every segment of every lane measured.
    fn ego_lane_scanning_all(lanes: &BTreeMap<i64, &MapPolyline>, x: f64, y: f64, yaw: f64) -> Option<i64> {
        let mut best: Option<(f64, i64)> = None;
        for lane in lanes.values() {
            for w in lane.points.windows(2) {
                let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
                let len2 = d[0] * d[0] + d[1] * d[1];
                if len2 <= 0.0 {
                    continue;
                }
                let t = (((x - w[0][0]) * d[0] + (y - w[0][1]) * d[1]) / len2).clamp(0.0, 1.0);
                let dist = (x - w[0][0] - t * d[0]).hypot(y - w[0][1] - t * d[1]);
                if dist < 3.0
                    && best.is_none_or(|(bd, _)| dist < bd)
                    && wrap_angle(d[1].atan2(d[0]) - yaw).abs() < std::f64::consts::FRAC_PI_3
                {
                    best = Some((dist, lane.id));
                }
            }
        }
        best.map(|(_, id)| id)
    }

    proptest::proptest! {
        /// Skipping far segments (box and squared tests) picks the same
        /// lane: random-walk lanes, egos on, beside and far from them.
        #[test]
        fn ego_lane_skipping_matches_the_full_scan(
            lanes in proptest::collection::vec(
                (proptest::collection::vec((0.2..4.0f64, -0.6..0.6f64), 1..40), -8.0..8.0f64),
                1..5,
            ),
            egos in proptest::collection::vec((-10.0..60.0f64, -15.0..15.0f64, -3.2..3.2f64), 1..30),
        ) {
            let map: Vec<MapPolyline> = lanes
                .iter()
                .enumerate()
                .map(|(i, (steps, y0))| {
                    let (mut x, mut y, mut h) = (0.0, *y0, 0.0);
                    let mut pts = vec![[x, y]];
                    for (len, turn) in steps {
                        h += turn;
                        x += len * h.cos();
                        y += len * h.sin();
                        pts.push([x, y]);
                    }
                    MapPolyline::new(i as i64, MapFeatureKind::LaneSurfaceStreet, pts)
                })
                .collect();
            let lanes = lanes_by_id(&map);
            for (x, y, yaw) in egos {
                proptest::prop_assert_eq!(ego_lane(&lanes, x, y, yaw).map(|l| l.id), ego_lane_scanning_all(&lanes, x, y, yaw));
            }
        }
    }
}
