//! Small hand-built scenes with exactly known geometry: a straight
//! multi-lane road with vehicles at constant speed. Tests use them where a
//! procedural scene would hide the expected answer, and the throughput
//! benchmark uses `benchmark_scene`, the SPEC workload (64 valid vehicles,
//! about 20k roadgraph points, 91 steps).

use crate::DT;
use crate::dynamics::{BicycleAction, ObjectState, bicycle_step};
use crate::scene::{MapFeatureKind, MapPolyline, ObjectInfo, ObjectType, Scene, Trajectories};

/// Width of one lane, m.
pub const LANE_WIDTH: f64 = 3.7;

/// A vehicle of a synthetic scene: lane index (0 = rightmost), start x (m),
/// speed (m/s) and constant acceleration (m/s^2).
#[derive(Clone, Copy, Debug)]
pub struct SyntheticVehicle {
    pub lane: usize,
    pub x: f64,
    pub speed: f64,
    pub accel: f64,
}

/// A straight road along +x from x = -50 to `length`, `lanes` lanes wide
/// (lane 0 centred on y = 0, lanes stacked to the left), road edges sampled
/// every `edge_spacing` m and oriented with the road on their left. Vehicle
/// 0 is the SDC. Logs are produced by the bicycle model, 91 steps,
/// current index 10.
pub fn straight_road_scene(lanes: usize, length: f64, edge_spacing: f64, vehicles: &[SyntheticVehicle]) -> Scene {
    let num_steps = 91;
    let lanes = lanes.max(1);
    let y_right = -0.5 * LANE_WIDTH;
    let y_left = y_right + lanes as f64 * LANE_WIDTH;
    let x0 = -50.0;
    let n_pts = ((length - x0) / edge_spacing).ceil() as usize + 1;
    let xs: Vec<f64> = (0..n_pts).map(|k| x0 + k as f64 * edge_spacing).collect();
    let mut map = vec![
        MapPolyline::new(
            1,
            MapFeatureKind::RoadEdgeBoundary,
            xs.iter().map(|&x| [x, y_right]).collect(),
        ),
        MapPolyline::new(
            2,
            MapFeatureKind::RoadEdgeBoundary,
            xs.iter().rev().map(|&x| [x, y_left]).collect(),
        ),
    ];
    for l in 0..lanes {
        let y = l as f64 * LANE_WIDTH;
        let mut lane = MapPolyline::new(
            100 + l as i64,
            MapFeatureKind::LaneSurfaceStreet,
            vec![[x0, y], [length, y]],
        );
        lane.speed_limit = Some(15.0);
        if l > 0 {
            lane.right_neighbors.push(100 + l as i64 - 1);
        }
        if l + 1 < lanes {
            lane.left_neighbors.push(100 + l as i64 + 1);
        }
        map.push(lane);
    }
    let mut log = Trajectories::new(vehicles.len(), num_steps);
    let mut objects = Vec::new();
    for (i, v) in vehicles.iter().enumerate() {
        objects.push(ObjectInfo {
            id: i as i64,
            kind: ObjectType::Vehicle,
            length: 4.5,
            width: 1.9,
            height: 1.6,
        });
        let mut s = ObjectState::along(v.x, (v.lane.min(lanes - 1)) as f64 * LANE_WIDTH, 0.0, v.speed);
        for t in 0..num_steps {
            log.set(i, t, s);
            s = bicycle_step(&s, BicycleAction::new(v.accel, 0.0), DT);
        }
    }
    let ego_y = log.y[log.idx(0, 10)];
    let route = (0..=20)
        .map(|k| [log.x[log.idx(0, 10)] + 10.0 * k as f64, ego_y])
        .collect();
    Scene {
        id: "synthetic/straight".into(),
        source: "synthetic".into(),
        objects,
        log,
        sdc: 0,
        current_index: 10,
        map,
        traffic_lights: Vec::new(),
        route,
        tags: vec!["family:synthetic".into()],
    }
}

/// The SPEC benchmark workload, WOMD-shaped: 64 valid vehicles on an
/// 8-lane road whose roadgraph (lane centres, 7 lane lines, 2 road edges,
/// all sampled every 0.5 m as WOMD samples its roadgraph) holds about 20k
/// points, 91 steps.
pub fn benchmark_scene() -> Scene {
    let mut vehicles = Vec::new();
    for k in 0..64 {
        vehicles.push(SyntheticVehicle {
            lane: k % 8,
            x: (k / 8) as f64 * 30.0 + (k % 3) as f64 * 4.0,
            speed: 10.0 + (k % 5) as f64,
            accel: 0.0,
        });
    }
    let mut scene = straight_road_scene(8, 540.0, 0.5, &vehicles);
    let x0 = -50.0;
    let xs: Vec<f64> = (0..=1180).map(|k| x0 + 0.5 * k as f64).collect();
    for lane in scene.map.iter_mut().filter(|p| p.kind.is_lane()) {
        let y = lane.points[0][1];
        lane.points = xs.iter().map(|&x| [x, y]).collect();
    }
    for l in 0..7 {
        let y = (l as f64 + 0.5) * LANE_WIDTH;
        let line = xs.iter().map(|&x| [x, y]).collect();
        scene.map.push(MapPolyline::new(
            200 + l,
            MapFeatureKind::RoadLineBrokenSingleWhite,
            line,
        ));
    }
    scene.id = "synthetic/benchmark".into();
    scene
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn benchmark_scene_matches_spec_workload() {
        let s = benchmark_scene();
        s.validate().unwrap();
        assert_eq!(s.num_objects(), 64);
        let pts: usize = s.map.iter().map(|p| p.points.len()).sum();
        assert!((19_000..=21_000).contains(&pts), "{pts}");
    }
}
