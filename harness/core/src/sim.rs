//! The closed-loop simulator. One `Simulation` is one episode: it starts
//! from the log at the scene's current index, asks for an action every
//! `action_repeat` steps, moves the ego with the bicycle model, moves the
//! other objects by log playback (default) or IDM along their own logged
//! paths, and accumulates the SPEC metrics every step. Stepping never
//! fails: non-finite actions are replaced by constant velocity and
//! out-of-range ones clipped, and the episode counts both.

use crate::agent::{Action, Observation};
use crate::dynamics::{BicycleAction, ObjectState, bicycle_step, is_kinematically_infeasible, track_waypoint};
use crate::episode::{EpisodeMetrics, StepRecord};
use crate::geometry::OrientedBox;
use crate::idm::{IdmParams, Leader, idm_accel};
use crate::metrics::{
    AllObjectScratch, ObjectStepCounts, all_object_step, ego_at_fault, first_overlap, max_corner_edge_distance,
};
use crate::roadgraph::ArcPolyline;
use crate::scene::{Scene, Trajectories};
use crate::{DEFAULT_ACTION_REPEAT, DT};
use serde::{Deserialize, Serialize};

// The old paths of what moved out: the per-scene precomputation and the
// rollout loop.
pub use crate::rollout::{run_episode, run_lockstep};
pub use crate::scene_geometry::SceneGeometry;

/// How the non-ego objects move.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum OtherAgents {
    /// Non-reactive replay of the log (the paper's evaluation setting).
    #[default]
    LogPlayback,
    /// IDM along each object's own logged path (reactive).
    Idm(IdmParams),
}

/// Which objects the per-step metrics are computed for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MetricScope {
    /// The ego only (what the tables report).
    #[default]
    Ego,
    /// The ego plus overlap/offroad/infeasibility of every valid object, as
    /// Waymax computes its metrics (used by the throughput benchmark).
    AllObjects,
}

/// Simulator settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    pub action_repeat: usize,
    pub other_agents: OtherAgents,
    pub metric_scope: MetricScope,
    /// Keep a `StepRecord` per simulated step.
    pub record_steps: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            action_repeat: DEFAULT_ACTION_REPEAT,
            other_agents: OtherAgents::LogPlayback,
            metric_scope: MetricScope::Ego,
            record_steps: false,
        }
    }
}

/// Logged travel (m, from the current step to the end) under which a
/// non-ego object counts as parked and keeps its logged (still) states
/// under reactive traffic.
pub const PARKED_TRAVEL_M: f64 = 0.5;

/// Reactive (IDM) state of the non-ego objects.
struct Reactive {
    params: IdmParams,
    /// Path and arc position of each reactive object; None = log playback.
    paths: Vec<Option<ArcPolyline>>,
    s: Vec<f64>,
    v: Vec<f64>,
}

#[derive(Default)]
struct Accum {
    div_sum: f64,
    div_n: u32,
    last_div: Option<f64>,
    collision: bool,
    at_fault: bool,
    first_collision: Option<u32>,
    offroad: bool,
    max_off: f64,
    infeasible: bool,
    replaced: u32,
    clipped: u32,
    progress: f64,
    /// Route metrics: any step wrong-way / off-route (None until a step
    /// has a value), progression at the last step.
    wrongway: Option<bool>,
    off_route: Option<bool>,
    progression: Option<f64>,
    /// Objects the ego has touched so far (fault is judged at first contact).
    contacted: Vec<usize>,
    steps: u32,
}

/// One closed-loop episode.
pub struct Simulation<'a> {
    scene: &'a Scene,
    geo: &'a SceneGeometry,
    cfg: SimConfig,
    step: usize,
    traj: Trajectories,
    boxes: Vec<OrientedBox>,
    valid: Vec<bool>,
    reactive: Option<Reactive>,
    acc: Accum,
    records: Vec<StepRecord>,
    object_counts: ObjectStepCounts,
    scratch: AllObjectScratch,
}

impl<'a> Simulation<'a> {
    pub fn new(scene: &'a Scene, geo: &'a SceneGeometry, cfg: SimConfig) -> Self {
        let mut traj = scene.log.clone();
        let t0 = scene.current_index;
        // The ego's future is what the episode produces: hide the log's.
        for t in t0 + 1..traj.num_steps {
            let k = traj.idx(scene.sdc, t);
            traj.valid[k] = false;
        }
        let n = scene.num_objects();
        let mut sim = Self {
            scene,
            geo,
            cfg: SimConfig {
                action_repeat: cfg.action_repeat.max(1),
                ..cfg
            },
            step: t0,
            traj,
            boxes: Vec::with_capacity(n),
            valid: Vec::with_capacity(n),
            reactive: None,
            acc: Accum::default(),
            records: Vec::new(),
            object_counts: ObjectStepCounts::default(),
            scratch: AllObjectScratch::default(),
        };
        if let OtherAgents::Idm(params) = cfg.other_agents {
            sim.reactive = Some(sim.init_reactive(params));
        }
        sim
    }

