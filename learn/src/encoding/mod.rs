//! Observation encoding shared by the learned agents (BC now, SAC and CIMRL
//! next): one decision point of one "ego" turned into fixed-size f32 arrays
//! in the ego frame (x forward, y left, origin at the ego's centre at the
//! decision step). It owns the choice of what a learned policy sees: the
//! ego's own history, the nearest objects with their history, size and
//! type, map polylines near the ego cut into fixed-length chunks and
//! resampled (VectorNet style), the route ahead and the speed limit, with
//! masks for whatever is missing. Any object of a scene can be the ego
//! (`EgoView`), so every logged vehicle is a training example; at
//! inference `EgoView::from_observation` centres on the SDC and reads only
//! the simulated past (`Observation::sim` up to `step`). No burn types
//! appear here: the arrays are plain `Vec<f32>`, row-major.
//!
//! Invariances by construction: everything is expressed relative to the
//! ego's pose, so a rigid transform of the whole scene leaves the encoding
//! unchanged (up to rounding); objects and map chunks are ordered by
//! distance (quantized to 1 mm) and then by id, never by their index in
//! the scene, so shuffling the scene's object order changes nothing.
//!
//! # Shapes
//! With `H = history`, `K = max_agents`, `L = max_polylines`,
//! `P = points_per_polyline`, `R = route_points`:
//! - `ego`: `(EGO_DIM,)` = `H * 7` (x, y, cos yaw, sin yaw, vx, vy, valid
//!   per history step, oldest first) + 2 (length, width) + 2 (speed limit,
//!   has speed limit) + `R * 3` (x, y, valid of the route ahead).
//! - `agents`: `(K, AGENT_DIM)` with `AGENT_DIM = H * 7 + 2 + 4` (history as
//!   for the ego, length, width, one-hot type vehicle/pedestrian/cyclist/
//!   other); `agent_mask`: `(K,)`, 1 for a real object, rows of padding 0.
//! - `map`: `(L, MAP_DIM)` with `MAP_DIM = P * 4 + 5 + 4 + 1` (x, y, dir
//!   cos, dir sin per point; one-hot class lane/road line/road edge/
//!   crosswalk/other; signal none-or-unknown/stop/caution/go; speed
//!   limit); `map_mask`: `(L,)`.
//! - `cv`: `(2,)` the ego's current velocity in its own frame, m/s (the
//!   constant-velocity prior of the BC decoder).
//!
//! Scales: positions / 20 m (history), / 30 m (map, route); speeds / 10
//! m/s; sizes / 5 m and / 2 m; speed limits / 30 m/s.
//!
//! # Files
//! This file keeps the public API and the encoder itself. The parts that
//! only make it fast or answer a narrower question live beside it:
//! `map_index` (per-map chunking, bounding boxes and the thread-local cache
//! of indexes), `speed_limit` (the ego lane's speed limit, also used by RL's
//! route features) and, in tests only, `reference` (the slow encoder the
//! fast one is proven bit-identical against).

use harness_core::geometry::wrap_angle;
use harness_core::roadgraph::ArcPolyline;
use harness_core::{MapFeatureKind, ObjectType, Observation, Scene, SignalState, Trajectories};
use serde::{Deserialize, Serialize};

mod map_index;
#[cfg(test)]
mod reference;
mod speed_limit;

pub use map_index::with_pinned_maps;
use map_index::{MapIndex, cached_index, chunk_distance};
pub use speed_limit::ego_lane_speed_limit;
use speed_limit::lane_speed_limit;

/// Features per history step (x, y, cos, sin, vx, vy, valid).
pub const STEP_DIM: usize = 7;
/// Features per map point (x, y, dir cos, dir sin).
pub const POINT_DIM: usize = 4;
/// Map chunk classes, signal states, speed limit.
pub const MAP_EXTRA: usize = 5 + 4 + 1;

const POS_SCALE: f64 = 20.0;
const MAP_SCALE: f64 = 30.0;
const SPEED_SCALE: f64 = 10.0;
const LIMIT_SCALE: f64 = 30.0;

