//! No-panic fuzzing of the four log parsers (`womd_json`, `commonroad`,
//! `womd_tfrecord`, `womd_tf_example`) on mutated real and written files:
//! proptest draws a
//! short list of byte mutations (bit flips, truncation, insertion of
//! random bytes or of tokens that matter to the format, deletion of a
//! range) and each parser must return `Ok` or `Err` without panicking;
//! whatever parses is also turned into scenes. TFRecord inputs are mutated
//! twice over: as raw file bytes (which the CRCs catch) and inside the
//! record's payload with the framing recomputed, so the mutations reach
//! the protobuf decoder and the conversion; a third kind edits the decoded
//! `Scenario` itself (out-of-range indices, non-finite and negative values,
//! inconsistent lengths, lane graphs that loop) so that every check of the
//! conversion is reached, not only the decoder's. tf.Example records get
//! the same three treatments: payload mutations re-framed, and edits of the
//! decoded features (dropped, shortened, lengthened, retyped, or given
//! special values), so every shape check is reached. The real files come from
//! ../shared/data (skipped with a notice when absent); the TFRecord input
//! is written from the smallest real WOMD scene, or from a procedural
//! scene when the data is absent. Case counts are modest (a few seconds in
//! release); `FUZZ_CASES=N` runs N cases per property for a longer search.

mod common;

use harness_scenarios::readers::tfrecord;
use harness_scenarios::readers::womd_proto::{FeatureData, MapPoint, Scenario};
use harness_scenarios::readers::womd_tf_example::{self, Example, Kind};
use harness_scenarios::readers::womd_tfrecord::{self, ScenarioReader};
use harness_scenarios::readers::{Recording, commonroad, womd_json};
use harness_scenarios::{SourceContext, build_source};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// One byte-level change; positions are fractions of the input length so
/// one strategy fits inputs of any size.
#[derive(Clone, Debug)]
enum Mutation {
    Flip { at: f64, bit: u8 },
    Truncate { keep: f64 },
    Insert { at: f64, bytes: Vec<u8> },
    Delete { at: f64, len: usize },
}

/// Tokens that steer a text parser into its value handling rather than
/// its syntax errors.
const TOKENS: &[&str] = &[
    "0",
    "-1",
    "1e999",
    "-1e999",
    "NaN",
    "null",
    "true",
    "[]",
    "{}",
    "\"",
    ",",
    ":",
    "-10000",
    "<",
    "/>",
    "</",
    "=\"",
    "\"\"",
    "99999999999999999999",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (0.0..1.0f64, 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        (0.0..1.0f64).prop_map(|keep| Mutation::Truncate { keep }),
        (0.0..1.0f64, proptest::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        (0.0..1.0f64, 0..TOKENS.len()).prop_map(|(at, k)| Mutation::Insert {
            at,
            bytes: TOKENS[k].as_bytes().to_vec()
        }),
        (0.0..1.0f64, 1usize..64).prop_map(|(at, len)| Mutation::Delete { at, len }),
    ]
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    proptest::collection::vec(mutation(), 1..6)
}

fn position(len: usize, at: f64) -> usize {
    ((len as f64) * at) as usize
}

fn apply(bytes: &mut Vec<u8>, mutations: &[Mutation]) {
    for m in mutations {
        match m {
            Mutation::Flip { at, bit } => {
                if !bytes.is_empty() {
                    let i = position(bytes.len() - 1, *at);
                    bytes[i] ^= 1 << bit;
                }
            }
            Mutation::Truncate { keep } => bytes.truncate(position(bytes.len(), *keep)),
            Mutation::Insert { at, bytes: new } => {
                let i = position(bytes.len(), *at);
                bytes.splice(i..i, new.iter().copied());
            }
            Mutation::Delete { at, len } => {
                let i = position(bytes.len(), *at);
                let end = (i + len).min(bytes.len());
                bytes.drain(i..end);
            }
        }
    }
}

/// Scenes from whatever parsed: every reader's output must also survive
/// `into_scene` for a few egos (routes, truncation, validation).
fn make_scenes(rec: &Recording) {
    for ego in 0..rec.objects.len().min(4) {
        let _ = rec.into_scene(ego, "m".into(), "m".into());
    }
}

fn smallest(dir: &Path, ext: &str) -> Option<PathBuf> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).ok()? {
            let p = e.ok()?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == ext) {
                files.push(p);
            }
        }
    }
    files.sort();
    files
        .into_iter()
        .min_by_key(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(u64::MAX))
}

