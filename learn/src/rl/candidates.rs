//! The candidate sets CIMRL chooses among and what its trajectory encoder
//! sees of each candidate. `Priors` builds the motion generators of a run
//! (the BC generator alone, or BC plus the lane lattice: the two rows of
//! the paper's in-house table) and proposes one set per decision, in a
//! fixed order (BC modes, then lattice candidates) capped at
//! `max_candidates`. `candidate_features` turns one candidate into a fixed
//! vector (`set_features`: a decision's whole set): its shape (positions
//! and speeds at 0.5 s intervals in the ego frame), where it came from (BC
//! probability, prior one-hot) and how it meets the scene over its horizon
//! (clearance to and first overlap with the other objects extrapolated at
//! constant velocity, and the worst road edge distance of the ego box
//! along it), then every term the rule over the same candidates
//! (heuristic-best) scores (`rule_features`). The interaction features are
//! part of the trajectory encoder's input rather than something the
//! network must discover: with minutes of CPU training the state encoder
//! alone cannot learn box geometry, and every prior-choosing planner in
//! the field scores candidates against the scene this way. The BC and
//! SAC baselines do not get them; the closing note says so.

use harness_agents::HeuristicBestParams;
use harness_agents::heuristic_best::cost_terms;
use harness_agents::lattice::{LaneLattice, LatticeParams};
use harness_agents::{Candidate, MotionGenerator, UnionGenerator};
use harness_core::geometry::{OrientedBox, boxes_overlap};
use harness_core::metrics::max_corner_edge_distance;
use harness_core::{AgentError, DT, Observation};
use serde::{Deserialize, Serialize};

/// Features per candidate: 25 of shape, prior and interaction, then the 8
/// terms the rule (heuristic-best) scores (`RULE_FEATURES`).
pub const CAND_DIM: usize = 33;
/// Index of the first of the rule's terms among the features.
pub const RULE_FEATURES: usize = 25;
/// Index of the prior's probability among the features (the next one is
/// the BC one-hot).
pub const PROB_FEATURE: usize = 18;

/// Sample times of the shape features, as waypoint indices (0.5 s .. 3 s).
const SAMPLES: [usize; 6] = [4, 9, 14, 19, 24, 29];

/// Which motion generators propose the candidates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorKind {
    /// The BC generator's modes only (CIMRL (BC)).
    #[default]
    Bc,
    /// BC modes plus the heuristic lane lattice (CIMRL (BC+Heuristics)).
    BcHeuristic,
}

/// The generators of one run: their union (BC modes first, then the
/// lattice), capped.
pub struct Priors {
    pub kind: PriorKind,
    generators: UnionGenerator,
    max_candidates: usize,
}

impl Priors {
    pub fn new(kind: PriorKind, bc: crate::bc::BcGenerator, lattice: LatticeParams, max_candidates: usize) -> Self {
        let mut parts: Vec<Box<dyn MotionGenerator>> = vec![Box::new(bc)];
        if kind == PriorKind::BcHeuristic {
            parts.push(Box::new(LaneLattice::new(lattice)));
        }
        Self {
            kind,
            generators: UnionGenerator::new("priors", parts),
            max_candidates: max_candidates.max(1),
        }
    }