/// What the encoder keeps (part of every checkpoint key).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderConfig {
    /// History steps including the current one (WOMD: 11).
    pub history: usize,
    /// Nearest objects kept.
    pub max_agents: usize,
    /// Objects farther than this are left out, m.
    pub agent_radius: f64,
    /// Map chunks kept (nearest first).
    pub max_polylines: usize,
    /// Points per map chunk.
    pub points_per_polyline: usize,
    /// Map chunks whose nearest point is farther are left out, m.
    pub map_radius: f64,
    /// Arc length of one map chunk, m.
    pub chunk_length: f64,
    /// Route points ahead of the ego.
    pub route_points: usize,
    /// Spacing of the route points, m.
    pub route_spacing: f64,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self {
            history: 11,
            max_agents: 16,
            agent_radius: 80.0,
            max_polylines: 64,
            points_per_polyline: 8,
            map_radius: 60.0,
            chunk_length: 15.0,
            route_points: 16,
            route_spacing: 4.0,
        }
    }
}

impl EncoderConfig {
    pub fn ego_dim(&self) -> usize {
        self.history * STEP_DIM + 4 + self.route_points * 3
    }

    pub fn agent_dim(&self) -> usize {
        self.history * STEP_DIM + 6
    }

    pub fn map_dim(&self) -> usize {
        self.points_per_polyline * POINT_DIM + MAP_EXTRA
    }

    pub fn validate(&self) -> Result<(), crate::error::ConfigError> {
        use crate::error::ConfigError::Rule;
        if self.history == 0 || self.history > 100 {
            return Err(Rule("encoder.history must be in 1..=100"));
        }
        if self.max_agents == 0 || self.max_polylines == 0 || self.points_per_polyline < 2 || self.route_points == 0 {
            return Err(Rule("encoder sizes must be positive (points_per_polyline >= 2)"));
        }
        let positive = [
            self.agent_radius,
            self.map_radius,
            self.chunk_length,
            self.route_spacing,
        ];
        if positive.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(Rule(
                "encoder radii, chunk_length and route_spacing must be finite and > 0",
            ));
        }
        Ok(())
    }
}

/// One encoded decision (see the module's `# Shapes`).
#[derive(Clone, Debug, PartialEq)]
pub struct Encoded {
    pub ego: Vec<f32>,
    pub agents: Vec<f32>,
    pub agent_mask: Vec<f32>,
    pub map: Vec<f32>,
    pub map_mask: Vec<f32>,
    pub cv: [f32; 2],
}

impl Encoded {
    /// Every array, concatenated (for comparisons and hashing).
    pub fn flat(&self) -> Vec<f32> {
        let mut v = Vec::new();
        for part in [&self.ego, &self.agents, &self.agent_mask, &self.map, &self.map_mask] {
            v.extend_from_slice(part);
        }
        v.extend_from_slice(&self.cv);
        v
    }
}

/// The decision point of one object seen as the ego.
#[derive(Clone, Copy)]
pub struct EgoView<'a> {
    pub scene: &'a Scene,
    /// States of every object, valid up to and including `step` (the log
    /// for training examples, the simulation at inference).
    pub traj: &'a Trajectories,
    pub step: usize,
    /// Index of the object at the centre.
    pub ego: usize,
    /// The ego's route (for training egos: their own logged path).
    pub route: &'a ArcPolyline,
}

impl<'a> EgoView<'a> {
    /// The SDC of an observation, reading only the simulated past.
    pub fn from_observation(obs: &Observation<'a>) -> Self {
        Self {
            scene: obs.scene,
            traj: obs.sim,
            step: obs.step,
            ego: obs.scene.sdc,
            route: &obs.geometry.route,
        }
    }
}

/// The route of a non-SDC training ego: its own logged path from the
/// scene's current index on (as the SDC's route is its logged path).
pub fn logged_route(scene: &Scene, object: usize) -> ArcPolyline {
    let log = &scene.log;
    let pts: Vec<[f64; 2]> = (scene.current_index..log.num_steps)
        .filter(|&t| log.is_valid(object, t))
        .map(|t| {
            let k = log.idx(object, t);
            [log.x[k], log.y[k]]
        })
        .collect();
    ArcPolyline::new(&pts)
}

/// A rigid transform into the ego frame.
#[derive(Clone, Copy)]
struct Frame {
    x: f64,
    y: f64,
    yaw: f64,
    c: f64,
    s: f64,
}

impl Frame {
    fn point(&self, p: [f64; 2]) -> [f64; 2] {
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        [self.c * dx + self.s * dy, -self.s * dx + self.c * dy]
    }

