//! Planar geometry for the metrics: angle wrapping, oriented boxes and the
//! separating-axis overlap test with SPEC semantics (overlap only when the
//! projections overlap with positive length on all four axes, so boxes that
//! merely touch do not collide), and a sweep-and-prune broad phase for the
//! every-object overlap metric.

use std::f64::consts::PI;

/// Wraps an angle to [-pi, pi).
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w.is_finite() { w } else { 0.0 }
}

/// Distance from `q` to the segment a-b: to its nearest point, or to `a`
/// when the segment has no length. The workspace's one point-to-segment
/// distance (the IDM agent's posted speed limit, the encoder's lane speed
/// limit, the route reader's lane match, mining's box distance); the
/// readers that also need the foot point compute that first and keep
/// their own rounding.
#[inline]
pub fn point_segment_distance(q: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let [ex, ey] = point_segment_offset(q, a, b);
    ex.hypot(ey)
}

/// The vector from the nearest point of segment a-b to `q` (its length is
/// `point_segment_distance`): callers that reject far segments compare its
/// squared length before paying for the hypot.
#[inline]
pub fn point_segment_offset(q: [f64; 2], a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((q[0] - a[0]) * d[0] + (q[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    [q[0] - a[0] - t * d[0], q[1] - a[1] - t * d[1]]
}

/// Whether `q` is more than `reach` outside segment a-b's bounding box
/// on either axis: then no point of the segment is within `reach` of `q`,
/// so a nearest-segment search can skip it before any division (a NaN
/// `q` is never outside).
#[inline]
pub fn beyond_segment_box(q: [f64; 2], a: [f64; 2], b: [f64; 2], reach: f64) -> bool {
    q[0] < a[0].min(b[0]) - reach
        || q[0] > a[0].max(b[0]) + reach
        || q[1] < a[1].min(b[1]) - reach
        || q[1] > a[1].max(b[1]) + reach
}

/// 2D cross product a.x*b.y - a.y*b.x.
#[inline]
pub fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// An oriented box: centre, full length (along yaw) and full width.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    pub x: f64,
    pub y: f64,
    pub length: f64,
    pub width: f64,
    pub yaw: f64,
}

impl OrientedBox {
    pub fn new(x: f64, y: f64, length: f64, width: f64, yaw: f64) -> Self {
        Self {
            x,
            y,
            length,
            width,
            yaw,
        }
    }

    /// Corners counter-clockwise from front-left: FL, RL, RR, FR.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let hl = 0.5 * self.length;
        let hw = 0.5 * self.width;
        let f = [c * hl, s * hl];
        let l = [-s * hw, c * hw];
        [
            [self.x + f[0] + l[0], self.y + f[1] + l[1]],
            [self.x - f[0] + l[0], self.y - f[1] + l[1]],
            [self.x - f[0] - l[0], self.y - f[1] - l[1]],
            [self.x + f[0] - l[0], self.y + f[1] - l[1]],
        ]
    }

    /// Radius of the circumscribed circle (broad phase).
    #[inline]
    pub fn radius(&self) -> f64 {
        0.5 * (self.length * self.length + self.width * self.width).sqrt()
    }
}

/// Separating-axis test on the 4 box axes. True iff the projections overlap
/// with positive length on every axis (touching boxes do not overlap). A
/// box of zero length or width projects to a point on one of its own axes,
/// so it never overlaps anything, exactly as in Waymax's `has_overlap`
/// (the zero-size pedestrians of GPUDrive/Nocturne conversions count as no
/// collision there, and here).
pub fn boxes_overlap(a: &OrientedBox, b: &OrientedBox) -> bool {
    let dx = b.x - a.x;
    let dy = b.y - a.y;
    let (sa, ca) = a.yaw.sin_cos();
    let (sb, cb) = b.yaw.sin_cos();
    let axes = [[ca, sa], [-sa, ca], [cb, sb], [-sb, cb]];
    let (ha, wa) = (0.5 * a.length, 0.5 * a.width);
    let (hb, wb) = (0.5 * b.length, 0.5 * b.width);
    for ax in axes {
        // Half extent of each box projected on the axis.
        let ra = ha * (ca * ax[0] + sa * ax[1]).abs() + wa * (-sa * ax[0] + ca * ax[1]).abs();
        let rb = hb * (cb * ax[0] + sb * ax[1]).abs() + wb * (-sb * ax[0] + cb * ax[1]).abs();
        let dist = (dx * ax[0] + dy * ax[1]).abs();
        // With both half extents positive, the projections share a stretch
        // of positive length iff the centres are closer than their sum; a
        // zero extent shares at most a point.
        if dist >= ra + rb || !(ra > 0.0 && rb > 0.0) {
            return false;
        }
    }
    true
}

/// For each box, whether it overlaps any other box (only entries with
/// `valid[i]` take part). Sweep-and-prune on x over circumscribed circles,
/// then the exact SAT. `out` is cleared and filled, one flag per box.
pub fn any_overlap_per_box(
    boxes: &[OrientedBox],
    valid: &[bool],
    scratch: &mut Vec<(f64, f64, usize)>,
    out: &mut Vec<bool>,
) {
    out.clear();
    out.resize(boxes.len(), false);
    scratch.clear();
    for (i, b) in boxes.iter().enumerate() {
        if valid[i] {
            let r = b.radius();
            scratch.push((b.x - r, b.x + r, i));
        }
    }
    scratch.sort_unstable_by(|p, q| p.0.total_cmp(&q.0).then(p.2.cmp(&q.2)));
    for k in 0..scratch.len() {
        let (_, hi, i) = scratch[k];
        for &(lo2, _, j) in &scratch[k + 1..] {
            if lo2 > hi {
                break;
            }
            let (a, b) = (&boxes[i], &boxes[j]);
            let ry = a.radius() + b.radius();
            if (a.y - b.y).abs() > ry || (out[i] && out[j]) {
                continue;
            }
            if boxes_overlap(a, b) {
                out[i] = true;
                out[j] = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn touching_boxes_do_not_overlap() {
        let a = OrientedBox::new(0.0, 0.0, 4.0, 2.0, 0.0);
        let b = OrientedBox::new(4.0, 0.0, 4.0, 2.0, 0.0);
        assert!(!boxes_overlap(&a, &b));
        let c = OrientedBox::new(3.999, 0.0, 4.0, 2.0, 0.0);
        assert!(boxes_overlap(&a, &c));
        let d = OrientedBox::new(0.0, 2.0, 4.0, 2.0, 0.0);
        assert!(!boxes_overlap(&a, &d));
    }

    /// Issue 11: a zero-size box (a pedestrian whose size the converter
    /// lost) inside another never overlaps it, as in Waymax.
    #[test]
    fn zero_size_boxes_never_overlap() {
        let ego = OrientedBox::new(0.0, 0.0, 4.5, 2.0, 0.3);
        for (l, w) in [(0.0, 0.0), (0.0, 0.8), (0.8, 0.0)] {
            for yaw in [0.0, 0.7, PI / 2.0] {
                let ped = OrientedBox::new(0.2, -0.1, l, w, yaw);
                assert!(!boxes_overlap(&ego, &ped), "{l} x {w} at {yaw}");
                assert!(!boxes_overlap(&ped, &ego), "{l} x {w} at {yaw}");
            }
        }
        // The same pedestrian with a size is a collision.
        assert!(boxes_overlap(&ego, &OrientedBox::new(0.2, -0.1, 0.8, 0.8, 0.0)));
    }

    #[test]
    fn rotated_diamond_gap() {
        // A box rotated 45 degrees whose corner stops short of the other box.
        let a = OrientedBox::new(0.0, 0.0, 2.0, 2.0, 0.0);
        let half_diag = 2f64.sqrt();
        let b = OrientedBox::new(1.0 + half_diag + 0.01, 0.0, 2.0, 2.0, PI / 4.0);
        assert!(!boxes_overlap(&a, &b));
        let c = OrientedBox::new(1.0 + half_diag - 0.01, 0.0, 2.0, 2.0, PI / 4.0);
        assert!(boxes_overlap(&a, &c));
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * PI) - (-PI)).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert_eq!(wrap_angle(f64::NAN), 0.0);
    }

    fn arb_box() -> impl Strategy<Value = OrientedBox> {
        (-10.0..10.0f64, -10.0..10.0f64, 0.5..8.0f64, 0.5..3.0f64, -4.0..4.0f64)
            .prop_map(|(x, y, l, w, yaw)| OrientedBox::new(x, y, l, w, yaw))
    }

    proptest! {
        #[test]
        fn overlap_is_symmetric(a in arb_box(), b in arb_box()) {
            prop_assert_eq!(boxes_overlap(&a, &b), boxes_overlap(&b, &a));
        }

        #[test]
        fn overlap_is_invariant_to_rigid_motion(a in arb_box(), b in arb_box(), th in -3.0..3.0f64, tx in -50.0..50.0f64) {
            let mv = |o: &OrientedBox| {
                let (s, c) = th.sin_cos();
                OrientedBox::new(c * o.x - s * o.y + tx, s * o.x + c * o.y, o.length, o.width, o.yaw + th)
            };
            // Skip near-touching cases where rounding decides.
            let margin = separation_margin(&a, &b);
            prop_assume!(margin.abs() > 1e-6);
            prop_assert_eq!(boxes_overlap(&a, &b), boxes_overlap(&mv(&a), &mv(&b)));
        }

        #[test]
        fn agrees_with_parry(a in arb_box(), b in arb_box()) {
            prop_assume!(separation_margin(&a, &b).abs() > 1e-3);
            prop_assert_eq!(boxes_overlap(&a, &b), parry_overlap(&a, &b));
        }

        #[test]
        fn broad_phase_matches_brute_force(bs in proptest::collection::vec(arb_box(), 1..20)) {
            let valid = vec![true; bs.len()];
            let mut out = Vec::new();
            any_overlap_per_box(&bs, &valid, &mut Vec::new(), &mut out);
            for i in 0..bs.len() {
                let brute = (0..bs.len()).any(|j| j != i && boxes_overlap(&bs[i], &bs[j]));
                prop_assert_eq!(out[i], brute);
            }
        }
    }

    /// Smallest (dist - (ra + rb)) over the 4 axes, negative when overlapping.
    fn separation_margin(a: &OrientedBox, b: &OrientedBox) -> f64 {
        let ca = a.corners();
        let cb = b.corners();
        let axes = [a.yaw, a.yaw + PI / 2.0, b.yaw, b.yaw + PI / 2.0];
        axes.iter()
            .map(|t| {
                let ax = [t.cos(), t.sin()];
                let pa: Vec<f64> = ca.iter().map(|p| p[0] * ax[0] + p[1] * ax[1]).collect();
                let pb: Vec<f64> = cb.iter().map(|p| p[0] * ax[0] + p[1] * ax[1]).collect();
                let (amin, amax) = (
                    pa.iter().cloned().fold(f64::MAX, f64::min),
                    pa.iter().cloned().fold(f64::MIN, f64::max),
                );
                let (bmin, bmax) = (
                    pb.iter().cloned().fold(f64::MAX, f64::min),
                    pb.iter().cloned().fold(f64::MIN, f64::max),
                );
                (bmin - amax).max(amin - bmax)
            })
            .fold(f64::MIN, f64::max)
    }

    fn parry_overlap(a: &OrientedBox, b: &OrientedBox) -> bool {
        use parry2d::math::{Pose, Vector};
        use parry2d::query::intersection_test;
        use parry2d::shape::Cuboid;
        let sa = Cuboid::new(Vector::new((a.length / 2.0) as f32, (a.width / 2.0) as f32));
        let sb = Cuboid::new(Vector::new((b.length / 2.0) as f32, (b.width / 2.0) as f32));
        let pa = Pose::new(Vector::new(a.x as f32, a.y as f32), a.yaw as f32);
        let pb = Pose::new(Vector::new(b.x as f32, b.y as f32), b.yaw as f32);
        intersection_test(&pa, &sa, &pb, &sb)
            .map(|r| r.intersecting)
            .unwrap_or(false)
    }
}
