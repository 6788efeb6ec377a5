//! The WOMD tf.Example reader on records harness writes from real scenes
//! (../shared/data/womd-json, skipped with a notice when absent) and from
//! procedural ones: each scene written and read back is the same scene up
//! to what the format rounds and does not store (`womd_tf_example::
//! as_stored`: f32 everywhere, the lane graph inferred again, no speed
//! limits), with the route the reader recomputes and its own tag; a
//! multi-scene file streams back in order (the read throughput is
//! printed), each record reads again by its offset, and the `log_replay`
//! source serves it under `format: womd_tf_example`; the file's `dir`
//! decides the offroad sign; damage is a typed error naming the file and
//! the record's byte offset (the Scenario reader's framing), bad features
//! are errors naming the feature.

mod common;

use harness_core::Scene;
use harness_scenarios::readers::route::{ROUTE_EXTENSION_M, ego_route};
use harness_scenarios::readers::tfrecord::{self, FrameProblem};
use harness_scenarios::readers::womd_tf_example::{
    self, Example, FORMAT_TAG, Kind, as_stored, example_to_recording, parse_bytes, read_record_at, scene_to_example,
    write_file,
};
use harness_scenarios::readers::womd_tfrecord::RecordProblem;
use harness_scenarios::readers::{ReadError, Recording, womd_json};
use harness_scenarios::{SourceContext, build_source};
use prost::Message;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn real_scenes() -> Option<Vec<Scene>> {
    let dir = common::shared_data("womd-json", "WOMD tf.Example round-trip")?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    Some(
        files
            .iter()
            .map(|p| {
                let rec = womd_json::read_file(p).unwrap_or_else(|e| panic!("{e}"));
                let ego = rec.sdc.unwrap_or_else(|| {
                    (0..rec.objects.len())
                        .find(|&i| rec.log.is_valid(i, rec.current_index))
                        .unwrap()
                });
                let name = p.file_stem().unwrap().to_string_lossy().into_owned();
                rec.into_scene(ego, format!("womd-json/{name}"), name).unwrap()
            })
            .collect(),
    )
}

fn procedural_scenes(count: u64) -> Vec<Scene> {
    let ctx = SourceContext {
        seed: 11,
        suite_dir: PathBuf::from("."),
        data_root: None,
    };
    let source = build_source("procedural", Some(count), &serde_json::Value::Null, &ctx).unwrap();
    (0..source.len()).map(|i| source.scene(i).unwrap()).collect()
}

/// What reading `written` back must give: the stored form, the route
/// `into_scene` computes, the reader's tag.
fn expected_after_round_trip(written: &Scene) -> Scene {
    let mut expected = as_stored(written);
    expected.route = ego_route(
        &expected.log,
        expected.sdc,
        expected.current_index,
        &expected.map,
        ROUTE_EXTENSION_M,
    );
    let log = &expected.log;
    let zero = (0..expected.objects.len())
        .filter(|&i| {
            let o = &expected.objects[i];
            (o.length == 0.0 || o.width == 0.0) && (0..log.num_steps).any(|t| log.is_valid(i, t))
        })
        .count();
    expected.tags = vec![FORMAT_TAG.to_string()];
    if zero > 0 {
        expected.tags.push(format!("imputed-sizes-display-only:{zero}"));
    }
    expected
}

fn scene_of(rec: &Recording, written: &Scene) -> Scene {
    assert_eq!(rec.name, written.id, "scenario/id is the scene id");
    assert_eq!(rec.sdc, Some(written.sdc));
    rec.into_scene(written.sdc, written.id.clone(), written.source.clone())
        .unwrap()
}

fn assert_round_trip(written: &Scene, read: &Scene) {
    let expected = expected_after_round_trip(written);
    assert_eq!(read.objects, expected.objects, "{}: objects", written.id);
    assert_eq!(read.log, expected.log, "{}: log", written.id);
    assert_eq!(read.map.len(), expected.map.len(), "{}: map size", written.id);
    for (a, b) in read.map.iter().zip(&expected.map) {
        assert_eq!(a, b, "{}: map polyline {}", written.id, b.id);
    }
    assert_eq!(read.traffic_lights, expected.traffic_lights, "{}: lights", written.id);
    assert_eq!(read.route, expected.route, "{}: route", written.id);
    assert_eq!(read, &expected, "{}", written.id);
}

fn encode(scene: &Scene) -> Vec<u8> {
    let mut out = Vec::new();
    womd_tf_example::write_scenes(&mut out, [scene], "memory").unwrap();
    out
}