    fn vector(&self, v: [f64; 2]) -> [f64; 2] {
        [self.c * v[0] + self.s * v[1], -self.s * v[0] + self.c * v[1]]
    }
}

fn f(v: f64) -> f32 {
    if v.is_finite() { v as f32 } else { 0.0 }
}

/// Distance quantized to 1 mm for ordering (rigid transforms move
/// distances by rounding only, so the order stays put).
fn dist_key(d: f64) -> i64 {
    if d.is_finite() {
        (d * 1000.0).round() as i64
    } else {
        i64::MAX
    }
}

fn push_history(out: &mut Vec<f32>, view: &EgoView<'_>, frame: &Frame, object: usize, history: usize) {
    for h in 0..history {
        let back = history - 1 - h;
        let t = view.step.checked_sub(back);
        match t.filter(|&t| view.traj.is_valid(object, t)) {
            Some(t) => {
                let st = view.traj.state(object, t);
                let p = frame.point([st.x, st.y]);
                let v = frame.vector([st.vx, st.vy]);
                let yaw = wrap_angle(st.yaw - frame.yaw);
                out.extend_from_slice(&[
                    f(p[0] / POS_SCALE),
                    f(p[1] / POS_SCALE),
                    f(yaw.cos()),
                    f(yaw.sin()),
                    f(v[0] / SPEED_SCALE),
                    f(v[1] / SPEED_SCALE),
                    1.0,
                ]);
            }
            None => out.extend_from_slice(&[0.0; STEP_DIM]),
        }
    }
}

fn type_one_hot(kind: ObjectType) -> [f32; 4] {
    match kind {
        ObjectType::Vehicle => [1.0, 0.0, 0.0, 0.0],
        ObjectType::Pedestrian => [0.0, 1.0, 0.0, 0.0],
        ObjectType::Cyclist => [0.0, 0.0, 1.0, 0.0],
        ObjectType::Other => [0.0, 0.0, 0.0, 1.0],
    }
}

fn map_class(kind: MapFeatureKind) -> usize {
    use MapFeatureKind::*;
    match kind {
        LaneFreeway | LaneSurfaceStreet | LaneBikeLane => 0,
        RoadLineBrokenSingleWhite
        | RoadLineSolidSingleWhite
        | RoadLineSolidDoubleWhite
        | RoadLineBrokenSingleYellow
        | RoadLineBrokenDoubleYellow
        | RoadLineSolidSingleYellow
        | RoadLineSolidDoubleYellow
        | RoadLinePassingDoubleYellow => 1,
        RoadEdgeBoundary | RoadEdgeMedian => 2,
        Crosswalk => 3,
        StopSign | SpeedBump | Driveway | Unknown => 4,
    }
}

/// The `max_polylines` nearest chunks within `map_radius`, encoded, nearest
/// first (ties by class, polyline id, chunk number, then map order).
fn map_chunks(cfg: &EncoderConfig, view: &EgoView<'_>, frame: &Frame, index: &MapIndex, map: &mut Vec<f32>) -> usize {
    let p = cfg.points_per_polyline;
    let reach = cfg.map_radius + index.tolerance(frame.x, frame.y);
    let mut near: Vec<((i64, usize, i64, usize), usize)> = Vec::new();
    for (range, bbox) in &index.polys {
        // Rejection tests first: the polyline's box, then each chunk's
        // circle (|e - q| >= |e - c| - r for every point q of the chunk).
        if !bbox.is_some_and(|b| b.within(frame.x, frame.y, reach)) {
            continue;
        }
        for k in range.clone() {
            let ch = &index.chunks[k];
            let (dx, dy) = (ch.centre[0] - frame.x, ch.centre[1] - frame.y);
            if dx * dx + dy * dy > (reach + ch.radius) * (reach + ch.radius) {
                continue;
            }
            let Some(d) = chunk_distance(&index.points[k * p..(k + 1) * p], frame.x, frame.y, reach) else {
                continue;
            };
            if !(d <= cfg.map_radius) {
                continue;
            }
            let poly = &view.scene.map[ch.poly];
            near.push(((dist_key(d), map_class(poly.kind), poly.id, ch.ci), k));
        }
    }
    // Stable, like the reference: equal keys keep map order.
    near.sort_by(|a, b| a.0.cmp(&b.0));
    near.truncate(cfg.max_polylines);
    for &(_, k) in &near {
        let ch = &index.chunks[k];
        let poly = &view.scene.map[ch.poly];
        let class = map_class(poly.kind);
        let signal = if poly.kind.is_lane() {
            view.scene
                .traffic_lights
                .iter()
                .find(|l| l.lane_id == poly.id)
                .and_then(|l| l.states.get(view.step).copied())
        } else {
            None
        };
        let signal_idx = match signal {
            Some(SignalState::Stop) => 1,
            Some(SignalState::Caution) => 2,
            Some(SignalState::Go) => 3,
            _ => 0,
        };
        let limit = poly.speed_limit.filter(|l| l.is_finite()).unwrap_or(0.0);
        for (q, dir) in &index.points[k * p..(k + 1) * p] {
            let lp = frame.point(*q);
            let ld = frame.vector(*dir);
            map.extend_from_slice(&[f(lp[0] / MAP_SCALE), f(lp[1] / MAP_SCALE), f(ld[0]), f(ld[1])]);
        }
        let mut one_hot = [0.0f32; 5];
        one_hot[class] = 1.0;
        map.extend_from_slice(&one_hot);
        let mut sig = [0.0f32; 4];
        sig[signal_idx] = 1.0;
        map.extend_from_slice(&sig);
        map.push(f(limit / LIMIT_SCALE));
    }
    near.len()
}

