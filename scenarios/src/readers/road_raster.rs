//! Raster and contour geometry of the CommonRoad reader's road edges: the
//! union of drivable lanelets rasterised into cells, closed with a disc
//! (an exact Euclidean distance transform), its contour traced into rings
//! with the road on their left, and the polyline helpers the edges are
//! built with (area, point-to-segment distance, simplification, length).
//! Kept apart from the XML reading so each file holds one idea.

/// Cell size of the drivable-area raster the road edges are traced from, m.
pub(crate) const RASTER_CELL_M: f64 = 0.2;
/// Most raster cells (larger maps get coarser cells).
pub(crate) const MAX_RASTER_CELLS: f64 = 8e6;

/// The drivable area as a raster: `inside[j * w + i]` is the cell whose
/// centre is `origin + ((i, j) + 0.5) * cell`. A raster makes the union of
/// overlapping, nearly touching and crossing lanelets exact up to a cell
/// without polygon clipping, and its contour is closed by construction.
pub(crate) struct Raster {
    pub(crate) w: usize,
    pub(crate) h: usize,
    pub(crate) cell: f64,
    pub(crate) origin: [f64; 2],
    pub(crate) inside: Vec<bool>,
}

impl Raster {
    /// An empty raster over `rings` with at least `margin` m of border, or
    /// None when there is nothing to cover.
    pub(crate) fn covering(rings: &[Vec<[f64; 2]>], margin: f64) -> Option<Self> {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in rings.iter().flatten() {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
            return None;
        }
        let span = [hi[0] - lo[0] + 2.0 * margin, hi[1] - lo[1] + 2.0 * margin];
        // Huge (or absurd) maps get coarser cells so memory stays bounded.
        let cell = RASTER_CELL_M.max((span[0] * span[1] / MAX_RASTER_CELLS).sqrt());
        // The border keeps the closed area (and so every contour) off the
        // raster's rim: closing by `margin` needs that many cells plus two.
        let border = (margin / cell).ceil() + 2.0;
        let (w, h) = (
            ((hi[0] - lo[0]) / cell).ceil() + 2.0 * border + 1.0,
            ((hi[1] - lo[1]) / cell).ceil() + 2.0 * border + 1.0,
        );
        if !(w * h <= 2.0 * MAX_RASTER_CELLS) {
            return None;
        }
        let (w, h) = (w as usize, h as usize);
        Some(Self {
            w,
            h,
            cell,
            origin: [lo[0] - border * cell, lo[1] - border * cell],
            inside: vec![false; w * h],
        })
    }

    /// Marks the cells whose centres are inside `ring` (even-odd scanline).
    pub(crate) fn fill(&mut self, ring: &[[f64; 2]]) {
        let n = ring.len();
        if n < 3 {
            return;
        }
        let (ylo, yhi) = ring.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p[1]), b.max(p[1]))
        });
        let j0 = ((ylo - self.origin[1]) / self.cell - 0.5).ceil().max(0.0);
        let j1 = ((yhi - self.origin[1]) / self.cell - 0.5)
            .floor()
            .min((self.h - 1) as f64);
        if !(j0 <= j1) {
            return;
        }
        let mut xs = Vec::new();
        for j in j0 as usize..=j1 as usize {
            let yc = self.origin[1] + (j as f64 + 0.5) * self.cell;
            xs.clear();
            for k in 0..n {
                let (a, b) = (ring[k], ring[(k + 1) % n]);
                if (a[1] > yc) != (b[1] > yc) {
                    xs.push(a[0] + (yc - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                let i0 = ((pair[0] - self.origin[0]) / self.cell - 0.5).ceil().max(0.0);
                let i1 = ((pair[1] - self.origin[0]) / self.cell - 0.5)
                    .floor()
                    .min((self.w - 1) as f64);
                if i0 <= i1 {
                    let row = j * self.w;
                    self.inside[row + i0 as usize..=row + i1 as usize].fill(true);
                }
            }
        }
    }

    /// Morphological closing with a disc of `radius` m (dilate, then erode):
    /// fills gaps narrower than 2 x radius between lanelets and rounds the
    /// road's concave corners to that radius, which the nearest-point
    /// offroad rule needs (at a sharp concave corner it misjudges the side).
    pub(crate) fn close(&mut self, radius: f64) {
        let r2 = (radius / self.cell).powi(2);
        if r2 < 1.0 {
            return;
        }
        let to_inside = sq_distance(&self.inside, self.w, self.h);
        let outside: Vec<bool> = to_inside.iter().map(|&d| d > r2).collect();
        let to_outside = sq_distance(&outside, self.w, self.h);
        for (c, d) in self.inside.iter_mut().zip(to_outside) {
            *c = *c || d > r2;
        }
    }

    /// Position of contour point `key`: the midpoint between two adjacent
    /// cell centres (even keys: cell (i, j) and (i + 1, j); odd: (i, j) and
    /// (i, j + 1)).
    pub(crate) fn midpoint(&self, key: usize) -> [f64; 2] {
        let (i, j) = ((key / 2) % self.w, (key / 2) / self.w);
        let (dx, dy) = if key % 2 == 0 { (1.0, 0.5) } else { (0.5, 1.0) };
        [
            self.origin[0] + (i as f64 + dx) * self.cell,
            self.origin[1] + (j as f64 + dy) * self.cell,
        ]
    }

    /// Closed contours of the inside cells (marching squares over cell
    /// centres), each oriented with the inside on its left: outer
    /// boundaries counter-clockwise, holes clockwise. Diagonal neighbours
    /// count as connected. Deterministic: contours start at their lowest key.
    pub(crate) fn contours(&self) -> Vec<Vec<[f64; 2]>> {
        const NONE: u32 = u32::MAX;
        let w = self.w;
        let mut next = vec![NONE; 2 * w * self.h];
        let at = |i: usize, j: usize| self.inside[j * w + i];
        for j in 0..self.h - 1 {
            for i in 0..w - 1 {
                // Corners and edges counter-clockwise from the bottom left;
                // edge k joins corner k to corner k + 1.
                let c = [at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)];
                if c.iter().all(|&v| v == c[0]) {
                    continue;
                }
                let keys = [
                    2 * (j * w + i),
                    2 * (j * w + i + 1) + 1,
                    2 * ((j + 1) * w + i),
                    2 * (j * w + i) + 1,
                ];
                // Leave at an inside -> outside crossing, arrive at the next
                // outside -> inside one: the inside stays on the left.
                for k in 0..4 {
                    if c[k] && !c[(k + 1) % 4] {
                        for m in 1..4 {
                            let e = (k + m) % 4;
                            if !c[e] && c[(e + 1) % 4] {
                                next[keys[k]] = keys[e] as u32;
                                break;
                            }
                        }
                    }
                }
            }
        }
        let mut seen = vec![false; next.len()];
        let mut out = Vec::new();
        for start in 0..next.len() {
            if next[start] == NONE || seen[start] {
                continue;
            }
            let mut ring = Vec::new();
            let mut k = start;
            while !seen[k] {
                seen[k] = true;
                ring.push(self.midpoint(k));
                match next[k] {
                    NONE => break,
                    n => k = n as usize,
                }
            }
            out.push(ring);
        }
        out
    }
}

