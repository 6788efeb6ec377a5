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

use harness_core::geometry::wrap_angle;
use harness_core::roadgraph::ArcPolyline;
use harness_core::scene::MapPolyline;
use harness_core::{MapFeatureKind, ObjectType, Observation, Scene, SignalState, Trajectories};
use serde::{Deserialize, Serialize};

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

    pub fn validate(&self) -> Result<(), String> {
        if self.history == 0 || self.history > 100 {
            return Err("encoder.history must be in 1..=100".into());
        }
        if self.max_agents == 0 || self.max_polylines == 0 || self.points_per_polyline < 2 || self.route_points == 0 {
            return Err("encoder sizes must be positive (points_per_polyline >= 2)".into());
        }
        let positive = [
            self.agent_radius,
            self.map_radius,
            self.chunk_length,
            self.route_spacing,
        ];
        if positive.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err("encoder radii, chunk_length and route_spacing must be finite and > 0".into());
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

/// The speed limit of the lane the ego is on: nearest lane centre within
/// 3 m whose direction is within 60 degrees of the ego's heading.
pub fn ego_lane_speed_limit(map: &[MapPolyline], x: f64, y: f64, yaw: f64) -> Option<f64> {
    lane_speed_limit(map, None, x, y, yaw)
}

/// Lanes closer than this can hold the ego (`ego_lane_speed_limit`), m.
const LANE_REACH: f64 = 3.0;
/// Slack of the conservative bounding-box and bounding-circle tests, m,
/// plus `RELATIVE_SLACK` times the coordinates' magnitude: far larger than
/// their rounding, so they never drop what the exact test keeps.
const SLACK: f64 = 1e-3;
const RELATIVE_SLACK: f64 = 1e-9;

/// `ego_lane_speed_limit`, skipping lanes whose bounding box (`boxes[i]` of
/// `map[i]`, when given) is farther than `LANE_REACH`: no segment of such a
/// lane can pass the exact test, so the result is the same.
fn lane_speed_limit(
    map: &[MapPolyline],
    boxes: Option<(&[Option<BBox>], f64)>,
    x: f64,
    y: f64,
    yaw: f64,
) -> Option<f64> {
    let mut best: Option<(f64, Option<f64>)> = None;
    for (i, lane) in map.iter().enumerate() {
        if !lane.kind.is_lane() {
            continue;
        }
        if let Some((boxes, tol)) = boxes {
            match boxes.get(i).copied().flatten() {
                Some(b) if b.within(x, y, LANE_REACH + tol) => {}
                // No finite point (every segment's distance is NaN) or too far.
                _ => continue,
            }
        }
        for w in lane.points.windows(2) {
            let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
            let len2 = d[0] * d[0] + d[1] * d[1];
            if !(len2 > 0.0) {
                continue;
            }
            let t = (((x - w[0][0]) * d[0] + (y - w[0][1]) * d[1]) / len2).clamp(0.0, 1.0);
            let dist = (x - w[0][0] - t * d[0]).hypot(y - w[0][1] - t * d[1]);
            // The heading test (an atan2) only for segments that can win.
            if dist < LANE_REACH
                && best.is_none_or(|(bd, _)| dist < bd)
                && wrap_angle(d[1].atan2(d[0]) - yaw).abs() < std::f64::consts::FRAC_PI_3
            {
                best = Some((dist, lane.speed_limit));
            }
        }
    }
    best.and_then(|(_, l)| l).filter(|l| l.is_finite() && *l > 0.0)
}

/// An axis-aligned box (min x, min y, max x, max y) of finite points.
#[derive(Clone, Copy, Debug)]
struct BBox([f64; 4]);

impl BBox {
    fn of(points: impl Iterator<Item = [f64; 2]>) -> Option<BBox> {
        let mut b: Option<[f64; 4]> = None;
        for p in points.filter(|p| p[0].is_finite() && p[1].is_finite()) {
            let v = b.get_or_insert([p[0], p[1], p[0], p[1]]);
            *v = [v[0].min(p[0]), v[1].min(p[1]), v[2].max(p[0]), v[3].max(p[1])];
        }
        b.map(BBox)
    }

    fn magnitude(&self) -> f64 {
        self.0.iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    /// Whether (x, y) is within `reach` of the box (squared distances: no
    /// square root in a rejection test).
    fn within(&self, x: f64, y: f64, reach: f64) -> bool {
        let [x0, y0, x1, y1] = self.0;
        let dx = (x0 - x).max(x - x1).max(0.0);
        let dy = (y0 - y).max(y - y1).max(0.0);
        dx * dx + dy * dy <= reach * reach
    }
}

/// One map chunk's place in a `MapIndex`.
struct ChunkGeom {
    /// Index of the polyline in the scene's map.
    poly: usize,
    /// Chunk number along its polyline.
    ci: usize,
    /// Bounding circle of the chunk's points.
    centre: [f64; 2],
    radius: f64,
}

/// What encoding needs from a scene's map that does not depend on the ego
/// or the step, computed once per map: every polyline cut into chunks of
/// `chunk_length` and resampled at `points_per_polyline` points (world
/// coordinates and unit directions), each chunk with a bounding circle and
/// each polyline with a bounding box (the search for the nearest chunks is
/// then a cheap rejection test for all but the few near the ego), and the
/// bounding box of every lane (the ego's speed limit). Resampling every
/// polyline at every decision was most of the encoding's cost.
struct MapIndex {
    chunk_length: f64,
    points_per_polyline: usize,
    /// `points_per_polyline` (point, direction) pairs per chunk, chunk-major.
    points: Vec<([f64; 2], [f64; 2])>,
    chunks: Vec<ChunkGeom>,
    /// Per polyline: its range in `chunks` and the box of its chunk points.
    polys: Vec<(std::ops::Range<usize>, Option<BBox>)>,
    /// Per polyline of the map: the box of its finite points.
    lane_boxes: Vec<Option<BBox>>,
    /// Largest finite |coordinate| of any point above (for the slack).
    magnitude: f64,
}

impl MapIndex {
    fn new(cfg: &EncoderConfig, map: &[MapPolyline]) -> Self {
        let p = cfg.points_per_polyline;
        let mut points = Vec::new();
        let mut chunks = Vec::new();
        let mut polys = Vec::with_capacity(map.len());
        for (pi, poly) in map.iter().enumerate() {
            let first = chunks.len();
            let line = ArcPolyline::new(&poly.points);
            let mut emit = |ci: usize, pts: &mut dyn Iterator<Item = ([f64; 2], [f64; 2])>| {
                let start = points.len();
                points.extend(pts);
                let own = &points[start..];
                let b = BBox::of(own.iter().map(|(q, _)| *q)).unwrap_or(BBox([0.0; 4]));
                let centre = [(b.0[0] + b.0[2]) / 2.0, (b.0[1] + b.0[3]) / 2.0];
                let radius = own
                    .iter()
                    .map(|(q, _)| (q[0] - centre[0]).hypot(q[1] - centre[1]))
                    .fold(0.0, f64::max);
                chunks.push(ChunkGeom {
                    poly: pi,
                    ci,
                    centre,
                    radius,
                });
            };
            if line.is_empty() {
                if let Some(pt) = poly.points.iter().find(|q| q[0].is_finite() && q[1].is_finite()) {
                    emit(0, &mut std::iter::repeat_n((*pt, [0.0, 0.0]), p));
                }
            } else {
                let n = (line.length() / cfg.chunk_length).ceil().max(1.0) as usize;
                for c in 0..n.min(10_000) {
                    let s0 = c as f64 * cfg.chunk_length;
                    let s1 = (s0 + cfg.chunk_length).min(line.length());
                    emit(
                        c,
                        &mut (0..p).map(|k| {
                            let s = s0 + (s1 - s0) * k as f64 / (p - 1) as f64;
                            let (q, h) = line.at(s);
                            (q, [h.cos(), h.sin()])
                        }),
                    );
                }
            }
            let range = first..chunks.len();
            let bbox = BBox::of(points[first * p..chunks.len() * p].iter().map(|(q, _)| *q));
            polys.push((range, bbox));
        }
        let lane_boxes = map
            .iter()
            .map(|poly| {
                if poly.kind.is_lane() {
                    BBox::of(poly.points.iter().copied())
                } else {
                    None
                }
            })
            .collect::<Vec<_>>();
        let magnitude = polys
            .iter()
            .filter_map(|(_, b)| b.as_ref())
            .chain(lane_boxes.iter().flatten())
            .map(BBox::magnitude)
            .fold(0.0, f64::max);
        Self {
            chunk_length: cfg.chunk_length,
            points_per_polyline: p,
            points,
            chunks,
            polys,
            lane_boxes,
            magnitude,
        }
    }

    /// The slack of the rejection tests around an ego at (x, y).
    fn tolerance(&self, x: f64, y: f64) -> f64 {
        SLACK + RELATIVE_SLACK * (self.magnitude + x.abs() + y.abs())
    }

    /// Whether this index was built with `cfg`'s chunking.
    fn fits(&self, cfg: &EncoderConfig) -> bool {
        self.chunk_length.to_bits() == cfg.chunk_length.to_bits() && self.points_per_polyline == cfg.points_per_polyline
    }
}

/// Maps indexed on this thread, most recent last, with a copy of the map
/// each was built from: a hit needs an equal map (exact comparison, so a
/// scene dropped and another allocated in its place can never be served
/// a stale index). 64: a batch of 64 scenes on one thread still hits (a
/// few MB for real maps).
const INDEX_CACHE: usize = 64;

type CachedIndex = (MapSummary, Vec<MapPolyline>, std::rc::Rc<MapIndex>);

/// A cheap summary that tells most unequal maps apart before `same_map`:
/// polyline count, point count, and the bits of the first polyline's first point.
type MapSummary = (usize, usize, [u64; 2]);

fn summary(map: &[MapPolyline]) -> MapSummary {
    let first = map
        .iter()
        .find_map(|p| p.points.first())
        .map_or([0; 2], |q| [q[0].to_bits(), q[1].to_bits()]);
    (map.len(), map.iter().map(|p| p.points.len()).sum(), first)
}

thread_local! {
    static INDEXES: std::cell::RefCell<Vec<CachedIndex>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The `MapIndex` of `map` under `cfg`, from this thread's cache or built.
fn cached_index(cfg: &EncoderConfig, map: &[MapPolyline]) -> std::rc::Rc<MapIndex> {
    INDEXES.with(|cell| {
        let mut cache = cell.borrow_mut();
        let sum = summary(map);
        if let Some(at) = cache
            .iter()
            .rposition(|(s, m, ix)| *s == sum && ix.fits(cfg) && same_map(m, map))
        {
            let entry = cache.remove(at);
            let ix = entry.2.clone();
            cache.push(entry);
            return ix;
        }
        let ix = std::rc::Rc::new(MapIndex::new(cfg, map));
        if cache.len() >= INDEX_CACHE {
            cache.remove(0);
        }
        cache.push((sum, map.to_vec(), ix.clone()));
        ix
    })
}

/// The distance from (x, y) to the nearest point of a chunk, bit for bit
/// the reference's `min` over every point's `hypot`, or `None` when the
/// nearest point is clearly beyond `reach`. Squared distances pick the
/// candidates; `hypot` runs only on points within a relative 1e-6 of the
/// smallest square (far beyond rounding), so the minimum is the same value.
/// Points whose square is NaN are skipped: their `hypot` is NaN or
/// infinite, which a `min` starting from infinity ignores.
fn chunk_distance(points: &[([f64; 2], [f64; 2])], x: f64, y: f64, reach: f64) -> Option<f64> {
    let sq = |q: &[f64; 2]| {
        let (dx, dy) = (q[0] - x, q[1] - y);
        dx * dx + dy * dy
    };
    let min_sq = points.iter().map(|(q, _)| sq(q)).fold(f64::INFINITY, f64::min);
    if min_sq > reach * reach * (1.0 + 1e-6) && min_sq.is_finite() {
        return None;
    }
    let near = min_sq * (1.0 + 1e-6);
    Some(
        points
            .iter()
            .filter(|(q, _)| sq(q) <= near)
            .map(|(q, _)| (q[0] - x).hypot(q[1] - y))
            .fold(f64::INFINITY, f64::min),
    )
}

/// Whether two maps are equal bit for bit (what `MapIndex::new` reads;
/// unlike `==`, NaN points compare equal to themselves, and the point
/// comparison has no early exit, so it vectorizes).
fn same_map(a: &[MapPolyline], b: &[MapPolyline]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(p, q)| {
            p.id == q.id
                && p.kind == q.kind
                && p.speed_limit.map(f64::to_bits) == q.speed_limit.map(f64::to_bits)
                && p.points.len() == q.points.len()
                && p.points.iter().zip(&q.points).fold(0u64, |acc, (u, v)| {
                    acc | (u[0].to_bits() ^ v[0].to_bits()) | (u[1].to_bits() ^ v[1].to_bits())
                }) == 0
        })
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
                let (q, _) = route.at(s);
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

    // The encoder as it was before `MapIndex` (straightforward: every
    // polyline resampled at every decision), kept to prove the fast path
    // bit-identical.
    mod reference {
        use super::super::*;

        /// The speed limit of the lane the ego is on: nearest lane centre within
        /// 3 m whose direction is within 60 degrees of the ego's heading.
        fn reference_lane_speed_limit(map: &[MapPolyline], x: f64, y: f64, yaw: f64) -> Option<f64> {
            let mut best: Option<(f64, Option<f64>)> = None;
            for lane in map.iter().filter(|p| p.kind.is_lane()) {
                for w in lane.points.windows(2) {
                    let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
                    let len2 = d[0] * d[0] + d[1] * d[1];
                    if !(len2 > 0.0) {
                        continue;
                    }
                    let t = (((x - w[0][0]) * d[0] + (y - w[0][1]) * d[1]) / len2).clamp(0.0, 1.0);
                    let dist = (x - w[0][0] - t * d[0]).hypot(y - w[0][1] - t * d[1]);
                    let gap = wrap_angle(d[1].atan2(d[0]) - yaw).abs();
                    if dist < 3.0 && gap < std::f64::consts::FRAC_PI_3 && best.is_none_or(|(bd, _)| dist < bd) {
                        best = Some((dist, lane.speed_limit));
                    }
                }
            }
            best.and_then(|(_, l)| l).filter(|l| l.is_finite() && *l > 0.0)
        }

        /// One map chunk before encoding.
        struct RefChunk {
            key: (i64, usize, i64, usize),
            features: Vec<f32>,
        }

        fn reference_map_chunks(cfg: &EncoderConfig, view: &EgoView<'_>, frame: &Frame) -> Vec<RefChunk> {
            let p = cfg.points_per_polyline;
            let mut out = Vec::new();
            for poly in &view.scene.map {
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
                let line = ArcPolyline::new(&poly.points);
                // (points, directions) of each chunk, in world coordinates.
                let mut chunks: Vec<Vec<([f64; 2], [f64; 2])>> = Vec::new();
                if line.is_empty() {
                    let Some(pt) = poly.points.iter().find(|q| q[0].is_finite() && q[1].is_finite()) else {
                        continue;
                    };
                    chunks.push(vec![(*pt, [0.0, 0.0]); p]);
                } else {
                    let n = (line.length() / cfg.chunk_length).ceil().max(1.0) as usize;
                    for c in 0..n.min(10_000) {
                        let s0 = c as f64 * cfg.chunk_length;
                        let s1 = (s0 + cfg.chunk_length).min(line.length());
                        chunks.push(
                            (0..p)
                                .map(|k| {
                                    let s = s0 + (s1 - s0) * k as f64 / (p - 1) as f64;
                                    let (q, h) = line.at(s);
                                    (q, [h.cos(), h.sin()])
                                })
                                .collect(),
                        );
                    }
                }
                for (ci, pts) in chunks.into_iter().enumerate() {
                    let d = pts
                        .iter()
                        .map(|(q, _)| (q[0] - frame.x).hypot(q[1] - frame.y))
                        .fold(f64::INFINITY, f64::min);
                    if !(d <= cfg.map_radius) {
                        continue;
                    }
                    let mut features = Vec::with_capacity(cfg.map_dim());
                    for (q, dir) in &pts {
                        let lp = frame.point(*q);
                        let ld = frame.vector(*dir);
                        features.extend_from_slice(&[f(lp[0] / MAP_SCALE), f(lp[1] / MAP_SCALE), f(ld[0]), f(ld[1])]);
                    }
                    let mut one_hot = [0.0f32; 5];
                    one_hot[class] = 1.0;
                    features.extend_from_slice(&one_hot);
                    let mut sig = [0.0f32; 4];
                    sig[signal_idx] = 1.0;
                    features.extend_from_slice(&sig);
                    features.push(f(limit / LIMIT_SCALE));
                    out.push(RefChunk {
                        key: (dist_key(d), class, poly.id, ci),
                        features,
                    });
                }
            }
            out.sort_by(|a, b| a.key.cmp(&b.key));
            out.truncate(cfg.max_polylines);
            out
        }

        /// Encodes one decision point (see `# Shapes`). Never fails: missing or
        /// non-finite values become zeros with their mask at 0.
        pub(super) fn encode_reference(cfg: &EncoderConfig, view: &EgoView<'_>) -> Encoded {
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
            match reference_lane_speed_limit(&scene.map, frame.x, frame.y, frame.yaw) {
                Some(l) => ego.extend_from_slice(&[f(l / LIMIT_SCALE), 1.0]),
                None => ego.extend_from_slice(&[0.0, 0.0]),
            }
            let route = view.route;
            let s0 = route.project([frame.x, frame.y]).map(|p| p.s.max(0.0));
            for k in 1..=cfg.route_points {
                let s = s0.map(|s0| s0 + k as f64 * cfg.route_spacing);
                match s.filter(|s| *s <= route.length()) {
                    Some(s) => {
                        let (q, _) = route.at(s);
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
            let chunks = reference_map_chunks(cfg, view, &frame);
            let mut map = Vec::with_capacity(cfg.max_polylines * cfg.map_dim());
            let mut map_mask = vec![0.0f32; cfg.max_polylines];
            for (slot, ch) in chunks.iter().enumerate() {
                map.extend_from_slice(&ch.features);
                map_mask[slot] = 1.0;
            }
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
    }
    use harness_core::SceneGeometry;
    use harness_scenarios::{ProceduralParams, generate_scene};
    use reference::encode_reference;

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