/// Encodes one decision point (see `# Shapes`). Never fails: missing or
/// non-finite values become zeros with their mask at 0. The map's
/// `MapIndex` comes from a small per-thread cache (built on first use).
pub fn encode(cfg: &EncoderConfig, view: &EgoView<'_>) -> Encoded {
    let index = cached_index(cfg, &view.scene.map);
    encode_with(cfg, view, &index)
}

/// `encode` with the index of the scene's map (`MapIndex::new(cfg,
/// &view.scene.map)`, from the cache).
fn encode_with(cfg: &EncoderConfig, view: &EgoView<'_>, index: &MapIndex) -> Encoded {
    let scene = view.scene;
    let me = view.traj.state(view.ego, view.step);
    let (s, c) = if me.yaw.is_finite() {
        me.yaw.sin_cos()
    } else {
        (0.0, 1.0)
    };
    let frame = Frame {
        x: if me.x.is_finite() { me.x } else { 0.0 },
        y: if me.y.is_finite() { me.y } else { 0.0 },
        yaw: if me.yaw.is_finite() { me.yaw } else { 0.0 },
        c,
        s,
    };
    let info = &scene.objects[view.ego];

    // Ego: history, size, speed limit, route ahead.
    let mut ego = Vec::with_capacity(cfg.ego_dim());
    push_history(&mut ego, view, &frame, view.ego, cfg.history);
    ego.push(f(info.length / 5.0));
    ego.push(f(info.width / 2.0));
    let lanes = (index.lane_boxes.as_slice(), index.tolerance(frame.x, frame.y));
    match lane_speed_limit(&scene.map, Some(lanes), frame.x, frame.y, frame.yaw) {
        Some(l) => ego.extend_from_slice(&[f(l / LIMIT_SCALE), 1.0]),
        None => ego.extend_from_slice(&[0.0, 0.0]),
    }
    let route = view.route;
    let s0 = route.project([frame.x, frame.y]).map(|p| p.s.max(0.0));
    for k in 1..=cfg.route_points {
        let s = s0.map(|s0| s0 + k as f64 * cfg.route_spacing);
        match s.filter(|s| *s <= route.length()) {
            Some(s) => {
                let q = route.point_at(s);
                let lp = frame.point(q);
                ego.extend_from_slice(&[f(lp[0] / MAP_SCALE), f(lp[1] / MAP_SCALE), 1.0]);
            }
            None => ego.extend_from_slice(&[0.0, 0.0, 0.0]),
        }
    }

    // Agents: the nearest valid objects.
    let mut near: Vec<(i64, i64, usize)> = (0..scene.num_objects())
        .filter(|&j| j != view.ego && view.traj.is_valid(j, view.step))
        .filter_map(|j| {
            let st = view.traj.state(j, view.step);
            let d = (st.x - frame.x).hypot(st.y - frame.y);
            (d <= cfg.agent_radius).then(|| (dist_key(d), scene.objects[j].id, j))
        })
        .collect();
    near.sort();
    near.truncate(cfg.max_agents);
    let mut agents = Vec::with_capacity(cfg.max_agents * cfg.agent_dim());
    let mut agent_mask = vec![0.0f32; cfg.max_agents];
    for (slot, &(_, _, j)) in near.iter().enumerate() {
        push_history(&mut agents, view, &frame, j, cfg.history);
        let o = &scene.objects[j];
        agents.push(f(o.length / 5.0));
        agents.push(f(o.width / 2.0));
        agents.extend_from_slice(&type_one_hot(o.kind));
        agent_mask[slot] = 1.0;
    }
    agents.resize(cfg.max_agents * cfg.agent_dim(), 0.0);

    // Map chunks.
    let mut map = Vec::with_capacity(cfg.max_polylines * cfg.map_dim());
    let kept = map_chunks(cfg, view, &frame, index, &mut map);
    let mut map_mask = vec![0.0f32; cfg.max_polylines];
    map_mask[..kept].fill(1.0);
    map.resize(cfg.max_polylines * cfg.map_dim(), 0.0);

    let v = frame.vector([me.vx, me.vy]);
    Encoded {
        ego,
        agents,
        agent_mask,
        map,
        map_mask,
        cv: [f(v[0]), f(v[1])],
    }
}