    /// One candidate set per observation, never empty.
    pub fn propose(&self, batch: &[Observation<'_>]) -> Result<Vec<Vec<Candidate>>, AgentError> {
        let mut sets = self.generators.propose(batch)?;
        for set in &mut sets {
            set.truncate(self.max_candidates);
        }
        Ok(sets)
    }
}

/// The imitation label of a decision (training only: it reads the log's
/// future): the index of the candidate whose waypoints stay nearest the
/// logged ego, by mean distance over the waypoints whose time the log
/// covers; None when the log covers none of them or the set is empty.
/// Picking it at every decision is the closed-loop ceiling of imitation
/// over a prior's candidates (`examples/oracle_select.rs`: 0.50% collision
/// and 0.39 m log ADE over BC + lattice candidates on 400 held-out
/// training-distribution scenes, 20.0% and 3.06 m over the BC modes alone).
pub fn nearest_to_log(obs: &Observation<'_>, set: &[Candidate]) -> Option<usize> {
    let ego = obs.ego();
    let (s, c) = ego.yaw.sin_cos();
    let log = &obs.scene.log;
    let me = obs.scene.sdc;
    let mut best: Option<(f64, usize)> = None;
    for (i, cand) in set.iter().enumerate() {
        let (mut sum, mut n) = (0.0, 0usize);
        for (k, w) in cand.waypoints.iter().enumerate() {
            let t = obs.step + k + 1;
            if !log.is_valid(me, t) {
                continue;
            }
            let l = log.state(me, t);
            let (x, y) = (ego.x + c * w[0] - s * w[1], ego.y + s * w[0] + c * w[1]);
            sum += (x - l.x).hypot(y - l.y);
            n += 1;
        }
        if n > 0 {
            let d = sum / n as f64;
            if d.is_finite() && best.is_none_or(|(b, _)| d < b) {
                best = Some((d, i));
            }
        }
    }
    best.map(|(_, i)| i)
}

/// The other objects valid at a decision, as the interaction features
/// read them: state, length, width and half-diagonal.
type Others = Vec<(harness_core::ObjectState, f64, f64, f64)>;

fn others(obs: &Observation<'_>) -> Others {
    (0..obs.scene.num_objects())
        .filter(|&j| j != obs.scene.sdc)
        .filter_map(|j| {
            let o = obs.object(j)?;
            let info = &obs.scene.objects[j];
            Some((o, info.length, info.width, 0.5 * info.length.hypot(info.width)))
        })
        .collect()
}

/// The trajectory encoder's input for one candidate (see the module doc).
pub fn candidate_features(obs: &Observation<'_>, cand: &Candidate) -> [f32; CAND_DIM] {
    features_among(obs, &others(obs), &HeuristicBestParams::default(), cand)
}

/// `candidate_features` of every candidate of a decision's set, one after
/// the other (the other objects gathered once, not once per candidate).
pub fn set_features(obs: &Observation<'_>, set: &[Candidate]) -> Vec<f32> {
    let others = others(obs);
    let rule = HeuristicBestParams::default();
    let mut f = Vec::with_capacity(set.len() * CAND_DIM);
    for c in set {
        f.extend_from_slice(&features_among(obs, &others, &rule, c));
    }
    f
}

/// The rule's terms of a candidate as features (`RULE_FEATURES..CAND_DIM`):
/// route progress and lateral offset at the end, the lane-change flag (of
/// lattice candidates), the first constant-velocity overlap and near miss
/// over all 30 waypoints (1 at once, falling to 0 at 3.5 s; 0 for none),
/// offroad, a red light crossed, and the rule's whole cost (tanh of
/// cost / 300, its offroad weight). Without them the critic could not see
/// what the rule it is compared with scores (CIMRL's pick matched the
/// rule's in 2.4% of decisions).
fn rule_features(
    f: &mut [f32; CAND_DIM],
    rule: &HeuristicBestParams,
    obs: &Observation<'_>,
    cand: &Candidate,
    is_bc: bool,
) {
    let Some(t) = cost_terms(rule, obs, cand) else { return };
    let soon = |k: Option<usize>| k.map_or(0.0, |k| (1.0 - (k + 1) as f64 * DT / 3.5).max(0.0) as f32);
    let r = RULE_FEATURES;
    f[r] = (t.progress / 30.0).clamp(-1.0, 2.0) as f32;
    f[r + 1] = (t.lateral_end.abs() / 3.5).clamp(0.0, 3.0) as f32;
    f[r + 2] = (t.lane_change && !is_bc) as u8 as f32;
    f[r + 3] = soon(t.first_hit);
    f[r + 4] = soon(t.first_near_miss);
    f[r + 5] = t.offroad as u8 as f32;
    f[r + 6] = (t.red_lights > 0) as u8 as f32;
    f[r + 7] = (t.cost / 300.0).tanh() as f32;
}

fn features_among(
    obs: &Observation<'_>,
    others: &Others,
    rule: &HeuristicBestParams,
    cand: &Candidate,
) -> [f32; CAND_DIM] {
    let mut f = [0f32; CAND_DIM];
    let w = &cand.waypoints;
    if w.is_empty() {
        return f;
    }
    let at = |k: usize| w[k.min(w.len() - 1)];
    let speed = |k: usize| {
        let k = k.min(w.len() - 1);
        let prev = if k == 0 { [0.0, 0.0, 0.0] } else { w[k - 1] };
        (w[k][0] - prev[0]).hypot(w[k][1] - prev[1]) / DT
    };
    for (j, &k) in SAMPLES.iter().enumerate() {
        let p = at(k);
        f[2 * j] = (p[0] / 20.0) as f32;
        f[2 * j + 1] = (p[1] / 5.0) as f32;
        f[12 + j] = (speed(k) / 10.0) as f32;
    }
    let is_bc = cand.label.starts_with("bc/");
    f[PROB_FEATURE] = cand.probability.unwrap_or(0.0) as f32;
    f[PROB_FEATURE + 1] = is_bc as u8 as f32;
    f[PROB_FEATURE + 2] = (!is_bc) as u8 as f32;
    rule_features(&mut f, rule, obs, cand, is_bc);

    let ego = obs.ego();
    let (sy, cy) = ego.yaw.sin_cos();
    let me = &obs.scene.objects[obs.scene.sdc];
    let world = |p: [f64; 3]| {
        (
            ego.x + cy * p[0] - sy * p[1],
            ego.y + sy * p[0] + cy * p[1],
            ego.yaw + p[2],
        )
    };
    let mut min_gap = f64::INFINITY;
    let mut min_gap_t = 0.0;
    let mut first_hit: Option<f64> = None;
    let mut worst_edge = f64::NEG_INFINITY;
    let my_half_diag = 0.5 * me.length.hypot(me.width);
    for &k in &SAMPLES {
        if k >= w.len() {
            break;
        }
        let t = (k + 1) as f64 * DT;
        let (x, y, yaw) = world(w[k]);
        let mine = OrientedBox::new(x, y, me.length, me.width, yaw);
        if let Some(d) = max_corner_edge_distance(&obs.geometry.edges, &mine) {
            worst_edge = worst_edge.max(d);
        }
        for &(o, length, width, half_diag) in others {
            let (ox, oy) = (o.x + o.vx * t, o.y + o.vy * t);
            let reach = my_half_diag + half_diag;
            let (dx, dy) = (ox - x, oy - y);
            // Skips the hypot when the squared distance (with a margin for
            // rounding) shows the gap can neither be a new minimum nor
            // negative: the result is the same, bit for bit.
            let floor = if first_hit.is_some() { min_gap } else { min_gap.max(0.0) };
            let bound = floor + reach;
            if bound.is_finite() && bound > 0.0 && dx * dx + dy * dy > bound * bound * (1.0 + 1e-9) {
                continue;
            }
            // Centre distance minus both half-diagonals: a cheap lower
            // bound of the box gap (negative when they may touch).
            let gap = dx.hypot(dy) - my_half_diag - half_diag;
            if gap < min_gap {
                min_gap = gap;
                min_gap_t = t;
            }
            if first_hit.is_none() && gap < 0.0 && boxes_overlap(&mine, &OrientedBox::new(ox, oy, length, width, o.yaw))
            {
                first_hit = Some(t);
            }
        }
    }
    f[21] = if min_gap.is_finite() {
        (min_gap / 10.0).clamp(-1.0, 3.0) as f32
    } else {
        3.0
    };
    f[22] = (min_gap_t / 3.0) as f32;
    f[23] = first_hit.map_or(0.0, |t| (1.0 - t / 3.5) as f32);
    f[24] = if worst_edge.is_finite() {
        (worst_edge / 2.0).clamp(-2.0, 2.0) as f32
    } else {
        -2.0
    };
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};
    use harness_core::{SceneGeometry, SimConfig, Simulation};

