//! Spatial queries on the map: the road-edge index behind the offroad metric
//! (nearest road-edge point by k-d tree, signed with Waymax's rule) and
//! arc-length polylines for routes and lanes (projection gives progress
//! and lateral offset).

use crate::geometry::cross;
use crate::scene::MapPolyline;
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// Road-edge points with their polyline directions, indexed for nearest
/// point queries. Built once per scene. Queries first search a uniform
/// grid ring by ring (exact: a ring search stops only when no unscanned
/// cell can hold a closer point), which is several times faster than the
/// k-d tree for the typical query a few metres from an edge; the k-d tree
/// answers the rare query far from every edge or outside the grid.
pub struct RoadEdgeIndex {
    points: Vec<[f64; 2]>,
    dirs: Vec<[f64; 2]>,
    polyline: Vec<u32>,
    tree: Option<ImmutableKdTree<f64, 2>>,
    grid: Option<PointGrid>,
}

/// Points bucketed in square cells (compressed rows: `start[c]..start[c+1]`
/// indexes `items`, which hold point indices in increasing order).
struct PointGrid {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    start: Vec<u32>,
    items: Vec<u32>,
}

/// Rings searched in the grid before falling back to the k-d tree.
const MAX_RINGS: i64 = 10;

impl PointGrid {
    fn new(points: &[[f64; 2]]) -> Option<Self> {
        const CELL: f64 = 4.0;
        const MAX_CELLS: usize = 4_000_000;
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for p in points {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        // A grid over absurd extents (a corrupt coordinate, say 1e20 m)
        // would overflow the cell counts; the k-d tree answers alone then.
        let sane = |v: f64| v.is_finite() && v.abs() <= 1e8;
        if !(lo.iter().chain(&hi).all(|v| sane(*v))) {
            return None;
        }
        let margin = CELL * MAX_RINGS as f64;
        let origin = [lo[0] - margin, lo[1] - margin];
        let mut cell = CELL;
        let (mut nx, mut ny);
        loop {
            nx = ((hi[0] + margin - origin[0]) / cell).ceil() as usize + 1;
            ny = ((hi[1] + margin - origin[1]) / cell).ceil() as usize + 1;
            if nx.saturating_mul(ny) <= MAX_CELLS {
                break;
            }
            cell *= 2.0;
        }
        let cell_of = |p: &[f64; 2]| {
            let cx = ((p[0] - origin[0]) / cell) as usize;
            let cy = ((p[1] - origin[1]) / cell) as usize;
            cy * nx + cx
        };
        let mut counts = vec![0u32; nx * ny + 1];
        for p in points {
            counts[cell_of(p) + 1] += 1;
        }
        for c in 0..nx * ny {
            counts[c + 1] += counts[c];
        }
        let start = counts.clone();
        let mut fill = counts;
        let mut items = vec![0u32; points.len()];
        for (i, p) in points.iter().enumerate() {
            let c = cell_of(p);
            items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        Some(Self {
            origin,
            cell,
            nx,
            ny,
            start,
            items,
        })
    }

    /// Exact nearest point (lowest index among equals), or None when the
    /// answer may lie beyond the searched rings.
    #[inline]
    fn nearest(&self, points: &[[f64; 2]], q: [f64; 2]) -> Option<usize> {
        let fx = (q[0] - self.origin[0]) / self.cell;
        let fy = (q[1] - self.origin[1]) / self.cell;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (cx, cy) = (fx as i64, fy as i64);
        if cx >= self.nx as i64 || cy >= self.ny as i64 {
            return None;
        }
        // Distance from q to the border of its own cell bounds what lies
        // outside ring r: at least r * cell + that margin.
        let inner = (fx - cx as f64)
            .min(1.0 - (fx - cx as f64))
            .min(fy - cy as f64)
            .min(1.0 - (fy - cy as f64))
            * self.cell;
        let (mut best_d2, mut best_i) = (f64::INFINITY, usize::MAX);
        for r in 0..=MAX_RINGS {
            let (y0, y1) = ((cy - r).max(0), (cy + r).min(self.ny as i64 - 1));
            for y in y0..=y1 {
                let on_edge_row = y == cy - r || y == cy + r;
                let row = y as usize * self.nx;
                let mut x = (cx - r).max(0);
                let x1 = (cx + r).min(self.nx as i64 - 1);
                while x <= x1 {
                    let c = row + x as usize;
                    for &i in &self.items[self.start[c] as usize..self.start[c + 1] as usize] {
                        let p = points[i as usize];
                        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                        let d2 = dx * dx + dy * dy;
                        if d2 < best_d2 || (d2 == best_d2 && (i as usize) < best_i) {
                            (best_d2, best_i) = (d2, i as usize);
                        }
                    }
                    // Inside the ring only the two border columns are new.
                    x = if on_edge_row || x == x1 { x + 1 } else { x1 };
                }
            }
            let reach = r as f64 * self.cell + inner;
            if best_d2 < reach * reach {
                return Some(best_i);
            }
        }
        None
    }
}

impl RoadEdgeIndex {
    /// Indexes every point of every road-edge polyline (boundary and median).
    /// A point's direction is the polyline's own (`MapPolyline::dirs`, as
    /// WOMD tf.Example files store them) when it has one per point, else
    /// the unit vector to the next point of its polyline, the last point
    /// repeating the last segment's direction.
    pub fn new(map: &[MapPolyline]) -> Self {
        let mut points = Vec::new();
        let mut dirs = Vec::new();
        let mut polyline = Vec::new();
        for (pi, pl) in map.iter().enumerate().filter(|(_, p)| p.kind.is_road_edge()) {
            let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
            if pl.dirs.len() == pl.points.len() {
                // The file's directions, exactly as stored (a non-finite one
                // reads as no direction: its cross product is 0).
                let kept: Vec<usize> = (0..pl.points.len()).filter(|&k| finite(&pl.points[k])).collect();
                if kept.len() < 2 {
                    continue;
                }
                for k in kept {
                    points.push(pl.points[k]);
                    dirs.push(if finite(&pl.dirs[k]) { pl.dirs[k] } else { [0.0, 0.0] });
                    polyline.push(pi as u32);
                }
                continue;
            }
            let pts: Vec<[f64; 2]> = pl.points.iter().copied().filter(finite).collect();
            if pts.len() < 2 {
                continue;
            }
            for k in 0..pts.len() {
                let (a, b) = if k + 1 < pts.len() {
                    (pts[k], pts[k + 1])
                } else {
                    (pts[k - 1], pts[k])
                };
                let d = [b[0] - a[0], b[1] - a[1]];
                let n = d[0].hypot(d[1]);
                dirs.push(if n > 0.0 { [d[0] / n, d[1] / n] } else { [0.0, 0.0] });
                points.push(pts[k]);
                polyline.push(pi as u32);
            }
        }
        let tree = if points.is_empty() {
            None
        } else {
            ImmutableKdTree::new_from_slice(&points).ok()
        };
        let grid = if points.is_empty() {
            None
        } else {
            PointGrid::new(&points)
        };
        Self {
            points,
            dirs,
            polyline,
            tree,
            grid,
        }
    }

    pub fn num_points(&self) -> usize {
        self.points.len()
    }

    /// Index of the nearest road-edge point.
    #[inline]
    pub fn nearest_point(&self, q: [f64; 2]) -> Option<usize> {
        if let Some(i) = self.grid.as_ref().and_then(|g| g.nearest(&self.points, q)) {
            return Some(i);
        }
        let tree = self.tree.as_ref()?;
        Some(tree.query(&q).nearest_one::<SquaredEuclidean<f64>>().execute().item as usize)
    }

    /// Signed distance from `q` to the nearest road-edge point: positive is
    /// off the road. Waymax rule (metrics/roadgraph.py): sign of
    /// cross(q - p, d) at the nearest point p, or of the previous point's
    /// cross product when that point is on the same polyline and its cross
    /// is smaller, signed (`cross_prior < cross`). Signed, not by absolute
    /// value: at a sharp corner of an edge the two crosses have opposite
    /// signs and about the same size, and Waymax lets the more on-road one
    /// (the negative) win. `None` when the map has no road edges.
    pub fn signed_distance(&self, q: [f64; 2]) -> Option<f64> {
        if !(q[0].is_finite() && q[1].is_finite()) {
            return None;
        }
        let i = self.nearest_point(q)?;
        let p = self.points[i];
        let to_q = [q[0] - p[0], q[1] - p[1]];
        let mut c = cross(to_q, self.dirs[i]);
        if i > 0 && self.polyline[i - 1] == self.polyline[i] {
            let cp = cross(to_q, self.dirs[i - 1]);
            if cp < c {
                c = cp;
            }
        }
        let dist = to_q[0].hypot(to_q[1]);
        Some(if c > 0.0 {
            dist
        } else if c < 0.0 {
            -dist
        } else {
            0.0
        })
    }
}

/// A polyline with cumulative arc length, for routes and lane paths.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ArcPolyline {
    pub points: Vec<[f64; 2]>,
    /// Cumulative arc length at each point (s[0] = 0).
    pub s: Vec<f64>,
}

/// Where a point projects on an `ArcPolyline`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// Arc length of the foot point.
    pub s: f64,
    /// Signed lateral offset, positive to the left of the direction of travel.
    pub lateral: f64,
    /// Segment index of the foot point.
    pub segment: usize,
}