    fn init_reactive(&mut self, params: IdmParams) -> Reactive {
        let scene = self.scene;
        let t0 = scene.current_index;
        let n = scene.num_objects();
        self.load_boxes(t0);
        let mut paths = Vec::with_capacity(n);
        let mut s = vec![0.0; n];
        let mut v = vec![0.0; n];
        for i in 0..n {
            // Objects already overlapping at the start (e.g. articulated
            // vehicles) stay on log playback, as in Waymax.
            let overlapping = self.valid[i] && first_overlap(&self.boxes[i], &self.boxes, &self.valid, i).is_some();
            if i == scene.sdc || !self.valid[i] || overlapping {
                paths.push(None);
                continue;
            }
            let log = &scene.log;
            let mut pts: Vec<[f64; 2]> = (t0..log.num_steps)
                .filter(|&t| log.is_valid(i, t))
                .map(|t| [log.x[log.idx(i, t)], log.y[log.idx(i, t)]])
                .collect();
            // Extend along the last heading so an object may drive past its log.
            // A parked object (one whose log never moves) stays on log
            // playback: it has no path to drive along, and IDM would
            // otherwise take a stalled car away at its desired speed.
            let travel = pts
                .windows(2)
                .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                .sum::<f64>();
            if travel < PARKED_TRAVEL_M {
                paths.push(None);
                continue;
            }
            let last = log.state(i, (t0..log.num_steps).rev().find(|&t| log.is_valid(i, t)).unwrap_or(t0));
            let (sy, cy) = last.yaw.sin_cos();
            pts.push([last.x + 200.0 * cy, last.y + 200.0 * sy]);
            let path = ArcPolyline::new(&pts);
            if path.is_empty() {
                paths.push(None);
                continue;
            }
            let st = log.state(i, t0);
            s[i] = path.project([st.x, st.y]).map_or(0.0, |p| p.s);
            v[i] = st.speed();
            paths.push(Some(path));
        }
        Reactive { params, paths, s, v }
    }

    /// Current scene step index.
    pub fn step(&self) -> usize {
        self.step
    }

    pub fn done(&self) -> bool {
        self.step + 1 >= self.scene.num_steps()
    }