#[test]
fn procedural_scenes_round_trip_through_tf_example() {
    let scenes = procedural_scenes(24);
    assert!(scenes.iter().any(|s| !s.traffic_lights.is_empty()));
    for scene in &scenes {
        let recs = parse_bytes(&encode(scene), Path::new("memory.tfrecord")).unwrap();
        assert_eq!(recs.len(), 1);
        let read = scene_of(&recs[0], scene);
        assert_round_trip(scene, &read);
        // "Up to rounding": f32 positions stay within a few mm of the scene.
        let worst = (0..scene.log.valid.len())
            .filter(|&k| scene.log.valid[k])
            .map(|k| {
                (read.log.x[k] - scene.log.x[k])
                    .abs()
                    .max((read.log.y[k] - scene.log.y[k]).abs())
            })
            .fold(0.0, f64::max);
        assert!(worst < 1e-3, "{}: {worst}", scene.id);
        // The graph re-inferred from the geometry keeps the generator's exits.
        for (a, b) in read.map.iter().zip(&scene.map) {
            for exit in &b.exit_lanes {
                assert!(
                    a.exit_lanes.contains(exit),
                    "{}: lane {} lost exit {exit}",
                    scene.id,
                    b.id
                );
            }
        }
    }
}

#[test]
fn real_scenes_round_trip_and_zero_sizes_stay_zero() {
    let Some(scenes) = real_scenes() else { return };
    let mut zero = 0;
    for scene in &scenes {
        let bytes = encode(scene);
        let recs = parse_bytes(&bytes, Path::new("memory.tfrecord")).unwrap();
        let read = scene_of(&recs[0], scene);
        assert_round_trip(scene, &read);
        zero += read.objects.iter().filter(|o| o.length == 0.0).count();
        let points: usize = scene.map.iter().map(|p| p.points.len()).sum();
        eprintln!(
            "{}: {} objects, {points} roadgraph points -> {} bytes",
            scene.id,
            scene.objects.len(),
            bytes.len()
        );
    }
    // The Nocturne samples carry zero-size pedestrians; they read as logged.
    assert!(zero > 0);
}

