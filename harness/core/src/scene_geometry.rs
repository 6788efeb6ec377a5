//! What the simulator and the agents precompute once per scene and share
//! across its episodes: the road-edge index, the route as an arc-length
//! polyline, the SDC's lane-graph paths and the logged ego's progress. It
//! sits below both `sim` and `agent` (observations carry it), so neither
//! imports the other for it.

use crate::roadgraph::{ArcPolyline, RoadEdgeIndex};
use crate::route_paths::SdcPaths;
use crate::scene::Scene;

/// Per-scene precomputation shared by every episode of the scene.
pub struct SceneGeometry {
    pub edges: RoadEdgeIndex,
    pub route: ArcPolyline,
    /// The SDC's lane-graph paths, for Waymax's route metrics.
    pub paths: SdcPaths,
    /// Route arc length of the logged ego at the current index.
    pub(crate) log_start_s: f64,
    /// Route progress of the logged ego at its last valid step, m.
    pub log_progress: f64,
    /// Path length the logged ego drives over the episode, m.
    pub log_path_length: f64,
}

impl SceneGeometry {
    pub fn new(scene: &Scene) -> Self {
        let edges = RoadEdgeIndex::new(&scene.map);
        let route = ArcPolyline::new(&scene.route);
        let ego = scene.sdc;
        let log = &scene.log;
        let xy = |t: usize| [log.x[log.idx(ego, t)], log.y[log.idx(ego, t)]];
        let s_of = |p: [f64; 2]| route.project(p).map_or(0.0, |pr| pr.s);
        let t0 = scene.current_index;
        let log_start_s = s_of(xy(t0));
        let mut last = t0;
        let mut path = 0.0;
        for t in t0 + 1..log.num_steps {
            if log.is_valid(ego, t) {
                let (a, b) = (xy(last), xy(t));
                path += (b[0] - a[0]).hypot(b[1] - a[1]);
                last = t;
            }
        }
        let log_progress = s_of(xy(last)) - log_start_s;
        Self {
            edges,
            route,
            paths: SdcPaths::new(scene),
            log_start_s,
            log_progress,
            log_path_length: path,
        }
    }
}
