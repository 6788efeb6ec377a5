//! Sampled planar paths: the building block of every lane centre, road line
//! and road edge of the corpus. A reference curve is integrated from a
//! curvature profile (straights, arcs, clothoid transitions) at ~1 m
//! spacing and lanes are offset copies of it; `LanePath` adds what the
//! traffic model needs at every step: arc length, segment directions,
//! curvature for feed-forward steering and an O(1) projection that walks
//! from the previous step's segment.

use std::f64::consts::PI;

/// Sample spacing of generated geometry (m): road edges need points about
/// every metre for the offroad metric.
pub const SPACING: f64 = 1.0;

/// Samples of a curve: points with the heading and curvature at each point.
#[derive(Clone, Debug, Default)]
pub struct SampledCurve {
    pub pts: Vec<[f64; 2]>,
    pub heading: Vec<f64>,
    pub curvature: Vec<f64>,
    /// Left unit normal at each point, computed on first `offset` use.
    normals: std::cell::OnceCell<Vec<[f64; 2]>>,
}

impl SampledCurve {
    /// Integrates a curvature profile from a start pose over `length`
    /// metres: the heading follows kappa(s) exactly in the midpoint sense,
    /// the position with the midpoint heading of each step.
    pub fn integrate(start: [f64; 2], heading0: f64, length: f64, kappa: impl Fn(f64) -> f64) -> Self {
        let n = (length / SPACING).ceil().max(1.0) as usize;
        let ds = length / n as f64;
        let mut c = SampledCurve::default();
        let (mut x, mut y, mut th) = (start[0], start[1], heading0);
        c.pts.reserve(n + 1);
        for k in 0..=n {
            let s = k as f64 * ds;
            c.pts.push([x, y]);
            c.heading.push(th);
            c.curvature.push(kappa(s));
            if k < n {
                let dth = kappa(s + 0.5 * ds) * ds;
                let mid = th + 0.5 * dth;
                x += ds * mid.cos();
                y += ds * mid.sin();
                th += dth;
            }
        }
        c
    }

    /// A circular arc of signed radius direction: `turn` > 0 turns left.
    pub fn arc(center: [f64; 2], radius: f64, angle0: f64, turn: f64) -> Self {
        // Fine in angle too: the offroad sign at a convex vertex is only
        // reliable when the turn at each vertex is well below 90 degrees.
        let n = ((radius * turn.abs()) / SPACING)
            .ceil()
            .max((turn.abs() / 0.2).ceil())
            .max(2.0) as usize;
        let mut c = SampledCurve::default();
        let sign = turn.signum();
        for k in 0..=n {
            let a = angle0 + turn * k as f64 / n as f64;
            c.pts.push([center[0] + radius * a.cos(), center[1] + radius * a.sin()]);
            c.heading.push(a + sign * 0.5 * PI);
            c.curvature.push(sign / radius);
        }
        c
    }

    /// A straight segment sampled at `SPACING`.
    pub fn line(a: [f64; 2], b: [f64; 2]) -> Self {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let n = (len / SPACING).ceil().max(1.0) as usize;
        let h = (b[1] - a[1]).atan2(b[0] - a[0]);
        let mut c = SampledCurve::default();
        for k in 0..=n {
            let t = k as f64 / n as f64;
            c.pts.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            c.heading.push(h);
            c.curvature.push(0.0);
        }
        c
    }

    /// Appends `other`, dropping its first point when it repeats our last.
    pub fn extend(&mut self, other: &SampledCurve) {
        let skip = match (self.pts.last(), other.pts.first()) {
            (Some(a), Some(b)) => usize::from((a[0] - b[0]).hypot(a[1] - b[1]) < 1e-6),
            _ => 0,
        };
        self.normals = Default::default();
        self.pts.extend_from_slice(&other.pts[skip..]);
        self.heading.extend_from_slice(&other.heading[skip..]);
        self.curvature.extend_from_slice(&other.curvature[skip..]);
    }

    /// The points `offset(k)` metres to the left of sample k, for k in
    /// `range`. Offsetting keeps the headings and scales the curvature.
    pub fn offset(&self, range: std::ops::Range<usize>, offset: impl Fn(usize) -> f64) -> Vec<[f64; 2]> {
        let normals = self.normals.get_or_init(|| {
            self.heading
                .iter()
                .map(|h| {
                    let (s, c) = h.sin_cos();
                    [-s, c]
                })
                .collect()
        });
        range
            .map(|k| {
                let o = offset(k);
                [self.pts[k][0] + o * normals[k][0], self.pts[k][1] + o * normals[k][1]]
            })
            .collect()
    }

