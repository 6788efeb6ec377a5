//! Metric definitions of SPEC.md, as pure functions over boxes and states,
//! so they can be unit-tested on hand-built scenes and reused by the
//! simulator (ego metrics every step) and the throughput benchmark (every
//! valid object, as Waymax computes them). Each returns a value and says
//! when it has none (invalid steps are masked, never averaged in).

use crate::geometry::{OrientedBox, any_overlap_per_box, boxes_overlap};
use crate::roadgraph::RoadEdgeIndex;

/// Largest signed road-edge distance over the 4 corners of `b` (positive =
/// that corner is off the road). None when the map has no road edges.
#[inline]
pub fn max_corner_edge_distance(edges: &RoadEdgeIndex, b: &OrientedBox) -> Option<f64> {
    let mut best: Option<f64> = None;
    for c in b.corners() {
        let d = edges.signed_distance(c)?;
        best = Some(best.map_or(d, |m: f64| m.max(d)));
    }
    best
}

/// Offroad iff any corner is strictly off the road (stops at the first).
#[inline]
pub fn is_offroad(edges: &RoadEdgeIndex, b: &OrientedBox) -> bool {
    b.corners()
        .into_iter()
        .any(|c| edges.signed_distance(c).is_some_and(|d| d > 0.0))
}

/// Index of the first object whose box overlaps `ego` (objects with
/// `valid[i]` false and `skip` are ignored), scanning in index order.
pub fn first_overlap(ego: &OrientedBox, boxes: &[OrientedBox], valid: &[bool], skip: usize) -> Option<usize> {
    let r = ego.radius();
    (0..boxes.len()).find(|&i| {
        if i == skip || !valid[i] {
            return false;
        }
        let b = &boxes[i];
        let reach = r + b.radius();
        (b.x - ego.x).abs() < reach && (b.y - ego.y).abs() < reach && boxes_overlap(ego, b)
    })
}

/// Whether a collision is the ego's fault: its front half touches the other
/// box, or the other object is (nearly) stationary. Being rear-ended by a
/// non-reactive log agent is not at fault.
pub fn ego_at_fault(ego: &OrientedBox, other: &OrientedBox, other_speed: f64) -> bool {
    const STATIONARY: f64 = 0.5;
    if other_speed < STATIONARY {
        return true;
    }
    let (s, c) = ego.yaw.sin_cos();
    let q = 0.25 * ego.length;
    let front = OrientedBox::new(ego.x + c * q, ego.y + s * q, 0.5 * ego.length, ego.width, ego.yaw);
    boxes_overlap(&front, other)
}

/// Every-object metrics of one step, as Waymax computes them for all valid
/// objects: how many overlap another object and how many are offroad.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ObjectStepCounts {
    pub valid: u32,
    pub overlapping: u32,
    pub offroad: u32,
    pub infeasible: u32,
}

/// Reusable buffers for `all_object_step`.
#[derive(Default)]
pub struct AllObjectScratch {
    sweep: Vec<(f64, f64, usize)>,
    overlap: Vec<bool>,
}

