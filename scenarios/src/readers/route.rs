//! The ego route of a recorded scene (SPEC "Time and scenes"): the ego's
//! logged xy from the current index on (valid steps only), extended by
//! about 50 m past the end of the log so that the route still leads
//! somewhere when a planner drives further than the logged ego did. The
//! extension follows the lane graph from the lane the ego ends on (the
//! best-aligned exit at each lane end), and continues straight along the
//! last heading when there is no lane or the graph ends.

use harness_core::geometry::{point_segment_distance, wrap_angle};
use harness_core::{MapPolyline, Trajectories};
use std::collections::{BTreeMap, BTreeSet};

/// How far past the end of the logged path the route extends, m.
pub const ROUTE_EXTENSION_M: f64 = 50.0;
/// A lane counts as the ego's when it passes this close to its last pose, m.
const LANE_MATCH_DISTANCE_M: f64 = 3.0;
/// ... and its direction there is within this angle of the ego heading, rad.
const LANE_MATCH_HEADING: f64 = std::f64::consts::FRAC_PI_4;

/// The route of object `ego` (see the module doc).
pub fn ego_route(
    log: &Trajectories,
    ego: usize,
    current_index: usize,
    map: &[MapPolyline],
    extension_m: f64,
) -> Vec<[f64; 2]> {
    let mut route: Vec<[f64; 2]> = Vec::new();
    let mut last_yaw = 0.0;
    for t in current_index..log.num_steps {
        if !log.is_valid(ego, t) {
            continue;
        }
        let k = log.idx(ego, t);
        let p = [log.x[k], log.y[k]];
        last_yaw = log.yaw[k];
        if route.last().is_none_or(|l| (p[0] - l[0]).hypot(p[1] - l[1]) > 1e-3) {
            route.push(p);
        }
    }
    let Some(&end) = route.last() else {
        return route;
    };
    // Travel direction at the end: the last logged metre of motion when
    // there is one (headings of slow objects are noisy), else the yaw.
    let heading = route
        .iter()
        .rev()
        .find(|p| (end[0] - p[0]).hypot(end[1] - p[1]) >= 1.0)
        .map_or(last_yaw, |p| (end[1] - p[1]).atan2(end[0] - p[0]));
    let along_lanes = follow_lanes(map, end, heading, extension_m);
    let mut remaining = extension_m;
    let mut tip = end;
    let mut tip_heading = heading;
    for p in along_lanes {
        let step = (p[0] - tip[0]).hypot(p[1] - tip[1]);
        if step < 1e-3 {
            continue;
        }
        tip_heading = (p[1] - tip[1]).atan2(p[0] - tip[0]);
        route.push(p);
        tip = p;
        remaining -= step;
        if remaining <= 0.0 {
            return route;
        }
    }
    let (s, c) = tip_heading.sin_cos();
    route.push([tip[0] + remaining * c, tip[1] + remaining * s]);
    route
}

/// Points along the lane graph ahead of `from` (heading `heading`), up to
/// about `distance` m; empty when no lane matches.
fn follow_lanes(map: &[MapPolyline], from: [f64; 2], heading: f64, distance: f64) -> Vec<[f64; 2]> {
    let lanes: BTreeMap<i64, &MapPolyline> = map
        .iter()
        .filter(|p| p.kind.is_lane() && p.points.len() >= 2)
        .map(|p| (p.id, p))
        .collect();
    // The nearest aligned lane segment (ties: lowest id, then segment).
    let mut best: Option<(f64, i64, usize)> = None;
    for (&id, lane) in &lanes {
        for k in 0..lane.points.len() - 1 {
            let (a, b) = (lane.points[k], lane.points[k + 1]);
            let d = [b[0] - a[0], b[1] - a[1]];
            let len2 = d[0] * d[0] + d[1] * d[1];
            if len2 < 1e-12 || wrap_angle(d[1].atan2(d[0]) - heading).abs() > LANE_MATCH_HEADING {
                continue;
            }
            let dist = point_segment_distance(from, a, b);
            if dist <= LANE_MATCH_DISTANCE_M && best.is_none_or(|(bd, _, _)| dist < bd) {
                best = Some((dist, id, k));
            }
        }
    }
    let Some((_, mut lane_id, segment)) = best else {
        return Vec::new();
    };
    let mut out: Vec<[f64; 2]> = lanes[&lane_id].points[segment + 1..].to_vec();
    let mut visited = BTreeSet::from([lane_id]);
    let mut travelled = path_length(from, &out);
    while travelled < distance {
        let lane = lanes[&lane_id];
        let end_dir = {
            let n = lane.points.len();
            let (a, b) = (lane.points[n - 2], lane.points[n - 1]);
            (b[1] - a[1]).atan2(b[0] - a[0])
        };
        // The exit that continues most straight (ties: lowest id).
        let next = lane
            .exit_lanes
            .iter()
            .filter(|id| !visited.contains(id))
            .filter_map(|id| lanes.get(id).map(|l| (*id, *l)))
            .map(|(id, l)| {
                let (a, b) = (l.points[0], l.points[1]);
                (wrap_angle((b[1] - a[1]).atan2(b[0] - a[0]) - end_dir).abs(), id)
            })
            .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        let Some((_, id)) = next else { break };
        visited.insert(id);
        lane_id = id;
        let before = out.last().copied().unwrap_or(from);
        let pts = &lanes[&id].points;
        travelled += path_length(before, pts);
        out.extend_from_slice(pts);
    }
    out
}

