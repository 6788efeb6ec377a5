//! Motion generators: the common interface of everything that proposes
//! candidate ego trajectories (the heuristic lane lattice now, the learned
//! BC generator next), which CIMRL chooses among. A generator returns, per
//! decision, a variable-size set of candidates with optional
//! probabilities; sets are order-free for their consumers (CIMRL is
//! equivariant to the order) but generators emit them in a fixed order so
//! runs stay deterministic. `UnionGenerator` composes generators (BC +
//! heuristics = the union of their sets). Also here: the shared pure-pursuit
//! rollout that turns a path and a speed rule into feasible waypoints, and
//! the leader search along a path (`path_leader`, used by the IDM agent
//! too; reactive traffic's leader is another question, asked along its
//! heading in core's sim).

use harness_core::dynamics::{BicycleAction, MAX_CURVATURE, ObjectState, bicycle_step};
use harness_core::geometry::wrap_angle;
use harness_core::roadgraph::ArcPolyline;
use harness_core::{Action, AgentError, DT, Observation, SignalState};

/// One candidate future of the ego.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// (x forward, y left, yaw) at 0.1 s spacing in the ego frame at
    /// decision time; the first waypoint is 0.1 s ahead.
    pub waypoints: Vec<[f64; 3]>,
    /// Probability from a learned generator; None for heuristic ones.
    pub probability: Option<f64>,
    /// What the candidate is, e.g. "keep/follow", "left/slow".
    pub label: String,
}

impl Candidate {
    /// The trajectory action that executes this candidate.
    pub fn to_action(&self) -> Action {
        Action::Trajectory(self.waypoints.clone())
    }
}

/// Proposes candidate trajectories for a batch of decisions.
pub trait MotionGenerator: Send + Sync {
    fn name(&self) -> &str;

    /// One candidate set per observation, in order.
    fn propose(&self, batch: &[Observation<'_>]) -> Result<Vec<Vec<Candidate>>, AgentError>;
}

/// The union of several generators' sets (BC + heuristics).
pub struct UnionGenerator {
    name: String,
    parts: Vec<Box<dyn MotionGenerator>>,
}

impl UnionGenerator {
    pub fn new(name: &str, parts: Vec<Box<dyn MotionGenerator>>) -> Self {
        Self {
            name: name.to_string(),
            parts,
        }
    }
}

impl MotionGenerator for UnionGenerator {
    fn name(&self) -> &str {
        &self.name
    }

    fn propose(&self, batch: &[Observation<'_>]) -> Result<Vec<Vec<Candidate>>, AgentError> {
        let mut out = vec![Vec::new(); batch.len()];
        for g in &self.parts {
            for (set, mut more) in out.iter_mut().zip(g.propose(batch)?) {
                set.append(&mut more);
            }
        }
        Ok(out)
    }
}

/// Rolls the ego out along `path` for `steps` steps: pure pursuit for the
/// curvature, `accel(step, state, arc_length)` for the speed, every step a
/// sanitized bicycle step, so the result is feasible by construction.
pub fn rollout_on_path(
    start: ObjectState,
    path: &ArcPolyline,
    steps: usize,
    accel: impl FnMut(usize, &ObjectState, f64) -> f64,
) -> Vec<ObjectState> {
    let s = path.project([start.x, start.y]).map_or(0.0, |p| p.s);
    rollout_on_path_from(start, path, s, steps, accel)
}

/// `rollout_on_path` from a known arc length of `start` on `path` (what
/// `rollout_on_path` computes first: `path.project([start.x, start.y])`'s
/// `s`, 0 without a projection), for callers that roll out several speed
/// profiles from one start and projected it already.
pub fn rollout_on_path_from(
    start: ObjectState,
    path: &ArcPolyline,
    start_s: f64,
    steps: usize,
    mut accel: impl FnMut(usize, &ObjectState, f64) -> f64,
) -> Vec<ObjectState> {
    let mut state = start;
    let mut s = start_s;
    let mut out = Vec::with_capacity(steps);
    for k in 0..steps {
        let v = state.speed();
        let lookahead = (0.8 * v + 4.0).max(4.0);
        let target = path.point_at(s + lookahead);
        let alpha = wrap_angle((target[1] - state.y).atan2(target[0] - state.x) - state.yaw);
        let dist = (target[0] - state.x).hypot(target[1] - state.y).max(1.0);
        let curvature = (2.0 * alpha.sin() / dist).clamp(-MAX_CURVATURE, MAX_CURVATURE);
        let (action, _) = BicycleAction::new(accel(k, &state, s), curvature).sanitize();
        let next = bicycle_step(&state, action, DT);
        s += (next.x - state.x).hypot(next.y - state.y);
        state = next;
        out.push(state);
    }
    out
}

/// States as waypoints in the frame of `origin`.
pub fn to_ego_waypoints(origin: &ObjectState, states: &[ObjectState]) -> Vec<[f64; 3]> {
    let (sy, cy) = origin.yaw.sin_cos();
    states
        .iter()
        .map(|st| {
            let (dx, dy) = (st.x - origin.x, st.y - origin.y);
            [cy * dx + sy * dy, -sy * dx + cy * dy, wrap_angle(st.yaw - origin.yaw)]
        })
        .collect()
}

/// The nearest thing ahead of the ego along a path, moving at constant
/// speed: its rear bumper's arc length and its speed along the path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathLeader {
    pub rear_s: f64,
    pub speed: f64,
}

/// The nearest object in the ego's corridor along `path` (half-width: the
/// two half-widths plus `margin`), or the stop line of a red light (and of
/// a yellow one the ego can stop for at `comfort_decel`) on the path.
pub fn path_leader(
    obs: &Observation<'_>,
    path: &ArcPolyline,
    ego_s: f64,
    margin: f64,
    obey_lights: bool,
    comfort_decel: f64,
) -> Option<PathLeader> {
    let scene = obs.scene;
    let ego = obs.ego();
    let ego_obj = &scene.objects[scene.sdc];
    let ego_front_s = ego_s + 0.5 * ego_obj.length;
    let mut best: Option<PathLeader> = None;
    let mut consider = |rear_s: f64, speed: f64| {
        if rear_s > ego_front_s - 0.5 && best.is_none_or(|b| rear_s < b.rear_s) {
            best = Some(PathLeader { rear_s, speed });
        }
    };
    for j in 0..scene.num_objects() {
        if j == scene.sdc {
            continue;
        }
        let Some(o) = obs.object(j) else { continue };
        if (o.x - ego.x).hypot(o.y - ego.y) > 120.0 {
            continue;
        }
        let Some(p) = path.project([o.x, o.y]) else { continue };
        let oj = &scene.objects[j];
        if p.s <= ego_s || p.lateral.abs() > 0.5 * (ego_obj.width + oj.width) + margin {
            continue;
        }
        let (_, h) = path.at(p.s);
        consider(p.s - 0.5 * oj.length, (o.vx * h.cos() + o.vy * h.sin()).max(0.0));
    }
    if obey_lights {
        for light in &scene.traffic_lights {
            let state = light.states.get(obs.step).copied().unwrap_or(SignalState::Unknown);
            let Some(p) = path.project(light.stop_point) else {
                continue;
            };
            if p.lateral.abs() > 2.5 || p.s < ego_front_s - 0.5 {
                continue;
            }
            let v = ego.speed();
            let must_stop = match state {
                SignalState::Stop => true,
                SignalState::Caution => p.s - ego_front_s > v * v / (2.0 * comfort_decel),
                _ => false,
            };
            if must_stop {
                consider(p.s, 0.0);
            }
        }
    }
    best
}
