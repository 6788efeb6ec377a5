//! Scenario families and mining: cut-in feasibility over the parameter
//! ranges (proptest), labels, the event families, mining scores on
//! hand-built logs with known time-to-collision, and deterministic selection.

use harness_core::DT;
use harness_core::dynamics::is_kinematically_infeasible;
use harness_core::geometry::boxes_overlap;
use harness_core::rng::derive_rng;
use harness_core::scene::{ObjectType, Scene};
use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};
use harness_scenarios::families::Side;
use harness_scenarios::families::cut_in::{CutInParams, inject_cut_in};
use harness_scenarios::families::event::{EventParams, inject_event};
use harness_scenarios::mining::{MineConfig, Selection, mine, scene_features, selection_json, write_selection_json};
use harness_scenarios::{Range, ScenarioSource, SourceContext, SourceError, build_source};
use proptest::prelude::*;
use serde_json::json;

fn car(lane: usize, x: f64, speed: f64) -> SyntheticVehicle {
    SyntheticVehicle {
        lane,
        x,
        speed,
        accel: 0.0,
    }
}

/// The injected object is the last one: feasible at every step, and out of
/// collision with every logged object at its first step and at the current index.
fn check_injected(original: &Scene, s: &Scene) -> Result<(), TestCaseError> {
    prop_assert!(s.validate().is_ok(), "{:?}", s.validate());
    prop_assert_eq!(s.num_objects(), original.num_objects() + 1);
    let k = s.num_objects() - 1;
    for t in 1..s.num_steps() {
        let (a, b) = (s.log.state(k, t - 1), s.log.state(k, t));
        prop_assert!(!is_kinematically_infeasible(&a, &b, DT), "infeasible at step {}", t);
    }
    for t in [0, s.current_index] {
        let b = s.log_box(k, t);
        for i in 0..original.num_objects() {
            if s.log.is_valid(i, t) {
                prop_assert!(
                    !boxes_overlap(&b, &s.log_box(i, t)),
                    "overlaps object {} at step {}",
                    i,
                    t
                );
            }
        }
    }
    Ok(())
}

fn fixed(v: f64) -> Range<f64> {
    Range::fixed(v)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Over the whole parameter space the cut-in is injected, feasible by
    /// construction, starts out of collision and the scene validates.
    #[test]
    fn cut_in_is_feasible_over_the_ranges(
        ego_speed in 3.0..30.0f64,
        left in any::<bool>(),
        gap in 0.0..100.0f64,
        dv in -15.0..15.0f64,
        lateral in 0.5..8.0f64,
        brake in 0.0..6.0f64,
        start in 0.0..7.0f64,
        seed in 0u64..1000,
    ) {
        let base = straight_road_scene(3, 800.0, 2.0, &[car(1, 0.0, ego_speed)]);
        let params = CutInParams {
            side: if left { Side::Left } else { Side::Right },
            initial_gap: fixed(gap),
            relative_speed: fixed(dv),
            lateral_duration: fixed(lateral),
            brake_after: fixed(brake),
            start_time: fixed(start),
            max_attempts: 1,
        };
        params.validate().unwrap();
        let mut rng = derive_rng(seed, &base.id, 0, "cut_in");
        let s = inject_cut_in(&base, &params, &mut rng);
        prop_assert!(s.tags.iter().any(|t| t == "injected:cut_in"), "{:?}", s.tags);
        check_injected(&base, &s)?;
    }

    /// On procedural scenes with the default ranges, whatever is injected is
    /// feasible and starts out of collision.
    #[test]
    fn cut_in_on_procedural_scenes(index in 0u64..400) {
        let base = harness_scenarios::generate_scene(&Default::default(), 3, index);
        let mut rng = derive_rng(3, &base.id, index, "cut_in");
        let s = inject_cut_in(&base, &CutInParams::default(), &mut rng);
        if s.tags.iter().any(|t| t == "injected:cut_in") {
            check_injected(&base, &s)?;
        } else {
            prop_assert_eq!(s.num_objects(), base.num_objects());
        }
    }
}

fn cut_in_once(ego_speed: f64, gap: f64, dv: f64, brake: f64) -> Scene {
    let base = straight_road_scene(3, 800.0, 2.0, &[car(1, 0.0, ego_speed)]);
    let params = CutInParams {
        side: Side::Left,
        initial_gap: fixed(gap),
        relative_speed: fixed(dv),
        lateral_duration: fixed(2.0),
        brake_after: fixed(brake),
        start_time: fixed(1.0),
        max_attempts: 1,
    };
    inject_cut_in(&base, &params, &mut derive_rng(1, &base.id, 0, "cut_in"))
}

