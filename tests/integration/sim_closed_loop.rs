//! Closed-loop behaviour on hand-built scenes where the right answer is
//! known: a constant-velocity ego runs into a stalled car at the predicted
//! step, braking to a stop is "stuck", being rear-ended is not at fault,
//! NaN actions are replaced and flagged, reactive traffic brakes.

use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};
use harness_core::{Action, BicycleAction, OtherAgents, SceneGeometry, SimConfig, Simulation};

fn run(
    scene: &harness_core::Scene,
    cfg: SimConfig,
    mut policy: impl FnMut(&Simulation) -> Action,
) -> harness_core::EpisodeMetrics {
    let geo = SceneGeometry::new(scene);
    let mut sim = Simulation::new(scene, &geo, cfg);
    while !sim.done() {
        let a = policy(&sim);
        sim.apply(&a);
    }
    sim.finish().0
}

fn cv(_: &Simulation) -> Action {
    Action::Bicycle(BicycleAction::new(0.0, 0.0))
}

#[test]
fn constant_velocity_hits_a_stalled_car_when_predicted() {
    // Ego at x = 0 (at step 0) doing 10 m/s; at step 10 it is at x = 10.
    // A stalled car centred at x = 60: boxes touch when the gap of
    // 60 - 4.5 - 10 = 45.5 m is closed, i.e. after 4.55 s = 45.5 steps, so
    // the first overlapping step is the 46th simulated step.
    let scene = straight_road_scene(
        1,
        300.0,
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
                x: 60.0,
                speed: 0.0,
                accel: 0.0,
            },
        ],
    );
    let m = run(&scene, SimConfig::default(), cv);
    assert!(m.collision && m.at_fault_collision);
    assert_eq!(m.first_collision_step, Some(46));
    assert_eq!(m.stuck, Some(false));
    assert!(!m.offroad && !m.kinematic_infeasible);
}

#[test]
fn braking_to_a_stop_is_stuck() {
    let scene = straight_road_scene(
        1,
        300.0,
        1.0,
        &[SyntheticVehicle {
            lane: 0,
            x: 0.0,
            speed: 8.0,
            accel: 0.0,
        }],
    );
    let m = run(&scene, SimConfig::default(), |_| {
        Action::Bicycle(BicycleAction::new(-6.0, 0.0))
    });
    assert_eq!(m.stuck, Some(true));
    assert!(m.progress_ratio.unwrap() < 0.2);
    assert!(!m.collision);
    // A parked log excludes the scene from the stuck denominator.
    let parked = straight_road_scene(
        1,
        300.0,
        1.0,
        &[SyntheticVehicle {
            lane: 0,
            x: 0.0,
            speed: 0.0,
            accel: 0.0,
        }],
    );
    let m = run(&parked, SimConfig::default(), cv);
    assert_eq!(m.stuck, None);
    assert_eq!(m.progress_ratio, None);
}

#[test]
fn rear_ended_by_the_log_is_not_at_fault() {
    // The ego stops; a log car behind at 12 m/s drives into it.
    let scene = straight_road_scene(
        1,
        300.0,
        1.0,
        &[
            SyntheticVehicle {
                lane: 0,
                x: 0.0,
                speed: 5.0,
                accel: 0.0,
            },
            SyntheticVehicle {
                lane: 0,
                x: -20.0,
                speed: 12.0,
                accel: 0.0,
            },
        ],
    );
    let m = run(&scene, SimConfig::default(), |_| {
        Action::Bicycle(BicycleAction::new(-6.0, 0.0))
    });
    assert!(m.collision);
    assert!(!m.at_fault_collision);
}

