//! Scenario families: sources that take the scenes of a nested base source
//! (any kind `build_source` knows, resolved recursively) and inject one
//! scripted road user around the ego — a cut-in (`cut_in`), a hard-braking
//! leader, a stalled vehicle, a merge conflict or a crossing pedestrian
//! (`event`). This module holds what the families share: the nested `base`
//! spec, sampled parameters (a fixed value or `{min, max}`), the ego's
//! logged path as a Frenet frame, the realisation of a Frenet plan into a
//! bicycle-model trajectory (sanitized actions through
//! `harness_core::dynamics::bicycle_step`, so kinematically feasible by
//! construction), the overlap checks against the logged objects, and the
//! bucketed tags that let reports break results down by parameter.

pub mod cut_in;
pub mod event;

use crate::params::Range;
use crate::source::{ScenarioSource, SourceContext, SourceError, build_source, field_of};
use harness_core::DT;
use harness_core::dynamics::{ObjectState, bicycle_step, track_waypoint};
use harness_core::geometry::{OrientedBox, boxes_overlap, wrap_angle};
use harness_core::rng::HarnessRng;
use harness_core::roadgraph::ArcPolyline;
use harness_core::scene::{ObjectInfo, ObjectType, Scene};
use harness_core::synthetic::LANE_WIDTH;
use serde::Deserialize;

pub use cut_in::{CutInParams, CutInSource, inject_cut_in};
pub use event::{EventKind, EventSource};

/// How far the ego path is extended straight beyond both ends of its log
/// and route, m: injected vehicles may start behind the ego's first logged
/// position or end beyond its route.
const PATH_EXTENSION: f64 = 1000.0;
/// Logged points closer than this to the previous kept point are dropped,
/// so a crawling ego does not produce a jagged heading.
const PATH_RESAMPLE: f64 = 0.5;
/// Half-width of the ego lane used to decide when a vehicle has entered it, m.
pub const EGO_LANE_HALF_WIDTH: f64 = 0.5 * LANE_WIDTH;
/// Deceleration the "unavoidable" labels assume the ego can brake at (the
/// bicycle model's limit), m/s^2.
pub const EGO_MAX_BRAKE: f64 = 6.0;

/// The nested source of a family: `base: {kind, count, seed, params}`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseSpec {
    pub kind: String,
    #[serde(default)]
    pub count: Option<u64>,
    /// Seed of the base source; defaults to the family's seed.
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub params: serde_json::Value,
}

/// Builds the base source; `outer_count` is the family's `count`, used
/// when the base does not give its own.
pub fn build_base(
    spec: &BaseSpec,
    outer_count: Option<u64>,
    ctx: &SourceContext,
) -> Result<Box<dyn ScenarioSource>, SourceError> {
    let ctx = SourceContext {
        seed: spec.seed.unwrap_or(ctx.seed),
        ..ctx.clone()
    };
    build_source(&spec.kind, spec.count.or(outer_count), &spec.params, &ctx).map_err(|e| match e {
        SourceError::BadParams { field, message } => SourceError::BadParams {
            field,
            message: format!("base: {message}"),
        },
        other => other,
    })
}

/// Splits a family's params into its `base` and the remaining keys.
pub fn split_base(params: &serde_json::Value, kind: &str) -> Result<(BaseSpec, serde_json::Value), SourceError> {
    let mut map = match params {
        serde_json::Value::Object(m) => m.clone(),
        _ => {
            return Err(SourceError::BadParams {
                field: Some("base".into()),
                message: format!("a `{kind}` source needs params with a `base` source"),
            });
        }
    };
    let base = map.remove("base").ok_or_else(|| SourceError::BadParams {
        field: Some("base".into()),
        message: format!("a `{kind}` source needs `base: {{kind: ..., count: ..., params: ...}}`"),
    })?;
    let base: BaseSpec = serde_json::from_value(base).map_err(|e| bad_serde(e, "base: "))?;
    Ok((base, serde_json::Value::Object(map)))
}

/// A serde error as `BadParams`, naming the unknown field when there is one.
pub fn bad_serde(e: serde_json::Error, prefix: &str) -> SourceError {
    let message = e.to_string();
    SourceError::BadParams {
        field: field_of(&message),
        message: format!("{prefix}{message}"),
    }
}

/// A short stable hash of a family's parameters, so scene ids differ
/// between sources that inject differently into the same base scene.
pub fn params_digest(params: &serde_json::Value) -> String {
    format!("{:08x}", harness_core::rng::stable_hash(&params.to_string()) as u32)
}

/// Which side of the ego an injected vehicle comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
    #[default]
    Either,
}

impl Side {
    /// +1 (left) or -1 (right); `Either` draws one.
    pub fn draw(self, rng: &mut HarnessRng) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
            Side::Either => {
                if crate::draw::unit(rng) < 0.5 {
                    1.0
                } else {
                    -1.0
                }
            }
        }
    }
}

