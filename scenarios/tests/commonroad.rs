//! The CommonRoad XML reader on the NGSIM scenarios in
//! ../shared/data/commonroad (skipped with a notice when absent): every
//! trajectory file reads and validates, set-based `_S-` files are reported
//! as unsupported, moving vehicles are on the road by the offroad sign
//! convention (the derived road edges keep the road on their left), the
//! ego-candidate counts are printed, and mutated files give errors, never
//! panics.

mod common;

use harness_core::ObjectType;
use harness_core::roadgraph::RoadEdgeIndex;
use harness_scenarios::readers::commonroad::{self, NGSIM_CURRENT_INDEX, parse_str};
use harness_scenarios::readers::{ReadError, Recording};
use proptest::prelude::*;
use std::path::PathBuf;

fn data_dir() -> Option<PathBuf> {
    common::shared_data("commonroad", "CommonRoad")
}

fn files(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for sub in ["ngsim", "commonroad-io"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|e| e == "xml") {
                v.push(p);
            }
        }
    }
    v.sort();
    v
}

/// Share of moving (> 2 m/s) vehicle centre-steps with negative signed distance.
fn moving_on_road(rec: &Recording) -> (u32, u32) {
    let idx = RoadEdgeIndex::new(&rec.map);
    let (mut on, mut off) = (0, 0);
    for i in (0..rec.objects.len()).filter(|&i| rec.objects[i].kind == ObjectType::Vehicle) {
        for t in 0..rec.num_steps() {
            let k = rec.log.idx(i, t);
            if rec.log.valid[k] && rec.log.vx[k].hypot(rec.log.vy[k]) > 2.0 {
                match idx.signed_distance([rec.log.x[k], rec.log.y[k]]) {
                    Some(d) if d < 0.0 => on += 1,
                    Some(_) => off += 1,
                    None => {}
                }
            }
        }
    }
    (on, off)
}

#[test]
fn every_ngsim_file_reads_or_is_reported_unsupported() {
    let Some(dir) = data_dir() else { return };
    let all = files(&dir);
    assert_eq!(all.len(), 134);
    let (mut scenes, mut set_based, mut candidates, mut candidates_5s, mut vehicles) = (0, 0, 0, 0, 0);
    let (mut on, mut off) = (0u32, 0u32);
    let mut worst_file = (1.0f64, String::new());
    let mut with_speed_limits = 0u32;
    for path in &all {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        match commonroad::read_file(path, true) {
            Err(ReadError::Unsupported { message, .. }) => {
                assert!(name.contains("_S-"), "{name}: {message}");
                set_based += 1;
            }
            Err(e) => panic!("{e}"),
            Ok(rec) => {
                assert!(!name.contains("_S-"), "{name}");
                assert_eq!(rec.current_index, NGSIM_CURRENT_INDEX, "{name}");
                assert!(rec.map.iter().any(|p| p.kind.is_road_edge()), "{name}: no road edges");
                with_speed_limits += rec.map.iter().any(|p| p.kind.is_lane() && p.speed_limit.is_some()) as u32;
                scenes += 1;
                vehicles += rec.objects.len();
                let egos: Vec<usize> = (0..rec.objects.len())
                    .filter(|&i| rec.log.is_valid(i, rec.current_index))
                    .collect();
                candidates += egos.len();
                candidates_5s += egos.iter().filter(|&&i| rec.valid_run_from_current(i) >= 50).count();
                let ego = egos[0];
                let short = rec.valid_run_from_current(ego) < 2;
                match rec.into_scene(ego, format!("commonroad/{name}"), name.clone()) {
                    Ok(scene) => {
                        assert!(!short, "{name}");
                        scene.validate().unwrap();
                    }
                    // An ego logged at the current step only has no closed
                    // loop (its scene ends there; log_replay serves none).
                    Err(harness_scenarios::readers::IntoSceneError::Invalid(
                        harness_core::SceneError::NoClosedLoopSteps { .. },
                    )) => {
                        assert!(short, "{name}")
                    }
                    Err(e) => panic!("{name}: {e}"),
                }
                let (o, f) = moving_on_road(&rec);
                on += o;
                off += f;
                let share = o as f64 / (o + f).max(1) as f64;
                if share < worst_file.0 {
                    worst_file = (share, name.clone());
                }
            }
        }
    }
    let share = on as f64 / (on + off) as f64;
    eprintln!(
        "CommonRoad: {scenes} scenes read, {set_based} set-based files rejected, {vehicles} recorded vehicles, \
         {candidates} ego candidates valid at step {NGSIM_CURRENT_INDEX} ({candidates_5s} with >= 5 s of log); \
         {with_speed_limits} files with speed limits; moving vehicle steps on the road {:.1}% (worst file {:.1}%: {})",
        100.0 * share,
        100.0 * worst_file.0,
        worst_file.1
    );
    assert_eq!(set_based, 8);
    assert_eq!(scenes, 126);
    assert!(
        share > 0.95,
        "only {:.1}% of moving vehicle steps on the road",
        100.0 * share
    );
}