#[test]
fn cut_in_labels_follow_stopping_distance() {
    let hard = cut_in_once(20.0, 2.0, -6.0, 4.0);
    assert!(hard.tags.contains(&"cut_in:unavoidable".to_string()), "{:?}", hard.tags);
    assert!(hard.tags.contains(&"cut_in_gap:0-5".to_string()));
    assert!(hard.tags.contains(&"cut_in_side:left".to_string()));
    let easy = cut_in_once(15.0, 40.0, 0.0, 0.0);
    assert!(easy.tags.contains(&"cut_in:avoidable".to_string()), "{:?}", easy.tags);
    assert!(easy.tags.contains(&"cut_in_gap:20+".to_string()));
    assert!(easy.tags.contains(&"cut_in_brake:none".to_string()));
    // The cutter ends in the ego lane, ahead of the ego.
    let k = easy.num_objects() - 1;
    let end = easy.log.state(k, easy.num_steps() - 1);
    assert!((end.y - 3.7).abs() < 0.05, "{}", end.y);
}

#[test]
fn cut_in_avoids_logged_traffic_in_the_target_lane() {
    // A car right next to where the cutter would start on the left: the
    // right side is the only clean draw.
    let base = straight_road_scene(
        3,
        800.0,
        2.0,
        &[car(1, 0.0, 15.0), car(2, 20.0, 15.0), car(2, 5.0, 15.0)],
    );
    let params = CutInParams {
        side: Side::Either,
        initial_gap: fixed(5.0),
        max_attempts: 16,
        ..Default::default()
    };
    let s = inject_cut_in(&base, &params, &mut derive_rng(9, &base.id, 0, "cut_in"));
    assert!(s.tags.contains(&"injected:cut_in".to_string()), "{:?}", s.tags);
    assert!(!s.tags.contains(&"cut_in:log_conflict".to_string()), "{:?}", s.tags);
    let k = s.num_objects() - 1;
    for t in 0..s.num_steps() {
        for i in 1..3 {
            assert!(
                !boxes_overlap(&s.log_box(k, t), &s.log_box(i, t)),
                "step {t} object {i}"
            );
        }
    }
}

fn event(params: serde_json::Value) -> EventParams {
    let mut p = params;
    p.as_object_mut().unwrap().remove("base");
    EventParams::parse(p).unwrap()
}

#[test]
fn event_families_inject_feasible_objects() {
    let base = straight_road_scene(3, 800.0, 2.0, &[car(1, 0.0, 12.0)]);
    for (name, params) in [
        ("hard_brake", json!({"event": "hard_brake"})),
        ("stalled", json!({"event": "stalled", "distance": 30})),
        ("merge_conflict", json!({"event": "merge_conflict", "side": "left"})),
        ("pedestrian_crossing", json!({"event": "pedestrian_crossing"})),
    ] {
        let p = event(params);
        let s = inject_event(&base, &p, &mut derive_rng(5, &base.id, 0, name));
        assert!(s.tags.contains(&format!("injected:{name}")), "{name}: {:?}", s.tags);
        let mut runner = proptest::test_runner::TestRunner::default();
        runner
            .run(&Just(()), |_| check_injected(&base, &s))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let k = s.num_objects() - 1;
        let last = s.log.state(k, s.num_steps() - 1);
        match name {
            "stalled" => {
                assert_eq!(s.log.state(k, 0), last);
                assert!((last.x - (s.log.x[s.log.idx(0, 10)] + 2.25 + 30.0)).abs() < 3.0);
                // 12 m/s needs 12 m at 6 m/s^2: 30 m ahead is avoidable.
                assert!(s.tags.contains(&"stalled:avoidable".to_string()));
            }
            "pedestrian_crossing" => {
                assert_eq!(s.objects[k].kind, ObjectType::Pedestrian);
                assert!((s.objects[k].length - 0.8).abs() < 1e-12);
                let first = s.log.state(k, 0);
                assert!(
                    first.y.signum() != last.y.signum(),
                    "crosses: {} -> {}",
                    first.y,
                    last.y
                );
            }
            "hard_brake" => {
                let speeds: Vec<f64> = (10..91).map(|t| s.log.state(k, t).speed()).collect();
                let min = speeds.iter().cloned().fold(f64::MAX, f64::min);
                assert!(min < 12.0 - 4.0, "the leader brakes: {min}");
            }
            _ => {
                // The merger ends in the ego lane.
                assert!((last.y - 3.7).abs() < 0.6, "{}", last.y);
            }
        }
    }
}