/// Draws a value of a sampled parameter (uniform on [min, max]).
pub fn sample(rng: &mut HarnessRng, r: &Range<f64>) -> f64 {
    crate::draw::uniform(rng, r.min, r.max)
}

/// Checks a sampled parameter: finite, ordered and inside [lo, hi].
pub fn check_range(key: &str, r: &Range<f64>, lo: f64, hi: f64) -> Result<(), SourceError> {
    let bad = |message: String| SourceError::BadParams {
        field: Some(key.to_string()),
        message,
    };
    for v in [r.min, r.max] {
        if !v.is_finite() || v < lo || v > hi {
            return Err(bad(format!("`{key}` must be between {lo} and {hi}, got {v}")));
        }
    }
    if r.min > r.max {
        return Err(bad(format!("`{key}`: min ({}) is larger than max ({})", r.min, r.max)));
    }
    Ok(())
}

/// Bucket label of `v` for tags: the half-open interval of `edges` that
/// holds it, written `lo-hi` (or `lo+` above the last edge, `<lo` below
/// the first). Signed quantities (any negative edge) use `lo..hi` so the
/// minus signs stay readable.
pub fn bucket(v: f64, edges: &[f64]) -> String {
    let signed = edges.iter().any(|e| *e < 0.0);
    let sep = if signed { ".." } else { "-" };
    let fmt = |x: f64| {
        let s = format!("{x:.2}");
        let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
        if s == "-0" { "0".to_string() } else { s }
    };
    if edges.is_empty() {
        return fmt(v);
    }
    if v < edges[0] {
        return format!("<{}", fmt(edges[0]));
    }
    for w in edges.windows(2) {
        if v < w[1] {
            return format!("{}{sep}{}", fmt(w[0]), fmt(w[1]));
        }
    }
    format!("{}+", fmt(*edges.last().unwrap()))
}

/// The ego's logged path (every valid logged position, then the route
/// beyond the log), extended straight at both ends, as a Frenet frame:
/// arc length `s` along it and lateral offset `d` (positive to the left).
pub struct EgoPath {
    line: ArcPolyline,
    /// Heading of each segment of `line`.
    headings: Vec<f64>,
}

impl EgoPath {
    pub fn from_scene(scene: &Scene) -> Self {
        let ego = scene.sdc;
        let mut pts: Vec<[f64; 2]> = Vec::new();
        let push = |p: [f64; 2], pts: &mut Vec<[f64; 2]>| {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return;
            }
            if pts
                .last()
                .is_none_or(|l: &[f64; 2]| (p[0] - l[0]).hypot(p[1] - l[1]) >= PATH_RESAMPLE)
            {
                pts.push(p);
            }
        };
        for t in 0..scene.num_steps() {
            if scene.log.is_valid(ego, t) {
                let k = scene.log.idx(ego, t);
                push([scene.log.x[k], scene.log.y[k]], &mut pts);
            }
        }
        // The route continues beyond the log (along the lane graph).
        let logged = ArcPolyline::new(&pts);
        for p in &scene.route {
            let beyond = match logged.project(*p) {
                Some(pr) => pr.s > logged.length() + PATH_RESAMPLE,
                None => true,
            };
            if beyond {
                push(*p, &mut pts);
            }
        }
        let mut line = ArcPolyline::new(&pts);
        if line.length() < 1.0 {
            // A stationary ego: a straight line along its heading.
            let s = scene.log.state(ego, scene.current_index);
            let (sy, cy) = s.yaw.sin_cos();
            line = ArcPolyline::new(&[[s.x, s.y], [s.x + cy, s.y + sy]]);
        }
        let n = line.points.len();
        let (a, b) = (line.points[0], line.points[1]);
        let h0 = (b[1] - a[1]).atan2(b[0] - a[0]);
        let (c, d) = (line.points[n - 2], line.points[n - 1]);
        let h1 = (d[1] - c[1]).atan2(d[0] - c[0]);
        let mut ext = vec![[a[0] - PATH_EXTENSION * h0.cos(), a[1] - PATH_EXTENSION * h0.sin()]];
        ext.extend(line.points.iter().copied());
        ext.push([d[0] + PATH_EXTENSION * h1.cos(), d[1] + PATH_EXTENSION * h1.sin()]);
        let line = ArcPolyline::new(&ext);
        let headings = line
            .points
            .windows(2)
            .map(|w| (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]))
            .collect();
        Self { line, headings }
    }

    /// Frenet coordinates (s, d) of a point.
    pub fn frenet(&self, p: [f64; 2]) -> (f64, f64) {
        self.line.project(p).map_or((0.0, 0.0), |pr| (pr.s, pr.lateral))
    }

    /// Heading at arc length `s`, interpolated between segment midpoints so
    /// that laterally offset points move smoothly around corners.
    pub fn heading(&self, s: f64) -> f64 {
        let s = s.clamp(0.0, self.line.length());
        let k = match self.line.s.binary_search_by(|v| v.total_cmp(&s)) {
            Ok(k) => k.min(self.headings.len() - 1),
            Err(k) => k.saturating_sub(1).min(self.headings.len() - 1),
        };
        let mid = |i: usize| 0.5 * (self.line.s[i] + self.line.s[i + 1]);
        let (i, j) = if s < mid(k) {
            (k.saturating_sub(1), k)
        } else {
            (k, (k + 1).min(self.headings.len() - 1))
        };
        if i == j {
            return self.headings[i];
        }
        let w = ((s - mid(i)) / (mid(j) - mid(i))).clamp(0.0, 1.0);
        wrap_angle(self.headings[i] + w * wrap_angle(self.headings[j] - self.headings[i]))
    }

    /// The point at Frenet coordinates (s, d).
    pub fn point(&self, s: f64, d: f64) -> [f64; 2] {
        let (p, _) = self.line.at(s);
        let h = self.heading(s);
        [p[0] - d * h.sin(), p[1] + d * h.cos()]
    }
}

