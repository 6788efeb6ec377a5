//! The WOMD TFRecord reader on records harness writes from real scenes
//! (../shared/data/womd-json, skipped with a notice when absent) and from
//! procedural ones: each scene written and read back is the same scene up
//! to what the format rounds (`womd_tfrecord::as_stored`: f32 headings,
//! velocities and sizes, speed limits through mph), with the route the
//! reader recomputes and its own tag; a multi-scene file streams back in
//! order and each record reads again by its offset; every kind of damage
//! is a typed error naming the file and the record's byte offset; the
//! `log_replay` source serves each scene of a TFRecord file as a scene.

mod common;

use harness_core::Scene;
use harness_scenarios::readers::route::{ROUTE_EXTENSION_M, ego_route};
use harness_scenarios::readers::tfrecord::{self, FrameProblem, RecordPart};
use harness_scenarios::readers::womd_proto::Scenario;
use harness_scenarios::readers::womd_tfrecord::{
    self, FORMAT_TAG, RecordProblem, ScenarioReader, as_stored, encode_scene, parse_bytes, read_record_at,
    scene_to_scenario, write_file,
};
use harness_scenarios::readers::{ReadError, Recording, womd_json};
use harness_scenarios::{SourceContext, build_source};
use prost::Message;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn json_files() -> Option<Vec<PathBuf>> {
    let dir = common::shared_data("womd-json", "WOMD TFRecord round-trip")?;
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    v.sort();
    Some(v)
}

/// The ego the JSON tests use: the SDC, or the first object valid at the
/// current index (older Nocturne files name no SDC).
fn default_ego(rec: &Recording) -> usize {
    rec.sdc.unwrap_or_else(|| {
        (0..rec.objects.len())
            .find(|&i| rec.log.is_valid(i, rec.current_index))
            .unwrap()
    })
}