    pub fn len(&self) -> usize {
        self.pts.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }
}

/// Reverses a polyline (road edges and opposite-direction lanes).
pub fn reversed(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.reverse();
    pts
}

/// A rigid transform (rotation then translation) placing locally built
/// geometry in the scene frame.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    pub cos: f64,
    pub sin: f64,
    pub origin: [f64; 2],
}

impl Frame {
    pub fn new(origin: [f64; 2], yaw: f64) -> Self {
        let (sin, cos) = yaw.sin_cos();
        Self { cos, sin, origin }
    }

    #[inline]
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.origin[0] + self.cos * p[0] - self.sin * p[1],
            self.origin[1] + self.sin * p[0] + self.cos * p[1],
        ]
    }

    pub fn apply_all(&self, pts: &mut [[f64; 2]]) {
        for p in pts {
            *p = self.apply(*p);
        }
    }
}

/// Where a point lies relative to a `LanePath`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LanePos {
    /// Arc length of the foot point (extends beyond both ends).
    pub s: f64,
    /// Signed lateral offset, positive to the left.
    pub lateral: f64,
    /// Segment of the foot point (the hint for the next projection).
    pub seg: usize,
}

/// A lane centre prepared for path tracking.
#[derive(Clone, Debug, Default)]
pub struct LanePath {
    pub pts: Vec<[f64; 2]>,
    /// Cumulative arc length at each point.
    pub s: Vec<f64>,
    /// Unit direction of each segment.
    pub dir: Vec<[f64; 2]>,
    /// Heading of each segment.
    pub heading: Vec<f64>,
    /// Curvature at each point (turning angle over the mean adjacent
    /// segment length), for feed-forward steering.
    pub curvature: Vec<f64>,
    /// Largest |curvature| along the lane (skips curve-speed look-ahead on
    /// straight lanes).
    pub max_abs_curvature: f64,
    /// Largest |curvature| in each `CURVATURE_BIN` of arc length.
    pub curvature_bins: Vec<f64>,
}

/// Bin length of `LanePath::curvature_bins`, m.
pub const CURVATURE_BIN: f64 = 5.0;

impl LanePath {
    /// Builds from points; consecutive duplicates are dropped. Needs at
    /// least two distinct points (callers always provide them).
    pub fn new(raw: &[[f64; 2]]) -> Self {
        let mut pts: Vec<[f64; 2]> = Vec::with_capacity(raw.len());
        for p in raw {
            if pts
                .last()
                .is_none_or(|l: &[f64; 2]| (p[0] - l[0]).hypot(p[1] - l[1]) > 1e-6)
            {
                pts.push(*p);
            }
        }
        if pts.len() < 2 {
            let p = pts.first().copied().unwrap_or([0.0, 0.0]);
            pts = vec![p, [p[0] + 1.0, p[1]]];
        }
        let nseg = pts.len() - 1;
        let mut s = Vec::with_capacity(pts.len());
        let mut dir = Vec::with_capacity(nseg);
        let mut heading = Vec::with_capacity(nseg);
        s.push(0.0);
        let mut lens = Vec::with_capacity(nseg);
        for k in 0..nseg {
            let d = [pts[k + 1][0] - pts[k][0], pts[k + 1][1] - pts[k][1]];
            let l = d[0].hypot(d[1]);
            lens.push(l);
            s.push(s[k] + l);
            dir.push([d[0] / l, d[1] / l]);
            heading.push(d[1].atan2(d[0]));
        }
        let mut curvature = vec![0.0; pts.len()];
        for k in 1..nseg {
            let turn = harness_core::geometry::wrap_angle(heading[k] - heading[k - 1]);
            curvature[k] = turn / (0.5 * (lens[k - 1] + lens[k]));
        }
        if nseg >= 2 {
            curvature[0] = curvature[1];
            curvature[nseg] = curvature[nseg - 1];
        }
        let max_abs_curvature = curvature.iter().fold(0.0f64, |m, c| m.max(c.abs()));
        let length = s[nseg];
        let mut curvature_bins = vec![0.0f64; (length / CURVATURE_BIN) as usize + 1];
        for k in 0..pts.len() {
            let b = ((s[k] / CURVATURE_BIN) as usize).min(curvature_bins.len() - 1);
            curvature_bins[b] = curvature_bins[b].max(curvature[k].abs());
        }
        Self {
            pts,
            s,
            dir,
            heading,
            curvature,
            max_abs_curvature,
            curvature_bins,
        }
    }

    #[inline]
    pub fn length(&self) -> f64 {
        *self.s.last().unwrap_or(&0.0)
    }

