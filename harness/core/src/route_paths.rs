//! The SDC's lane-graph paths and Waymax's three route metrics on them:
//! `sdc_wrongway` (metrics/roadgraph.py `WrongWayMetric`), `sdc_off_route`
//! and `sdc_progression` (metrics/route.py `OffRouteMetric`,
//! `ProgressionMetric`). Waymax reads the paths (`SimulatorState.sdc_paths`:
//! points every 0.5 m along the lane centres the SDC may legally follow
//! from its starting position, each path flagged on or off the logged
//! route) from Waymo-internal `path_samples/*` features that the public
//! WOMD does not ship, so this module builds them from the scene's lane
//! graph, the way the public ScenarioMax converter does for V-Max:
//!
//! - roots: the lanes passing within 2.5 m (else 5 m) of the SDC's first
//!   logged position whose direction there is within 60 degrees of its
//!   logged heading, and the lanes beside them (their left / right
//!   neighbours, transitively, equally aligned): changing lanes is legal
//!   driving, and without them a logged lane change 3.6 m over would read
//!   as wrong-way (3.5 m threshold);
//! - paths: every chain of exit lanes from a root (no lane twice, at most
//!   10 lanes after the root, at most 400 m, the 800 points x 0.5 m of
//!   Waymax's `num_points_per_path`), starting at the root's nearest point
//!   to the SDC, at most 45 paths (Waymax's `num_paths`), lanes and exits
//!   in map order; points are the lanes' own, with segments longer than
//!   1 m resampled every <= 0.5 m so distances to points mean what they
//!   mean on WOMD's 0.5 m roadgraph;
//! - on route: the paths that lead to where the logged SDC ends, i.e. pass
//!   within 5 m (Waymax's `MAX_DISTANCE_TO_ROUTE_PATH`) of its last valid
//!   position (so every lane of the road the log ends on, one lane over
//!   included, is on the route, and a fork the log did not take is not);
//!   a log that ends farther than that from every path has no route (the
//!   lane graph does not hold where the SDC went).
//!
//! The metrics then follow Waymax's code: distances to path *points*
//! (nearest by k-d tree), Waymax's thresholds, and a value per step that
//! is `None` (Waymax's invalid) where Waymax's is invalid: every metric
//! without paths, off-route and progression without an on-route path.

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::scene::Scene;

/// `WrongWayMetric.WRONG_WAY_THRES`: farther than this from every path
/// point is driving the wrong way, m.
pub const WRONG_WAY_THRESHOLD_M: f64 = 3.5;
/// `OffRouteMetric.MAX_DISTANCE_TO_ROUTE_PATH`, m.
pub const MAX_DISTANCE_TO_ROUTE_PATH_M: f64 = 5.0;
/// `OffRouteMetric.MAX_RELATIVE_DISTANCE_TO_OFF_ROUTE_PATH`, m.
pub const MAX_RELATIVE_DISTANCE_TO_OFF_ROUTE_PATH_M: f64 = 2.0;
/// route.py `FULL_PROGRESS_VALUE`: the progression where the logged SDC ends.
pub const FULL_PROGRESS_VALUE: f64 = 1.0;

/// Root search radii around the SDC's start, m (the second when the first
/// finds no lane).
const ROOT_RADII_M: [f64; 2] = [2.5, 5.0];
/// A root lane's direction must have at least this cosine with the SDC's
/// heading (60 degrees).
const ROOT_ALIGNMENT: f64 = 0.5;
/// Waymax's default `num_paths`.
pub const MAX_PATHS: usize = 45;
/// 800 points x 0.5 m (Waymax's default `num_points_per_path`), m.
pub const MAX_PATH_LENGTH_M: f64 = 400.0;
/// Exit lanes followed after the root.
const MAX_LANES_AFTER_ROOT: usize = 10;
/// Point spacing of resampled segments, m (WOMD's roadgraph sampling).
const POINT_SPACING_M: f64 = 0.5;
/// Segments longer than this are resampled, m.
const RESAMPLE_ABOVE_M: f64 = 1.0;

/// One path: points from the SDC's start along a chain of lanes.
#[derive(Clone, Debug, PartialEq)]
pub struct SdcPath {
    pub points: Vec<[f64; 2]>,
    /// Arc length of each point from the path's first point, m.
    pub arc_length: Vec<f64>,
    /// The lane ids the path runs along, in order.
    pub lanes: Vec<i64>,
    pub on_route: bool,
}

