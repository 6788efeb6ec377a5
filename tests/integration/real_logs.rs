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
    // Real logs put a few egos over the edges (measured: 1 of 51; 3 under
    // the |cross| corner rule before Waymax's signed one, issue 11);
    // they are reported above, not hidden; the bound catches a regression
    // in the edges or their orientation.
    assert!(
        offroads as f64 <= EXPERT_WOMD_OFFROAD_MAX * n as f64,
        "expert offroad on {offroads} of {n} WOMD JSON egos"
    );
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

/// Bound on the expert's offroad share over the WOMD JSON every-vehicle
/// egos (measured 1 of 51, 2.0%; 3 of 51 before Waymax's corner rule).
const EXPERT_WOMD_OFFROAD_MAX: f64 = 0.10;
/// Bound on the expert's offroad share over all NGSIM egos of
/// suites/ngsim.yaml. Measured 14.6% (Lankershim 23.9%, Peachtree 33.8%,
/// US101 9.2%; before the union-based road edges 37.7%), every excursion
/// under 1.3 m: box corners over the outermost lanelet bound (OSM lanelets
/// vs NGSIM positions), not missing road.
const EXPERT_NGSIM_OFFROAD_MAX: f64 = 0.20;

/// The expert over every NGSIM ego of suites/ngsim.yaml: offroad per
/// location (the scene names say which) below `EXPERT_NGSIM_OFFROAD_MAX`.
/// The deepest excursion is printed: where it is metres, the expert left
/// the log (its logged box stays within 1.3 m of the lanelets).
#[test]
fn ngsim_expert_stays_on_the_lanelets() {
    let Some(dir) = shared_data("commonroad") else { return };
    let long =
        source(serde_json::json!({"format": "commonroad", "data_root": dir, "ego": "every_vehicle", "min_length": 50}));
    let mut per: std::collections::BTreeMap<&str, (u32, u32)> = Default::default();
    let mut deepest = (0.0f64, String::new());
    for i in 0..long.len() {
        let scene = long.scene(i).unwrap_or_else(|e| panic!("{e}"));
        let m = run_expert(&scene);
        let loc = ["Lanker", "Peach", "US101", "I80"]
            .into_iter()
            .find(|l| scene.id.contains(l))
            .unwrap_or("other");
        let e = per.entry(loc).or_default();
        e.0 += 1;
        e.1 += m.offroad as u32;
        if m.max_offroad_distance > deepest.0 {
            deepest = (m.max_offroad_distance, scene.id.clone());
        }
    }
    let (n, off) = per.values().fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    for (loc, (k, o)) in &per {
        eprintln!(
            "expert NGSIM offroad {loc}: {o}/{k} ({:.1}%)",
            100.0 * *o as f64 / *k as f64
        );
    }
    eprintln!(
        "expert NGSIM offroad: {off}/{n} ({:.1}%), deepest {:.2} m ({})",
        100.0 * off as f64 / n as f64,
        deepest.0,
        deepest.1
    );
    assert!(off as f64 <= EXPERT_NGSIM_OFFROAD_MAX * n as f64, "{off}/{n}");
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

/// The lane lattice proposes lane changes on the real WOMD scenes now that
/// the JSON reader infers lane neighbours: over the SDC's decisions along
/// its logged path, some candidate set of some multi-lane scene holds a
/// left or right change.
#[test]
fn lattice_proposes_lane_changes_on_real_womd_scenes() {
    use harness_agents::MotionGenerator;
    let Some(dir) = shared_data("womd-json") else { return };
    let root = dir.display().to_string();
    let sdc =
        source(serde_json::json!({"format": "womd_json", "data_root": root, "files": ["gpudrive-*", "tfrecord-*"]}));
    let lattice = harness_agents::lattice::LaneLattice::new(Default::default());
    let mut changes = 0;
    let mut decisions = 0;
    for i in 0..sdc.len() {
        let scene = sdc.scene(i).unwrap_or_else(|e| panic!("{e}"));
        let geo = SceneGeometry::new(&scene);
        let log = &scene.log;
        for t in (scene.current_index..log.num_steps).step_by(10) {
            if !log.is_valid(scene.sdc, t) {
                continue;
            }
            let obs = harness_core::Observation {
                scene: &scene,
                geometry: &geo,
                sim: log,
                step: t,
                action_repeat: 5,
            };
            let set = lattice.propose(std::slice::from_ref(&obs)).unwrap();
            decisions += 1;
            changes += set[0]
                .iter()
                .filter(|c| c.label.starts_with("left") || c.label.starts_with("right"))
                .count();
        }
    }
    eprintln!("lattice on real WOMD SDC logs: {changes} lane-change candidates over {decisions} decisions");
    assert!(changes > 0);
}

/// Unsupported (set-based) files are skipped with a notice the source
/// returns instead of printing; a family built over the source passes it on.
#[test]
fn skipped_files_are_a_returned_notice() {
    let Some(dir) = shared_data("commonroad") else { return };
    let base = serde_json::json!({"format": "commonroad", "data_root": dir, "files": ["ngsim/USA_Lanker-1_1_*"]});
    let w = source(base.clone()).warnings();
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(
        w[0].starts_with("log_replay: skipped 1 unsupported file(s)") && w[0].contains("USA_Lanker-1_1_S-1.xml"),
        "{w:?}"
    );
    let mined = build_source(
        "long_tail",
        None,
        &serde_json::json!({"base": {"kind": "log_replay", "params": base}, "top_k": 1}),
        &SourceContext::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(mined.warnings(), w);
    let supported = source(serde_json::json!({"format": "commonroad", "data_root": dir,
        "files": ["ngsim/USA_Lanker-1_1_T-1.xml"]}));
    assert!(supported.warnings().is_empty());
}