#[test]
fn bad_params_name_the_key() {
    let ctx = SourceContext {
        seed: 1,
        ..Default::default()
    };
    let base = json!({"kind": "procedural", "count": 4});
    let err = |kind: &str, p: serde_json::Value| match build_source(kind, None, &p, &ctx) {
        Err(SourceError::BadParams { field, message }) => (field, message),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted {p}"),
    };
    let (f, _) = err("cut_in", json!({"base": base, "gapp": 3}));
    assert_eq!(f.as_deref(), Some("gapp"));
    let (f, m) = err("cut_in", json!({"base": base, "initial_gap": {"min": 5, "max": 2}}));
    assert_eq!(f.as_deref(), Some("initial_gap"), "{m}");
    let (f, _) = err("cut_in", json!({"initial_gap": 3}));
    assert_eq!(f.as_deref(), Some("base"));
    let (f, _) = err("event", json!({"base": base, "event": "stalled", "decel": 3}));
    assert_eq!(f.as_deref(), Some("decel"));
    let (f, _) = err("event", json!({"base": base, "event": "meteor"}));
    assert_eq!(f.as_deref(), Some("event"));
    let (f, _) = err("long_tail", json!({"base": base}));
    assert_eq!(f.as_deref(), Some("top_k"));
    let (f, m) = err(
        "cut_in",
        json!({"base": {"kind": "procedural", "count": 2, "params": {"lanez": 2}}}),
    );
    assert_eq!(f.as_deref(), Some("lanez"), "{m}");
    // Nested sources resolve recursively, and the outer count limits.
    let s = build_source(
        "cut_in",
        Some(3),
        &json!({"base": {"kind": "event", "params": {"event": "stalled", "base": {"kind": "procedural", "count": 5}}}}),
        &ctx,
    )
    .unwrap();
    assert_eq!(s.len(), 3);
    let scene = s.scene(1).unwrap();
    scene.validate().unwrap();
    assert!(scene.id.starts_with("cut_in-"), "{}", scene.id);
}

/// Ego at 10 m/s from x = 0, a leader in its lane at x = 60 doing 5 m/s:
/// at the last step (t = 9 s) the ego is at 90, the leader at 105, bumper gap
/// 10.5 m, closing 5 m/s: TTC 2.1 s, required deceleration 25 / 21 m/s^2.
#[test]
fn mining_features_on_a_known_log() {
    let s = straight_road_scene(2, 400.0, 2.0, &[car(0, 0.0, 10.0), car(0, 60.0, 5.0)]);
    let f = scene_features(&s);
    assert!((f.min_ttc - 2.1).abs() < 1e-9, "{}", f.min_ttc);
    assert!((f.required_decel - 25.0 / 21.0).abs() < 1e-9, "{}", f.required_decel);
    assert!((f.closest_approach - 10.5).abs() < 1e-9, "{}", f.closest_approach);
    assert_eq!(f.lane_changes, 0);
    // Within 30 m from step 66 on (gap 30 - 0.5 * 5.6 ... ): a fraction of one object per step.
    assert!(f.density > 0.0 && f.density < 1.0, "{}", f.density);
    // A leader in the other lane is not in the corridor.
    let side = straight_road_scene(2, 400.0, 2.0, &[car(0, 0.0, 10.0), car(1, 60.0, 5.0)]);
    let g = scene_features(&side);
    assert_eq!(g.min_ttc, harness_scenarios::mining::TTC_CAP);
    assert_eq!(g.required_decel, 0.0);
    // Never side by side: the closest corners are 10.5 m along and 1.8 m across.
    assert!(
        (g.closest_approach - 10.5f64.hypot(3.7 - 1.9)).abs() < 1e-9,
        "{}",
        g.closest_approach
    );
}