fn json_sample() -> Option<&'static Vec<u8>> {
    static SAMPLE: OnceLock<Option<Vec<u8>>> = OnceLock::new();
    SAMPLE
        .get_or_init(|| {
            let dir = common::shared_data("womd-json", "WOMD JSON fuzz")?;
            std::fs::read(smallest(&dir, "json")?).ok()
        })
        .as_ref()
}

fn commonroad_sample() -> Option<&'static Vec<u8>> {
    static SAMPLE: OnceLock<Option<Vec<u8>>> = OnceLock::new();
    SAMPLE
        .get_or_init(|| {
            let dir = common::shared_data("commonroad", "CommonRoad fuzz")?;
            std::fs::read(smallest(&dir, "xml")?).ok()
        })
        .as_ref()
}

/// The payload (one encoded Scenario) of the TFRecord sample.
fn scenario_payload() -> &'static Vec<u8> {
    static PAYLOAD: OnceLock<Vec<u8>> = OnceLock::new();
    PAYLOAD.get_or_init(|| {
        let from_real = json_sample().and_then(|bytes| {
            let rec = womd_json::parse_str(&String::from_utf8_lossy(bytes), "sample", "sample.json").ok()?;
            let ego = rec
                .sdc
                .or_else(|| (0..rec.objects.len()).find(|&i| rec.log.is_valid(i, rec.current_index)))?;
            rec.into_scene(ego, "sample".into(), "sample".into()).ok()
        });
        let scene = from_real.unwrap_or_else(|| {
            let ctx = SourceContext {
                seed: 5,
                suite_dir: PathBuf::from("."),
                data_root: None,
            };
            build_source("procedural", Some(1), &serde_json::Value::Null, &ctx)
                .unwrap()
                .scene(0)
                .unwrap()
        });
        use prost::Message;
        womd_tfrecord::scene_to_scenario(&scene).unwrap().encode_to_vec()
    })
}

/// A two-record TFRecord file of the sample scene.
fn tfrecord_sample() -> &'static Vec<u8> {
    static FILE: OnceLock<Vec<u8>> = OnceLock::new();
    FILE.get_or_init(|| {
        let mut out = Vec::new();
        for _ in 0..2 {
            tfrecord::write_record(&mut out, scenario_payload()).unwrap();
        }
        out
    })
}

/// The sample scene (real when the data is present) as one encoded tf.Example.
fn example_payload() -> &'static Vec<u8> {
    static PAYLOAD: OnceLock<Vec<u8>> = OnceLock::new();
    PAYLOAD.get_or_init(|| {
        use prost::Message;
        let scenario = Scenario::decode(scenario_payload().as_slice()).unwrap();
        let rec = womd_tfrecord::scenario_to_recording(&scenario, "sample", true).unwrap();
        let scene = rec
            .into_scene(rec.sdc.unwrap_or(0), "sample".into(), "sample".into())
            .unwrap();
        womd_tf_example::scene_to_example(&scene).unwrap().encode_to_vec()
    })
}

fn sample_example() -> &'static Example {
    static EXAMPLE: OnceLock<Example> = OnceLock::new();
    EXAMPLE.get_or_init(|| {
        use prost::Message;
        Example::decode(example_payload().as_slice()).unwrap()
    })
}

