//! Corpus-level properties of the procedural generator: determinism,
//! structural validity, exact bicycle consistency of every logged vehicle,
//! the SDC staying on the road, rare logged overlaps, and throughput.

use harness_core::dynamics::{ObjectState, bicycle_step, inverse_from_states, track_waypoint};
use harness_core::geometry::boxes_overlap;
use harness_core::roadgraph::{ArcPolyline, RoadEdgeIndex};
use harness_core::{DT, Scene};
use harness_scenarios::{FamilyWeights, ProceduralParams, generate_scene};

fn only(family: &str) -> ProceduralParams {
    ProceduralParams {
        families: FamilyWeights {
            straight: (family == "straight") as u8 as f64,
            curved: (family == "curved") as u8 as f64,
            merge: (family == "merge") as u8 as f64,
            intersection: (family == "intersection") as u8 as f64,
        },
        ..Default::default()
    }
}

const FAMILIES: [&str; 4] = ["straight", "curved", "merge", "intersection"];

/// Largest positive signed distance of the SDC's corners over the log (or
/// the least negative one when always on the road).
fn sdc_max_offroad(scene: &Scene, edges: &RoadEdgeIndex) -> f64 {
    let mut worst = f64::NEG_INFINITY;
    for t in 0..scene.num_steps() {
        if !scene.log.is_valid(scene.sdc, t) {
            continue;
        }
        for c in scene.log_box(scene.sdc, t).corners() {
            worst = worst.max(edges.signed_distance(c).unwrap_or(f64::NEG_INFINITY));
        }
    }
    worst
}

fn any_offroad_object(scene: &Scene, edges: &RoadEdgeIndex) -> usize {
    (0..scene.num_objects())
        .filter(|&i| {
            (0..scene.num_steps()).any(|t| {
                scene.log.is_valid(i, t)
                    && scene
                        .log_box(i, t)
                        .corners()
                        .iter()
                        .any(|c| edges.signed_distance(*c).unwrap_or(-1.0) > 0.0)
            })
        })
        .count()
}

fn overlapping_pairs(scene: &Scene) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::new();
    for t in 0..scene.num_steps() {
        for i in 0..scene.num_objects() {
            for j in i + 1..scene.num_objects() {
                if scene.log.is_valid(i, t) && scene.log.is_valid(j, t) {
                    let (a, b) = (scene.log_box(i, t), scene.log_box(j, t));
                    if (a.x - b.x).hypot(a.y - b.y) < 15.0 && boxes_overlap(&a, &b) {
                        out.push((t, i, j));
                    }
                }
            }
        }
    }
    out
}

