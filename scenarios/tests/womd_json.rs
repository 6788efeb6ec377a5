//! The GPUDrive/Nocturne JSON reader on the real WOMD samples in
//! ../shared/data/womd-json (skipped with a notice when absent): every file
//! reads and validates, headings agree with the velocity direction, traffic
//! lights and the SDC come through, logged vehicles are on the road by the
//! offroad sign convention, and mutated files give errors, never panics.

mod common;

use harness_core::geometry::wrap_angle;
use harness_core::roadgraph::RoadEdgeIndex;
use harness_core::{MapFeatureKind, ObjectType};
use harness_scenarios::readers::womd_json::{self, parse_str};
use harness_scenarios::readers::{ReadError, Recording};
use proptest::prelude::*;
use std::path::PathBuf;

fn data_dir() -> Option<PathBuf> {
    common::shared_data("womd-json", "WOMD JSON")
}

fn files(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    v.sort();
    v
}

fn read_all() -> Option<Vec<(String, Recording)>> {
    let dir = data_dir()?;
    Some(
        files(&dir)
            .into_iter()
            .map(|p| {
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                let rec = womd_json::read_file(&p).unwrap_or_else(|e| panic!("{e}"));
                (name, rec)
            })
            .collect(),
    )
}

#[test]
fn every_sample_reads_and_validates() {
    let Some(all) = read_all() else { return };
    assert_eq!(all.len(), 6, "SOURCES.md lists six scenes");
    for (name, rec) in &all {
        assert_eq!(rec.num_steps(), 91, "{name}");
        assert_eq!(rec.current_index, 10, "{name}");
        let expect_sdc = !name.starts_with("nocturne");
        assert_eq!(rec.sdc.is_some(), expect_sdc, "{name}");
        let ego = rec
            .sdc
            .unwrap_or_else(|| (0..rec.objects.len()).find(|&i| rec.log.is_valid(i, 10)).unwrap());
        let scene = rec.into_scene(ego, format!("womd-json/{name}"), name.clone()).unwrap();
        scene.validate().unwrap();
        assert!(scene.route.len() >= 2, "{name}");
        // Sentinels never leak into valid steps.
        for k in 0..rec.log.valid.len() {
            if rec.log.valid[k] {
                assert!(rec.log.x[k] != -10000.0 && rec.log.yaw[k].abs() <= std::f64::consts::PI + 1e-9);
            }
        }
        let kinds = |k: MapFeatureKind| rec.map.iter().filter(|p| p.kind == k).count();
        assert!(kinds(MapFeatureKind::RoadEdgeBoundary) > 0, "{name}");
        assert!(rec.map.iter().any(|p| p.kind.is_lane()), "{name}");
        assert!(
            rec.map.iter().any(|p| !p.exit_lanes.is_empty()),
            "{name}: lanes connected"
        );
    }
    let columnar = &all.iter().find(|(n, _)| n.starts_with("nocturne-columnar")).unwrap().1;
    assert_eq!(columnar.traffic_lights.len(), 11);
    assert!(columnar.traffic_lights.iter().all(|l| l.states.len() == 91));
    assert!(columnar.tags.contains(&"schema:nocturne-columnar".to_string()));
    let gpudrive = &all.iter().find(|(n, _)| n.starts_with("gpudrive")).unwrap().1;
    assert_eq!(gpudrive.sdc, Some(24));
    assert_eq!(gpudrive.objects.len(), 25);
}

/// Headings (radians in GPUDrive, unwrapped degrees in Nocturne) agree
/// with the direction of the logged velocity for moving objects.
#[test]
fn headings_match_velocity_direction() {
    let Some(all) = read_all() else { return };
    for (name, rec) in &all {
        let log = &rec.log;
        let mut errors = Vec::new();
        for i in 0..rec.objects.len() {
            for t in 0..log.num_steps {
                let k = log.idx(i, t);
                if log.valid[k] && log.vx[k].hypot(log.vy[k]) > 3.0 {
                    errors.push(wrap_angle(log.yaw[k] - log.vy[k].atan2(log.vx[k])).abs());
                }
            }
        }
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        assert!(median < 0.1, "{name}: median heading error {median} rad");
    }
}