/// Squared distance (in cells) from every cell to the nearest marked cell
/// (exact Euclidean distance transform, Felzenszwalb & Huttenlocher 2012).
pub(crate) fn sq_distance(mask: &[bool], w: usize, h: usize) -> Vec<f64> {
    const FAR: f64 = 1e20;
    let mut g: Vec<f64> = mask.iter().map(|&m| if m { 0.0 } else { FAR }).collect();
    let n = w.max(h);
    let (mut f, mut d, mut v, mut z) = (vec![0.0; n], vec![0.0; n], vec![0usize; n], vec![0.0; n + 1]);
    for i in 0..w {
        for j in 0..h {
            f[j] = g[j * w + i];
        }
        distance_1d(&f[..h], &mut d[..h], &mut v, &mut z);
        for j in 0..h {
            g[j * w + i] = d[j];
        }
    }
    for j in 0..h {
        f[..w].copy_from_slice(&g[j * w..(j + 1) * w]);
        distance_1d(&f[..w], &mut d[..w], &mut v, &mut z);
        g[j * w..(j + 1) * w].copy_from_slice(&d[..w]);
    }
    g
}

/// One dimension of `sq_distance`: d[q] = min_p (q - p)^2 + f[p] by the
/// lower envelope of parabolas.
pub(crate) fn distance_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let sq = |q: usize| (q as f64) * (q as f64);
    let mut k = 0;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + sq(q)) - (f[p] + sq(p))) / (2.0 * (q - p) as f64);
            if k > 0 && s <= z[k] {
                k -= 1;
                continue;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    k = 0;
    for (q, out) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        *out = (q as f64 - p as f64).powi(2) + f[p];
    }
}

/// Signed area (positive counter-clockwise) of a closed ring.
pub(crate) fn ring_area(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    0.5 * (0..n)
        .map(|k| {
            let (a, b) = (ring[k], ring[(k + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
}

/// Distance from `p` to the segment a-b, with the segment parameter of the
/// foot point (unclamped).
pub(crate) fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64) {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        ((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2
    } else {
        0.0
    };
    let tc = t.clamp(0.0, 1.0);
    let f = [a[0] + tc * d[0], a[1] + tc * d[1]];
    ((p[0] - f[0]).hypot(p[1] - f[1]), t)
}

/// Douglas-Peucker: the points of `pts` within `tol` m of the simplified
/// line are dropped (the ends are kept).
pub(crate) fn simplify(pts: &[[f64; 2]], tol: f64) -> Vec<[f64; 2]> {
    if pts.len() < 3 {
        return pts.to_vec();
    }
    let mut keep = vec![false; pts.len()];
    keep[0] = true;
    keep[pts.len() - 1] = true;
    let mut stack = vec![(0, pts.len() - 1)];
    while let Some((a, b)) = stack.pop() {
        let (mut worst, mut at) = (0.0, a);
        for k in a + 1..b {
            let d = segment_distance(pts[k], pts[a], pts[b]).0;
            if d > worst {
                (worst, at) = (d, k);
            }
        }
        if worst > tol {
            keep[at] = true;
            stack.push((a, at));
            stack.push((at, b));
        }
    }
    pts.iter().zip(keep).filter(|(_, k)| *k).map(|(p, _)| *p).collect()
}

pub(crate) fn path_length(pts: &[[f64; 2]]) -> f64 {
    pts.windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_transform_is_exact_on_a_small_grid() {
        let (w, h) = (7, 5);
        let mut mask = vec![false; w * h];
        mask[2 * w + 3] = true;
        mask[w * h - 1] = true;
        let d = sq_distance(&mask, w, h);
        for j in 0..h {
            for i in 0..w {
                let brute = [(3usize, 2usize), (w - 1, h - 1)]
                    .iter()
                    .map(|&(a, b)| (i as f64 - a as f64).powi(2) + (j as f64 - b as f64).powi(2))
                    .fold(f64::INFINITY, f64::min);
                assert_eq!(d[j * w + i], brute, "({i}, {j})");
            }
        }
    }
}