/// Points of a set of paths, deduplicated, with the lowest path index
/// holding each point and the point's arc length on that path (Waymax's
/// argmin over paths picks the lowest index among equals).
struct PointSet {
    tree: ImmutableKdTree<f64, 2>,
    points: Vec<[f64; 2]>,
    path: Vec<u32>,
    arc: Vec<f64>,
}

impl PointSet {
    fn new(paths: &[SdcPath], keep: impl Fn(&SdcPath) -> bool) -> Option<Self> {
        let mut seen = std::collections::BTreeSet::new();
        let (mut points, mut path, mut arc) = (Vec::new(), Vec::new(), Vec::new());
        for (pi, p) in paths.iter().enumerate().filter(|(_, p)| keep(p)) {
            for (q, s) in p.points.iter().zip(&p.arc_length) {
                if seen.insert((q[0].to_bits(), q[1].to_bits())) {
                    points.push(*q);
                    path.push(pi as u32);
                    arc.push(*s);
                }
            }
        }
        if points.is_empty() {
            return None;
        }
        let tree = ImmutableKdTree::new_from_slice(&points).ok()?;
        Some(Self {
            tree,
            points,
            path,
            arc,
        })
    }

    /// Index of the nearest point and its distance.
    fn nearest(&self, q: [f64; 2]) -> (usize, f64) {
        let i = self
            .tree
            .query(&q)
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute()
            .item as usize;
        let p = self.points[i];
        (i, (p[0] - q[0]).hypot(p[1] - q[1]))
    }
}

/// The SDC's paths of a scene with the indexes the route metrics query.
pub struct SdcPaths {
    paths: Vec<SdcPath>,
    all: Option<PointSet>,
    on_route: Option<PointSet>,
    off_route: Option<PointSet>,
    /// Per path: arc length of its point nearest the logged SDC's first
    /// and last valid positions.
    start_arc: Vec<f64>,
    end_arc: Vec<f64>,
}

impl SdcPaths {
    /// The paths of `scene`'s SDC (see the module doc); no paths when the
    /// map has no lane near its start.
    pub fn new(scene: &Scene) -> Self {
        let log = &scene.log;
        let ego = scene.sdc;
        let valid: Vec<usize> = (0..log.num_steps).filter(|&t| log.is_valid(ego, t)).collect();
        let (Some(&first), Some(&last)) = (valid.first(), valid.last()) else {
            return Self::from_paths(Vec::new(), [0.0; 2], [0.0; 2]);
        };
        let xy = |t: usize| [log.x[log.idx(ego, t)], log.y[log.idx(ego, t)]];
        let start = xy(first);
        let heading = log.yaw[log.idx(ego, first)];
        let mut paths = build_paths(scene, start, heading);
        let logged: Vec<[f64; 2]> = valid.iter().map(|&t| xy(t)).collect();
        mark_on_route(&mut paths, &logged);
        Self::from_paths(paths, start, xy(last))
    }

    /// Paths given directly (tests, or a source that ships Waymax's own
    /// `path_samples`), with the logged SDC's first and last positions.
    pub fn from_paths(paths: Vec<SdcPath>, start: [f64; 2], end: [f64; 2]) -> Self {
        let arc_nearest = |p: &SdcPath, q: [f64; 2]| {
            (0..p.points.len())
                .min_by(|&a, &b| dist2(p.points[a], q).total_cmp(&dist2(p.points[b], q)).then(a.cmp(&b)))
                .map_or(0.0, |k| p.arc_length[k])
        };
        let start_arc = paths.iter().map(|p| arc_nearest(p, start)).collect();
        let end_arc = paths.iter().map(|p| arc_nearest(p, end)).collect();
        Self {
            all: PointSet::new(&paths, |_| true),
            on_route: PointSet::new(&paths, |p| p.on_route),
            off_route: PointSet::new(&paths, |p| !p.on_route),
            paths,
            start_arc,
            end_arc,
        }
    }

    pub fn paths(&self) -> &[SdcPath] {
        &self.paths
    }

    /// Whether some path is on the logged route.
    pub fn has_route(&self) -> bool {
        self.on_route.is_some()
    }

    /// Waymax's `sdc_wrongway` at SDC position `q`: 0 within
    /// [`WRONG_WAY_THRESHOLD_M`] of some path point, else the distance to
    /// the nearest one; `None` without paths.
    pub fn wrongway(&self, q: [f64; 2]) -> Option<f64> {
        self.step(q).wrongway
    }