#[test]
fn lights_and_lane_graph_come_through() {
    let Some(dir) = data_dir() else { return };
    let rec = commonroad::read_file(&dir.join("ngsim/USA_Lanker-1_10_T-1.xml"), true).unwrap();
    assert!(!rec.traffic_lights.is_empty());
    assert!(rec.traffic_lights.iter().all(|l| l.states.len() == rec.num_steps()));
    let lane = rec.map.iter().find(|p| p.id == 3419).unwrap();
    assert_eq!(lane.exit_lanes, vec![3432]);
    assert_eq!(lane.right_neighbors, vec![3422]);
    assert!(
        lane.left_neighbors.is_empty(),
        "the left neighbour drives the other way"
    );
    // Lane centre = mean of the bounds.
    assert!((lane.points[0][0] - 0.5 * (30.6183386 + 27.9870954)).abs() < 1e-9);
}

fn sample_text() -> Option<String> {
    let dir = data_dir()?;
    let p = files(&dir)
        .into_iter()
        .min_by_key(|p| std::fs::metadata(p).unwrap().len())?;
    Some(std::fs::read_to_string(p).unwrap())
}

#[test]
fn malformed_xml_is_an_error() {
    let e = parse_str("<commonRoad><lanelet>", "x", "bad.xml", true).unwrap_err();
    assert!(
        matches!(e, ReadError::Xml { .. }) && e.to_string().starts_with("bad.xml"),
        "{e}"
    );
    let e = parse_str("<commonRoad timeStepSize=\"0.1\"/>", "x", "empty.xml", true).unwrap_err();
    assert!(e.to_string().contains("no recorded dynamic obstacle"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Truncated, byte-flipped and element-deleted files never panic.
    #[test]
    fn mutated_xml_never_panics(cut in 0.0..1.0f64, flips in proptest::collection::vec((0.0..1.0f64, any::<u8>()), 0..8),
                                delete in proptest::option::of(0usize..8)) {
        let Some(text) = sample_text() else { return Ok(()) };
        let mut text = text;
        if let Some(k) = delete {
            let tags = ["<x>", "<time>", "<orientation>", "<rectangle>", "<leftBound>", "<exact>", "<point>", "<initialState>"];
            let close = tags[k].replace('<', "</");
            if let (Some(a), Some(b)) = (text.find(tags[k]), text.find(&close)) && a < b {
                text.replace_range(a..b + close.len(), "");
            }
        }
        let mut bytes = text.into_bytes();
        for (at, b) in flips {
            let i = ((bytes.len() - 1) as f64 * at) as usize;
            bytes[i] = b;
        }
        bytes.truncate(((bytes.len() as f64) * (0.6 + 0.4 * cut)) as usize + 1);
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(rec) = parse_str(&text, "m", "mutated.xml", true) {
            for ego in 0..rec.objects.len().min(4) {
                let _ = rec.into_scene(ego, "m".into(), "m".into());
            }
        }
    }
}

/// NGSIM location of a scene id or file name (US101, Lankershim, Peachtree).
fn location(name: &str) -> &'static str {
    if name.contains("Lanker") {
        "Lankershim"
    } else if name.contains("Peach") {
        "Peachtree"
    } else if name.contains("US101") {
        "US101"
    } else if name.contains("I80") {
        "I-80"
    } else {
        "other"
    }
}

/// How far the logged ego box (the path the expert tracks) gets off the
/// road over its episode, m (positive: offroad at some step).
fn logged_ego_offroad(scene: &harness_core::Scene) -> f64 {
    let idx = RoadEdgeIndex::new(&scene.map);
    let (e, log) = (scene.sdc, &scene.log);
    let o = &scene.objects[e];
    (scene.current_index..log.num_steps)
        .take_while(|&t| log.is_valid(e, t))
        .filter_map(|t| {
            let k = log.idx(e, t);
            let b = harness_core::geometry::OrientedBox::new(log.x[k], log.y[k], o.length, o.width, log.yaw[k]);
            harness_core::metrics::max_corner_edge_distance(&idx, &b)
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The suite `ngsim` scenes (every moving vehicle with 5 s of log as the
/// ego): the share whose logged box leaves the derived road edges, per
/// location, and how far. Measured with the union-based edges: 11.8% of
/// egos (Lankershim 16.8%, Peachtree 22.1%, US101 8.9%), every excursion
/// under 1.3 m (median 0.36 m: box corners over the outermost lanelet
/// bound); the earlier per-bound probe edges left dangling ends inside the
/// road and gave 69% / 53% / 23% expert offroad with 6 m median excursions.
#[test]
fn logged_egos_stay_on_the_derived_road() {
    let Some(dir) = data_dir() else { return };
    let params = serde_json::json!({
        "format": "commonroad", "data_root": dir, "ego": "every_vehicle", "min_length": 50
    });
    let src = harness_scenarios::build_source("log_replay", None, &params, &Default::default()).unwrap();
    let mut per: std::collections::BTreeMap<&str, (u32, u32)> = Default::default();
    let mut worst: Vec<(f64, String)> = Vec::new();
    for i in 0..src.len() {
        let scene = src.scene(i).unwrap();
        let depth = logged_ego_offroad(&scene);
        let off = depth > 0.0;
        let e = per.entry(location(&scene.id)).or_default();
        e.0 += 1;
        e.1 += off as u32;
        if off {
            worst.push((depth, format!("{i}:{}", scene.id)));
        }
    }
    let (n, off) = per.values().fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    for (loc, (n, o)) in &per {
        eprintln!(
            "logged ego offroad {loc}: {o}/{n} = {:.2}%",
            100.0 * *o as f64 / *n as f64
        );
    }
    eprintln!(
        "logged ego offroad all: {off}/{n} = {:.2}%",
        100.0 * off as f64 / n as f64
    );
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    let q = |f: f64| {
        worst
            .get(((worst.len() as f64 - 1.0) * f) as usize)
            .map_or(0.0, |w| w.0)
    };
    eprintln!(
        "offroad depth quantiles (max, 10%, 25%, 50%, 75%, 90%): {:.2} {:.2} {:.2} {:.2} {:.2} {:.2}",
        q(0.0),
        q(0.1),
        q(0.25),
        q(0.5),
        q(0.75),
        q(0.9)
    );
    for (d, k) in worst.iter().take(5) {
        eprintln!("  offroad {d:.2} m: {k}");
    }
    assert!(
        off as f64 <= 0.15 * n as f64,
        "{off}/{n} logged egos off the derived road"
    );
    assert!(q(0.0) < 2.0, "a logged ego {:.2} m off the derived road", q(0.0));
}

/// A minimal CommonRoad file: one lanelet along x (at `offset` m, with
/// `left_points` points on its left bound) and one car driving it.
fn tiny_xml(offset: f64, left_points: usize, car_x: &str) -> String {
    let bound = |y: f64, n: usize| -> String {
        (0..n)
            .map(|k| {
                format!(
                    "<point><x>{}</x><y>{y}</y></point>",
                    offset + 100.0 * k as f64 / (n.max(2) - 1) as f64
                )
            })
            .collect()
    };
    let state = |t: u32, x: &str| {
        format!(
            "<time><exact>{t}</exact></time><position><point><x>{x}</x><y>{}</y></point></position>\
             <orientation><exact>0</exact></orientation><velocity><exact>10</exact></velocity>",
            offset + 1.75
        )
    };
    let traj: String = (1..30)
        .map(|t| format!("<state>{}</state>", state(t, &format!("{}", offset + 5.0 + t as f64))))
        .collect();
    format!(
        "<?xml version=\"1.0\"?><commonRoad timeStepSize=\"0.1\" commonRoadVersion=\"2020a\">\
         <lanelet id=\"1\"><leftBound>{}</leftBound><rightBound>{}</rightBound><laneletType>urban</laneletType></lanelet>\
         <dynamicObstacle id=\"7\"><type>car</type><shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape>\
         <initialState>{}</initialState><trajectory>{traj}</trajectory></dynamicObstacle></commonRoad>",
        bound(offset + 3.5, left_points),
        bound(offset, 2),
        state(0, car_x)
    )
}

#[test]
fn the_tiny_file_reads() {
    let rec = parse_str(&tiny_xml(0.0, 2, "5"), "tiny", "tiny.xml", true).unwrap();
    assert_eq!(rec.objects.len(), 1);
}

/// A coordinate of 1e20 is reported as out of range, not as "a state
/// without a position point".
#[test]
fn an_implausible_coordinate_is_reported_as_such() {
    let e = parse_str(&tiny_xml(0.0, 2, "1e20"), "tiny", "tiny.xml", false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("1e20") || e.contains("100000000000000000000"), "{e}");
    assert!(e.contains("plausible") && !e.contains("without a position"), "{e}");
}

/// A lanelet bound with one point used to pass `check` (which reads no
/// map) and fail in `run`; the map-less read now checks the lanelets too.
#[test]
fn a_lanelet_with_one_boundary_point_fails_without_the_map_too() {
    for with_map in [false, true] {
        let e = parse_str(&tiny_xml(0.0, 1, "5"), "tiny", "tiny.xml", with_map)
            .unwrap_err()
            .to_string();
        assert!(e.contains("fewer than two points"), "{with_map}: {e}");
    }
    let dir = std::env::temp_dir().join(format!("harness-cr-one-point-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("one.xml"), tiny_xml(0.0, 1, "5")).unwrap();
    let params = serde_json::json!({"format": "commonroad", "data_root": dir, "ego": "every_vehicle"});
    let e = harness_scenarios::build_source("log_replay", None, &params, &Default::default())
        .err()
        .expect("refused at build time")
        .to_string();
    assert!(e.contains("fewer than two points"), "{e}");
}

/// A map 9e6 m across (inside the coordinate limit) blew the edge raster
/// up to 4.8 GB; its extent is now refused with the limit, quickly.
#[test]
fn a_map_wider_than_the_raster_limit_is_refused_fast() {
    let started = std::time::Instant::now();
    let mut text = tiny_xml(0.0, 2, "5");
    // Stretch the left bound's last point to 9e6 m.
    let at = text.find("<x>100</x>").unwrap();
    text.replace_range(at..at + "<x>100</x>".len(), "<x>9000000</x>");
    for with_map in [false, true] {
        let e = parse_str(&text, "wide", "wide.xml", with_map).unwrap_err().to_string();
        assert!(e.contains("100000 m"), "{e}");
    }
    assert!(started.elapsed().as_secs() < 5, "{:?}", started.elapsed());
}

/// When no file has an ego, the message states the whole rule (an unbroken
/// logged future of at least `min_length` steps), not only a step count.
#[test]
fn no_ego_states_the_unbroken_future_rule() {
    let dir = std::env::temp_dir().join(format!("harness-cr-no-ego-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("tiny.xml"), tiny_xml(0.0, 2, "5")).unwrap();
    let params =
        serde_json::json!({"format": "commonroad", "data_root": dir, "ego": "every_vehicle", "min_length": 500});
    let e = harness_scenarios::build_source("log_replay", None, &params, &Default::default())
        .err()
        .expect("no ego")
        .to_string();
    assert!(e.contains("unbroken") && e.contains("min_length: 500"), "{e}");
}