impl ArcPolyline {
    /// Drops repeated points; fewer than two distinct points give an empty line.
    pub fn new(raw: &[[f64; 2]]) -> Self {
        let mut line = Self {
            points: Vec::with_capacity(raw.len()),
            s: Vec::with_capacity(raw.len()),
        };
        line.append(raw);
        if line.points.len() < 2 {
            return Self::default();
        }
        line
    }

    /// `ArcPolyline::new(raw ++ more)` for this line built as `new(raw)`,
    /// bit for bit, without measuring `raw` again (lane paths that start
    /// with a lane already measured). `None` when this line is empty: the
    /// point `new` may have kept of `raw` is gone with it.
    pub fn extended(&self, more: &[[f64; 2]]) -> Option<Self> {
        if self.is_empty() {
            return None;
        }
        let mut line = self.clone();
        line.append(more);
        Some(line)
    }

    /// `new`'s scan, continued from the points kept so far: drops
    /// non-finite points and repeats of the last kept point, and carries
    /// the arc length on from the last one (the same additions, in the
    /// same order, as one scan of everything).
    fn append(&mut self, raw: &[[f64; 2]]) {
        let measured = self.points.len();
        for p in raw {
            if !(p[0].is_finite() && p[1].is_finite()) {
                continue;
            }
            // (The squared test first: hypot only for points that may be
            // repeats, the same ones are dropped.)
            if let Some(l) = self.points.last()
                && (p[0] - l[0]).powi(2) + (p[1] - l[1]).powi(2) < 1e-12 * (1.0 + 1e-6)
                && (p[0] - l[0]).hypot(p[1] - l[1]) < 1e-6
            {
                continue;
            }
            self.points.push(*p);
        }
        let mut acc = self.s.last().copied().unwrap_or(0.0);
        for k in measured..self.points.len() {
            if k > 0 {
                let (a, b) = (self.points[k - 1], self.points[k]);
                acc += (b[0] - a[0]).hypot(b[1] - a[1]);
            }
            self.s.push(acc);
        }
    }