/// Both ways of reading tf.Example TFRecord bytes.
fn read_tf_example(bytes: &[u8]) {
    if let Ok(recs) = womd_tf_example::parse_bytes(bytes, Path::new("mutated.tfrecord")) {
        recs.iter().for_each(make_scenes);
    }
    let reader =
        ScenarioReader::new(bytes, Path::new("mutated.tfrecord"), true).decoding(womd_tf_example::decode_record);
    for entry in reader.take(4).flatten() {
        make_scenes(&entry.recording);
    }
}

/// A change to one feature of a decoded tf.Example; the feature is picked
/// by a fraction of the sorted key list.
#[derive(Clone, Debug)]
enum FeatureEdit {
    Drop(f64),
    Truncate {
        feature: f64,
        keep: f64,
    },
    Extend {
        feature: f64,
        extra: usize,
    },
    /// Float list <-> int64 list (values converted), bytes become floats.
    Retype(f64),
    Value {
        feature: f64,
        at: f64,
        value: f64,
    },
}

fn feature_edit() -> impl Strategy<Value = FeatureEdit> {
    prop_oneof![
        (0.0..1.0f64).prop_map(FeatureEdit::Drop),
        (0.0..1.0f64, 0.0..1.0f64).prop_map(|(feature, keep)| FeatureEdit::Truncate { feature, keep }),
        (0.0..1.0f64, 1usize..300).prop_map(|(feature, extra)| FeatureEdit::Extend { feature, extra }),
        (0.0..1.0f64).prop_map(FeatureEdit::Retype),
        (0.0..1.0f64, 0.0..1.0f64, special_value()).prop_map(|(feature, at, value)| FeatureEdit::Value {
            feature,
            at,
            value
        }),
    ]
}

fn edit_example(e: &mut Example, edits: &[FeatureEdit]) {
    let Some(features) = e.features.as_mut() else { return };
    let map = &mut features.feature;
    for edit in edits {
        let keys: Vec<String> = map.keys().cloned().collect();
        let key = |f: f64| pick(keys.len(), f).map(|k| keys[k].clone());
        match edit {
            FeatureEdit::Drop(f) => {
                if let Some(k) = key(*f) {
                    map.remove(&k);
                }
            }
            FeatureEdit::Truncate { feature, keep } => {
                if let Some(kind) = key(*feature)
                    .and_then(|k| map.get_mut(&k))
                    .and_then(|f| f.kind.as_mut())
                {
                    match kind {
                        Kind::FloatList(l) => l.value.truncate(position(l.value.len(), *keep)),
                        Kind::Int64List(l) => l.value.truncate(position(l.value.len(), *keep)),
                        Kind::BytesList(l) => l.value.truncate(position(l.value.len(), *keep)),
                    }
                }
            }
            FeatureEdit::Extend { feature, extra } => {
                if let Some(kind) = key(*feature)
                    .and_then(|k| map.get_mut(&k))
                    .and_then(|f| f.kind.as_mut())
                {
                    match kind {
                        Kind::FloatList(l) => l.value.extend(std::iter::repeat_n(1.0, *extra)),
                        Kind::Int64List(l) => l.value.extend(std::iter::repeat_n(1, *extra)),
                        Kind::BytesList(l) => l.value.push(vec![0xff; *extra]),
                    }
                }
            }
            FeatureEdit::Retype(f) => {
                if let Some(feature) = key(*f).and_then(|k| map.get_mut(&k)) {
                    feature.kind = match feature.kind.take() {
                        Some(Kind::FloatList(l)) => Some(Kind::Int64List(womd_tf_example::Int64List {
                            value: l.value.iter().map(|&v| v as i64).collect(),
                        })),
                        Some(Kind::Int64List(l)) => Some(Kind::FloatList(womd_tf_example::FloatList {
                            value: l.value.iter().map(|&v| v as f32).collect(),
                        })),
                        Some(Kind::BytesList(_)) | None => {
                            Some(Kind::FloatList(womd_tf_example::FloatList { value: vec![f32::NAN] }))
                        }
                    };
                }
            }
            FeatureEdit::Value { feature, at, value } => {
                if let Some(kind) = key(*feature)
                    .and_then(|k| map.get_mut(&k))
                    .and_then(|f| f.kind.as_mut())
                {
                    match kind {
                        Kind::FloatList(l) => {
                            if let Some(i) = pick(l.value.len(), *at) {
                                l.value[i] = *value as f32;
                            }
                        }
                        Kind::Int64List(l) => {
                            if let Some(i) = pick(l.value.len(), *at) {
                                l.value[i] = if value.is_finite() { *value as i64 } else { i64::MIN };
                            }
                        }
                        Kind::BytesList(_) => {}
                    }
                }
            }
        }
    }
}