#[test]
fn same_arguments_same_scene() {
    let p = ProceduralParams::default();
    for i in 0..40 {
        let a = generate_scene(&p, 11, i);
        let b = generate_scene(&p, 11, i);
        assert_eq!(a, b);
        // Bitwise, not just ==: compare the float bits of the log.
        assert!(a.log.x.iter().zip(&b.log.x).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert_eq!(a.id, format!("procedural/s11/{i:06}"));
    }
    assert_ne!(generate_scene(&p, 11, 0), generate_scene(&p, 12, 0));
}

#[test]
fn scenes_validate_and_look_like_their_family() {
    for fam in FAMILIES {
        let p = only(fam);
        for i in 0..500 {
            let s = generate_scene(&p, 5, i);
            s.validate().unwrap_or_else(|e| panic!("{}: {e}", s.id));
            assert_eq!(s.num_steps(), 91);
            assert_eq!(s.current_index, 10);
            assert!(s.tags.contains(&format!("family:{fam}")), "{:?}", s.tags);
            let mut sorted = s.tags.clone();
            sorted.sort();
            assert_eq!(sorted, s.tags);
            assert!(
                (0..91).all(|t| s.log.is_valid(s.sdc, t)),
                "{}: sdc not valid throughout",
                s.id
            );
            assert!(s.route.len() >= 81 + 40, "{}: short route {}", s.id, s.route.len());
            assert_eq!(
                s.route[0],
                [s.log.x[s.log.idx(s.sdc, 10)], s.log.y[s.log.idx(s.sdc, 10)]]
            );
            if fam == "intersection" {
                assert!(!s.traffic_lights.is_empty() && s.traffic_lights.iter().all(|l| l.states.len() == 91));
            }
            for pl in &s.map {
                if pl.kind.is_lane() {
                    assert!(pl.speed_limit.is_some_and(|v| v > 0.0));
                }
            }
        }
    }
}

/// Every logged vehicle is reproduced by tracking its own log with the
/// inverse bicycle model (closed loop, `track_waypoint`) and by replaying
/// open-loop expert labels (`inverse_from_states`).
#[test]
fn logs_are_bicycle_consistent() {
    let p = ProceduralParams::default();
    let mut worst_tracked = 0.0f64;
    let mut worst_replayed = 0.0f64;
    for i in 0..300 {
        let s = generate_scene(&p, 9, i);
        for o in 0..s.num_objects() {
            let valid: Vec<usize> = (0..s.num_steps()).filter(|&t| s.log.is_valid(o, t)).collect();
            if valid.len() < 2 {
                continue;
            }
            let mut tracked = s.log.state(o, valid[0]);
            let mut replayed = tracked;
            for w in valid.windows(2) {
                assert_eq!(w[1], w[0] + 1, "validity must be one contiguous run");
                let (prev, next) = (s.log.state(o, w[0]), s.log.state(o, w[1]));
                tracked = bicycle_step(&tracked, track_waypoint(&tracked, [next.x, next.y, next.yaw], DT), DT);
                replayed = bicycle_step(&replayed, inverse_from_states(&prev, &next, DT), DT);
                let d = |a: &ObjectState| (a.x - next.x).hypot(a.y - next.y);
                worst_tracked = worst_tracked.max(d(&tracked));
                worst_replayed = worst_replayed.max(d(&replayed));
            }
        }
    }
    println!("bicycle consistency: tracked {worst_tracked:.3e} m, open-loop replay {worst_replayed:.3e} m");
    assert!(worst_tracked < 1e-6, "tracking error {worst_tracked}");
    assert!(worst_replayed < 1e-6, "open-loop replay error {worst_replayed}");
}

#[test]
fn sdc_stays_on_road_and_logs_rarely_overlap() {
    let n = 400;
    let mut total_off = 0;
    let mut total_overlap = 0;
    for fam in FAMILIES {
        let p = only(fam);
        let (mut off, mut overlap, mut objects_off, mut objects) = (0, 0, 0, 0);
        let mut worst = f64::NEG_INFINITY;
        for i in 0..n {
            let s = generate_scene(&p, 21, i);
            let edges = RoadEdgeIndex::new(&s.map);
            let d = sdc_max_offroad(&s, &edges);
            worst = worst.max(d);
            if d > 0.0 {
                off += 1;
            }
            objects_off += any_offroad_object(&s, &edges);
            objects += s.num_objects();
            let pairs = overlapping_pairs(&s);
            if !pairs.is_empty() {
                overlap += 1;
            }
        }
        println!(
            "{fam:>12}: sdc offroad {off}/{n}, worst sdc corner {worst:+.2} m, objects ever offroad {objects_off}/{objects}, scenes with logged overlaps {overlap}/{n}"
        );
        total_off += off;
        total_overlap += overlap;
    }
    let scenes = 4 * n;
    println!("all: sdc offroad {total_off}/{scenes}, overlaps {total_overlap}/{scenes}");
    assert!(total_off as f64 <= 0.01 * scenes as f64);
    assert!((total_overlap as f64) < 0.02 * scenes as f64);
}

#[test]
fn sdc_moves_and_interacts() {
    let p = ProceduralParams::default();
    let n = 400;
    let mut interacting = 0;
    for i in 0..n {
        let s = generate_scene(&p, 3, i);
        let a = s.log.state(s.sdc, 0);
        let b = s.log.state(s.sdc, 90);
        assert!((a.x - b.x).hypot(a.y - b.y) >= 5.0, "{}: sdc does not move", s.id);
        // A leader: an object ahead on the SDC's route, in its lane.
        let route = ArcPolyline::new(&s.route);
        // (The route bends on curves; a lane change right after the current
        // step bends it away from the leader, so also look straight ahead.)
        let c = s.log_box(s.sdc, 10);
        // Within 45 m or a 2.5 s time headway (centre to centre).
        let reach = 45f64.max(2.5 * s.log.state(s.sdc, 10).speed());
        let near = (0..s.num_objects()).any(|o| {
            if o == s.sdc || !s.log.is_valid(o, 10) {
                return false;
            }
            let q = [s.log.x[s.log.idx(o, 10)], s.log.y[s.log.idx(o, 10)]];
            let on_route = route
                .project(q)
                .is_some_and(|p| p.s > 0.0 && p.s < 45.0 && p.lateral.abs() < 1.8);
            let rel = [q[0] - c.x, q[1] - c.y];
            let ahead = rel[0] * c.yaw.cos() + rel[1] * c.yaw.sin();
            let side = -rel[0] * c.yaw.sin() + rel[1] * c.yaw.cos();
            on_route || (ahead > 0.0 && ahead < reach && side.abs() < 1.8)
        });
        let special = s
            .tags
            .iter()
            .any(|t| t.starts_with("event:") || t.starts_with("maneuver:"));
        if near || special {
            interacting += 1;
        } else if std::env::var("SHOW").is_ok() {
            println!("no interaction: {} {:?} objects {}", s.id, s.tags, s.num_objects());
        }
    }
    println!("sdc interacting: {interacting}/{n}");
    assert!(interacting as f64 >= 0.9 * n as f64);
}

#[test]
fn events_are_injected_at_their_rates() {
    let mut p = ProceduralParams::default();
    p.families.intersection = 0.0;
    p.event_probability.hard_brake = 0.3;
    p.event_probability.cut_in = 0.3;
    p.event_probability.stalled = 0.3;
    let n = 300;
    let mut counts = [0; 3];
    for i in 0..n {
        let s = generate_scene(&p, 8, i);
        for (k, tag) in ["event:hard_brake", "event:cut_in", "event:stalled"].iter().enumerate() {
            if s.tags.iter().any(|t| t == tag) {
                counts[k] += 1;
            }
        }
    }
    println!(
        "events over {n} scenes: hard_brake {}, cut_in {}, stalled {}",
        counts[0], counts[1], counts[2]
    );
    assert!(counts.iter().all(|&c| c as f64 > 0.15 * n as f64));
}

#[test]
fn generation_rate() {
    let p = ProceduralParams::default();
    let n = 2000;
    let start = std::time::Instant::now();
    let mut objects = 0;
    for i in 0..n {
        objects += generate_scene(&p, 1, i).num_objects();
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "generated {n} scenes in {secs:.2} s: {:.0} scenes/s, {:.1} objects/scene",
        n as f64 / secs,
        objects as f64 / n as f64
    );
}

#[test]
fn yaml_keys_parse() {
    let yaml = "families: {straight: 1, curved: 0, merge: 2, intersection: 0.5}\nlanes: {min: 2, max: 3}\ndensity: 20\nevent_probability: {cut_in: 0.2}\nnum_steps: 91\n";
    let p: ProceduralParams = serde_saphyr::from_str(yaml).unwrap();
    assert_eq!(p.lanes.min, 2);
    assert_eq!(p.density.min, 20.0);
    assert_eq!(p.density.max, 20.0);
    assert_eq!(p.event_probability.cut_in, 0.2);
    assert_eq!(
        p.event_probability.hard_brake,
        ProceduralParams::default().event_probability.hard_brake
    );
    p.validate().unwrap();
    assert!(serde_saphyr::from_str::<ProceduralParams>("lanez: 3\n").is_err());
    let bad: ProceduralParams = serde_saphyr::from_str("lanes: {min: 0, max: 3}\n").unwrap();
    assert!(bad.validate().unwrap_err().to_string().contains("lanes"));
}

mod props {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
        #[test]
        fn any_valid_params_generate_valid_scenes(
            w in proptest::collection::vec(0.0..3.0f64, 4),
            lanes in (1i64..=6, 0i64..=3),
            density in (0.0..120.0f64, 0.0..60.0f64),
            limit in (3.0..45.0f64, 0.0..10.0f64),
            street in (3.0..45.0f64, 0.0..10.0f64),
            trucks in 0.0..1.0f64,
            events in (0.0..0.25f64, 0.0..0.25f64, 0.0..0.25f64, 0.0..0.25f64),
            steps in (3i64..200, 0i64..200, 0i64..120),
            seed in any::<u64>(), index in any::<u64>(),
        ) {
            prop_assume!(w.iter().sum::<f64>() > 0.0);
            let p = ProceduralParams {
                families: FamilyWeights { straight: w[0], curved: w[1], merge: w[2], intersection: w[3] },
                lanes: harness_scenarios::Range::new(lanes.0, (lanes.0 + lanes.1).min(6)),
                density: harness_scenarios::Range::new(density.0, (density.0 + density.1).min(120.0)),
                freeway_speed_limit: harness_scenarios::Range::new(limit.0, (limit.0 + limit.1).min(45.0)),
                street_speed_limit: harness_scenarios::Range::new(street.0, (street.0 + street.1).min(45.0)),
                truck_fraction: trucks,
                event_probability: harness_scenarios::EventProbabilities { hard_brake: events.0, cut_in: events.1, stalled: events.2, blocked_lane: events.3 },
                blocked_lane: Default::default(),
                num_steps: steps.0,
                // At least one closed-loop step: current_index < num_steps - 1.
                current_index: steps.1 % (steps.0 - 1),
                burn_in_steps: steps.2,
            };
            prop_assert!(p.validate().is_ok());
            let s = generate_scene(&p, seed, index);
            prop_assert!(s.validate().is_ok(), "{:?}", s.validate());
            prop_assert_eq!(s.num_steps() as i64, p.num_steps);
            prop_assert_eq!(s.current_index as i64, p.current_index);
        }
    }
}