    pub fn is_empty(&self) -> bool {
        self.points.len() < 2
    }

    pub fn length(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    /// Orthogonal projection on the nearest segment (ends extend the line).
    ///
    /// Interior segments that cannot be nearer than the best so far are
    /// skipped without being measured: every point of segments `k..j` lies
    /// within arc length `s[j + 1] - s[k]` of point `k` (a chord is never
    /// longer than its arc), so when that is below `|q - p_k| - best -
    /// SKIP_MARGIN` none of them can win the strict `<` below. The margin
    /// (1 um) dwarfs the rounding of `s` and of the foot points, so the
    /// segments measured, and the result, are the same as scanning all.
    ///
    /// "Best" is also bounded from the start by the nearest of every
    /// `BOUND_STRIDE`-th vertex (and the last): a vertex is a point of the
    /// line, so the winning segment is no farther than it. Without that
    /// bound a scan measures every segment up to the nearest one (each is
    /// about as near as the best before it); with it, the scan jumps to
    /// the few segments around the nearest vertex. Segments the bound
    /// skips are more than `SKIP_MARGIN` farther than the winner, so the
    /// result stays that of scanning all.
    pub fn project(&self, q: [f64; 2]) -> Option<Projection> {
        const SKIP_MARGIN: f64 = 1e-6;
        const BOUND_STRIDE: usize = 8;
        if self.is_empty() {
            return None;
        }
        let last = self.points.len() - 2;
        let square = |a: [f64; 2]| {
            let (dx, dy) = (q[0] - a[0], q[1] - a[1]);
            dx * dx + dy * dy
        };
        // NaN squares (a non-finite query) never lower the bound.
        let vertex_bound =
            self.points
                .iter()
                .step_by(BOUND_STRIDE)
                .chain(self.points.last())
                .fold(f64::INFINITY, |m, a| {
                    let d2 = square(*a);
                    if d2 < m { d2 } else { m }
                });
        let mut best: Option<(f64, Projection)> = None;
        let mut k = 0;
        while k <= last {
            if k > 0
                && k < last
                && let Some((bd, _)) = best
            {
                let a = self.points[k];
                let bd = if vertex_bound < bd { vertex_bound } else { bd };
                // sqrt instead of hypot: a few ulps, far inside the margin.
                let slack = square(a).sqrt() - bd.sqrt() - SKIP_MARGIN;
                if slack > 0.0 {
                    let from = k;
                    while k < last && self.s[k + 1] - self.s[from] <= slack {
                        k += 1;
                    }
                    if k != from {
                        continue;
                    }
                }
            }
            self.measure_segment(k, last, q, &mut best);
            k += 1;
        }
        best.map(|(_, p)| p)
    }

    /// Segment `k`'s foot point of `q` (the first and last segments extend
    /// their lines, `last` = the last segment's index); it replaces `best`
    /// when its squared distance is strictly smaller.
    #[inline]
    fn measure_segment(&self, k: usize, last: usize, q: [f64; 2], best: &mut Option<(f64, Projection)>) {
        let a = self.points[k];
        let b = self.points[k + 1];
        let d = [b[0] - a[0], b[1] - a[1]];
        let len2 = d[0] * d[0] + d[1] * d[1];
        let t_raw = ((q[0] - a[0]) * d[0] + (q[1] - a[1]) * d[1]) / len2;
        let lo = if k == 0 { f64::NEG_INFINITY } else { 0.0 };
        let hi = if k == last { f64::INFINITY } else { 1.0 };
        let t = t_raw.clamp(lo, hi);
        let f = [a[0] + t * d[0], a[1] + t * d[1]];
        let dist2 = (q[0] - f[0]).powi(2) + (q[1] - f[1]).powi(2);
        if best.as_ref().is_none_or(|(bd, _)| dist2 < *bd) {
            let len = len2.sqrt();
            let lateral = cross(d, [q[0] - a[0], q[1] - a[1]]) / len;
            *best = Some((
                dist2,
                Projection {
                    s: self.s[k] + t * len,
                    lateral,
                    segment: k,
                },
            ));
        }
    }

    /// Point and heading at arc length `s` (clamped to the line).
    pub fn at(&self, s: f64) -> ([f64; 2], f64) {
        let Some((k, t)) = self.segment_at(s) else {
            return ([0.0, 0.0], 0.0);
        };
        let (a, b) = (self.points[k], self.points[k + 1]);
        (self.lerp(k, t), (b[1] - a[1]).atan2(b[0] - a[0]))
    }

    /// The point of `at(s)` alone: the same arithmetic without the
    /// heading's atan2, for callers that only need the point (pure-pursuit
    /// targets, resampling).
    pub fn point_at(&self, s: f64) -> [f64; 2] {
        self.segment_at(s).map_or([0.0, 0.0], |(k, t)| self.lerp(k, t))
    }

    /// The segment and the fraction along it at arc length `s` (clamped).
    #[inline]
    fn segment_at(&self, s: f64) -> Option<(usize, f64)> {
        if self.is_empty() {
            return None;
        }
        let s = s.clamp(0.0, self.length());
        let k = match self.s.binary_search_by(|v| v.total_cmp(&s)) {
            Ok(k) => k.min(self.points.len() - 2),
            Err(k) => k.saturating_sub(1).min(self.points.len() - 2),
        };
        let seg = self.s[k + 1] - self.s[k];
        Some((k, if seg > 0.0 { (s - self.s[k]) / seg } else { 0.0 }))
    }

    #[inline]
    fn lerp(&self, k: usize, t: f64) -> [f64; 2] {
        let (a, b) = (self.points[k], self.points[k + 1]);
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::MapFeatureKind;

    fn straight_road() -> Vec<MapPolyline> {
        // Road between y = -2 and y = 2; road on the left of each edge.
        let right = (0..=20).map(|i| [i as f64, -2.0]).collect();
        let left = (0..=20).rev().map(|i| [i as f64, 2.0]).collect();
        vec![
            MapPolyline::new(1, MapFeatureKind::RoadEdgeBoundary, right),
            MapPolyline::new(2, MapFeatureKind::RoadEdgeBoundary, left),
        ]
    }

    #[test]
    fn absurd_coordinates_fall_back_to_the_tree_without_panicking() {
        // One corrupt point 1e20 m away (a flipped exponent bit in a log).
        for far in [1e20, f64::MAX, -1e300] {
            let mut road = straight_road();
            road[0].points.push([far, -2.0]);
            let idx = RoadEdgeIndex::new(&road);
            assert!(idx.grid.is_none());
            let d = idx.signed_distance([5.3, 1.0]).unwrap();
            assert!(d < 0.0, "{far}: {d}");
        }
    }

    #[test]
    fn signed_distance_sign_follows_orientation() {
        let idx = RoadEdgeIndex::new(&straight_road());
        let inside = idx.signed_distance([5.3, 1.0]).unwrap();
        assert!(inside < 0.0 && (inside + 1.0).abs() < 0.2);
        assert!(idx.signed_distance([5.3, -2.5]).unwrap() > 0.0);
        assert!(idx.signed_distance([5.3, 2.5]).unwrap() > 0.0);
    }

    proptest::proptest! {
        /// The grid answer is the brute-force argmin (lowest index on ties),
        /// near the edges, far from them and outside the grid.
        #[test]
        fn nearest_point_is_exact(
            pts in proptest::collection::vec((-60.0..60.0f64, -60.0..60.0f64), 2..80),
            queries in proptest::collection::vec((-150.0..150.0f64, -150.0..150.0f64), 1..40),
        ) {
            let line: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            let idx = RoadEdgeIndex::new(&[MapPolyline::new(1, MapFeatureKind::RoadEdgeBoundary, line.clone())]);
            for (x, y) in queries {
                let q = [x, y];
                let brute = (0..line.len())
                    .min_by(|&a, &b| {
                        let da = (line[a][0] - q[0]).powi(2) + (line[a][1] - q[1]).powi(2);
                        let db = (line[b][0] - q[0]).powi(2) + (line[b][1] - q[1]).powi(2);
                        da.total_cmp(&db).then(a.cmp(&b))
                    })
                    .unwrap();
                let got = idx.nearest_point(q).unwrap();
                let d = |i: usize| (line[i][0] - q[0]).powi(2) + (line[i][1] - q[1]).powi(2);
                // The k-d tree fallback may break exact ties differently.
                proptest::prop_assert!(got == brute || d(got) == d(brute));
            }
        }
    }

    /// Every segment measured, in order (first strict minimum kept): what
    /// `project` computes without skipping.
    fn project_scanning_all(pl: &ArcPolyline, q: [f64; 2]) -> Option<Projection> {
        let last = pl.points.len().checked_sub(2)?;
        let mut best = None;
        for k in 0..=last {
            pl.measure_segment(k, last, q, &mut best);
        }
        best.map(|(_, p)| p)
    }

    proptest::proptest! {
        /// Skipping segments that cannot win changes nothing, bit for bit:
        /// random walks (dense and sparse points, turns and reversals) and
        /// queries on, near and far from them.
        #[test]
        fn projection_skipping_matches_the_full_scan(
            steps in proptest::collection::vec((0.05..6.0f64, -2.5..2.5f64), 1..120),
            queries in proptest::collection::vec((-0.5..1.5f64, -30.0..30.0f64), 1..30),
        ) {
            let (mut x, mut y, mut h) = (0.0, 0.0, 0.0);
            let mut raw = vec![[x, y]];
            for (len, turn) in &steps {
                h += turn;
                x += len * f64::cos(h);
                y += len * f64::sin(h);
                raw.push([x, y]);
            }
            let pl = ArcPolyline::new(&raw);
            for (u, off) in queries {
                // Along the walk's chord, off to the side.
                let q = [u * x - off * y.signum(), u * y + off];
                let got = pl.project(q);
                let want = project_scanning_all(&pl, q);
                proptest::prop_assert_eq!(got.map(|p| (p.s.to_bits(), p.lateral.to_bits(), p.segment)),
                    want.map(|p| (p.s.to_bits(), p.lateral.to_bits(), p.segment)));
                // Near a vertex (where the vertex bound is tightest: every
                // eighth one bounds the search) and far from the whole walk.
                let v = pl.points[((u.abs() * 997.0) as usize) % pl.points.len()];
                for q in [[v[0] + 0.01 * off, v[1] - 0.003 * off], [v[0] + 10.0 * off, v[1] + 7.0 * off]] {
                    let got = pl.project(q);
                    let want = project_scanning_all(&pl, q);
                    proptest::prop_assert_eq!(got.map(|p| (p.s.to_bits(), p.lateral.to_bits(), p.segment)),
                        want.map(|p| (p.s.to_bits(), p.lateral.to_bits(), p.segment)));
                }
                // And exactly on a vertex.
                if let Some(v) = pl.points.get(pl.points.len() / 2) {
                    let got = pl.project(*v).map(|p| (p.s.to_bits(), p.segment));
                    let want = project_scanning_all(&pl, *v).map(|p| (p.s.to_bits(), p.segment));
                    proptest::prop_assert_eq!(got, want);
                }
            }
        }
    }

    proptest::proptest! {
        /// `point_at` is `at`'s point, bit for bit, inside the line, at its
        /// vertices and clamped beyond both ends.
        #[test]
        fn point_at_is_the_point_of_at(
            pts in proptest::collection::vec((-50.0..50.0f64, -50.0..50.0f64), 0..40),
            fractions in proptest::collection::vec(-0.2..1.2f64, 1..20),
        ) {
            let raw: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            let pl = ArcPolyline::new(&raw);
            let bits = |p: [f64; 2]| (p[0].to_bits(), p[1].to_bits());
            for f in fractions {
                let s = f * pl.length();
                proptest::prop_assert_eq!(bits(pl.point_at(s)), bits(pl.at(s).0));
            }
            for &s in &pl.s {
                proptest::prop_assert_eq!(bits(pl.point_at(s)), bits(pl.at(s).0));
            }
        }
    }

    proptest::proptest! {
        /// `new(a).extended(b)` is `new(a ++ b)`, bit for bit, with repeats
        /// and non-finite points on either side of the seam; `None` exactly
        /// when `new(a)` is empty.
        #[test]
        fn extended_is_new_of_the_concatenation(
            a in proptest::collection::vec((0u8..8, -30.0..30.0f64, -30.0..30.0f64), 0..30),
            b in proptest::collection::vec((0u8..8, -30.0..30.0f64, -30.0..30.0f64), 0..30),
        ) {
            // 0: a repeat of the previous point, 1: a NaN, else the point.
            let raw = |v: &[(u8, f64, f64)], prev: Option<[f64; 2]>| {
                let mut out: Vec<[f64; 2]> = Vec::new();
                for &(kind, x, y) in v {
                    let last = out.last().copied().or(prev);
                    out.push(match (kind, last) {
                        (0, Some(l)) => [l[0] + 1e-9, l[1]],
                        (1, _) => [f64::NAN, y],
                        _ => [x, y],
                    });
                }
                out
            };
            let ra = raw(&a, None);
            let rb = raw(&b, ra.last().copied());
            let whole: Vec<[f64; 2]> = ra.iter().chain(&rb).copied().collect();
            let bits = |l: &ArcPolyline| {
                (
                    l.points.iter().map(|p| (p[0].to_bits(), p[1].to_bits())).collect::<Vec<_>>(),
                    l.s.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                )
            };
            let head = ArcPolyline::new(&ra);
            match head.extended(&rb) {
                Some(got) => proptest::prop_assert_eq!(bits(&got), bits(&ArcPolyline::new(&whole))),
                None => proptest::prop_assert!(head.is_empty()),
            }
        }
    }

    /// Waymax's corner rule (issue 11): at the corner point of an edge that
    /// turns right (the road wraps around the corner), a query on the road
    /// beside the incoming segment has a positive cross with the corner's
    /// own direction and a larger-magnitude negative cross with the prior
    /// point's. The old |cross| comparison kept the positive one (offroad
    /// at +0.5 m); Waymax's signed `cross_prior < cross` takes the prior's
    /// (on the road, -0.5 m).
    #[test]
    fn right_angle_corner_uses_the_signed_smaller_cross() {
        // East along y = 0 to the corner (10, 0), then south: the road is
        // left of each segment, y > 0 or x > 10.
        let mut pts: Vec<[f64; 2]> = (0..=10).map(|i| [i as f64, 0.0]).collect();
        pts.extend((1..=10).map(|i| [10.0, -(i as f64)]));
        let idx = RoadEdgeIndex::new(&[MapPolyline::new(1, MapFeatureKind::RoadEdgeBoundary, pts)]);
        let q = [9.7, 0.4];
        let i = idx.nearest_point(q).unwrap();
        assert_eq!(idx.points[i], [10.0, 0.0], "the corner is the nearest point");
        let to_q = [q[0] - 10.0, q[1]];
        let (c, c_prior) = (cross(to_q, idx.dirs[i]), cross(to_q, idx.dirs[i - 1]));
        assert!(
            (c - 0.3).abs() < 1e-12 && (c_prior + 0.4).abs() < 1e-12,
            "{c} {c_prior}"
        );
        // The old rule (smaller |cross|) would keep +0.3: offroad at +0.5 m.
        let old = if c_prior.abs() < c.abs() { c_prior } else { c };
        assert!(old > 0.0);
        let d = idx.signed_distance(q).unwrap();
        assert!((d + 0.5).abs() < 1e-12, "Waymax: on the road at -0.5 m, got {d}");
        // Where both crosses agree nothing changes: off the road in the
        // corner's outside quadrant, on it past the corner.
        assert!(idx.signed_distance([9.7, -0.4]).unwrap() > 0.0);
        assert!(idx.signed_distance([10.3, 0.4]).unwrap() < 0.0);
    }

    #[test]
    fn stored_directions_are_used_as_given() {
        // The same straight edge, but the file says its points face west:
        // the road side flips with them (no recomputation).
        let mut edge = MapPolyline::new(
            1,
            MapFeatureKind::RoadEdgeBoundary,
            vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]],
        );
        let q = [1.0, 1.0];
        assert!(
            RoadEdgeIndex::new(std::slice::from_ref(&edge))
                .signed_distance(q)
                .unwrap()
                < 0.0
        );
        edge.dirs = vec![[-1.0, 0.0]; 3];
        assert!(RoadEdgeIndex::new(&[edge]).signed_distance(q).unwrap() > 0.0);
    }

    #[test]
    fn no_edges_no_distance() {
        assert!(RoadEdgeIndex::new(&[]).signed_distance([0.0, 0.0]).is_none());
    }

    #[test]
    fn projection_gives_arc_length_and_side() {
        let pl = ArcPolyline::new(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]);
        let p = pl.project([4.0, 1.0]).unwrap();
        assert!((p.s - 4.0).abs() < 1e-12 && (p.lateral - 1.0).abs() < 1e-12);
        let p = pl.project([11.0, 5.0]).unwrap();
        assert!((p.s - 15.0).abs() < 1e-12 && p.lateral < 0.0);
        let (pt, h) = pl.at(12.0);
        assert!((pt[0] - 10.0).abs() < 1e-12 && (pt[1] - 2.0).abs() < 1e-12);
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