/// Both ways of reading TFRecord bytes: collected and streamed record by record.
fn read_tfrecord(bytes: &[u8]) {
    if let Ok(recs) = womd_tfrecord::parse_bytes(bytes, Path::new("mutated.tfrecord")) {
        recs.iter().for_each(make_scenes);
    }
    for item in ScenarioReader::new(bytes, Path::new("mutated.tfrecord"), true).take(4) {
        if let Ok(entry) = item {
            make_scenes(&entry.recording);
        }
    }
}

/// Cases per property: `FUZZ_CASES`, or the modest default.
fn cases(default: u32) -> u32 {
    std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(48), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_womd_json_never_panics(m in mutations()) {
        let Some(sample) = json_sample() else { return Ok(()) };
        let mut bytes = sample.clone();
        apply(&mut bytes, &m);
        if let Ok(rec) = womd_json::parse_str(&String::from_utf8_lossy(&bytes), "m", "mutated.json") {
            make_scenes(&rec);
        }
    }

    #[test]
    fn mutated_commonroad_never_panics(m in mutations()) {
        let Some(sample) = commonroad_sample() else { return Ok(()) };
        let mut bytes = sample.clone();
        apply(&mut bytes, &m);
        let text = String::from_utf8_lossy(&bytes);
        for with_map in [false, true] {
            if let Ok(rec) = commonroad::parse_str(&text, "m", "mutated.xml", with_map) {
                make_scenes(&rec);
            }
        }
    }

    #[test]
    fn mutated_tfrecord_files_never_panic(m in mutations()) {
        let mut bytes = tfrecord_sample().clone();
        apply(&mut bytes, &m);
        read_tfrecord(&bytes);
    }
}

/// A change to one field of a decoded Scenario; indices are fractions.
#[derive(Clone, Debug)]
enum Edit {
    SdcTrackIndex(Option<i32>),
    CurrentTimeIndex(Option<i32>),
    DropState {
        track: f64,
        step: f64,
    },
    StateValue {
        track: f64,
        step: f64,
        field: usize,
        value: f64,
    },
    ObjectType {
        track: f64,
        code: i32,
    },
    DropTimestamps(usize),
    /// A lane's exit (or entry) becomes another feature's id, itself, or any id.
    LaneLink {
        lane: f64,
        to: f64,
        exit: bool,
        any: Option<i64>,
    },
    MapPoint {
        feature: f64,
        point: f64,
        value: f64,
    },
    ClearPolyline {
        feature: f64,
    },
    FeatureType {
        feature: f64,
        code: i32,
    },
    SignalState {
        step: f64,
        lane: f64,
        code: i32,
        stop_x: Option<f64>,
    },
}

fn special_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-1.0),
        Just(-1e12),
        Just(1e39),
        Just(f64::from(f32::MAX)),
        -1e4..1e4f64,
    ]
}