#[test]
fn reactive_traffic_brakes_behind_a_stopped_ego() {
    let scene = straight_road_scene(
        1,
        300.0,
        1.0,
        &[
            SyntheticVehicle {
                lane: 0,
                x: 0.0,
                speed: 5.0,
                accel: 0.0,
            },
            SyntheticVehicle {
                lane: 0,
                x: -40.0,
                speed: 12.0,
                accel: 0.0,
            },
        ],
    );
    // Non-reactive, the car behind drives into the stopped ego.
    let stop = |_: &Simulation| Action::Bicycle(BicycleAction::new(-6.0, 0.0));
    assert!(run(&scene, SimConfig::default(), stop).collision);
    let cfg = SimConfig {
        other_agents: OtherAgents::Idm(Default::default()),
        ..SimConfig::default()
    };
    let m = run(&scene, cfg, stop);
    assert!(!m.collision, "IDM follower should stop behind the ego");
}

#[test]
fn bad_actions_never_crash_and_are_flagged() {
    let scene = straight_road_scene(
        2,
        300.0,
        1.0,
        &[SyntheticVehicle {
            lane: 0,
            x: 0.0,
            speed: 10.0,
            accel: 0.0,
        }],
    );
    let m = run(&scene, SimConfig::default(), |_| {
        Action::Bicycle(BicycleAction::new(f64::NAN, f64::INFINITY))
    });
    assert_eq!(m.replaced_actions, 16);
    assert!(m.log_ade.unwrap() < 1e-9, "the fallback is constant velocity");
    let m = run(&scene, SimConfig::default(), |_| Action::Trajectory(vec![]));
    assert_eq!(m.replaced_actions, 16);
    let m = run(&scene, SimConfig::default(), |_| {
        Action::Trajectory(vec![[f64::NAN, 0.0, 0.0]; 5])
    });
    assert_eq!(m.replaced_actions, 16);
    let m = run(&scene, SimConfig::default(), |_| {
        Action::Bicycle(BicycleAction::new(100.0, -5.0))
    });
    assert_eq!(m.clipped_actions, 80);
    assert!(!m.kinematic_infeasible, "clipped actions are feasible");
}

#[test]
fn offroad_when_steering_off_a_straight_road() {
    let scene = straight_road_scene(
        1,
        300.0,
        1.0,
        &[SyntheticVehicle {
            lane: 0,
            x: 0.0,
            speed: 10.0,
            accel: 0.0,
        }],
    );
    let m = run(&scene, SimConfig::default(), |_| {
        Action::Bicycle(BicycleAction::new(0.0, 0.1))
    });
    assert!(m.offroad && m.max_offroad_distance > 0.0);
}

#[test]
fn reactive_traffic_leaves_a_parked_car_parked() {
    // A constant-velocity ego at 10 m/s and a stalled car 60 m ahead in
    // its lane. Under reactive traffic the stalled car (whose log never
    // moves) must stay put, so the ego hits it exactly as under log
    // playback; a moving car keeps being driven by IDM.
    let scene = straight_road_scene(
        2,
        300.0,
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
                x: 60.0,
                speed: 0.0,
                accel: 0.0,
            },
            SyntheticVehicle {
                lane: 1,
                x: 20.0,
                speed: 8.0,
                accel: 0.0,
            },
        ],
    );
    let replay = run(&scene, SimConfig::default(), cv);
    let cfg = SimConfig {
        other_agents: OtherAgents::Idm(Default::default()),
        ..SimConfig::default()
    };
    let reactive = run(&scene, cfg, cv);
    assert!(replay.collision);
    assert_eq!(reactive.collision, replay.collision);
    assert_eq!(reactive.first_collision_step, replay.first_collision_step);

    let geo = SceneGeometry::new(&scene);
    let mut sim = Simulation::new(&scene, &geo, cfg);
    while !sim.done() {
        sim.apply(&cv(&sim));
    }
    let t = sim.step();
    let parked = sim.observation().sim.state(1, t);
    assert!((parked.x - 60.0).abs() < 1e-9 && parked.speed() < 1e-9, "{parked:?}");
    let moving = sim.observation().sim.state(2, t);
    let logged = scene.log.state(2, t);
    assert!(moving.x > 20.0 + 1.0, "the moving car drives on under IDM: {moving:?}");
    assert!(
        (moving.x - logged.x).abs() > 1e-6,
        "IDM, not the log, moves it: {moving:?} vs {logged:?}"
    );
}