/// Encodes the SDC of an observation.
pub fn encode_observation(cfg: &EncoderConfig, obs: &Observation<'_>) -> Encoded {
    encode(cfg, &EgoView::from_observation(obs))
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::reference::encode_reference;
    use harness_core::SceneGeometry;
    use harness_scenarios::{ProceduralParams, generate_scene};

    fn scene(index: u64) -> Scene {
        generate_scene(&ProceduralParams::default(), 11, index)
    }

    fn enc(cfg: &EncoderConfig, scene: &Scene) -> Encoded {
        let geo = SceneGeometry::new(scene);
        let view = EgoView {
            scene,
            traj: &scene.log,
            step: scene.current_index,
            ego: scene.sdc,
            route: &geo.route,
        };
        encode(cfg, &view)
    }

    fn bits(e: &Encoded) -> Vec<u32> {
        e.flat().iter().map(|v| v.to_bits()).collect()
    }

    /// Every vehicle of `s` as the ego at every `stride`-th valid step:
    /// the fast encoder against the reference, bit for bit. Returns the
    /// decisions compared.
    fn compare_with_reference(cfg: &EncoderConfig, s: &Scene, stride: usize) -> usize {
        let geo = SceneGeometry::new(s);
        let mut n = 0;
        for ego in 0..s.num_objects() {
            let own = logged_route(s, ego);
            let route = if ego == s.sdc { &geo.route } else { &own };
            for step in (0..s.log.num_steps).step_by(stride) {
                if !s.log.is_valid(ego, step) {
                    continue;
                }
                let view = EgoView {
                    scene: s,
                    traj: &s.log,
                    step,
                    ego,
                    route,
                };
                let (fast, slow) = (encode(cfg, &view), encode_reference(cfg, &view));
                assert_eq!(bits(&fast), bits(&slow), "{}: ego {ego} step {step}", s.id);
                n += 1;
            }
        }
        n
    }

    #[test]
    fn fast_encoding_is_bit_identical_to_the_reference() {
        let cfg = EncoderConfig::default();
        let mut n = 0;
        for i in 0..6 {
            let s = scene(i);
            n += compare_with_reference(&cfg, &s, 9);
            // Far from the origin (the cache must not serve the untransformed
            // map: same id, other coordinates).
            n += compare_with_reference(&cfg, &transformed(&s, 1.3, 2.0e5, -7.0e4), 23);
        }
        // Small radii and short chunks: many ties and rejections.
        let tight = EncoderConfig {
            max_polylines: 5,
            map_radius: 12.0,
            chunk_length: 4.0,
            points_per_polyline: 3,
            ..EncoderConfig::default()
        };
        n += compare_with_reference(&tight, &scene(7), 11);
        // Non-finite map points.
        let mut broken = scene(8);
        broken.map[0].points[1] = [f64::NAN, 3.0];
        if let Some(p) = broken.map.get_mut(1).and_then(|p| p.points.last_mut()) {
            *p = [f64::INFINITY, 0.0];
        }
        n += compare_with_reference(&cfg, &broken, 17);
        assert!(n >= 300, "only {n} decisions compared");
        // Real NGSIM maps (lanelet-derived, 0.5 m road edges) when present.
        let root = std::env::var_os("HARNESS_DATA_ROOT")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"));
        let ngsim = root.join("commonroad");
        if !ngsim.is_dir() {
            eprintln!("notice: {} is absent: NGSIM encodings not compared", ngsim.display());
            return;
        }
        let params = serde_json::json!({"format": "commonroad", "data_root": ngsim, "limit": 400});
        let ctx = harness_scenarios::SourceContext::default();
        let source = harness_scenarios::build_source("log_replay", None, &params, &ctx).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        let mut real = 0;
        for i in 0..source.len() {
            let s = source.scene(i).unwrap();
            if seen.insert(s.source.clone()) && seen.len() <= 3 {
                real += compare_with_reference(&cfg, &s, 37);
            }
        }
        assert!(real > 50, "{real} NGSIM decisions");
    }

    /// Timing, not a check: `cargo test --release -p harness-learn --lib
    /// encoding_speed -- --ignored --nocapture` prints the reference and
    /// the fast encoder's time per decision on the SDCs of 64 procedural
    /// scenes at their current index (as `examples/bc_latency.rs` does).
    #[test]
    #[ignore]
    fn encoding_speed() {
        let cfg = EncoderConfig::default();
        let scenes: Vec<Scene> = (0..64)
            .map(|i| generate_scene(&ProceduralParams::default(), 99, i))
            .collect();
        let geos: Vec<SceneGeometry> = scenes.iter().map(SceneGeometry::new).collect();
        let views: Vec<EgoView> = scenes
            .iter()
            .zip(&geos)
            .map(|(s, g)| EgoView {
                scene: s,
                traj: &s.log,
                step: s.current_index,
                ego: s.sdc,
                route: &g.route,
            })
            .collect();
        for (name, run) in [
            (
                "reference",
                &(|v: &EgoView| encode_reference(&cfg, v)) as &dyn Fn(&EgoView) -> Encoded,
            ),
            ("fast", &|v: &EgoView| encode(&cfg, v)),
        ] {
            for batch in [1usize, 64] {
                let reps = 512 / batch;
                let t = std::time::Instant::now();
                for r in 0..reps {
                    let start = (r * batch) % (64 - batch + 1);
                    for v in &views[start..start + batch] {
                        std::hint::black_box(run(v));
                    }
                }
                let us = t.elapsed().as_secs_f64() * 1e6 / (reps * batch) as f64;
                eprintln!("{name:>9} encoding, batch {batch:>2}: {us:.1} us per decision");
            }
        }
    }

    #[test]
    fn shapes_and_masks() {
        let cfg = EncoderConfig::default();
        for i in 0..4 {
            let s = scene(i);
            let e = enc(&cfg, &s);
            assert_eq!(e.ego.len(), cfg.ego_dim());
            assert_eq!(e.agents.len(), cfg.max_agents * cfg.agent_dim());
            assert_eq!(e.agent_mask.len(), cfg.max_agents);
            assert_eq!(e.map.len(), cfg.max_polylines * cfg.map_dim());
            assert_eq!(e.map_mask.len(), cfg.max_polylines);
            assert!(e.flat().iter().all(|v| v.is_finite()));
            // The current step of the ego is valid, at the origin, heading 0.
            let cur = (cfg.history - 1) * STEP_DIM;
            assert_eq!(&e.ego[cur..cur + 4], &[0.0, 0.0, 1.0, 0.0]);
            assert_eq!(e.ego[cur + 6], 1.0);
            // Masks are a prefix of ones; padded rows are all zero.
            for (mask, rows, dim) in [
                (&e.agent_mask, &e.agents, cfg.agent_dim()),
                (&e.map_mask, &e.map, cfg.map_dim()),
            ] {
                let n = mask.iter().filter(|m| **m == 1.0).count();
                assert!(mask[..n].iter().all(|m| *m == 1.0) && mask[n..].iter().all(|m| *m == 0.0));
                assert!(rows[n * dim..].iter().all(|v| *v == 0.0));
            }
            assert!(e.map_mask[0] == 1.0, "procedural scenes have a map near the ego");
            let valid_objects = (0..s.num_objects())
                .filter(|&j| j != s.sdc && s.log.is_valid(j, s.current_index))
                .count();
            let n_agents = e.agent_mask.iter().filter(|m| **m == 1.0).count();
            assert!(n_agents <= valid_objects.min(cfg.max_agents));
        }
    }

    #[test]
    fn history_before_the_log_is_masked() {
        let cfg = EncoderConfig::default();
        let s = scene(1);
        let geo = SceneGeometry::new(&s);
        let view = EgoView {
            scene: &s,
            traj: &s.log,
            step: 3,
            ego: s.sdc,
            route: &geo.route,
        };
        let e = encode(&cfg, &view);
        // Steps -7..=-1 do not exist: the first 7 history slots are invalid.
        for h in 0..cfg.history - 4 {
            assert_eq!(&e.ego[h * STEP_DIM..(h + 1) * STEP_DIM], &[0.0; STEP_DIM]);
        }
    }

    fn transformed(s: &Scene, angle: f64, tx: f64, ty: f64) -> Scene {
        let (sn, cs) = angle.sin_cos();
        let pt = |p: [f64; 2]| [cs * p[0] - sn * p[1] + tx, sn * p[0] + cs * p[1] + ty];
        let mut out = s.clone();
        let log = &mut out.log;
        for k in 0..log.x.len() {
            let p = pt([log.x[k], log.y[k]]);
            let v = [cs * log.vx[k] - sn * log.vy[k], sn * log.vx[k] + cs * log.vy[k]];
            (log.x[k], log.y[k]) = (p[0], p[1]);
            (log.vx[k], log.vy[k]) = (v[0], v[1]);
            log.yaw[k] = wrap_angle(log.yaw[k] + angle);
        }
        for poly in &mut out.map {
            for p in &mut poly.points {
                *p = pt(*p);
            }
        }
        for l in &mut out.traffic_lights {
            l.stop_point = pt(l.stop_point);
        }
        for p in &mut out.route {
            *p = pt(*p);
        }
        out
    }

    #[test]
    fn rigid_transform_leaves_the_encoding_unchanged() {
        let cfg = EncoderConfig::default();
        for i in 0..4 {
            let s = scene(i);
            let a = enc(&cfg, &s).flat();
            for (angle, tx, ty) in [(0.7, 120.0, -35.0), (-2.9, -400.0, 900.0)] {
                let b = enc(&cfg, &transformed(&s, angle, tx, ty)).flat();
                assert_eq!(a.len(), b.len());
                let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
                assert!(worst < 1e-4, "scene {i}: max difference {worst}");
            }
        }
    }

    #[test]
    fn object_order_does_not_matter() {
        let cfg = EncoderConfig::default();
        for i in 0..4 {
            let s = scene(i);
            let a = enc(&cfg, &s);
            // Reverse the object order (the SDC index moves with it).
            let n = s.num_objects();
            let perm: Vec<usize> = (0..n).rev().collect();
            let mut p = s.clone();
            p.objects = perm.iter().map(|&j| s.objects[j].clone()).collect();
            let mut log = Trajectories::new(n, s.log.num_steps);
            for (new, &old) in perm.iter().enumerate() {
                for t in 0..s.log.num_steps {
                    let (ko, kn) = (s.log.idx(old, t), log.idx(new, t));
                    log.x[kn] = s.log.x[ko];
                    log.y[kn] = s.log.y[ko];
                    log.yaw[kn] = s.log.yaw[ko];
                    log.vx[kn] = s.log.vx[ko];
                    log.vy[kn] = s.log.vy[ko];
                    log.valid[kn] = s.log.valid[ko];
                }
            }
            p.log = log;
            p.sdc = n - 1 - s.sdc;
            let b = enc(&cfg, &p);
            assert_eq!(a, b, "scene {i}");
        }
    }

    #[test]
    fn non_sdc_egos_encode_in_their_own_frame() {
        let cfg = EncoderConfig::default();
        let s = scene(2);
        let t = s.current_index;
        let other = (0..s.num_objects())
            .find(|&j| j != s.sdc && s.log.is_valid(j, t))
            .expect("a second object");
        let route = logged_route(&s, other);
        let e = encode(
            &cfg,
            &EgoView {
                scene: &s,
                traj: &s.log,
                step: t,
                ego: other,
                route: &route,
            },
        );
        let cur = (cfg.history - 1) * STEP_DIM;
        assert_eq!(&e.ego[cur..cur + 4], &[0.0, 0.0, 1.0, 0.0]);
        assert!(e.flat().iter().all(|v| v.is_finite()));
    }
}