/// The logged ego along its path: arc length of its centre and its speed
/// at step `t`, None when the ego is not valid there.
pub fn ego_along(scene: &Scene, path: &EgoPath, t: usize) -> Option<(f64, f64)> {
    if !scene.log.is_valid(scene.sdc, t) {
        return None;
    }
    let st = scene.log.state(scene.sdc, t);
    Some((path.frenet([st.x, st.y]).0, st.speed()))
}

/// A desired motion in the ego's Frenet frame, one (s, d) per log step.
#[derive(Clone, Debug, Default)]
pub struct FrenetPlan {
    pub s: Vec<f64>,
    pub d: Vec<f64>,
}

/// Steps of look-ahead of the pursuit heading: the yaw command points at
/// the planned position this far ahead, which corrects lateral errors
/// left by clipped curvature instead of only matching the planned heading.
const PURSUIT_STEPS: usize = 5;

/// Turns a plan into a trajectory of the bicycle model: the first state is
/// the plan's first pose with its speed, then every step is
/// `bicycle_step` of a `track_waypoint` action (clipped to the limits)
/// towards the next planned position, steered at the planned position
/// `PURSUIT_STEPS` ahead. Kinematically feasible by construction.
pub fn realize(path: &EgoPath, plan: &FrenetPlan) -> Vec<ObjectState> {
    let n = plan.s.len();
    let pts: Vec<[f64; 2]> = (0..n).map(|t| path.point(plan.s[t], plan.d[t])).collect();
    // Planned yaw: direction of the next move; standing still keeps the
    // direction of the nearest move (a pedestrian faces where it walks).
    let mut yaw = vec![f64::NAN; n];
    for t in 0..n.saturating_sub(1) {
        let (dx, dy) = (pts[t + 1][0] - pts[t][0], pts[t + 1][1] - pts[t][1]);
        if dx.hypot(dy) > 1e-3 {
            yaw[t] = dy.atan2(dx);
        }
    }
    let mut next = f64::NAN;
    for t in (0..n).rev() {
        if yaw[t].is_nan() {
            yaw[t] = next;
        } else {
            next = yaw[t];
        }
    }
    let mut prev = f64::NAN;
    for t in 0..n {
        if yaw[t].is_nan() {
            yaw[t] = if prev.is_nan() { path.heading(plan.s[t]) } else { prev };
        } else {
            prev = yaw[t];
        }
    }
    let speed0 = if n > 1 {
        (pts[1][0] - pts[0][0]).hypot(pts[1][1] - pts[0][1]) / DT
    } else {
        0.0
    };
    let mut out = Vec::with_capacity(n);
    let mut st = ObjectState::along(pts[0][0], pts[0][1], yaw[0], speed0);
    out.push(st);
    for t in 0..n.saturating_sub(1) {
        let look = pts[(t + PURSUIT_STEPS).min(n - 1)];
        let (lx, ly) = (look[0] - st.x, look[1] - st.y);
        let yaw_cmd = if lx.hypot(ly) > 1.0 { ly.atan2(lx) } else { yaw[t + 1] };
        let a = track_waypoint(&st, [pts[t + 1][0], pts[t + 1][1], yaw_cmd], DT);
        st = bicycle_step(&st, a, DT);
        out.push(st);
    }
    out
}

/// Which logged objects an injected trajectory may not overlap.
#[derive(Clone, Copy, Debug)]
pub struct ConflictCheck {
    /// Non-ego objects are checked at steps [0, others_until].
    pub others_until: usize,
    /// The logged ego is checked at steps [0, ego_until] (its logged future
    /// ignores the injected object, so only the history counts).
    pub ego_until: usize,
}