    pub fn observation(&self) -> Observation<'_> {
        Observation {
            scene: self.scene,
            geometry: self.geo,
            sim: &self.traj,
            step: self.step,
            action_repeat: self.cfg.action_repeat,
        }
    }

    /// Executes one decision: `action_repeat` steps, or fewer at the end.
    pub fn apply(&mut self, action: &Action) {
        let repeat = self.cfg.action_repeat.min(self.scene.num_steps() - 1 - self.step);
        match action {
            Action::Bicycle(a) => {
                let (a, flags) = a.sanitize();
                self.acc.replaced += flags.replaced as u32;
                for _ in 0..repeat {
                    self.acc.clipped += flags.clipped as u32;
                    self.substep(a);
                }
            }
            Action::Trajectory(wps) => {
                let usable = wps.len().min(repeat);
                if wps[..usable]
                    .iter()
                    .any(|w| !(w[0].is_finite() && w[1].is_finite() && w[2].is_finite()))
                    || wps.is_empty()
                {
                    self.acc.replaced += 1;
                    for _ in 0..repeat {
                        self.substep(BicycleAction::default());
                    }
                    return;
                }
                // Waypoints are in the ego frame at decision time.
                let e = self.traj.state(self.scene.sdc, self.step);
                let (sy, cy) = e.yaw.sin_cos();
                for k in 0..repeat {
                    let a = match wps.get(k) {
                        Some(w) => {
                            let target = [e.x + cy * w[0] - sy * w[1], e.y + sy * w[0] + cy * w[1], e.yaw + w[2]];
                            let now = self.traj.state(self.scene.sdc, self.step);
                            track_waypoint(&now, target, DT)
                        }
                        None => BicycleAction::default(),
                    };
                    self.substep(a);
                }
            }
        }
    }

    fn load_boxes(&mut self, t: usize) {
        self.boxes.clear();
        self.valid.clear();
        for (i, o) in self.scene.objects.iter().enumerate() {
            let k = self.traj.idx(i, t);
            self.boxes.push(OrientedBox::new(
                self.traj.x[k],
                self.traj.y[k],
                o.length,
                o.width,
                self.traj.yaw[k],
            ));
            self.valid.push(self.traj.valid[k]);
        }
    }

    fn move_reactive(&mut self, t: usize) {
        let Some(r) = self.reactive.as_mut() else { return };
        let scene = self.scene;
        let n = scene.num_objects();
        let t1 = t + 1;
        let mut updates: Vec<(usize, ObjectState)> = Vec::new();
        for i in 0..n {
            let Some(path) = r.paths[i].as_ref() else { continue };
            let leader = heading_frame_leader(scene, &self.traj, i, t);
            let v = r.v[i];
            let a = idm_accel(&r.params, v, leader).clamp(-crate::dynamics::MAX_ACCEL, crate::dynamics::MAX_ACCEL);
            let v1 = (v + a * DT).max(0.0);
            r.s[i] += 0.5 * (v + v1) * DT;
            r.v[i] = v1;
            let (p, h) = path.at(r.s[i]);
            updates.push((i, ObjectState::along(p[0], p[1], h, v1)));
        }
        for (i, st) in updates {
            let valid = scene.log.is_valid(i, t1);
            self.traj.set(i, t1, st);
            let k = self.traj.idx(i, t1);
            self.traj.valid[k] = valid;
        }
    }

    fn substep(&mut self, action: BicycleAction) {
        let scene = self.scene;
        let ego = scene.sdc;
        let t = self.step;
        let t1 = t + 1;
        let prev = self.traj.state(ego, t);
        let next = bicycle_step(&prev, action, DT);
        self.move_reactive(t);
        self.traj.set(ego, t1, next);
        self.step = t1;
        self.acc.steps += 1;

        // Metrics at the new step.
        self.load_boxes(t1);
        let ego_box = self.boxes[ego];
        let log = &scene.log;
        let log_valid = log.is_valid(ego, t1);
        let divergence = log_valid.then(|| {
            let k = log.idx(ego, t1);
            (next.x - log.x[k]).hypot(next.y - log.y[k])
        });
        if let Some(d) = divergence {
            self.acc.div_sum += d;
            self.acc.div_n += 1;
            self.acc.last_div = Some(d);
        }
        let hit = first_overlap(&ego_box, &self.boxes, &self.valid, ego);
        if hit.is_some() {
            if !self.acc.collision {
                self.acc.first_collision = Some(self.acc.steps);
            }
            self.acc.collision = true;
            // Fault is judged when the ego first touches each object: a log
            // car that rear-ends the ego keeps driving through it afterwards.
            for j in 0..scene.num_objects() {
                if j == ego || !self.valid[j] || self.acc.contacted.contains(&j) {
                    continue;
                }
                if crate::geometry::boxes_overlap(&ego_box, &self.boxes[j]) {
                    self.acc.contacted.push(j);
                    let other_speed = self.traj.state(j, t1).speed();
                    self.acc.at_fault |= ego_at_fault(&ego_box, &self.boxes[j], other_speed);
                }
            }
        }
        let edge_distance = max_corner_edge_distance(&self.geo.edges, &ego_box);
        let offroad = edge_distance.is_some_and(|d| d > 0.0);
        if offroad {
            self.acc.offroad = true;
            self.acc.max_off = self.acc.max_off.max(edge_distance.unwrap_or(0.0));
        }
        let infeasible = is_kinematically_infeasible(&prev, &next, DT);
        self.acc.infeasible |= infeasible;
        let progress = self
            .geo
            .route
            .project([next.x, next.y])
            .map_or(0.0, |p| p.s - self.geo.log_start_s);
        self.acc.progress = progress;
        let route = self.geo.paths.step([next.x, next.y]);
        if let Some(d) = route.wrongway {
            self.acc.wrongway = Some(self.acc.wrongway.unwrap_or(false) || d > 0.0);
        }
        if let Some(d) = route.off_route {
            self.acc.off_route = Some(self.acc.off_route.unwrap_or(false) || d > 0.0);
        }
        self.acc.progression = route.progression;

        if self.cfg.metric_scope == MetricScope::AllObjects {
            let mut c = all_object_step(&self.geo.edges, &self.boxes, &self.valid, &mut self.scratch);
            for i in 0..scene.num_objects() {
                if self.traj.is_valid(i, t) && self.traj.is_valid(i, t1) {
                    let (a, b) = (self.traj.state(i, t), self.traj.state(i, t1));
                    c.infeasible += is_kinematically_infeasible(&a, &b, DT) as u32;
                }
            }
            self.object_counts.valid += c.valid;
            self.object_counts.overlapping += c.overlapping;
            self.object_counts.offroad += c.offroad;
            self.object_counts.infeasible += c.infeasible;
        }
        if self.cfg.record_steps {
            self.records.push(StepRecord {
                step: t1 as u32,
                x: next.x,
                y: next.y,
                yaw: next.yaw,
                vx: next.vx,
                vy: next.vy,
                accel: action.accel,
                curvature: action.curvature,
                log_valid,
                log_divergence: divergence,
                overlap: hit.is_some(),
                edge_distance,
                offroad,
                infeasible,
                progress,
                wrongway_distance: route.wrongway,
                off_route_distance: route.off_route,
                progression: route.progression,
            });
        }
    }

    /// Totals of the every-object metrics (MetricScope::AllObjects only).
    pub fn object_counts(&self) -> ObjectStepCounts {
        self.object_counts
    }

    /// The simulated trajectories so far.
    pub fn trajectories(&self) -> &Trajectories {
        &self.traj
    }

    /// The step records so far (empty unless `record_steps`); RL training
    /// reads the ones a decision added to get its reward and cost.
    pub fn records(&self) -> &[StepRecord] {
        &self.records
    }

    /// Episode metrics and (if recorded) the per-step records.
    pub fn finish(self) -> (EpisodeMetrics, Vec<StepRecord>) {
        const STUCK_MIN_LOG_MOTION: f64 = 5.0;
        const STUCK_PROGRESS_RATIO: f64 = 0.2;
        let a = &self.acc;
        let log_moves = self.geo.log_path_length >= STUCK_MIN_LOG_MOTION;
        let progress_ratio = (self.geo.log_progress.abs() > 1.0).then(|| a.progress / self.geo.log_progress);
        let stuck = log_moves.then(|| !a.collision && progress_ratio.is_some_and(|r| r < STUCK_PROGRESS_RATIO));
        let metrics = EpisodeMetrics {
            num_steps: a.steps,
            log_ade: (a.div_n > 0).then(|| a.div_sum / a.div_n as f64),
            log_fde: a.last_div,
            collision: a.collision,
            at_fault_collision: a.at_fault,
            first_collision_step: a.first_collision,
            offroad: a.offroad,
            max_offroad_distance: a.max_off,
            kinematic_infeasible: a.infeasible,
            progress: a.progress,
            log_progress: self.geo.log_progress,
            progress_ratio,
            stuck,
            sdc_wrongway: a.wrongway,
            sdc_off_route: a.off_route,
            sdc_progression: a.progression,
            replaced_actions: a.replaced,
            clipped_actions: a.clipped,
        };
        (metrics, self.records)
    }
}