    #[test]
    fn the_imitation_label_is_the_candidate_nearest_the_logged_ego() {
        let v = |lane, x, speed| SyntheticVehicle {
            lane,
            x,
            speed,
            accel: 0.0,
        };
        // The logged ego drives at 10 m/s in its lane.
        let scene = straight_road_scene(2, 300.0, 1.0, &[v(0, 0.0, 10.0)]);
        let geo = SceneGeometry::new(&scene);
        let sim = Simulation::new(&scene, &geo, SimConfig::default());
        let obs = sim.observation();
        let cand = |speed: f64, lateral: f64| Candidate {
            waypoints: (1..=30).map(|k| [speed * k as f64 * DT, lateral, 0.0]).collect(),
            probability: None,
            label: "keep".into(),
        };
        let set = [cand(0.0, 0.0), cand(10.0, 3.5), cand(10.0, 0.0), cand(14.0, 0.0)];
        assert_eq!(nearest_to_log(&obs, &set), Some(2));
        // The order of the set does not matter, only the distances.
        let reversed: Vec<Candidate> = set.iter().rev().cloned().collect();
        assert_eq!(nearest_to_log(&obs, &reversed), Some(1));
        assert_eq!(nearest_to_log(&obs, &[]), None);
        // Past the log's end there is nothing to imitate.
        let last = Observation {
            step: scene.num_steps() - 1,
            ..obs
        };
        assert_eq!(nearest_to_log(&last, &set), None);
    }