fn edit() -> impl Strategy<Value = Edit> {
    let frac = || 0.0..1.0f64;
    prop_oneof![
        proptest::option::of(-3i32..100).prop_map(Edit::SdcTrackIndex),
        proptest::option::of(-3i32..100).prop_map(Edit::CurrentTimeIndex),
        (frac(), frac()).prop_map(|(track, step)| Edit::DropState { track, step }),
        (frac(), frac(), 0usize..9, special_value()).prop_map(|(track, step, field, value)| Edit::StateValue {
            track,
            step,
            field,
            value
        }),
        (frac(), -2i32..8).prop_map(|(track, code)| Edit::ObjectType { track, code }),
        (0usize..100).prop_map(Edit::DropTimestamps),
        (frac(), frac(), any::<bool>(), proptest::option::of(any::<i64>()))
            .prop_map(|(lane, to, exit, any)| Edit::LaneLink { lane, to, exit, any }),
        (frac(), frac(), special_value()).prop_map(|(feature, point, value)| Edit::MapPoint { feature, point, value }),
        frac().prop_map(|feature| Edit::ClearPolyline { feature }),
        (frac(), -2i32..12).prop_map(|(feature, code)| Edit::FeatureType { feature, code }),
        (frac(), frac(), -2i32..12, proptest::option::of(special_value())).prop_map(|(step, lane, code, stop_x)| {
            Edit::SignalState {
                step,
                lane,
                code,
                stop_x,
            }
        }),
    ]
}

fn pick(len: usize, at: f64) -> Option<usize> {
    (len > 0).then(|| position(len - 1, at))
}

/// A feature's points; None for a stop sign (one optional position).
fn polyline_of(f: &mut FeatureData) -> Option<&mut Vec<MapPoint>> {
    match f {
        FeatureData::Lane(l) => Some(&mut l.polyline),
        FeatureData::RoadLine(l) => Some(&mut l.polyline),
        FeatureData::RoadEdge(e) => Some(&mut e.polyline),
        FeatureData::StopSign(_) => None,
        FeatureData::Crosswalk(p) | FeatureData::SpeedBump(p) | FeatureData::Driveway(p) => Some(&mut p.polygon),
    }
}