/// Whether `states` (valid from step 0) overlaps a logged object at a
/// checked step.
pub fn overlaps_log(scene: &Scene, states: &[ObjectState], length: f64, width: f64, check: ConflictCheck) -> bool {
    for (t, st) in states.iter().enumerate() {
        let b = OrientedBox::new(st.x, st.y, length, width, st.yaw);
        for i in 0..scene.num_objects() {
            let until = if i == scene.sdc {
                check.ego_until
            } else {
                check.others_until
            };
            if t > until || !scene.log.is_valid(i, t) {
                continue;
            }
            let o = scene.log_box(i, t);
            if (o.x - b.x).hypot(o.y - b.y) > o.radius() + b.radius() {
                continue;
            }
            if boxes_overlap(&b, &o) {
                return true;
            }
        }
    }
    false
}

/// A new object with the given trajectory (valid from step 0 to the end).
pub fn add_object(scene: &mut Scene, kind: ObjectType, length: f64, width: f64, states: &[ObjectState]) -> usize {
    let n = scene.num_objects();
    let steps = scene.num_steps();
    let id = scene.objects.iter().map(|o| o.id).max().unwrap_or(0) + 1;
    scene.objects.push(ObjectInfo {
        id,
        kind,
        length,
        width,
        height: if kind == ObjectType::Pedestrian { 1.75 } else { 1.6 },
    });
    let log = &mut scene.log;
    let mut grown = harness_core::Trajectories::new(n + 1, steps);
    for i in 0..n {
        for t in 0..steps {
            let k = log.idx(i, t);
            let g = grown.idx(i, t);
            grown.x[g] = log.x[k];
            grown.y[g] = log.y[k];
            grown.yaw[g] = log.yaw[k];
            grown.vx[g] = log.vx[k];
            grown.vy[g] = log.vy[k];
            grown.valid[g] = log.valid[k];
        }
    }
    for (t, st) in states.iter().enumerate().take(steps) {
        grown.set(n, t, *st);
    }
    *log = grown;
    n
}

/// Adds tags and keeps them sorted and unique.
pub fn push_tags(scene: &mut Scene, tags: impl IntoIterator<Item = String>) {
    scene.tags.extend(tags);
    scene.tags.sort();
    scene.tags.dedup();
}

/// The non-ego logged objects in the ego lane at step `t`: (s of centre,
/// speed along the path, length), for car-following of injected vehicles.
pub fn lane_occupants(scene: &Scene, path: &EgoPath, t: usize) -> Vec<(f64, f64, f64)> {
    let mut out = Vec::new();
    for i in 0..scene.num_objects() {
        if i == scene.sdc || !scene.log.is_valid(i, t) {
            continue;
        }
        let st = scene.log.state(i, t);
        let (s, d) = path.frenet([st.x, st.y]);
        if d.abs() < EGO_LANE_HALF_WIDTH {
            let h = path.heading(s);
            let v = st.vx * h.cos() + st.vy * h.sin();
            out.push((s, v, scene.objects[i].length));
        }
    }
    out
}

/// Whether an ego at arc length `ego_front` with `ego_speed`, braking at
/// `EGO_MAX_BRAKE` from step `from` on, reaches `rear[t]` (the injected
/// object's rear arc length per step) at some step: a collision it cannot
/// avoid by braking alone.
pub fn cannot_stop_before(rear: &[f64], from: usize, ego_front: f64, ego_speed: f64) -> bool {
    let stop_time = ego_speed / EGO_MAX_BRAKE;
    rear.iter().enumerate().skip(from).any(|(t, &r)| {
        let tau = ((t - from) as f64 * DT).min(stop_time);
        let front = ego_front + ego_speed * tau - 0.5 * EGO_MAX_BRAKE * tau * tau;
        front >= r
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_name_their_interval() {
        let edges = [0.0, 5.0, 10.0, 20.0];
        assert_eq!(bucket(7.0, &edges), "5-10");
        assert_eq!(bucket(25.0, &edges), "20+");
        assert_eq!(bucket(-1.0, &edges), "<0");
        assert_eq!(bucket(-1.0, &[-2.0, 0.0, 2.0]), "-2..0");
        assert_eq!(bucket(0.25, &[0.0, 0.5]), "0-0.5");
    }

    #[test]
    fn cannot_stop_when_the_gap_is_short() {
        // 20 m/s needs 33.3 m at 6 m/s^2: a stationary rear at 20 m is hit, at 40 m not.
        assert!(cannot_stop_before(&[20.0; 60], 0, 0.0, 20.0));
        assert!(!cannot_stop_before(&[40.0; 60], 0, 0.0, 20.0));
    }
}