/// The offroad convention (road on the left of every edge, negative signed
/// distance on the road) holds on the real maps: moving logged vehicles
/// (above 2 m/s) are on the road side. Parked cars are often off the road
/// (parking lots, driveways), so they are only reported.
fn moving_on_road_share(rec: &Recording) -> (f64, f64) {
    let idx = RoadEdgeIndex::new(&rec.map);
    let (mut moving, mut parked) = ([0u32; 2], [0u32; 2]);
    for i in (0..rec.objects.len()).filter(|&i| rec.objects[i].kind == ObjectType::Vehicle) {
        for t in 0..rec.num_steps() {
            if !rec.log.is_valid(i, t) {
                continue;
            }
            let k = rec.log.idx(i, t);
            let d = idx.signed_distance([rec.log.x[k], rec.log.y[k]]).unwrap();
            let bucket = if rec.log.vx[k].hypot(rec.log.vy[k]) > 2.0 {
                &mut moving
            } else {
                &mut parked
            };
            bucket[(d >= 0.0) as usize] += 1;
        }
    }
    let share = |b: [u32; 2]| b[0] as f64 / (b[0] + b[1]).max(1) as f64;
    (share(moving), share(parked))
}

#[test]
fn logged_vehicles_are_on_the_road() {
    let Some(all) = read_all() else { return };
    for (name, rec) in &all {
        let (moving, parked) = moving_on_road_share(rec);
        eprintln!(
            "{name}: moving vehicle steps on the road {:.1}%, slow/parked {:.1}%; tags {:?}",
            100.0 * moving,
            100.0 * parked,
            rec.tags
        );
        assert!(
            moving > 0.95,
            "{name}: only {:.1}% of moving vehicle steps on the road",
            100.0 * moving
        );
        assert!(
            !rec.tags.iter().any(|t| t.starts_with("road-edges-reversed")),
            "{name}: {:?}",
            rec.tags
        );
    }
}

/// The orientation check repairs a map whose edges were all reversed.
#[test]
fn reversed_road_edges_are_detected_and_fixed() {
    let Some(all) = read_all() else { return };
    for (name, rec) in &all {
        let mut broken = rec.clone();
        let mut edges = 0;
        for p in broken.map.iter_mut().filter(|p| p.kind.is_road_edge()) {
            p.points.reverse();
            edges += 1;
        }
        assert!(moving_on_road_share(&broken).0 < 0.5, "{name}");
        let fixed = womd_json::orient_road_edges(&mut broken.map);
        let (moving, _) = moving_on_road_share(&broken);
        eprintln!(
            "{name}: {fixed} of {edges} reversed edges re-oriented; moving on road {:.1}%",
            100.0 * moving
        );
        assert!(moving > 0.9, "{name}: {:.1}%", 100.0 * moving);
    }
}

fn sample_text() -> Option<String> {
    let dir = data_dir()?;
    // The smallest file keeps the fuzz cases fast.
    let p = files(&dir)
        .into_iter()
        .min_by_key(|p| std::fs::metadata(p).unwrap().len())?;
    Some(std::fs::read_to_string(p).unwrap())
}