    /// Waymax's `sdc_off_route` at `q`: the distance to the nearest
    /// on-route point when that is beyond [`MAX_DISTANCE_TO_ROUTE_PATH_M`]
    /// or beyond the nearest off-route point's distance plus
    /// [`MAX_RELATIVE_DISTANCE_TO_OFF_ROUTE_PATH_M`], else 0; `None`
    /// without an on-route path.
    pub fn off_route(&self, q: [f64; 2]) -> Option<f64> {
        self.step(q).off_route
    }

    /// Waymax's `sdc_progression` at `q`: on the on-route path nearest `q`,
    /// (arc(q) - arc(log start)) / (arc(log end) - arc(log start)) with
    /// arcs taken at each position's nearest path point, 1 when the log's
    /// start and end meet; `None` without an on-route path.
    pub fn progression(&self, q: [f64; 2]) -> Option<f64> {
        self.step(q).progression
    }
}

/// The three route metrics of one step (each `None` where Waymax's is
/// invalid).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RouteStep {
    pub wrongway: Option<f64>,
    pub off_route: Option<f64>,
    pub progression: Option<f64>,
}

impl SdcPaths {
    /// All three metrics at `q`, each point set queried once.
    pub fn step(&self, q: [f64; 2]) -> RouteStep {
        if !(q[0].is_finite() && q[1].is_finite()) {
            return RouteStep::default();
        }
        let wrongway = self.all.as_ref().map(|set| {
            let (_, d) = set.nearest(q);
            if d < WRONG_WAY_THRESHOLD_M { 0.0 } else { d }
        });
        let Some(on_set) = self.on_route.as_ref() else {
            return RouteStep {
                wrongway,
                ..RouteStep::default()
            };
        };
        let (i, on) = on_set.nearest(q);
        let off = self.off_route.as_ref().map_or(f64::INFINITY, |s| s.nearest(q).1);
        let is_off = on > MAX_DISTANCE_TO_ROUTE_PATH_M || on - off > MAX_RELATIVE_DISTANCE_TO_OFF_ROUTE_PATH_M;
        let path = on_set.path[i] as usize;
        let (start, end) = (self.start_arc[path], self.end_arc[path]);
        RouteStep {
            wrongway,
            off_route: Some(if is_off { on } else { 0.0 }),
            progression: Some(if end == start {
                FULL_PROGRESS_VALUE
            } else {
                (on_set.arc[i] - start) / (end - start)
            }),
        }
    }
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// A lane segment's foot point nearest `q`: (distance, segment, point).
fn nearest_on_lane(points: &[[f64; 2]], q: [f64; 2]) -> Option<(f64, usize, [f64; 2])> {
    let mut best: Option<(f64, usize, [f64; 2])> = None;
    for k in 0..points.len().saturating_sub(1) {
        let (a, b) = (points[k], points[k + 1]);
        let d = [b[0] - a[0], b[1] - a[1]];
        let len2 = d[0] * d[0] + d[1] * d[1];
        if !(len2 > 0.0) {
            continue;
        }
        let t = (((q[0] - a[0]) * d[0] + (q[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0);
        let f = [a[0] + t * d[0], a[1] + t * d[1]];
        let dist = dist2(f, q).sqrt();
        if best.is_none_or(|(bd, _, _)| dist < bd) {
            best = Some((dist, k, f));
        }
    }
    best
}

/// A lane of the map: id, points, exit lanes.
type Lane<'a> = (i64, &'a [[f64; 2]], &'a [i64]);

/// Lanes of the map by id (the first polyline of an id wins), in map order,
/// with each lane's left and right neighbours.
fn lanes_of(scene: &Scene) -> (Vec<Lane<'_>>, Vec<Vec<i64>>) {
    let mut out: Vec<Lane<'_>> = Vec::new();
    let mut beside: Vec<Vec<i64>> = Vec::new();
    for p in scene.map.iter().filter(|p| p.kind.is_lane() && p.points.len() >= 2) {
        if p.points.iter().all(|q| q[0].is_finite() && q[1].is_finite()) && !out.iter().any(|l| l.0 == p.id) {
            out.push((p.id, p.points.as_slice(), p.exit_lanes.as_slice()));
            beside.push(p.left_neighbors.iter().chain(&p.right_neighbors).copied().collect());
        }
    }
    (out, beside)
}

fn build_paths(scene: &Scene, start: [f64; 2], heading: f64) -> Vec<SdcPath> {
    let (lanes, beside) = lanes_of(scene);
    let (hs, hc) = heading.sin_cos();
    // Where the SDC's start lies on lane `li`: (distance, segment, foot),
    // when the lane runs the SDC's way there.
    let aligned_foot = |li: usize| {
        let points = lanes[li].1;
        let (d, k, foot) = nearest_on_lane(points, start)?;
        let (a, b) = (points[k], points[k + 1]);
        let n = (b[0] - a[0]).hypot(b[1] - a[1]);
        let align = ((b[0] - a[0]) * hc + (b[1] - a[1]) * hs) / n;
        (align > ROOT_ALIGNMENT).then_some((d, li, k, foot))
    };
    let mut roots: Vec<(f64, usize, usize, [f64; 2])> = Vec::new();
    for radius in ROOT_RADII_M {
        roots = (0..lanes.len())
            .filter_map(aligned_foot)
            .filter(|r| r.0 <= radius)
            .collect();
        if !roots.is_empty() {
            break;
        }
    }
    // The lanes beside the roots, transitively (a multi-lane road).
    let mut k = 0;
    while k < roots.len() {
        let li = roots[k].1;
        for id in &beside[li] {
            if let Some(lj) = lanes.iter().position(|l| l.0 == *id)
                && !roots.iter().any(|r| r.1 == lj)
                && let Some(root) = aligned_foot(lj)
            {
                roots.push(root);
            }
        }
        k += 1;
    }
    roots.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    let mut chains: Vec<Vec<usize>> = Vec::new();
    for &(_, li, k, foot) in &roots {
        let mut first = vec![foot];
        first.extend_from_slice(&lanes[li].1[k + 1..]);
        let length = polyline_length(&first);
        let mut chain = vec![li];
        extend_chains(&lanes, &mut chain, length, &mut chains);
        if chains.len() >= MAX_PATHS {
            break;
        }
    }
    chains.truncate(MAX_PATHS);
    let mut paths = Vec::with_capacity(chains.len());
    for chain in chains {
        let root = roots.iter().find(|r| r.1 == chain[0]).copied();
        let Some((_, _, k, foot)) = root else { continue };
        let mut raw = vec![foot];
        raw.extend_from_slice(&lanes[chain[0]].1[k + 1..]);
        for &li in &chain[1..] {
            raw.extend_from_slice(lanes[li].1);
        }
        let (points, arc_length) = resample(&raw);
        paths.push(SdcPath {
            points,
            arc_length,
            lanes: chain.iter().map(|&li| lanes[li].0).collect(),
            on_route: false,
        });
    }
    paths
}

/// Depth-first over exit lanes: pushes every maximal chain (a leaf: no
/// unvisited exit, the lane cap or the length cap reached).
fn extend_chains(lanes: &[(i64, &[[f64; 2]], &[i64])], chain: &mut Vec<usize>, length: f64, out: &mut Vec<Vec<usize>>) {
    if out.len() >= MAX_PATHS {
        return;
    }
    let last = chain[chain.len() - 1];
    let nexts: Vec<usize> = if length >= MAX_PATH_LENGTH_M || chain.len() > MAX_LANES_AFTER_ROOT {
        Vec::new()
    } else {
        lanes[last]
            .2
            .iter()
            .filter_map(|id| lanes.iter().position(|l| l.0 == *id))
            .filter(|li| !chain.contains(li))
            .collect()
    };
    if nexts.is_empty() {
        out.push(chain.clone());
        return;
    }
    for li in nexts {
        let join = lanes[last].1[lanes[last].1.len() - 1];
        let added = polyline_length(lanes[li].1) + (lanes[li].1[0][0] - join[0]).hypot(lanes[li].1[0][1] - join[1]);
        chain.push(li);
        extend_chains(lanes, chain, length + added, out);
        chain.pop();
        if out.len() >= MAX_PATHS {
            return;
        }
    }
}

fn polyline_length(points: &[[f64; 2]]) -> f64 {
    points.windows(2).map(|w| dist2(w[0], w[1]).sqrt()).sum()
}

/// Drops repeated points, resamples long segments and cuts the path at
/// [`MAX_PATH_LENGTH_M`]; returns the points and their arc lengths.
fn resample(raw: &[[f64; 2]]) -> (Vec<[f64; 2]>, Vec<f64>) {
    let mut points: Vec<[f64; 2]> = Vec::with_capacity(raw.len());
    let mut arc: Vec<f64> = Vec::with_capacity(raw.len());
    for &p in raw {
        let Some(&a) = points.last() else {
            points.push(p);
            arc.push(0.0);
            continue;
        };
        let d = dist2(a, p).sqrt();
        if d < 1e-6 {
            continue;
        }
        let pieces = if d > RESAMPLE_ABOVE_M {
            (d / POINT_SPACING_M).ceil() as usize
        } else {
            1
        };
        let s0 = arc[arc.len() - 1];
        for j in 1..=pieces {
            let t = j as f64 / pieces as f64;
            let s = s0 + t * d;
            if s > MAX_PATH_LENGTH_M {
                return (points, arc);
            }
            points.push(if j == pieces {
                p
            } else {
                [a[0] + t * (p[0] - a[0]), a[1] + t * (p[1] - a[1])]
            });
            arc.push(s);
        }
    }
    (points, arc)
}

/// Flags the paths on the logged route (see the module doc): those within
/// [`MAX_DISTANCE_TO_ROUTE_PATH_M`] of the log's last position.
fn mark_on_route(paths: &mut [SdcPath], logged: &[[f64; 2]]) {
    let Some(&end) = logged.last() else { return };
    for p in paths.iter_mut() {
        let nearest = p.points.iter().map(|&q| dist2(q, end)).fold(f64::INFINITY, f64::min);
        p.on_route = nearest.sqrt() <= MAX_DISTANCE_TO_ROUTE_PATH_M;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::ObjectState;
    use crate::scene::{MapFeatureKind, MapPolyline, ObjectInfo, ObjectType, Trajectories};

    /// Lane 1 runs east to (50, 0) and forks: lane 2 straight on, lane 3
    /// up the y axis. Lane 4 runs west at y = 3.7 (the other direction).
    /// The logged SDC drives along y = 0 from x = 0 at `speed` for 91 steps.
    fn fork_scene(speed: f64, lateral_end: f64) -> Scene {
        let lane = |id, pts: Vec<[f64; 2]>, exits: Vec<i64>| {
            let mut p = MapPolyline::new(id, MapFeatureKind::LaneSurfaceStreet, pts);
            p.exit_lanes = exits;
            p
        };
        let map = vec![
            lane(4, vec![[150.0, 3.7], [-50.0, 3.7]], vec![]),
            lane(1, vec![[-50.0, 0.0], [0.0, 0.0], [50.0, 0.0]], vec![2, 3]),
            lane(2, vec![[50.0, 0.0], [150.0, 0.0]], vec![]),
            lane(3, vec![[50.0, 0.0], [50.0, 100.0]], vec![]),
        ];
        let mut log = Trajectories::new(1, 91);
        for t in 0..91 {
            let y = lateral_end * t as f64 / 90.0;
            log.set(0, t, ObjectState::along(speed * 0.1 * t as f64, y, 0.0, speed));
        }
        Scene {
            id: "fork".into(),
            source: "test".into(),
            objects: vec![ObjectInfo {
                id: 0,
                kind: ObjectType::Vehicle,
                length: 4.5,
                width: 2.0,
                height: 1.5,
            }],
            log,
            sdc: 0,
            current_index: 10,
            map,
            traffic_lights: Vec::new(),
            route: Vec::new(),
            tags: Vec::new(),
        }
    }

    #[test]
    fn paths_follow_the_lane_graph_from_the_start_and_flag_the_route() {
        let paths = SdcPaths::new(&fork_scene(10.0, 0.0));
        let lanes: Vec<(Vec<i64>, bool)> = paths.paths().iter().map(|p| (p.lanes.clone(), p.on_route)).collect();
        // The westbound lane is 3.7 m away and points the other way: no root.
        assert_eq!(lanes, vec![(vec![1, 2], true), (vec![1, 3], false)]);
        let p = &paths.paths()[0];
        assert_eq!(p.points[0], [0.0, 0.0], "a path starts at the SDC's start");
        assert!(
            p.points
                .windows(2)
                .all(|w| dist2(w[0], w[1]).sqrt() <= POINT_SPACING_M + 1e-9)
        );
        assert!((p.arc_length.last().unwrap() - 150.0).abs() < 1e-9);
    }

    #[test]
    fn waymax_values_on_and_off_the_paths() {
        let paths = SdcPaths::new(&fork_scene(10.0, 0.0));
        // On the logged route: all zero; progression runs 0 -> 1 over the log
        // (start x = 0, end x = 90).
        let on = paths.step([45.0, 0.2]);
        assert_eq!((on.wrongway, on.off_route), (Some(0.0), Some(0.0)));
        assert!((on.progression.unwrap() - 0.5).abs() < 1e-9, "{on:?}");
        assert!((paths.progression([90.0, 0.0]).unwrap() - 1.0).abs() < 1e-9);
        assert!((paths.progression([0.0, 0.0]).unwrap()).abs() < 1e-9);
        // Up the left fork: legal (not wrong-way) but 20 m off the route.
        let fork = paths.step([50.0, 20.0]);
        assert_eq!(fork.wrongway, Some(0.0));
        assert!((fork.off_route.unwrap() - 20.0).abs() < 1e-9, "{fork:?}");
        // Just up the fork, 3 m from the route but 0 m from the off-route
        // path: off by Waymax's relative rule (3 - 0 > 2).
        assert!((paths.off_route([50.0, 3.0]).unwrap() - 3.0).abs() < 1e-9);
        // In the oncoming lane, 3.7 m from every path: wrong way, and (as
        // close to the route as to the fork) not off route.
        let oncoming = paths.step([20.0, 3.7]);
        assert!((oncoming.wrongway.unwrap() - 3.7).abs() < 1e-9, "{oncoming:?}");
        assert_eq!(oncoming.off_route, Some(0.0));
        assert_eq!(paths.wrongway([20.0, 3.4]), Some(0.0), "under the 3.5 m threshold");
    }

    #[test]
    fn no_lanes_or_no_route_give_none_never_zero() {
        let mut scene = fork_scene(10.0, 0.0);
        scene.map.clear();
        let none = SdcPaths::new(&scene).step([10.0, 0.0]);
        assert_eq!(none, RouteStep::default());
        // A log that ends 20 m beside every path has no route: wrong-way
        // still has paths to measure against, the route metrics do not.
        let paths = SdcPaths::new(&fork_scene(10.0, 20.0));
        assert!(!paths.has_route());
        let s = paths.step([10.0, 0.0]);
        assert_eq!((s.wrongway, s.off_route, s.progression), (Some(0.0), None, None));
    }

    /// A logged lane change: the lane beside the start lane is a root too,
    /// so the changed-to lane is neither wrong-way nor off the route (the
    /// lanes within 5 m of where the log ends are on it), while a lane
    /// farther over is off route.
    #[test]
    fn lanes_beside_the_start_lane_are_paths_too() {
        let mut scene = fork_scene(10.0, 3.6);
        let lane = |id, y: f64, left: Vec<i64>, right: Vec<i64>| {
            let mut p = MapPolyline::new(id, MapFeatureKind::LaneSurfaceStreet, vec![[-50.0, y], [150.0, y]]);
            (p.left_neighbors, p.right_neighbors) = (left, right);
            p
        };
        scene.map = vec![
            lane(10, 0.0, vec![11], vec![]),
            lane(11, 3.6, vec![12], vec![10]),
            lane(12, 7.2, vec![13], vec![11]),
            lane(13, 10.8, vec![], vec![12]),
        ];
        let paths = SdcPaths::new(&scene);
        let lanes: Vec<(Vec<i64>, bool)> = paths.paths().iter().map(|p| (p.lanes.clone(), p.on_route)).collect();
        // The log ends on lane 11: lanes 10-12 lead within 5 m of it.
        let expected = [(10, true), (11, true), (12, true), (13, false)];
        assert_eq!(lanes, expected.map(|(l, on)| (vec![l], on)).to_vec());
        for t in 0..91 {
            let k = scene.log.idx(0, t);
            let s = paths.step([scene.log.x[k], scene.log.y[k]]);
            assert_eq!((s.wrongway, s.off_route), (Some(0.0), Some(0.0)), "step {t}");
        }
        // Two lanes over: legal, but 3.6 m closer to an off-route path.
        assert_eq!(paths.wrongway([40.0, 10.8]), Some(0.0));
        assert!((paths.off_route([40.0, 10.8]).unwrap() - 3.6).abs() < 1e-9);
    }

    #[test]
    fn a_stationary_log_has_full_progress() {
        let paths = SdcPaths::new(&fork_scene(0.0, 0.0));
        assert_eq!(paths.progression([0.0, 0.0]), Some(FULL_PROGRESS_VALUE));
    }
}