#[test]
fn mining_ranks_the_closing_scene_first_and_is_deterministic() {
    struct Hand(Vec<Scene>);
    impl ScenarioSource for Hand {
        fn len(&self) -> u64 {
            self.0.len() as u64
        }
        fn scene(&self, i: u64) -> Result<Scene, SourceError> {
            Ok(self.0[i as usize].clone())
        }
    }
    let scenes = Hand(vec![
        straight_road_scene(2, 400.0, 2.0, &[car(0, 0.0, 10.0), car(1, 60.0, 5.0)]),
        straight_road_scene(2, 400.0, 2.0, &[car(0, 0.0, 10.0), car(0, 60.0, 5.0)]),
        straight_road_scene(2, 400.0, 2.0, &[car(0, 0.0, 10.0), car(0, 200.0, 10.0)]),
    ]);
    let top = MineConfig {
        top_k: Some(2),
        ..Default::default()
    };
    let got = mine(&scenes, &top).unwrap();
    assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), vec![1, 0]);
    assert!(got[0].1.score > got[1].1.score);

    let ctx = SourceContext {
        seed: 11,
        ..Default::default()
    };
    let params = json!({"base": {"kind": "procedural", "count": 60}, "top_percent": 10});
    let a = build_source("long_tail", None, &params, &ctx).unwrap();
    let b = build_source("long_tail", None, &params, &ctx).unwrap();
    assert_eq!(a.len(), 6);
    for i in 0..a.len() {
        let (x, y) = (a.scene(i).unwrap(), b.scene(i).unwrap());
        assert_eq!(x.id, y.id);
        assert!(x.tags.iter().any(|t| t.starts_with("mined:score=")), "{:?}", x.tags);
    }
    let base = build_source("procedural", Some(60), &serde_json::Value::Null, &ctx).unwrap();
    for selection in [Selection::Top, Selection::Random] {
        let cfg = MineConfig {
            top_percent: Some(10.0),
            selection,
            seed: 11,
            ..Default::default()
        };
        let first = mine(base.as_ref(), &cfg).unwrap();
        let again = mine(base.as_ref(), &cfg).unwrap();
        assert_eq!(first, again);
        assert_eq!(first.len(), 6);
        if selection == Selection::Top {
            assert!(
                first
                    .windows(2)
                    .all(|w| w[0].1.score > w[1].1.score || (w[0].1.score == w[1].1.score && w[0].0 < w[1].0))
            );
            let dir = std::env::temp_dir().join(format!("harness-mining-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join("selected.json");
            write_selection_json(&path, &first).unwrap();
            let back: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            // serde_json's float parsing may differ in the last bit: compare the indices.
            let indices: Vec<u64> = back["selected"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v["index"].as_u64().unwrap())
                .collect();
            assert_eq!(indices, first.iter().map(|f| f.0).collect::<Vec<_>>());
            assert_eq!(selection_json(&first)["weights"], back["weights"]);
            assert_eq!(back["selected"][0]["index"], json!(first[0].0));
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }
}

/// The numbers of docs/scenarios.md: score distribution of the default
/// 2000-scene corpus (seed 42) and the mined threshold. Run with
/// `cargo test --release -p harness-scenarios --test families -- --ignored --nocapture`.
#[test]
#[ignore]
fn mining_report_default_corpus() {
    let ctx = SourceContext {
        seed: 42,
        ..Default::default()
    };
    let base = build_source("procedural", Some(2000), &serde_json::Value::Null, &ctx).unwrap();
    let scores = harness_scenarios::mining::score_corpus(base.as_ref()).unwrap();
    let mut s: Vec<f64> = scores.iter().map(|x| x.score).collect();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    println!(
        "candidates {} min {:.3} q1 {:.3} median {:.3} q3 {:.3} p95 {:.3} max {:.3}",
        s.len(),
        q(0.0),
        q(0.25),
        q(0.5),
        q(0.75),
        q(0.95),
        q(1.0)
    );
    let mean = |f: &dyn Fn(&harness_scenarios::mining::Scores) -> f64, set: &[&harness_scenarios::mining::Scores]| {
        set.iter().map(|x| f(x)).sum::<f64>() / set.len() as f64
    };
    let top = mine(
        base.as_ref(),
        &MineConfig {
            top_percent: Some(5.0),
            ..Default::default()
        },
    )
    .unwrap();
    let top_s: Vec<&_> = top.iter().map(|t| &t.1).collect();
    let all_s: Vec<&_> = scores.iter().collect();
    for (name, set) in [("top5%", &top_s), ("all", &all_s)] {
        println!(
            "{name}: ttc {:.2} decel {:.2} approach {:.2} lane_changes {:.2} density {:.2} rarity {:.2}",
            mean(&|x| x.features.min_ttc, set),
            mean(&|x| x.features.required_decel, set),
            mean(&|x| x.features.closest_approach, set),
            mean(&|x| x.features.lane_changes as f64, set),
            mean(&|x| x.features.density, set),
            mean(&|x| x.features.rarity, set),
        );
    }
}