/// The leader of reactive object `i` at step `t`: the nearest valid object
/// straight ahead in `i`'s heading frame (up to 80 m, laterally within
/// the two half-widths plus 0.3 m), its bumper gap and speed along that
/// heading. Reactive traffic follows its own path, so this looks along the
/// heading only; the ego's IDM agent asks another question
/// (`harness_agents::motion::path_leader`: along its route path, with
/// traffic lights).
fn heading_frame_leader(scene: &Scene, traj: &Trajectories, i: usize, t: usize) -> Option<Leader> {
    let me = traj.state(i, t);
    let (sy, cy) = me.yaw.sin_cos();
    let oi = &scene.objects[i];
    let mut leader: Option<Leader> = None;
    for j in 0..scene.num_objects() {
        if j == i || !traj.is_valid(j, t) {
            continue;
        }
        let other = traj.state(j, t);
        let (dx, dy) = (other.x - me.x, other.y - me.y);
        let long = dx * cy + dy * sy;
        let lat = -dx * sy + dy * cy;
        let oj = &scene.objects[j];
        if long <= 0.0 || long > 80.0 || lat.abs() > 0.5 * (oi.width + oj.width) + 0.3 {
            continue;
        }
        let gap = long - 0.5 * (oi.length + oj.length);
        let speed_along = other.vx * cy + other.vy * sy;
        if leader.is_none_or(|l| gap < l.gap) {
            leader = Some(Leader {
                gap,
                speed: speed_along,
            });
        }
    }
    leader
}
