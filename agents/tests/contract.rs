//! The expert reproduces bicycle-consistent logs. (Every registered kind,
//! these and the learned ones, passes the agent contract in
//! harness-learn's tests/contract.rs, beside the one registry.)

use harness_agents::build_agent;
use harness_core::sim::run_episode;
use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};
use harness_core::{SceneGeometry, SimConfig};

fn scenes() -> Vec<harness_core::Scene> {
    let mut out = Vec::new();
    for k in 0..3 {
        let mut s = straight_road_scene(
            2,
            400.0,
            1.0,
            &[
                SyntheticVehicle {
                    lane: 0,
                    x: 0.0,
                    speed: 10.0 + k as f64,
                    accel: 0.3,
                },
                SyntheticVehicle {
                    lane: 0,
                    x: 30.0,
                    speed: 6.0,
                    accel: -0.5,
                },
                SyntheticVehicle {
                    lane: 1,
                    x: 10.0,
                    speed: 12.0,
                    accel: 0.0,
                },
            ],
        );
        s.id = format!("synthetic/{k}");
        out.push(s);
    }
    for k in 0..4 {
        out.push(harness_scenarios::generate_scene(&Default::default(), 3, k));
    }
    out
}

#[test]
fn expert_reproduces_bicycle_logs() {
    let agent = build_agent("expert", "expert", &serde_json::Value::Null).unwrap();
    for scene in scenes() {
        let geo = SceneGeometry::new(&scene);
        let rng = harness_core::rng::derive_rng(0, &scene.id, 0, "agent");
        let (m, _) = run_episode(agent.as_ref(), &scene, &geo, SimConfig::default(), rng).unwrap();
        assert!(m.log_ade.unwrap() < 1e-6, "{}: ade {:?}", scene.id, m.log_ade);
        assert!(!m.kinematic_infeasible, "{}", scene.id);
    }
}