fn edit_scenario(s: &mut Scenario, edits: &[Edit]) {
    let ids: Vec<i64> = s.map_features.iter().map(|f| f.id).collect();
    for e in edits {
        match *e {
            Edit::SdcTrackIndex(k) => s.sdc_track_index = k,
            Edit::CurrentTimeIndex(k) => s.current_time_index = k,
            Edit::DropState { track, step } => {
                if let Some(i) = pick(s.tracks.len(), track) {
                    let states = &mut s.tracks[i].states;
                    if let Some(t) = pick(states.len(), step) {
                        states.remove(t);
                    }
                }
            }
            Edit::StateValue {
                track,
                step,
                field,
                value,
            } => {
                if let Some(i) = pick(s.tracks.len(), track)
                    && let Some(t) = pick(s.tracks[i].states.len(), step)
                {
                    let st = &mut s.tracks[i].states[t];
                    let v32 = value as f32;
                    match field {
                        0 => st.center_x = value,
                        1 => st.center_y = value,
                        2 => st.length = v32,
                        3 => st.width = v32,
                        4 => st.height = v32,
                        5 => st.heading = v32,
                        6 => st.velocity_x = v32,
                        7 => st.velocity_y = v32,
                        _ => st.valid = !st.valid,
                    }
                }
            }
            Edit::ObjectType { track, code } => {
                if let Some(i) = pick(s.tracks.len(), track) {
                    s.tracks[i].object_type = code;
                }
            }
            Edit::DropTimestamps(n) => {
                let keep = s.timestamps_seconds.len().saturating_sub(n);
                s.timestamps_seconds.truncate(keep);
            }
            Edit::LaneLink { lane, to, exit, any } => {
                let lanes: Vec<usize> = (0..s.map_features.len())
                    .filter(|&k| matches!(s.map_features[k].feature_data, Some(FeatureData::Lane(_))))
                    .collect();
                if let Some(k) = pick(lanes.len(), lane) {
                    let k = lanes[k];
                    let target = any
                        .or_else(|| pick(ids.len(), to).map(|j| ids[j]))
                        .unwrap_or(s.map_features[k].id);
                    if let Some(FeatureData::Lane(l)) = &mut s.map_features[k].feature_data {
                        if exit {
                            l.exit_lanes.push(target)
                        } else {
                            l.entry_lanes.push(target)
                        }
                    }
                }
            }
            Edit::MapPoint { feature, point, value } => {
                if let Some(k) = pick(s.map_features.len(), feature)
                    && let Some(data) = &mut s.map_features[k].feature_data
                {
                    if let FeatureData::StopSign(sign) = data {
                        if let Some(p) = &mut sign.position {
                            p.x = value;
                        }
                    } else if let Some(line) = polyline_of(data)
                        && let Some(j) = pick(line.len(), point)
                    {
                        line[j].y = value;
                    }
                }
            }
            Edit::ClearPolyline { feature } => {
                if let Some(k) = pick(s.map_features.len(), feature)
                    && let Some(data) = &mut s.map_features[k].feature_data
                {
                    match polyline_of(data) {
                        Some(line) => line.clear(),
                        None => {
                            if let FeatureData::StopSign(sign) = data {
                                sign.position = None;
                            }
                        }
                    }
                }
            }
            Edit::FeatureType { feature, code } => {
                if let Some(k) = pick(s.map_features.len(), feature) {
                    match &mut s.map_features[k].feature_data {
                        Some(FeatureData::Lane(l)) => l.r#type = code,
                        Some(FeatureData::RoadLine(l)) => l.r#type = code,
                        Some(FeatureData::RoadEdge(e)) => e.r#type = code,
                        _ => s.map_features[k].feature_data = None,
                    }
                }
            }
            Edit::SignalState {
                step,
                lane,
                code,
                stop_x,
            } => {
                if let Some(t) = pick(s.dynamic_map_states.len(), step) {
                    let lanes = &mut s.dynamic_map_states[t].lane_states;
                    match pick(lanes.len(), lane) {
                        Some(j) => {
                            lanes[j].state = code;
                            if let (Some(x), Some(p)) = (stop_x, &mut lanes[j].stop_point) {
                                p.x = x;
                            }
                        }
                        None => lanes.push(Default::default()),
                    }
                }
            }
        }
    }
}

fn sample_scenario() -> &'static Scenario {
    static SCENARIO: OnceLock<Scenario> = OnceLock::new();
    SCENARIO.get_or_init(|| {
        use prost::Message;
        Scenario::decode(scenario_payload().as_slice()).unwrap()
    })
}