/// Overlap and offroad for every valid object of one step.
pub fn all_object_step(
    edges: &RoadEdgeIndex,
    boxes: &[OrientedBox],
    valid: &[bool],
    scratch: &mut AllObjectScratch,
) -> ObjectStepCounts {
    any_overlap_per_box(boxes, valid, &mut scratch.sweep, &mut scratch.overlap);
    let mut counts = ObjectStepCounts::default();
    for (i, b) in boxes.iter().enumerate() {
        if !valid[i] {
            continue;
        }
        counts.valid += 1;
        counts.overlapping += scratch.overlap[i] as u32;
        counts.offroad += is_offroad(edges, b) as u32;
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{MapFeatureKind, MapPolyline};

    /// A straight two-lane road between y = -3.5 and y = 3.5.
    fn road() -> RoadEdgeIndex {
        let right = (0..=100).map(|i| [i as f64, -3.5]).collect();
        let left = (0..=100).rev().map(|i| [i as f64, 3.5]).collect();
        RoadEdgeIndex::new(&[
            MapPolyline::new(1, MapFeatureKind::RoadEdgeBoundary, right),
            MapPolyline::new(2, MapFeatureKind::RoadEdgeMedian, left),
        ])
    }

    #[test]
    fn offroad_corner_just_inside_and_just_outside() {
        let edges = road();
        // Width 2: corners at y = centre +- 1, x on edge sample points (the
        // metric measures to the nearest edge point, as Waymax does).
        let inside = OrientedBox::new(50.0, 2.49, 4.0, 2.0, 0.0);
        assert!(!is_offroad(&edges, &inside));
        let outside = OrientedBox::new(50.0, 2.51, 4.0, 2.0, 0.0);
        assert!(is_offroad(&edges, &outside));
        let d = max_corner_edge_distance(&edges, &outside).unwrap();
        assert!((d - 0.01).abs() < 1e-9, "{d}");
        // Right edge, rotated box whose front-right corner pokes out.
        let rotated = OrientedBox::new(50.0, -2.0, 4.0, 2.0, -0.4);
        assert!(is_offroad(&edges, &rotated));
    }

    #[test]
    fn overlap_touching_is_not_a_collision() {
        let ego = OrientedBox::new(0.0, 0.0, 4.0, 2.0, 0.0);
        let touching = OrientedBox::new(4.0, 0.0, 4.0, 2.0, 0.0);
        let into = OrientedBox::new(3.9, 0.0, 4.0, 2.0, 0.0);
        let far = OrientedBox::new(30.0, 0.0, 4.0, 2.0, 0.0);
        let boxes = [ego, touching, far];
        assert_eq!(first_overlap(&ego, &boxes, &[true, true, true], 0), None);
        let boxes = [ego, into, far];
        assert_eq!(first_overlap(&ego, &boxes, &[true, true, true], 0), Some(1));
        // An invalid object never collides.
        assert_eq!(first_overlap(&ego, &boxes, &[true, false, true], 0), None);
    }

    /// Issue 11: a pedestrian logged with a zero size standing inside the
    /// ego's box is no collision (Waymax counts none); the imputed 0.8 m
    /// box the readers used to give it was one.
    #[test]
    fn zero_size_pedestrian_inside_the_ego_is_not_a_collision() {
        let ego = OrientedBox::new(10.0, 0.0, 4.5, 2.0, 0.0);
        let logged = OrientedBox::new(10.5, 0.3, 0.0, 0.0, 1.0);
        let (l, w) = crate::ObjectType::Pedestrian.typical_size();
        let imputed = OrientedBox::new(10.5, 0.3, l, w, 1.0);
        assert_eq!(first_overlap(&ego, &[ego, logged], &[true, true], 0), None);
        assert_eq!(first_overlap(&ego, &[ego, imputed], &[true, true], 0), Some(1));
        let edges = road();
        let c = all_object_step(&edges, &[ego, logged], &[true, true], &mut AllObjectScratch::default());
        assert_eq!(c.overlapping, 0);
    }

    #[test]
    fn fault_front_versus_rear() {
        let ego = OrientedBox::new(0.0, 0.0, 4.0, 2.0, 0.0);
        let ahead = OrientedBox::new(3.9, 0.0, 4.0, 2.0, 0.0);
        let behind = OrientedBox::new(-3.9, 0.0, 4.0, 2.0, 0.0);
        assert!(ego_at_fault(&ego, &ahead, 10.0));
        assert!(!ego_at_fault(&ego, &behind, 10.0));
        assert!(ego_at_fault(&ego, &behind, 0.0));
    }

    #[test]
    fn all_object_counts() {
        let edges = road();
        let boxes = [
            OrientedBox::new(10.0, 0.0, 4.0, 2.0, 0.0),
            OrientedBox::new(13.0, 0.0, 4.0, 2.0, 0.0),
            OrientedBox::new(40.0, 5.0, 4.0, 2.0, 0.0),
        ];
        let c = all_object_step(&edges, &boxes, &[true, true, true], &mut AllObjectScratch::default());
        assert_eq!(
            c,
            ObjectStepCounts {
                valid: 3,
                overlapping: 2,
                offroad: 1,
                infeasible: 0
            }
        );
    }
}