/// The file's directions are kept as stored, never recomputed: edge
/// directions turned by 30 degrees read back turned (and the offroad sign
/// is computed from `MapPolyline::dirs`, see harness-core's roadgraph tests).
#[test]
fn the_files_dir_is_used_not_recomputed() {
    let scene = procedural_scenes(1).remove(0);
    let mut example = scene_to_example(&scene).unwrap();
    let features = &mut example.features.as_mut().unwrap().feature;
    let types = match &features["roadgraph_samples/type"].kind {
        Some(Kind::Int64List(l)) => l.value.clone(),
        _ => unreachable!(),
    };
    let Some(Kind::FloatList(dir)) = &mut features.get_mut("roadgraph_samples/dir").unwrap().kind else {
        unreachable!()
    };
    let (s, c) = 30f32.to_radians().sin_cos();
    for (k, t) in types.iter().enumerate() {
        if *t == 15 || *t == 16 {
            let (x, y) = (dir.value[3 * k], dir.value[3 * k + 1]);
            dir.value[3 * k] = c * x - s * y;
            dir.value[3 * k + 1] = s * x + c * y;
        }
    }
    let stored: Vec<[f32; 2]> = dir.value.chunks(3).map(|d| [d[0], d[1]]).collect();
    let rec = example_to_recording(&example, "x", true).unwrap();
    let mut edges = 0;
    let mut k = 0;
    for p in &rec.map {
        assert_eq!(p.dirs.len(), p.points.len());
        for d in &p.dirs {
            assert_eq!(*d, [f64::from(stored[k][0]), f64::from(stored[k][1])], "point {k}");
            k += 1;
        }
        if p.kind.is_road_edge() {
            edges += 1;
            assert_ne!(p.dirs, p.derived_dirs(), "polyline {}: recomputed", p.id);
        }
    }
    assert!(edges > 0);
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("womd-tf-example-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A multi-scene file streams back in order, each record reads again by
/// its offset; the throughput of reading (framing, CRCs, protobuf decode,
/// conversion with the map) is printed.
#[test]
fn a_multi_scene_file_streams_back_in_order_with_its_throughput() {
    let mut scenes = real_scenes().unwrap_or_default();
    scenes.extend(procedural_scenes(30));
    let dir = temp_dir("stream");
    let path = dir.join("validation_tfexample.tfrecord-00000-of-00001");
    let size = write_file(&path, &scenes).unwrap();
    assert_eq!(size, std::fs::metadata(&path).unwrap().len());
    let mut best = f64::INFINITY;
    let mut entries = Vec::new();
    for _ in 0..3 {
        let start = Instant::now();
        entries = womd_tf_example::open(&path, true)
            .unwrap()
            .map(|e| e.unwrap_or_else(|e| panic!("{e}")))
            .collect();
        best = best.min(start.elapsed().as_secs_f64());
    }
    assert_eq!(entries.len(), scenes.len());
    let mut offset = 0;
    for (k, (entry, scene)) in entries.iter().zip(&scenes).enumerate() {
        assert_eq!((entry.index, entry.offset), (k as u64, offset));
        offset += tfrecord::framed_len(scene_to_example(scene).unwrap().encoded_len() as u64);
        assert_round_trip(scene, &scene_of(&entry.recording, scene));
    }
    for (entry, scene) in entries.iter().zip(&scenes).rev() {
        let rec = read_record_at(&path, entry.offset, entry.index, true).unwrap();
        assert_eq!(rec, entry.recording, "{}", scene.id);
    }
    eprintln!(
        "tf.Example: {} scenes, {size} bytes ({:.0} KB/scene, padded to WOMD's shapes); read in {best:.3} s: \
         {:.0} scenes/s, {:.0} MB/s",
        scenes.len(),
        size as f64 / scenes.len() as f64 / 1e3,
        scenes.len() as f64 / best,
        size as f64 / best / 1e6
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn log_replay_reads_womd_tf_example_from_the_womd_layout() {
    let scenes = procedural_scenes(6);
    let root = temp_dir("layout");
    let dir = root.join("tf_example").join("validation");
    std::fs::create_dir_all(&dir).unwrap();
    write_file(&dir.join("validation_tfexample.tfrecord-00000-of-00002"), &scenes[..3]).unwrap();
    write_file(&dir.join("validation_tfexample.tfrecord-00001-of-00002"), &scenes[3..]).unwrap();
    // --data-root at WOMD's `uncompressed/` folder finds tf_example/.
    let ctx = SourceContext {
        seed: 1,
        suite_dir: PathBuf::from("."),
        data_root: Some(root.clone()),
    };
    let params = serde_json::json!({"format": "womd_tf_example", "files": ["validation"]});
    let source = build_source("log_replay", None, &params, &ctx).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(source.len(), 6);
    for (k, written) in scenes.iter().enumerate() {
        let scene = source.scene(k as u64).unwrap();
        assert_eq!(
            scene.id,
            format!("womd-tf-example/{}/ego{}", written.id, written.objects[written.sdc].id)
        );
        assert_eq!(
            scene.source,
            format!(
                "validation/validation_tfexample.tfrecord-0000{}-of-00002#{}",
                k / 3,
                k % 3
            )
        );
        let mut expected = expected_after_round_trip(written);
        (expected.id, expected.source) = (scene.id.clone(), scene.source.clone());
        assert_eq!(scene, expected);
    }
    // A damaged file is a data error naming the file, the record and its offset.
    let damaged = dir.join("validation_tfexample.tfrecord-00001-of-00002");
    let mut bytes = std::fs::read(&damaged).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&damaged, bytes).unwrap();
    let e = build_source("log_replay", None, &params, &ctx)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("validation_tfexample.tfrecord-00001-of-00002")
            && e.contains("data CRC mismatch")
            && e.contains("at byte"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

fn read_error(bytes: &[u8]) -> (RecordProblem, u64, String) {
    match parse_bytes(bytes, Path::new("damaged.tfrecord")) {
        Err(ReadError::Record { problem, offset, .. }) => {
            let text = format!("{problem}");
            (problem, offset, text)
        }
        Err(other) => panic!("not a record error: {other}"),
        Ok(_) => panic!("damaged input read"),
    }
}

#[test]
fn damaged_records_are_typed_errors_at_their_offset() {
    let scenes = procedural_scenes(2);
    let mut good = Vec::new();
    womd_tf_example::write_scenes(&mut good, &scenes, "memory").unwrap();
    let second = tfrecord::framed_len(scene_to_example(&scenes[0]).unwrap().encoded_len() as u64);
    let mut bytes = good.clone();
    bytes[second as usize + 100] ^= 0x55;
    let (p, offset, text) = read_error(&bytes);
    assert!(
        matches!(p, RecordProblem::Frame(FrameProblem::DataCrc { .. })) && offset == second,
        "{text}"
    );
    let (p, offset, text) = read_error(&good[..second as usize + 30]);
    assert!(
        matches!(p, RecordProblem::Frame(FrameProblem::Truncated { .. })) && offset == second,
        "{text}"
    );

    // Not a protobuf: a decode error; a protobuf that is no WOMD example:
    // an error naming the missing feature.
    let mut bytes = good.clone();
    tfrecord::write_record(&mut bytes, &[0x0f, 0x01]).unwrap();
    let (p, offset, text) = read_error(&bytes);
    assert!(
        matches!(p, RecordProblem::DecodeExample(_)) && offset == good.len() as u64,
        "{text}"
    );
    assert!(text.contains("not a tf.Example"), "{text}");
    let mut bytes = Vec::new();
    tfrecord::write_record(&mut bytes, &Example::default().encode_to_vec()).unwrap();
    let (p, _, text) = read_error(&bytes);
    assert!(
        matches!(p, RecordProblem::InvalidExample(_)) && text.contains("missing feature `state/id`"),
        "{text}"
    );

    // Shapes that disagree name the feature.
    let mut example = scene_to_example(&scenes[0]).unwrap();
    let f = &mut example.features.as_mut().unwrap().feature;
    if let Some(Kind::FloatList(l)) = &mut f.get_mut("state/future/y").unwrap().kind {
        l.value.pop();
    }
    let e = example_to_recording(&example, "x", true).unwrap_err().to_string();
    assert!(e.contains("`state/future/y`"), "{e}");
    // Two SDCs, a fractional id.
    let mut example = scene_to_example(&scenes[0]).unwrap();
    let f = &mut example.features.as_mut().unwrap().feature;
    if let Some(Kind::Int64List(l)) = &mut f.get_mut("state/is_sdc").unwrap().kind {
        l.value[0] = 1;
        l.value[1] = 1;
    }
    assert!(
        example_to_recording(&example, "x", true)
            .unwrap_err()
            .to_string()
            .contains("is_sdc")
    );
    let mut example = scene_to_example(&scenes[0]).unwrap();
    let f = &mut example.features.as_mut().unwrap().feature;
    if let Some(Kind::FloatList(l)) = &mut f.get_mut("state/id").unwrap().kind {
        l.value[0] = 1.5;
    }
    assert!(
        example_to_recording(&example, "x", true)
            .unwrap_err()
            .to_string()
            .contains("not an integer id")
    );
}

#[test]
fn unrepresentable_scenes_are_write_errors() {
    let mut scene = procedural_scenes(1).remove(0);
    scene.objects[0].id = 1 << 25;
    let e = scene_to_example(&scene).unwrap_err().to_string();
    assert!(e.contains("holds it exactly"), "{e}");
    let mut scene = procedural_scenes(1).remove(0);
    while scene.objects.len() <= womd_tf_example::OBJECT_SLOTS {
        let mut o = scene.objects[0].clone();
        o.id += 10_000 + scene.objects.len() as i64;
        scene.objects.push(o);
    }
    let mut log = harness_core::Trajectories::new(scene.objects.len(), scene.log.num_steps);
    for i in 0..scene.log.num_objects {
        for t in 0..scene.log.num_steps {
            if scene.log.is_valid(i, t) {
                log.set(i, t, scene.log.state(i, t));
            }
        }
    }
    scene.log = log;
    let e = scene_to_example(&scene).unwrap_err().to_string();
    assert!(e.contains("holds 128"), "{e}");
}

/// Reliability item 18: a `scenario/id` of the wrong type (an int64 list
/// here) was silently ignored and the fallback name used; it is now an
/// error naming the feature. Absent, it still falls back.
#[test]
fn a_scenario_id_of_the_wrong_type_is_an_error_naming_it() {
    let scene = procedural_scenes(1).remove(0);
    let mut example = scene_to_example(&scene).unwrap();
    let features = &mut example.features.as_mut().unwrap().feature;
    let mut wrong = features["state/type"].clone();
    wrong.kind = Some(Kind::Int64List(womd_tf_example::Int64List { value: vec![7] }));
    features.insert("scenario/id".into(), wrong);
    let e = example_to_recording(&example, "fallback", false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("`scenario/id`") && e.contains("bytes list"), "{e}");
    example.features.as_mut().unwrap().feature.remove("scenario/id");
    assert_eq!(
        example_to_recording(&example, "fallback", false).unwrap().name,
        "fallback"
    );
}
