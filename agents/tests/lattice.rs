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
