//! The speed limit of the lane the ego is on. It is a separate question
//! from encoding (RL's route features ask it directly through
//! `ego_lane_speed_limit`), and the encoder asks it with the map index's
//! lane boxes so that lanes far from the ego are skipped without changing
//! the answer. This file owns that query and its reach; the boxes belong
//! to `map_index`.

use harness_core::geometry::{point_segment_offset, wrap_angle};
use harness_core::scene::MapPolyline;

use super::map_index::BBox;

/// The speed limit of the lane the ego is on: nearest lane centre within
/// 3 m whose direction is within 60 degrees of the ego's heading.
pub fn ego_lane_speed_limit(map: &[MapPolyline], x: f64, y: f64, yaw: f64) -> Option<f64> {
    lane_speed_limit(map, None, x, y, yaw)
}

/// Lanes closer than this can hold the ego (`ego_lane_speed_limit`), m.
const LANE_REACH: f64 = 3.0;

/// `ego_lane_speed_limit`, skipping lanes whose bounding box (`boxes[i]` of
/// `map[i]`, when given) is farther than `LANE_REACH`: no segment of such a
/// lane can pass the exact test, so the result is the same.
pub(super) fn lane_speed_limit(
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
            let [ex, ey] = point_segment_offset([x, y], w[0], w[1]);
            // Segments clearly beyond the reach (squared, with a margin for
            // hypot's rounding) skip the hypot: the same ones fail below.
            if ex * ex + ey * ey > LANE_REACH * LANE_REACH * (1.0 + 1e-9) {
                continue;
            }
            let dist = ex.hypot(ey);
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
