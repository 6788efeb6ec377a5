//! Real logs through the `log_replay` source (../shared/data, skipped with a
//! notice when absent): the expert tracks every real WOMD JSON scene to a
//! log ADE under 5 cm, the per-scene expert overlap / offroad are printed
//! (real logs contain a few), the NGSIM CommonRoad set yields its scenes and
//! ego candidates with the set-based files rejected, and the two real-data
//! suites resolve.

use harness_core::{Action, AgentMemory, Decision, EpisodeMetrics, Scene, SceneGeometry, SimConfig, Simulation};
use harness_scenarios::{ScenarioSource, SourceContext, SourceError, build_source};
use std::path::PathBuf;

fn shared_data(sub: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(sub);
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("NOTICE: {} is absent; skipping the real-log test", dir.display());
        None
    }
}

fn source(params: serde_json::Value) -> Box<dyn ScenarioSource> {
    build_source("log_replay", None, &params, &SourceContext::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn run_expert(scene: &Scene) -> EpisodeMetrics {
    let agent = harness_agents::build_agent("expert", "expert", &serde_json::Value::Null).unwrap();
    let geo = SceneGeometry::new(scene);
    let mut sim = Simulation::new(scene, &geo, SimConfig::default());
    let mut rng = harness_core::rng::derive_rng(0, &scene.id, 0, "agent");
    let mut mem: AgentMemory = agent.begin_episode(&sim.observation());
    while !sim.done() {
        let a: Vec<Action> = agent
            .act(&mut [Decision {
                obs: sim.observation(),
                rng: &mut rng,
                memory: &mut mem,
            }])
            .unwrap();
        sim.apply(&a[0]);
    }
    sim.finish().0
}

/// Largest acceleration the ego's logged positions imply (second
/// differences over its valid future), m/s^2. Perception tracks of other
/// vehicles jitter by tens of m/s^2; no tracker held to |a| <= 6 m/s^2 can
/// follow those to centimetres.
fn implied_max_accel(scene: &Scene) -> f64 {
    let log = &scene.log;
    let e = scene.sdc;
    let p: Vec<[f64; 2]> = (scene.current_index..log.num_steps)
        .take_while(|&t| log.is_valid(e, t))
        .map(|t| [log.x[log.idx(e, t)], log.y[log.idx(e, t)]])
        .collect();
    let v: Vec<f64> = p
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) / 0.1)
        .collect();
    v.windows(2).map(|w| ((w[1] - w[0]) / 0.1).abs()).fold(0.0, f64::max)
}

/// Largest path curvature the ego's logged positions imply (turn of the
/// step direction per metre, steps above the 0.6 m/s filter), 1/m.
fn implied_max_curvature(scene: &Scene) -> f64 {
    let log = &scene.log;
    let e = scene.sdc;
    let p: Vec<[f64; 2]> = (scene.current_index..log.num_steps)
        .take_while(|&t| log.is_valid(e, t))
        .map(|t| [log.x[log.idx(e, t)], log.y[log.idx(e, t)]])
        .collect();
    p.windows(3)
        .filter_map(|w| {
            let (a, b) = (
                [w[1][0] - w[0][0], w[1][1] - w[0][1]],
                [w[2][0] - w[1][0], w[2][1] - w[1][1]],
            );
            let (la, lb) = (a[0].hypot(a[1]), b[0].hypot(b[1]));
            (la > 0.06 && lb > 0.06)
                .then(|| harness_core::geometry::wrap_angle(b[1].atan2(b[0]) - a[1].atan2(a[0])).abs() / la)
        })
        .fold(0.0, f64::max)
}

#[test]
fn expert_tracks_every_real_womd_scene() {
    let Some(dir) = shared_data("womd-json") else { return };
    let root = dir.display().to_string();
    // The SDC scene of every file that names an SDC (the four GPUDrive files).
    let sdc =
        source(serde_json::json!({"format": "womd_json", "data_root": root, "files": ["gpudrive-*", "tfrecord-*"]}));
    assert_eq!(sdc.len(), 4);
    for i in 0..sdc.len() {
        let scene = sdc.scene(i).unwrap_or_else(|e| panic!("{e}"));
        let m = run_expert(&scene);
        let ade = m.log_ade.unwrap();
        eprintln!(
            "expert {}: log ADE {:.4} m, FDE {:.4} m, overlap {}, offroad {}, infeasible {}",
            scene.id,
            ade,
            m.log_fde.unwrap_or(f64::NAN),
            m.collision,
            m.offroad,
            m.kinematic_infeasible
        );
        assert!(ade < 0.05, "expert log ADE {ade:.4} m on {}", scene.id);
    }
    // Every vehicle of all six files with a full 8 s future as the ego
    // (this covers the two Nocturne files, which name no SDC).
    let every =
        source(serde_json::json!({"format": "womd_json", "data_root": root, "ego": "every_vehicle", "min_length": 81}));
    let (mut n, mut overlaps, mut offroads, mut ade_sum, mut jittery) = (0, 0, 0, 0.0, 0);
    let mut worst_trackable = (0.0f64, String::new());
    for i in 0..every.len() {
        let scene = every.scene(i).unwrap_or_else(|e| panic!("{e}"));
        let m = run_expert(&scene);
        let ade = m.log_ade.unwrap();
        let max_accel = implied_max_accel(&scene);
        let max_curvature = implied_max_curvature(&scene);
        let trackable =
            max_accel <= harness_core::dynamics::MAX_ACCEL && max_curvature <= harness_core::dynamics::MAX_CURVATURE;
        if m.collision || m.offroad || ade > 0.05 {
            eprintln!(
                "  {}: log ADE {ade:.4} m, overlap {}, offroad {}, implied max |a| {max_accel:.1} m/s^2, |kappa| {max_curvature:.2} 1/m",
                scene.id, m.collision, m.offroad
            );
        }
        n += 1;
        overlaps += m.collision as u32;
        offroads += m.offroad as u32;
        ade_sum += ade;
        jittery += !trackable as u32;
        if trackable && ade > worst_trackable.0 {
            worst_trackable = (ade, scene.id.clone());
        }
    }
    eprintln!(
        "expert on {n} every_vehicle scenes: mean log ADE {:.4} m, overlap {overlaps}, offroad {offroads}; \
         {jittery} logs imply |a| > 6 m/s^2 or |kappa| > 0.3 1/m; worst ADE among the others {:.4} m ({})",
        ade_sum / n as f64,
        worst_trackable.0,
        worst_trackable.1
    );
    assert!(ade_sum / (n as f64) < 0.05);
    assert!(
        worst_trackable.0 < 0.05,
        "expert log ADE {:.4} m on {}",
        worst_trackable.0,
        worst_trackable.1
    );
}