#[test]
fn errors_name_file_line_and_column() {
    let e = parse_str("{\"objects\": [}", "x", "bad.json").unwrap_err();
    assert!(matches!(e, ReadError::Json { line: 1, .. }), "{e}");
    assert!(e.to_string().starts_with("bad.json:1:"), "{e}");
    let e = parse_str("{\"objects\": [], \"roads\": []}", "x", "empty.json").unwrap_err();
    assert!(e.to_string().contains("no objects"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Truncated, byte-flipped and key-deleted files give errors, not panics.
    #[test]
    fn mutated_json_never_panics(cut in 0.0..1.0f64, flips in proptest::collection::vec((0.0..1.0f64, any::<u8>()), 0..8),
                                 delete in proptest::option::of(0usize..12)) {
        let Some(text) = sample_text() else { return Ok(()) };
        let mut bytes = text.into_bytes();
        if let Some(k) = delete {
            let keys = ["\"valid\"", "\"heading\"", "\"position\"", "\"velocity\"", "\"width\"", "\"length\"",
                        "\"geometry\"", "\"type\"", "\"x\"", "\"roads\"", "\"objects\"", "\"metadata\""];
            let s = String::from_utf8(bytes).unwrap();
            bytes = s.replacen(keys[k], "\"deleted\"", 1).into_bytes();
        }
        for (at, b) in flips {
            let i = ((bytes.len() - 1) as f64 * at) as usize;
            bytes[i] = b;
        }
        bytes.truncate(((bytes.len() as f64) * (0.5 + 0.5 * cut)) as usize + 1);
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(rec) = parse_str(&text, "m", "mutated.json") {
            for ego in 0..rec.objects.len() {
                let _ = rec.into_scene(ego, "m".into(), "m".into());
            }
        }
    }
}

/// The files carry no lane neighbours; the reader infers them (parallel,
/// same-direction lanes 2-5 m apart): every file with multi-lane roads gets
/// some, links are mostly mutual (A left of B <=> B right of A), and no lane
/// is its own neighbour.
#[test]
fn lane_neighbours_are_inferred() {
    let Some(all) = read_all() else { return };
    for (name, rec) in &all {
        let lanes: Vec<_> = rec.map.iter().filter(|p| p.kind.is_lane()).collect();
        let with = lanes
            .iter()
            .filter(|l| !l.left_neighbors.is_empty() || !l.right_neighbors.is_empty())
            .count();
        let by_id: std::collections::BTreeMap<i64, _> = lanes.iter().map(|l| (l.id, *l)).collect();
        let (mut links, mut mutual) = (0, 0);
        for l in &lanes {
            assert!(
                !l.left_neighbors.contains(&l.id) && !l.right_neighbors.contains(&l.id),
                "{name}"
            );
            for n in &l.left_neighbors {
                links += 1;
                mutual += by_id.get(n).is_some_and(|m| m.right_neighbors.contains(&l.id)) as u32;
            }
            for n in &l.right_neighbors {
                links += 1;
                mutual += by_id.get(n).is_some_and(|m| m.left_neighbors.contains(&l.id)) as u32;
            }
        }
        eprintln!(
            "{name}: {with}/{} lanes with a neighbour, {links} links, {mutual} mutual",
            lanes.len()
        );
        assert!(with > 0, "{name}: no lane neighbours inferred");
        assert!(mutual as f64 >= 0.6 * links as f64, "{name}: {mutual}/{links} mutual");
    }
}

/// Two parallel lanes 3.7 m apart and one the other way: neighbours are
/// the same-direction pair only, on the right sides.
#[test]
fn neighbours_of_hand_built_lanes() {
    use harness_core::MapPolyline;
    let line = |y: f64, rev: bool| {
        let mut p: Vec<[f64; 2]> = (0..=20).map(|i| [i as f64 * 2.0, y]).collect();
        if rev {
            p.reverse();
        }
        p
    };
    let mut map = vec![
        MapPolyline::new(1, MapFeatureKind::LaneSurfaceStreet, line(0.0, false)),
        MapPolyline::new(2, MapFeatureKind::LaneSurfaceStreet, line(3.7, false)),
        MapPolyline::new(3, MapFeatureKind::LaneSurfaceStreet, line(7.4, true)),
        MapPolyline::new(4, MapFeatureKind::RoadEdgeBoundary, line(-2.0, false)),
    ];
    assert_eq!(womd_json::infer_lane_neighbors(&mut map), 2);
    assert_eq!(map[0].left_neighbors, vec![2]);
    assert!(map[0].right_neighbors.is_empty());
    assert_eq!(map[1].right_neighbors, vec![1]);
    assert!(map[1].left_neighbors.is_empty(), "lane 3 drives the other way");
    assert!(map[2].left_neighbors.is_empty() && map[2].right_neighbors.is_empty());
}
