//! The speed limit of the lane the ego is on. It is a separate question
//! from encoding (RL's route features ask it directly through
//! `ego_lane_speed_limit`), and the encoder asks it with the map index's
//! lane boxes so that lanes far from the ego are skipped without changing
//! the answer. This file owns that query and its reach; the boxes belong
//! to `map_index`.

use harness_core::geometry::{beyond_segment_box, point_segment_offset, wrap_angle};
use harness_core::scene::MapPolyline;

use super::map_index::BBox;

/// The speed limit of the lane the ego is on: nearest lane centre within
/// 3 m whose direction is within 60 degrees of the ego's heading.
pub fn ego_lane_speed_limit(map: &[MapPolyline], x: f64, y: f64, yaw: f64) -> Option<f64> {
    lane_speed_limit(map, None, x, y, yaw)
}

/// Lanes closer than this can hold the ego (`ego_lane_speed_limit`), m.
const LANE_REACH: f64 = 3.0;

/// Slack of the segment box test, m.
const SEGMENT_SLACK: f64 = 1e-3;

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
            // A segment whose bounding box is beyond the reach (by far more
            // than rounding) fails the squared test below too: it is
            // skipped before point_segment_offset's division. (A NaN ego
            // is never skipped here; a NaN point fails `len2 > 0`.)
            if beyond_segment_box([x, y], w[0], w[1], LANE_REACH + SEGMENT_SLACK) {
                continue;
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::rng::{rng_from_seed, unit_f64};
    use harness_core::scene::MapFeatureKind;

    /// The skipping (lane boxes, segment boxes, the squared test) changes
    /// no answer: 300 seeded maps of random-walk lanes, egos on, beside and
    /// far from them at any heading, against the plain definition of the
    /// reference encoder.
    #[test]
    fn lane_speed_limit_is_the_plain_definition() {
        let mut rng = rng_from_seed(15);
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * unit_f64(&mut rng);
        let mut found = 0;
        for _ in 0..300 {
            let map: Vec<MapPolyline> = (0..u(1.0, 5.0) as i64)
                .map(|i| {
                    let (mut x, mut y, mut h) = (0.0, u(-8.0, 8.0), 0.0);
                    let mut pts = vec![[x, y]];
                    for _ in 0..u(1.0, 40.0) as usize {
                        let len: f64 = u(0.2, 4.0);
                        h += u(-0.6, 0.6);
                        x += len * f64::cos(h);
                        y += len * f64::sin(h);
                        pts.push([x, y]);
                    }
                    let mut lane = MapPolyline::new(i, MapFeatureKind::LaneSurfaceStreet, pts);
                    lane.speed_limit = Some(u(5.0, 30.0));
                    lane
                })
                .collect();
            let index = super::super::map_index::test_index(&map);
            for _ in 0..20 {
                let (x, y, yaw) = (u(-10.0, 60.0), u(-15.0, 15.0), u(-3.2, 3.2));
                let want = super::super::reference::reference_lane_speed_limit(&map, x, y, yaw).map(f64::to_bits);
                found += want.is_some() as usize;
                assert_eq!(lane_speed_limit(&map, None, x, y, yaw).map(f64::to_bits), want);
                let boxes = (index.lane_boxes.as_slice(), index.tolerance(x, y));
                assert_eq!(lane_speed_limit(&map, Some(boxes), x, y, yaw).map(f64::to_bits), want);
            }
        }
        assert!(found > 300, "egos on a lane: {found}");
    }
}