    #[test]
    fn features_see_a_car_ahead_and_the_road_edge() {
        let v = |lane, x, speed| SyntheticVehicle {
            lane,
            x,
            speed,
            accel: 0.0,
        };
        // A stopped car 20 m ahead in the ego's lane.
        let scene = straight_road_scene(2, 300.0, 1.0, &[v(0, 0.0, 10.0), v(0, 20.0, 0.0)]);
        let geo = SceneGeometry::new(&scene);
        let sim = Simulation::new(&scene, &geo, SimConfig::default());
        let obs = sim.observation();
        let straight = Candidate {
            waypoints: (1..=30).map(|k| [k as f64, 0.0, 0.0]).collect(),
            probability: Some(0.25),
            label: "bc/0".into(),
        };
        let f = candidate_features(&obs, &straight);
        assert!((f[0] - 5.0 / 20.0).abs() < 1e-6, "x at 0.5 s");
        assert!((f[12] - 1.0).abs() < 1e-6, "10 m/s");
        assert_eq!((f[18], f[19], f[20]), (0.25, 1.0, 0.0));
        assert!(f[23] > 0.0, "the straight candidate runs into the stopped car");
        assert!(f[24] < 0.0, "and stays on the road");
        // Change into the left lane and stop short: no overlap.
        let left = Candidate {
            waypoints: (1..=30).map(|k| [(k as f64 * 0.3).min(6.0), 3.7, 0.0]).collect(),
            probability: None,
            label: "left/stop".into(),
        };
        let g = candidate_features(&obs, &left);
        assert_eq!(g[23], 0.0);
        assert_eq!((g[19], g[20]), (0.0, 1.0));
        // Far to the right, off the road.
        let off = Candidate {
            waypoints: (1..=30).map(|k| [k as f64, -8.0, 0.0]).collect(),
            probability: None,
            label: "x".into(),
        };
        assert!(candidate_features(&obs, &off)[24] > 0.0);
        // A whole set at once: the same features, in order.
        let set = [straight, left, off];
        let one_by_one: Vec<f32> = set.iter().flat_map(|c| candidate_features(&obs, c)).collect();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&set_features(&obs, &set)), bits(&one_by_one));
        // The rule's terms: the straight run hits and nears the stopped car
        // and makes progress, in lane; the left stop changes lanes without
        // a hit; off the road is offroad; the cost feature is the rule's.
        let r = RULE_FEATURES;
        let [straight, left, off] = &set;
        let f = candidate_features(&obs, straight);
        assert!(f[r] > 0.0 && f[r + 3] > 0.0 && f[r + 4] >= f[r + 3], "{:?}", &f[r..]);
        assert_eq!(f[r + 2], 0.0, "a BC mode is never a lattice lane change");
        assert_eq!(f[r + 5], 0.0);
        let g = candidate_features(&obs, left);
        assert_eq!((g[r + 2], g[r + 3]), (1.0, 0.0), "{:?}", &g[r..]);
        assert!(g[r + 1] > 0.9, "3.7 m off the route: {}", g[r + 1]);
        assert_eq!(candidate_features(&obs, off)[r + 5], 1.0);
        let rule = HeuristicBestParams::default();
        let cost = cost_terms(&rule, &obs, straight).unwrap().cost;
        assert_eq!(f[r + 7], (cost / 300.0).tanh() as f32);
        assert_eq!(
            cost,
            harness_agents::HeuristicBestAgent::new("h", rule)
                .unwrap()
                .cost(&obs, straight)
        );
    }
}