fn path_length(from: [f64; 2], pts: &[[f64; 2]]) -> f64 {
    let mut last = from;
    let mut length = 0.0;
    for p in pts {
        length += (p[0] - last[0]).hypot(p[1] - last[1]);
        last = *p;
    }
    length
}

/// Connects lanes whose end point meets another lane's start point (within
/// `tolerance` m): exits and entries for maps that store geometry only.
pub fn connect_lanes_by_endpoints(map: &mut [MapPolyline], tolerance: f64) {
    let lanes: Vec<(usize, [f64; 2], [f64; 2])> = map
        .iter()
        .enumerate()
        .filter(|(_, p)| p.kind.is_lane() && p.points.len() >= 2)
        .map(|(i, p)| (i, p.points[0], *p.points.last().unwrap_or(&p.points[0])))
        .collect();
    // A grid over start points keeps this linear in the number of lanes.
    let cell = tolerance.max(1e-3);
    let key = |p: [f64; 2]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut starts: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for (n, (_, start, _)) in lanes.iter().enumerate() {
        starts.entry(key(*start)).or_default().push(n);
    }
    let mut links: Vec<(usize, usize)> = Vec::new();
    for (from, (i, _, end)) in lanes.iter().enumerate() {
        let (cx, cy) = key(*end);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &to in starts.get(&(cx + dx, cy + dy)).map_or(&[][..], |v| v.as_slice()) {
                    let (j, start, _) = lanes[to];
                    if to != from && (start[0] - end[0]).hypot(start[1] - end[1]) <= tolerance {
                        links.push((*i, j));
                    }
                }
            }
        }
    }
    links.sort_unstable();
    for (i, j) in links {
        let (from_id, to_id) = (map[i].id, map[j].id);
        if !map[i].exit_lanes.contains(&to_id) {
            map[i].exit_lanes.push(to_id);
        }
        if !map[j].entry_lanes.contains(&from_id) {
            map[j].entry_lanes.push(from_id);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::{MapFeatureKind, ObjectState};

    fn straight_log(speed: f64, steps: usize) -> Trajectories {
        let mut log = Trajectories::new(1, steps);
        for t in 0..steps {
            log.set(0, t, ObjectState::along(speed * 0.1 * t as f64, 0.0, 0.0, speed));
        }
        log
    }

    #[test]
    fn route_follows_the_log_then_the_lane_graph() {
        let log = straight_log(10.0, 21);
        // Lane 1 along the log to x = 30, then lane 2 turns up the y axis.
        let mut map = vec![
            MapPolyline::new(
                1,
                MapFeatureKind::LaneSurfaceStreet,
                vec![[0.0, 0.5], [15.0, 0.5], [30.0, 0.5]],
            ),
            MapPolyline::new(2, MapFeatureKind::LaneSurfaceStreet, vec![[30.0, 0.5], [30.0, 100.0]]),
        ];
        connect_lanes_by_endpoints(&mut map, 0.5);
        assert_eq!(map[0].exit_lanes, vec![2]);
        assert_eq!(map[1].entry_lanes, vec![1]);
        let route = ego_route(&log, 0, 10, &map, 50.0);
        assert_eq!(route[0], [10.0, 0.0]);
        let last = *route.last().unwrap();
        assert!((last[0] - 30.0).abs() < 1e-9 && last[1] > 20.0, "{last:?}");
    }

    #[test]
    fn route_goes_straight_without_lanes() {
        let log = straight_log(10.0, 21);
        let route = ego_route(&log, 0, 10, &[], 50.0);
        let last = *route.last().unwrap();
        assert!((last[0] - 70.0).abs() < 1e-9 && last[1].abs() < 1e-9);
    }
}