/// Every real scene as `Recording::into_scene` makes it.
fn real_scenes() -> Option<Vec<Scene>> {
    Some(
        json_files()?
            .iter()
            .map(|p| {
                let rec = womd_json::read_file(p).unwrap_or_else(|e| panic!("{e}"));
                let name = p.file_stem().unwrap().to_string_lossy().into_owned();
                rec.into_scene(default_ego(&rec), format!("womd-json/{name}"), name)
                    .unwrap()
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

/// What reading `written` back must give: the stored rounding, the route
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
    expected.tags = vec![FORMAT_TAG.to_string()];
    // Zero-size objects keep their size and are counted in a tag.
    let log = &expected.log;
    let zero = (0..expected.objects.len())
        .filter(|&i| {
            let o = &expected.objects[i];
            (o.length == 0.0 || o.width == 0.0) && (0..log.num_steps).any(|t| log.is_valid(i, t))
        })
        .count();
    if zero > 0 {
        expected.tags.push(format!("imputed-sizes-display-only:{zero}"));
    }
    expected
}

/// `rec` (read back from `written`) as a scene with `written`'s id and source.
fn scene_of(rec: &Recording, written: &Scene) -> Scene {
    assert_eq!(rec.name, written.id, "the scenario id is the scene id");
    assert_eq!(rec.sdc, Some(written.sdc));
    rec.into_scene(written.sdc, written.id.clone(), written.source.clone())
        .unwrap()
}

fn assert_round_trip(written: &Scene, read: &Scene) {
    let expected = expected_after_round_trip(written);
    // Field by field first, for a readable failure.
    assert_eq!(read.objects, expected.objects, "{}: objects", written.id);
    assert_eq!(read.log, expected.log, "{}: log", written.id);
    assert_eq!(read.map, expected.map, "{}: map", written.id);
    assert_eq!(read.traffic_lights, expected.traffic_lights, "{}: lights", written.id);
    assert_eq!(read.route, expected.route, "{}: route", written.id);
    assert_eq!(read, &expected, "{}", written.id);
}

#[test]
fn real_scenes_round_trip_through_tfrecord() {
    let Some(scenes) = real_scenes() else { return };
    assert_eq!(scenes.len(), 6);
    for scene in &scenes {
        let bytes = encode_scene(scene).unwrap();
        let recs = parse_bytes(&bytes, Path::new("memory.tfrecord")).unwrap();
        assert_eq!(recs.len(), 1);
        let read = scene_of(&recs[0], scene);
        assert_round_trip(scene, &read);
        // Positions and the map are doubles in WOMD: bit-exact, not rounded.
        assert_eq!(read.log.x, as_stored(scene).log.x);
        assert_eq!(read.map, scene.map, "{}: no map field is rounded", scene.id);
        // The real scenes' routes do not move under the f32 headings.
        assert_eq!(read.route, scene.route, "{}", scene.id);
        let max_yaw_rounding = (0..scene.log.valid.len())
            .filter(|&k| scene.log.valid[k])
            .map(|k| (read.log.yaw[k] - scene.log.yaw[k]).abs())
            .fold(0.0, f64::max);
        assert!(max_yaw_rounding < 1e-6, "{}: {max_yaw_rounding}", scene.id);
        eprintln!(
            "{}: {} objects, {} map features, {} lights -> {} bytes; max heading rounding {max_yaw_rounding:.2e} rad",
            scene.id,
            scene.objects.len(),
            scene.map.len(),
            scene.traffic_lights.len(),
            bytes.len()
        );
    }
}

#[test]
fn procedural_scenes_round_trip_with_speed_limits_and_lights() {
    let scenes = procedural_scenes(24);
    assert!(scenes.iter().any(|s| !s.traffic_lights.is_empty()));
    assert!(scenes.iter().any(|s| s.map.iter().any(|p| p.speed_limit.is_some())));
    for scene in &scenes {
        let bytes = encode_scene(scene).unwrap();
        let recs = parse_bytes(&bytes, Path::new("memory.tfrecord")).unwrap();
        let read = scene_of(&recs[0], scene);
        assert_round_trip(scene, &read);
    }
}

/// The scenes a multi-scene test file holds: the real ones when present,
/// procedural ones always.
fn file_scenes() -> Vec<Scene> {
    let mut scenes = real_scenes().unwrap_or_default();
    scenes.extend(procedural_scenes(10));
    scenes
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("womd-tfrecord-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_multi_scene_file_streams_back_in_order() {
    let scenes = file_scenes();
    let dir = temp_dir("stream");
    let path = dir.join("scenes.tfrecord");
    let size = write_file(&path, &scenes).unwrap();
    assert_eq!(size, std::fs::metadata(&path).unwrap().len());
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["scenes.tfrecord"], "no temporary file is left");

    let start = Instant::now();
    let entries: Vec<_> = ScenarioReader::open(&path, true)
        .unwrap()
        .map(|e| e.unwrap_or_else(|e| panic!("{e}")))
        .collect();
    let seconds = start.elapsed().as_secs_f64();
    assert_eq!(entries.len(), scenes.len());
    let mut offset = 0;
    for (k, (entry, scene)) in entries.iter().zip(&scenes).enumerate() {
        assert_eq!(entry.index, k as u64);
        assert_eq!(entry.offset, offset);
        offset += tfrecord::framed_len(scene_to_scenario(scene).unwrap().encoded_len() as u64);
        assert_round_trip(scene, &scene_of(&entry.recording, scene));
    }
    assert_eq!(offset, size);
    // Each record again by its offset, last first.
    for (entry, scene) in entries.iter().zip(&scenes).rev() {
        let rec = read_record_at(&path, entry.offset, entry.index, true).unwrap();
        assert_eq!(rec, entry.recording, "{}", scene.id);
    }
    eprintln!(
        "{} scenes, {size} bytes ({:.0} KB/scene); streamed and converted in {:.3} s ({:.0} scenes/s)",
        scenes.len(),
        size as f64 / scenes.len() as f64 / 1e3,
        seconds,
        scenes.len() as f64 / seconds
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A written file of two small procedural scenes and the offset of the second.
fn two_scene_file() -> (Vec<u8>, u64) {
    let scenes = procedural_scenes(2);
    let mut bytes = Vec::new();
    womd_tfrecord::write_scenes(&mut bytes, &scenes, "memory").unwrap();
    let second = tfrecord::framed_len(scene_to_scenario(&scenes[0]).unwrap().encoded_len() as u64);
    (bytes, second)
}

/// The error of parsing `bytes` as `damaged.tfrecord`, with its problem.
fn record_error(bytes: &[u8]) -> (ReadError, String) {
    let e = parse_bytes(bytes, Path::new("damaged.tfrecord")).expect_err("damaged input reads as an error");
    let text = e.to_string();
    assert!(text.starts_with("damaged.tfrecord: record "), "{text}");
    (e, text)
}

fn problem(e: &ReadError) -> (&RecordProblem, u64) {
    match e {
        ReadError::Record { problem, offset, .. } => (problem, *offset),
        other => panic!("not a record error: {other}"),
    }
}

#[test]
fn corrupt_crcs_are_typed_errors_at_the_record_offset() {
    let (good, second) = two_scene_file();
    let mut bytes = good.clone();
    bytes[second as usize + 10] ^= 0x55; // length CRC of record 1
    let (e, text) = record_error(&bytes);
    let (p, offset) = problem(&e);
    assert!(
        matches!(p, RecordProblem::Frame(FrameProblem::LengthCrc { .. })),
        "{text}"
    );
    assert_eq!(offset, second);
    assert!(text.contains(&format!("record 1 at byte {second}")), "{text}");

    let mut bytes = good.clone();
    bytes[second as usize + 40] ^= 0x55; // data of record 1
    let (e, text) = record_error(&bytes);
    assert!(
        matches!(problem(&e), (RecordProblem::Frame(FrameProblem::DataCrc { .. }), o) if o == second),
        "{text}"
    );

    let mut bytes = good;
    bytes[second as usize - 1] ^= 0x55; // data CRC of record 0
    let (e, text) = record_error(&bytes);
    assert!(
        matches!(problem(&e), (RecordProblem::Frame(FrameProblem::DataCrc { .. }), 0)),
        "{text}"
    );
}

#[test]
fn truncated_files_are_typed_errors_naming_the_part() {
    let (good, second) = two_scene_file();
    let end = good.len() as u64;
    for (cut, part) in [
        (second + 7, RecordPart::Header),
        (second + 12, RecordPart::Data),
        (second + 500, RecordPart::Data),
        (end - 4, RecordPart::Footer),
        (end - 1, RecordPart::Footer),
    ] {
        let (e, text) = record_error(&good[..cut as usize]);
        match problem(&e) {
            (RecordProblem::Frame(FrameProblem::Truncated { part: p, .. }), offset) => {
                assert_eq!((*p, offset), (part, second), "{text}");
            }
            _ => panic!("cut at {cut}: {text}"),
        }
        assert!(text.contains("truncated"), "{text}");
    }
}

#[test]
fn a_record_that_is_not_a_scenario_is_a_decode_error() {
    let (mut bytes, second) = two_scene_file();
    // Field 1 with wire type 7 (there is none): no protobuf at all.
    tfrecord::write_record(&mut bytes, &[0x0f, 0x01, 0x02]).unwrap();
    let third = bytes.len() as u64 - tfrecord::framed_len(3);
    let (e, text) = record_error(&bytes);
    assert!(
        matches!(problem(&e), (RecordProblem::Decode(_), o) if o == third),
        "{text}"
    );
    assert!(text.contains("not a WOMD Scenario"), "{text}");
    assert!(third > second);

    // A valid protobuf but an empty Scenario: decodes, then is invalid.
    let mut bytes = Vec::new();
    tfrecord::write_record(&mut bytes, &Scenario::default().encode_to_vec()).unwrap();
    let (e, text) = record_error(&bytes);
    assert!(matches!(problem(&e), (RecordProblem::InvalidScenario(_), 0)), "{text}");

    // The stream goes on past a record that does not decode (its framing
    // is sound): the next scene still reads.
    let (good, _) = two_scene_file();
    let mut bytes = Vec::new();
    tfrecord::write_record(&mut bytes, &[0x0f]).unwrap();
    bytes.extend(&good);
    let items: Vec<_> = ScenarioReader::new(bytes.as_slice(), Path::new("m.tfrecord"), true).collect();
    assert_eq!(items.len(), 3);
    assert!(items[0].is_err() && items[1].is_ok() && items[2].is_ok());
}

#[test]
fn absurd_lengths_are_errors_without_huge_allocations() {
    let (good, second) = two_scene_file();
    for length in [u64::MAX, 1 << 40, tfrecord::MAX_RECORD_BYTES + 1, 700 << 20] {
        let mut bytes = good[..second as usize].to_vec();
        let header = length.to_le_bytes();
        bytes.extend(header);
        bytes.extend(tfrecord::masked_crc32c(&header).to_le_bytes());
        bytes.extend([0u8; 64]);
        let (e, text) = record_error(&bytes);
        let (p, offset) = problem(&e);
        assert_eq!(offset, second, "{text}");
        if length > tfrecord::MAX_RECORD_BYTES {
            assert!(
                matches!(p, RecordProblem::Frame(FrameProblem::TooLong { .. })),
                "{text}"
            );
        } else {
            assert!(
                matches!(
                    p,
                    RecordProblem::Frame(FrameProblem::Truncated {
                        part: RecordPart::Data,
                        ..
                    })
                ),
                "{text}"
            );
        }
    }
}

#[test]
fn missing_files_and_bad_offsets_are_errors() {
    let e = ScenarioReader::open(Path::new("/nonexistent/x.tfrecord"), true)
        .err()
        .unwrap();
    assert!(matches!(e, ReadError::Io { .. }), "{e}");
    let dir = temp_dir("offsets");
    let path = dir.join("two.tfrecord");
    write_file(&path, &procedural_scenes(2)).unwrap();
    let size = std::fs::metadata(&path).unwrap().len();
    for offset in [5, size, size + 100] {
        let e = read_record_at(&path, offset, 1, true).unwrap_err();
        assert!(matches!(e, ReadError::Record { offset: o, .. } if o == offset), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Whether the scene's ego is valid at every step from the current one on
/// until its last valid step.
fn unbroken_future(scene: &Scene) -> bool {
    let valid: Vec<bool> = (scene.current_index..scene.num_steps())
        .map(|t| scene.log.is_valid(scene.sdc, t))
        .collect();
    let run = valid.iter().take_while(|&&v| v).count();
    run == valid.iter().filter(|&&v| v).count()
}

#[test]
fn log_replay_serves_every_scene_of_tfrecord_files() {
    let scenes = file_scenes();
    let dir = temp_dir("log-replay");
    let (a, b) = scenes.split_at(scenes.len() / 2);
    write_file(&dir.join("validation.tfrecord-00000-of-00002"), a).unwrap();
    write_file(&dir.join("validation.tfrecord-00001-of-00002"), b).unwrap();
    std::fs::write(dir.join("notes.json"), "{}").unwrap(); // another format: ignored
    let ctx = SourceContext {
        seed: 1,
        suite_dir: dir.clone(),
        data_root: None,
    };
    let params = serde_json::json!({"format": "womd_tfrecord", "data_root": "."});
    let source = build_source("log_replay", None, &params, &ctx).unwrap_or_else(|e| panic!("{e}"));
    // `ego: sdc` (the default) with `min_length: 1` keeps the scenes whose
    // ego is logged without a hole from the current step on.
    let served: Vec<usize> = (0..scenes.len()).filter(|&i| unbroken_future(&scenes[i])).collect();
    assert!(served.len() + 1 >= scenes.len(), "{} of {}", served.len(), scenes.len());
    assert_eq!(source.len(), served.len() as u64);
    for (k, &i) in served.iter().enumerate() {
        let written = &scenes[i];
        let scene = source.scene(k as u64).unwrap();
        let file = if i < a.len() { 0 } else { 1 };
        let record = if i < a.len() { i } else { i - a.len() };
        assert_eq!(
            scene.id,
            format!("womd-tfrecord/{}/ego{}", written.id, written.objects[written.sdc].id)
        );
        assert_eq!(
            scene.source,
            format!("validation.tfrecord-0000{file}-of-00002#{record}")
        );
        let mut expected = expected_after_round_trip(written);
        (expected.id, expected.source) = (scene.id.clone(), scene.source.clone());
        assert_eq!(scene, expected);
    }
    // `limit` stops the listing inside a file.
    let params = serde_json::json!({"format": "womd_tfrecord", "data_root": ".", "limit": 2});
    let source = build_source("log_replay", None, &params, &ctx).unwrap();
    assert_eq!(source.len(), 2);
    // A damaged file is a data error naming the file and the record.
    let mut bytes = std::fs::read(dir.join("validation.tfrecord-00001-of-00002")).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(dir.join("validation.tfrecord-00001-of-00002"), bytes).unwrap();
    let params = serde_json::json!({"format": "womd_tfrecord", "data_root": "."});
    let e = build_source("log_replay", None, &params, &ctx)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("validation.tfrecord-00001-of-00002") && e.contains("data CRC mismatch") && e.contains("at byte"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unrepresentable_scenes_are_write_errors() {
    let mut scene = procedural_scenes(1).remove(0);
    scene.objects[0].id = i64::from(i32::MAX) + 1;
    let e = encode_scene(&scene).unwrap_err();
    assert!(e.to_string().contains("int32"), "{e}");
    let mut scene = procedural_scenes(1).remove(0);
    scene.map.push(harness_core::MapPolyline::new(
        99_999,
        harness_core::MapFeatureKind::Unknown,
        vec![[0.0, 0.0], [1.0, 0.0]],
    ));
    let e = encode_scene(&scene).unwrap_err();
    assert!(e.to_string().contains("unknown kind"), "{e}");
}