fn flips() -> impl Strategy<Value = Vec<Mutation>> {
    proptest::collection::vec(
        (0.0..1.0f64, 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        1..4,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(96), failure_persistence: None, ..ProptestConfig::default() })]

    /// Mutations inside the payload, re-framed with valid CRCs, so they
    /// reach prost (and, for bit flips, mostly the conversion) instead of
    /// stopping at a CRC.
    #[test]
    fn mutated_scenario_bytes_never_panic(m in prop_oneof![mutations(), flips()]) {
        let mut payload = scenario_payload().clone();
        apply(&mut payload, &m);
        let mut bytes = Vec::new();
        tfrecord::write_record(&mut bytes, &payload).unwrap();
        read_tfrecord(&bytes);
    }

    /// Field-level edits of the decoded Scenario: every one converts to a
    /// recording or an error, and recordings make scenes or errors.
    #[test]
    fn edited_scenarios_never_panic(edits in proptest::collection::vec(edit(), 1..6)) {
        let mut scenario = sample_scenario().clone();
        edit_scenario(&mut scenario, &edits);
        for with_map in [false, true] {
            if let Ok(rec) = womd_tfrecord::scenario_to_recording(&scenario, "edited", with_map) {
                make_scenes(&rec);
                if let Some(sdc) = rec.sdc {
                    let _ = rec.into_scene(sdc, "m".into(), "m".into());
                }
            }
        }
        use prost::Message;
        let mut bytes = Vec::new();
        tfrecord::write_record(&mut bytes, &scenario.encode_to_vec()).unwrap();
        read_tfrecord(&bytes);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(64), failure_persistence: None, ..ProptestConfig::default() })]

    /// Mutations inside a tf.Example payload, re-framed with valid CRCs.
    #[test]
    fn mutated_tf_example_bytes_never_panic(m in prop_oneof![mutations(), flips()]) {
        let mut payload = example_payload().clone();
        apply(&mut payload, &m);
        let mut bytes = Vec::new();
        tfrecord::write_record(&mut bytes, &payload).unwrap();
        read_tf_example(&bytes);
    }

    /// Raw file bytes of a two-record tf.Example file (the CRCs catch most).
    #[test]
    fn mutated_tf_example_files_never_panic(m in mutations()) {
        let mut bytes = Vec::new();
        for _ in 0..2 {
            tfrecord::write_record(&mut bytes, example_payload()).unwrap();
        }
        apply(&mut bytes, &m);
        read_tf_example(&bytes);
    }

    /// Feature-level edits: every one converts to a recording or an error.
    #[test]
    fn edited_tf_examples_never_panic(edits in proptest::collection::vec(feature_edit(), 1..6)) {
        let mut example = sample_example().clone();
        edit_example(&mut example, &edits);
        for with_map in [false, true] {
            if let Ok(rec) = womd_tf_example::example_to_recording(&example, "edited", with_map) {
                make_scenes(&rec);
            }
        }
    }
}

/// The panic the fuzzing found: a map point at 1e20 m (one exponent bit
/// from a real coordinate) wrapped the road-edge grid's cell count in
/// harness-core. The readers now drop such values like non-finite ones.
#[test]
fn huge_coordinates_are_dropped_not_panicking() {
    // Twelve logged steps: the closed loop starts at step 10 and has one.
    let steps = 12;
    let positions: Vec<String> = (0..steps).map(|k| format!(r#"{{"x": {k}, "y": 0}}"#)).collect();
    let velocity = vec![r#"{"x": 10, "y": 0}"#; steps].join(", ");
    let json = format!(
        r#"{{"objects": [{{"position": [{}], "heading": [{}],
        "velocity": [{velocity}], "valid": [{}], "width": 2, "length": 4,
        "type": "vehicle"}}],
        "roads": [{{"type": "lane", "geometry": [{{"x": 0, "y": 1}}, {{"x": 50, "y": 1}}]}},
                  {{"type": "road_edge", "geometry": [{{"x": 0, "y": -5}}, {{"x": 1e20, "y": -5}}, {{"x": 50, "y": -5}}]}}]}}"#,
        positions.join(", "),
        vec!["0"; steps].join(", "),
        vec!["true"; steps].join(", ")
    );
    let json = json.as_str();
    let rec = womd_json::parse_str(json, "huge", "huge.json").unwrap();
    let edge = rec.map.iter().find(|p| p.kind.is_road_edge()).unwrap();
    assert_eq!(edge.points, vec![[0.0, -5.0], [50.0, -5.0]]);
    rec.into_scene(0, "huge".into(), "huge".into()).unwrap();

    let mut scenario = sample_scenario().clone();
    for f in &mut scenario.map_features {
        if let Some(FeatureData::RoadEdge(e)) = &mut f.feature_data {
            e.polyline[0].x = 1e20;
        }
    }
    let rec = womd_tfrecord::scenario_to_recording(&scenario, "huge", true).unwrap();
    assert!(rec.map.iter().all(|p| p.points.iter().all(|q| q[0].abs() < 1e7)));

    if let Some(sample) = commonroad_sample() {
        let mut text = String::from_utf8_lossy(sample).into_owned();
        let (a, b) = (text.find("<x>").unwrap() + 3, text.find("</x>").unwrap());
        text.replace_range(a..b, "1e20");
        let _ = commonroad::parse_str(&text, "huge", "huge.xml", true);
    }
}
