//! The lane lattice proposes the options the lane graph offers, every
//! candidate is kinematically feasible (executing it through the tracker
//! reproduces it), and sets compose by union.

use harness_agents::{LaneLattice, LatticeParams, MotionGenerator, UnionGenerator};
use harness_core::dynamics::{ObjectState, bicycle_step, is_kinematically_infeasible, track_waypoint};
use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};
use harness_core::{DT, SceneGeometry, SimConfig, Simulation};

fn two_lane_scene() -> harness_core::Scene {
    straight_road_scene(
        2,
        400.0,
        1.0,
        &[
            SyntheticVehicle {
                lane: 0,
                x: 0.0,
                speed: 10.0,
                accel: 0.0,
            },
            SyntheticVehicle {
                lane: 0,
                x: 40.0,
                speed: 5.0,
                accel: 0.0,
            },
        ],
    )
}

#[test]
fn options_follow_the_lane_graph() {
    let scene = two_lane_scene();
    let geo = SceneGeometry::new(&scene);
    let sim = Simulation::new(&scene, &geo, SimConfig::default());
    let lattice = LaneLattice::new(LatticeParams::default());
    let sets = lattice.propose(&[sim.observation()]).unwrap();
    let labels: Vec<&str> = sets[0].iter().map(|c| c.label.as_str()).collect();
    assert_eq!(sets[0].len(), 10, "{labels:?}");
    assert!(
        labels.contains(&"keep0/follow") && labels.contains(&"left/keep"),
        "{labels:?}"
    );
    assert!(
        !labels.iter().any(|l| l.starts_with("right")),
        "lane 0 has no right neighbour: {labels:?}"
    );
    for c in &sets[0] {
        assert_eq!(c.waypoints.len(), 30);
        assert!(c.probability.is_none());
    }
    let left = sets[0].iter().find(|c| c.label == "left/keep").unwrap();
    assert!(left.waypoints.last().unwrap()[1] > 0.5, "a left change moves left");
    let stop = sets[0].iter().find(|c| c.label == "keep0/stop").unwrap();
    let keep = sets[0].iter().find(|c| c.label == "keep0/keep").unwrap();
    assert!(stop.waypoints.last().unwrap()[0] < keep.waypoints.last().unwrap()[0]);

    let union = UnionGenerator::new(
        "twice",
        vec![
            Box::new(LaneLattice::new(LatticeParams::default())),
            Box::new(LaneLattice::new(LatticeParams {
                lane_changes: false,
                ..Default::default()
            })),
        ],
    );
    assert_eq!(union.propose(&[sim.observation()]).unwrap()[0].len(), 15);
}

#[test]
fn every_candidate_is_feasible_on_procedural_scenes() {
    let lattice = LaneLattice::new(LatticeParams::default());
    let mut branching = 0;
    // Later current indices put egos near forks and turns.
    for (i, current) in (0..40).zip([10, 30, 50, 70].into_iter().cycle()) {
        let mut scene = harness_scenarios::generate_scene(&Default::default(), 11, i);
        scene.current_index = current;
        let geo = SceneGeometry::new(&scene);
        let sim = Simulation::new(&scene, &geo, SimConfig::default());
        let obs = sim.observation();
        let ego = obs.ego();
        let set = &lattice.propose(&[obs]).unwrap()[0];
        assert!(!set.is_empty(), "{}: no candidate", scene.id);
        branching += set.iter().any(|c| c.label.starts_with("keep1")) as u32;
        let (sy, cy) = ego.yaw.sin_cos();
        for c in set {
            let mut s = ego;
            for w in &c.waypoints {
                let target = [
                    ego.x + cy * w[0] - sy * w[1],
                    ego.y + sy * w[0] + cy * w[1],
                    ego.yaw + w[2],
                ];
                let next = bicycle_step(&s, track_waypoint(&s, target, DT), DT);
                assert!(!is_kinematically_infeasible(&s, &next, DT), "{} {}", scene.id, c.label);
                assert!(
                    (next.x - target[0]).hypot(next.y - target[1]) < 1e-6,
                    "{} {}: not reproducible",
                    scene.id,
                    c.label
                );
                s = ObjectState { ..next };
            }
        }
    }
    assert!(branching > 0, "some scene offers a fork or turn");
}

/// A slow ego behind a stopped car 12 m ahead: with the default minimum
/// blend distance (15 m) the lane-change paths reach the next lane only
/// past the car; a shorter minimum moves across before it. The default is
/// left out of the serialised parameters (checkpoint keys of configs that
/// embed them stay as they were).
#[test]
fn the_minimum_lane_change_distance_is_a_parameter() {
    let scene = straight_road_scene(
        2,
        400.0,
        1.0,
        &[
            SyntheticVehicle {
                lane: 0,
                x: 0.0,
                speed: 1.0,
                accel: 0.0,
            },
            SyntheticVehicle {
                lane: 0,
                x: 16.5,
                speed: 0.0,
                accel: 0.0,
            },
        ],
    );
    let geo = SceneGeometry::new(&scene);
    let sim = Simulation::new(&scene, &geo, SimConfig::default());
    let lateral_at = |min: f64, x: f64| {
        let lattice = LaneLattice::new(LatticeParams {
            min_lane_change_distance: min,
            ..Default::default()
        });
        let paths = lattice.lane_paths(&sim.observation());
        let left = paths.iter().find(|p| p.label == "left").expect("a left option");
        let ego = sim.observation().ego();
        let q = left.path.project([ego.x + x, ego.y]).unwrap();
        let (p, _) = left.path.at(q.s);
        (p[1] - ego.y).abs()
    };
    assert!(lateral_at(15.0, 8.0) < 2.5, "default: {}", lateral_at(15.0, 8.0));
    assert!(lateral_at(8.0, 8.0) > 3.0, "8 m: {}", lateral_at(8.0, 8.0));
    let json = serde_json::to_value(LatticeParams::default()).unwrap();
    assert!(json.get("min_lane_change_distance").is_none(), "{json}");
    let short = LatticeParams {
        min_lane_change_distance: 8.0,
        ..Default::default()
    };
    let back: LatticeParams = serde_json::from_value(serde_json::to_value(&short).unwrap()).unwrap();
    assert_eq!(back, short);
    assert!(
        LatticeParams {
            min_lane_change_distance: 0.0,
            ..Default::default()
        }
        .validate()
        .is_err()
    );
}