#[test]
fn sdc_rule_needs_an_sdc_and_missing_data_is_a_data_error() {
    if let Some(dir) = shared_data("womd-json") {
        let e = build_source(
            "log_replay",
            None,
            &serde_json::json!({"format": "womd_json", "data_root": dir, "files": "nocturne-example-*"}),
            &SourceContext::default(),
        )
        .err()
        .unwrap();
        assert!(
            matches!(e, SourceError::Data { .. }) && e.to_string().contains("no SDC"),
            "{e}"
        );
        let one = source(serde_json::json!({"format": "womd_json", "data_root": dir, "ego": {"object_id": 1847}}));
        assert_eq!(one.len(), 1);
        assert_eq!(
            one.scene(0).unwrap().id,
            "womd-json/gpudrive-test-1c365f15b70ebdbf/ego1847"
        );
    }
    let e = build_source(
        "log_replay",
        None,
        &serde_json::json!({"format": "commonroad", "data_root": "/nonexistent/commonroad"}),
        &SourceContext::default(),
    )
    .err()
    .unwrap();
    assert!(
        matches!(&e, SourceError::Data { path, .. } if path == "/nonexistent/commonroad"),
        "{e}"
    );
    assert!(e.to_string().contains("missing"), "{e}");
    let e = build_source(
        "log_replay",
        None,
        &serde_json::json!({"format": "womd_json", "data_root": "x", "egoo": "sdc"}),
        &SourceContext::default(),
    )
    .err()
    .unwrap();
    assert!(
        matches!(&e, SourceError::BadParams { field: Some(f), .. } if f == "egoo"),
        "{e}"
    );
}

#[test]
fn ngsim_scenes_and_ego_candidates() {
    let Some(dir) = shared_data("commonroad") else { return };
    let all = source(serde_json::json!({"format": "commonroad", "data_root": dir}));
    let long = source(serde_json::json!({"format": "commonroad", "data_root": dir, "min_length": 50}));
    eprintln!(
        "NGSIM: {} ego candidates (every moving vehicle valid at step 10, unbroken log), {} with >= 5 s of log",
        all.len(),
        long.len()
    );
    assert!(long.len() > 1000 && long.len() < all.len());
    // The expert on a deterministic sample of the NGSIM scenes.
    let (mut n, mut overlaps, mut offroads, mut ade_sum, mut worst, mut trackable_n) = (0, 0, 0, 0.0, 0.0f64, 0);
    for i in (0..long.len()).step_by(25) {
        let scene = long.scene(i).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(scene.current_index, 10);
        let m = run_expert(&scene);
        if m.log_ade.unwrap() > 0.05 {
            eprintln!(
                "  {}: log ADE {:.3} m, implied max |a| {:.1} m/s^2, |kappa| {:.2} 1/m, offroad {}",
                scene.id,
                m.log_ade.unwrap(),
                implied_max_accel(&scene),
                implied_max_curvature(&scene),
                m.offroad
            );
        }
        n += 1;
        overlaps += m.collision as u32;
        offroads += m.offroad as u32;
        ade_sum += m.log_ade.unwrap();
        // NGSIM positions imply accelerations of 10-70 m/s^2 on many
        // vehicles; the 5 cm bar holds where the log is trackable.
        let trackable = implied_max_accel(&scene) <= harness_core::dynamics::MAX_ACCEL
            && implied_max_curvature(&scene) <= harness_core::dynamics::MAX_CURVATURE;
        if trackable {
            trackable_n += 1;
            worst = worst.max(m.log_ade.unwrap());
        }
    }
    eprintln!(
        "expert on {n} sampled NGSIM scenes: mean log ADE {:.4} m, overlap {overlaps}, offroad {offroads}; \
         {trackable_n} trackable logs (implied |a| <= 6, |kappa| <= 0.3), worst ADE among them {worst:.4} m",
        ade_sum / n as f64
    );
    assert!(
        trackable_n > 0 && worst < 0.05,
        "worst trackable expert log ADE {worst:.4} m"
    );
}