    #[inline]
    pub fn num_segments(&self) -> usize {
        self.pts.len() - 1
    }

    /// Projection by walking from segment `hint` towards the foot point;
    /// the ends extend the first and last segments. O(1) when the hint is
    /// last step's segment.
    pub fn project(&self, q: [f64; 2], hint: usize) -> LanePos {
        let last = self.num_segments() - 1;
        let mut k = hint.min(last);
        let along = |k: usize| {
            let a = self.pts[k];
            let d = self.dir[k];
            (q[0] - a[0]) * d[0] + (q[1] - a[1]) * d[1]
        };
        let mut t = along(k);
        if t < 0.0 {
            while k > 0 && t < 0.0 {
                k -= 1;
                t = along(k);
            }
        } else {
            while k < last && t > self.s[k + 1] - self.s[k] {
                k += 1;
                t = along(k);
            }
        }
        let a = self.pts[k];
        let d = self.dir[k];
        let lateral = d[0] * (q[1] - a[1]) - d[1] * (q[0] - a[0]);
        LanePos {
            s: self.s[k] + t,
            lateral,
            seg: k,
        }
    }

    /// Segment containing arc length `s`, searching from `hint`.
    #[inline]
    pub fn segment_at(&self, s: f64, hint: usize) -> usize {
        let last = self.num_segments() - 1;
        let mut k = hint.min(last);
        while k > 0 && s < self.s[k] {
            k -= 1;
        }
        while k < last && s > self.s[k + 1] {
            k += 1;
        }
        k
    }

    /// Point at arc length `s` (the ends extend linearly).
    pub fn point_at(&self, s: f64, hint: usize) -> [f64; 2] {
        let k = self.segment_at(s, hint);
        let t = s - self.s[k];
        [self.pts[k][0] + t * self.dir[k][0], self.pts[k][1] + t * self.dir[k][1]]
    }

    /// Curvature at arc length `s`, linear between points.
    pub fn curvature_at(&self, s: f64, hint: usize) -> f64 {
        let k = self.segment_at(s, hint);
        let seg = self.s[k + 1] - self.s[k];
        let t = ((s - self.s[k]) / seg).clamp(0.0, 1.0);
        self.curvature[k] + t * (self.curvature[k + 1] - self.curvature[k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrated_arc_has_its_curvature() {
        let c = SampledCurve::integrate([0.0, 0.0], 0.0, 100.0, |_| 0.01);
        let lane = LanePath::new(&c.pts);
        assert!((lane.length() - 100.0).abs() < 1e-3);
        assert!((lane.curvature_at(50.0, 0) - 0.01).abs() < 1e-6);
        // Endpoint of a 100 m arc of radius 100: (R sin 1, R (1 - cos 1)).
        let end = *c.pts.last().unwrap();
        assert!((end[0] - 100.0 * 1f64.sin()).abs() < 1e-3 && (end[1] - 100.0 * (1.0 - 1f64.cos())).abs() < 1e-3);
    }

    #[test]
    fn projection_walks_from_the_hint() {
        let lane = LanePath::new(&SampledCurve::line([0.0, 0.0], [50.0, 0.0]).pts);
        let p = lane.project([30.4, 1.5], 0);
        assert!((p.s - 30.4).abs() < 1e-9 && (p.lateral - 1.5).abs() < 1e-9 && p.seg == 30);
        let p = lane.project([3.2, -0.5], 45);
        assert!((p.s - 3.2).abs() < 1e-9 && (p.lateral + 0.5).abs() < 1e-9);
        let p = lane.project([55.0, 0.0], 10);
        assert!((p.s - 55.0).abs() < 1e-9);
        assert!((lane.point_at(-2.0, 7)[0] + 2.0).abs() < 1e-9);
    }

    #[test]
    fn offsets_are_to_the_left() {
        let c = SampledCurve::line([0.0, 0.0], [10.0, 0.0]);
        let left = c.offset(0..c.len(), |_| 2.0);
        assert!(left.iter().all(|p| (p[1] - 2.0).abs() < 1e-12));
    }

    #[test]
    fn arcs_turn_the_right_way() {
        let left = SampledCurve::arc([0.0, 10.0], 10.0, -0.5 * PI, 0.5 * PI);
        let lane = LanePath::new(&left.pts);
        assert!(lane.curvature_at(5.0, 0) > 0.09);
        let right = SampledCurve::arc([0.0, -10.0], 10.0, 0.5 * PI, -0.5 * PI);
        let lane = LanePath::new(&right.pts);
        assert!(lane.curvature_at(5.0, 0) < -0.09);
        assert!((lane.heading[0]).abs() < 0.1);
    }
}
