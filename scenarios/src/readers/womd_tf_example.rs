//! WOMD `tf.Example` TFRecord files (`uncompressed/tf_example/{training,
//! validation}/*.tfrecord-*`), the input Waymax's own data loader reads,
//! without TensorFlow. A record is a protobuf `tf.Example`: three small
//! messages ([`Example`], [`Features`], [`Feature`]) declared here with
//! prost derives, holding flattened, fixed-shape features:
//!
//! - `state/id`, `state/type` (float), `state/is_sdc` (int64), one per
//!   object slot (WOMD has 128, padded with -1);
//! - `state/{past,current,future}/{x, y, bbox_yaw, length, width, height,
//!   velocity_x, velocity_y}` (float) and `.../valid` (int64), shaped
//!   (objects, steps) with 10, 1 and 80 steps in WOMD;
//! - `roadgraph_samples/{xyz, dir}` (float, 3 per point), `.../{type, id,
//!   valid}` (int64), 20,000 points in WOMD, polylines already sampled,
//!   each point with its direction;
//! - `traffic_light_state/{past,current,future}/{state, valid, id, x, y}`,
//!   shaped (steps, 16 slots);
//! - `scenario/id` (bytes).
//!
//! Framing, CRC checks and the byte-offset errors are the Scenario
//! reader's (`womd_tfrecord::ScenarioReader` with this module's
//! [`decode_record`]). Conversion follows Waymax (dataloader/
//! womd_factories.py) where the harness has a choice and the Scenario
//! reader elsewhere: an object's length, width and height are the mean
//! over its valid steps (Waymax's `masked_mean`), zero sizes stay zero;
//! padding slots (id -1, never valid) are dropped; the step split gives
//! the current index (the number of past steps); roadgraph points are
//! grouped into polylines by runs of equal (id, type), keep the file's
//! `dir` (the offroad sign uses it, as Waymax does; it is never
//! recomputed) and unknown type codes are dropped; traffic lights become
//! one light per lane as in the Scenario reader. The format carries no
//! lane graph or speed limits: lanes are connected where one ends at
//! another's start and neighbours inferred from the geometry, as for the
//! GPUDrive/Nocturne JSON (`womd_json`), and lanes have no speed limit.
//! Bad input (missing or mistyped features, shapes that do not agree,
//! non-integral ids) is a typed error naming the record, never a panic.
//!
//! Writing ([`scene_to_example`], [`write_file`]) pads to WOMD's shapes
//! (128 objects, 20,000 roadgraph points, 16 signal slots; a scene with
//! more roadgraph points or signals keeps them all, more than 128 objects
//! is an error) so that reading back gives [`as_stored`]: everything in
//! f32, invalid steps zeroed, the lane graph re-inferred, no speed limits.

use super::tfrecord::{self};
use super::womd_json::{LANE_JOIN_TOLERANCE_M, ZERO_SIZE_TAG, infer_lane_neighbors, orient_road_edges};
use super::womd_tfrecord::{
    self, MAX_SIGNAL_CELLS, RecordProblem, ScenarioReader, WriteError, object_type, object_type_code, signal_state,
    signal_state_code,
};
use super::{ReadError, Recording, is_plausible, route::connect_lanes_by_endpoints};
use harness_core::geometry::wrap_angle;
use harness_core::{MapFeatureKind, MapPolyline, ObjectInfo, Scene, SignalState, TrafficLight, Trajectories};
use prost::Message;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Write};
use std::path::Path;

/// The tag every scene read from a tf.Example file carries.
pub const FORMAT_TAG: &str = "womd-tf-example";
/// Object slots of a WOMD tf.Example.
pub const OBJECT_SLOTS: usize = 128;
/// Roadgraph points of a WOMD tf.Example.
pub const ROADGRAPH_POINTS: usize = 20_000;
/// Traffic-light slots per step of a WOMD tf.Example.
pub const SIGNAL_SLOTS: usize = 16;
/// Microseconds between steps (timestamps written, not read).
const STEP_MICROS: i64 = 100_000;
/// The largest object id a float `state/id` holds exactly (2^24).
const MAX_EXACT_ID: i64 = 1 << 24;

/// `tensorflow.Example`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Example {
    #[prost(message, optional, tag = "1")]
    pub features: Option<Features>,
}

/// `tensorflow.Features`: name -> feature. A `BTreeMap`, so encoding is
/// deterministic (sorted keys).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Features {
    #[prost(btree_map = "string, message", tag = "1")]
    pub feature: BTreeMap<String, Feature>,
}

/// `tensorflow.Feature`: one list of bytes, floats or int64s.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Feature {
    #[prost(oneof = "Kind", tags = "1, 2, 3")]
    pub kind: Option<Kind>,
}

/// `Feature.kind`.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum Kind {
    #[prost(message, tag = "1")]
    BytesList(BytesList),
    #[prost(message, tag = "2")]
    FloatList(FloatList),
    #[prost(message, tag = "3")]
    Int64List(Int64List),
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct BytesList {
    #[prost(bytes = "vec", repeated, tag = "1")]
    pub value: Vec<Vec<u8>>,
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct FloatList {
    #[prost(float, repeated, packed = "true", tag = "1")]
    pub value: Vec<f32>,
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct Int64List {
    #[prost(int64, repeated, packed = "true", tag = "1")]
    pub value: Vec<i64>,
}

/// The three time groups of WOMD's flattened features, in order.
const TIME_GROUPS: [&str; 3] = ["past", "current", "future"];

/// Why a tf.Example is not a usable recording; every message names the
/// feature or the object slot.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ExampleError {
    #[error("missing feature `{0}`")]
    Missing(String),
    #[error("feature `{key}` is not {want}")]
    WrongType { key: String, want: &'static str },
    #[error("feature `{key}` has {got} values, expected {want}")]
    Length { key: String, got: usize, want: usize },
    #[error("feature `{key}` has {got} values, not a multiple of {slots} objects")]
    NotPerObject { key: String, got: usize, slots: usize },
    #[error("`state/id` lists no object")]
    NoObject,
    #[error("`state/current/x` holds {0} steps per object, expected 1")]
    CurrentSteps(usize),
    #[error("every object slot is padding")]
    AllPadding,
    #[error("object slot {slot}: `state/id` {id} is not an integer id")]
    NonIntegerId { slot: usize, id: f64 },
    #[error("object slots {first} and {second} are both `state/is_sdc`")]
    TwoSdcs { first: usize, second: usize },
    #[error("object slot {slot} (id {id}): invalid size {length} x {width} at step {step}")]
    InvalidSize {
        slot: usize,
        id: f64,
        length: f64,
        width: f64,
        step: usize,
    },
    #[error("feature `roadgraph_samples/xyz` has {0} values, not 3 per point")]
    RoadgraphPoints(usize),
    #[error("more than {lanes} signalled lanes over {steps} steps")]
    TooManySignals { lanes: usize, steps: usize },
}

/// Typed access to an Example's features; errors name the feature.
struct Fields<'a>(&'a BTreeMap<String, Feature>);

impl<'a> Fields<'a> {
    fn get(&self, key: &str) -> Option<&'a Kind> {
        self.0.get(key).and_then(|f| f.kind.as_ref())
    }

    fn floats(&self, key: &str) -> Result<&'a [f32], ExampleError> {
        match self.get(key) {
            Some(Kind::FloatList(l)) => Ok(&l.value),
            Some(_) => Err(ExampleError::WrongType {
                key: key.to_string(),
                want: "a float list",
            }),
            None => Err(ExampleError::Missing(key.to_string())),
        }
    }

    fn ints(&self, key: &str) -> Result<&'a [i64], ExampleError> {
        match self.get(key) {
            Some(Kind::Int64List(l)) => Ok(&l.value),
            Some(_) => Err(ExampleError::WrongType {
                key: key.to_string(),
                want: "an int64 list",
            }),
            None => Err(ExampleError::Missing(key.to_string())),
        }
    }

    /// A float feature of exactly `len` values.
    fn floats_n(&self, key: &str, len: usize) -> Result<&'a [f32], ExampleError> {
        let v = self.floats(key)?;
        check_len(key, v.len(), len)?;
        Ok(v)
    }

    fn ints_n(&self, key: &str, len: usize) -> Result<&'a [i64], ExampleError> {
        let v = self.ints(key)?;
        check_len(key, v.len(), len)?;
        Ok(v)
    }

    fn has(&self, key: &str) -> bool {
        self.0.contains_key(key)
    }
}

fn check_len(key: &str, got: usize, want: usize) -> Result<(), ExampleError> {
    if got == want {
        Ok(())
    } else {
        Err(ExampleError::Length {
            key: key.to_string(),
            got,
            want,
        })
    }
}

/// One record's bytes (a tf.Example) to a recording; the decoder
/// `log_replay` hands `ScenarioReader` for this format.
pub fn decode_record(data: &[u8], file_name: &str, index: u64, with_map: bool) -> Result<Recording, RecordProblem> {
    let example = Example::decode(data).map_err(RecordProblem::DecodeExample)?;
    let fallback = format!("{file_name}-{index:05}");
    Ok(example_to_recording(&example, &fallback, with_map)?)
}

/// Streams the scenes of a tf.Example TFRecord file (see `ScenarioReader`).
pub fn open(path: &Path, with_map: bool) -> Result<ScenarioReader<BufReader<File>>, ReadError> {
    ScenarioReader::open_with(path, with_map, decode_record)
}

/// Every scene of a file, in order.
pub fn read_file(path: &Path) -> Result<Vec<Recording>, ReadError> {
    open(path, true)?.map(|r| r.map(|e| e.recording)).collect()
}

/// Every scene of in-memory TFRecord bytes; `path` names them in errors.
pub fn parse_bytes(bytes: &[u8], path: &Path) -> Result<Vec<Recording>, ReadError> {
    let records = tfrecord::RecordReader::new(bytes).with_remaining(bytes.len() as u64);
    ScenarioReader::from_records(records, path, true)
        .decoding(decode_record)
        .map(|r| r.map(|e| e.recording))
        .collect()
}

/// The record at `offset` (found by an earlier pass).
pub fn read_record_at(path: &Path, offset: u64, index: u64, with_map: bool) -> Result<Recording, ReadError> {
    womd_tfrecord::read_record_at_with(path, offset, index, with_map, decode_record)
}

/// A decoded tf.Example as a recording named by its `scenario/id` (or
/// `fallback_name`); `with_map: false` leaves the map empty. Errors say
/// which feature is missing or inconsistent.
pub fn example_to_recording(example: &Example, fallback_name: &str, with_map: bool) -> Result<Recording, ExampleError> {
    let empty = BTreeMap::new();
    let f = Fields(example.features.as_ref().map_or(&empty, |f| &f.feature));
    let ids = f.floats("state/id")?;
    let slots = ids.len();
    if slots == 0 {
        return Err(ExampleError::NoObject);
    }
    let types = f.floats_n("state/type", slots)?;
    let is_sdc = f.ints_n("state/is_sdc", slots)?;
    // Steps per time group, from the x feature's length.
    let mut steps = [0usize; 3];
    for (g, group) in TIME_GROUPS.iter().enumerate() {
        let key = format!("state/{group}/x");
        let n = f.floats(&key)?.len();
        if n % slots != 0 {
            return Err(ExampleError::NotPerObject { key, got: n, slots });
        }
        steps[g] = n / slots;
    }
    if steps[1] != 1 {
        return Err(ExampleError::CurrentSteps(steps[1]));
    }
    let current_index = steps[0];
    let num_steps = steps[0] + steps[1] + steps[2];
    let grid = |name: &str| per_step_floats(&f, name, slots, &steps);
    let at = |parts: &[&[f32]; 3], i: usize, t: usize| -> f64 {
        let (g, tt) = group_of(t, &steps);
        f64::from(parts[g][i * steps[g] + tt])
    };
    let mut valid_parts: [&[i64]; 3] = [&[], &[], &[]];
    for (g, group) in TIME_GROUPS.iter().enumerate() {
        valid_parts[g] = f.ints_n(&format!("state/{group}/valid"), slots * steps[g])?;
    }
    let valid_at = |i: usize, t: usize| {
        let (g, tt) = group_of(t, &steps);
        valid_parts[g][i * steps[g] + tt] != 0
    };
    let (x, y, yaw, vx, vy) = (
        grid("x")?,
        grid("y")?,
        grid("bbox_yaw")?,
        grid("velocity_x")?,
        grid("velocity_y")?,
    );
    let (length, width) = (grid("length")?, grid("width")?);
    let height = if f.has("state/current/height") {
        Some(grid("height")?)
    } else {
        None
    };

    let mut kept: Vec<usize> = Vec::new();
    for i in 0..slots {
        let padding = ids[i] == -1.0 && !(0..num_steps).any(|t| valid_at(i, t));
        if !padding {
            kept.push(i);
        }
    }
    if kept.is_empty() {
        return Err(ExampleError::AllPadding);
    }
    let mut objects = Vec::with_capacity(kept.len());
    let mut log = Trajectories::new(kept.len(), num_steps);
    let mut sdc = None;
    let mut zero_sizes = 0usize;
    for (o, &i) in kept.iter().enumerate() {
        let id = f64::from(ids[i]);
        if !(id.is_finite() && id.fract() == 0.0 && id.abs() <= MAX_EXACT_ID as f64) {
            return Err(ExampleError::NonIntegerId { slot: i, id });
        }
        if is_sdc[i] == 1 {
            if let Some(other) = sdc {
                return Err(ExampleError::TwoSdcs {
                    first: kept[other],
                    second: i,
                });
            }
            sdc = Some(o);
        }
        let (mut size_n, mut sums) = (0u32, [0.0f64; 3]);
        for t in 0..num_steps {
            if !valid_at(i, t) {
                continue;
            }
            let (l, w) = (at(&length, i, t), at(&width, i, t));
            if !(l.is_finite() && w.is_finite() && l >= 0.0 && w >= 0.0) {
                return Err(ExampleError::InvalidSize {
                    slot: i,
                    id,
                    length: l,
                    width: w,
                    step: t,
                });
            }
            let h = height.as_ref().map_or(0.0, |h| at(h, i, t));
            size_n += 1;
            sums[0] += l;
            sums[1] += w;
            sums[2] += if h.is_finite() { h } else { 0.0 };
            let state = [at(&x, i, t), at(&y, i, t), at(&yaw, i, t), at(&vx, i, t), at(&vy, i, t)];
            if state.iter().all(|&v| is_plausible(v)) {
                log.set(
                    o,
                    t,
                    harness_core::ObjectState {
                        x: state[0],
                        y: state[1],
                        yaw: wrap_angle(state[2]),
                        vx: state[3],
                        vy: state[4],
                    },
                );
            }
        }
        // Waymax's masked mean over valid steps (exact for a constant size).
        let mean = |k: usize| if size_n > 0 { sums[k] / f64::from(size_n) } else { 0.0 };
        let (l, w) = (mean(0), mean(1));
        if size_n > 0 && (l == 0.0 || w == 0.0) {
            zero_sizes += 1;
        }
        objects.push(ObjectInfo {
            id: id as i64,
            kind: object_type(types[i] as i32),
            length: l,
            width: w,
            height: mean(2),
        });
    }

    let mut map = Vec::new();
    let mut flipped = 0;
    if with_map {
        map = roadgraph(&f)?;
        connect_lanes_by_endpoints(&mut map, LANE_JOIN_TOLERANCE_M);
        infer_lane_neighbors(&mut map);
        flipped = orient_road_edges(&mut map);
    }
    let traffic_lights = traffic_lights(&f, &steps)?;
    let mut tags = vec![FORMAT_TAG.to_string()];
    if flipped > 0 {
        tags.push(format!("road-edges-reversed:{flipped}"));
    }
    if zero_sizes > 0 {
        tags.push(format!("{ZERO_SIZE_TAG}:{zero_sizes}"));
    }
    // Absent or empty: the fallback name. Of another type: an error, not
    // a silently different scene name.
    let name = match f.get("scenario/id") {
        Some(Kind::BytesList(b)) if b.value.first().is_some_and(|v| !v.is_empty()) => {
            String::from_utf8_lossy(&b.value[0]).into_owned()
        }
        Some(Kind::BytesList(_)) | None => fallback_name.to_string(),
        Some(_) => {
            return Err(ExampleError::WrongType {
                key: "scenario/id".into(),
                want: "a bytes list",
            });
        }
    };
    Ok(Recording {
        name,
        objects,
        log,
        current_index,
        sdc,
        map,
        traffic_lights,
        tags,
    })
}

/// A per-step float feature's three time groups, each checked to hold
/// `slots` x its steps values.
fn per_step_floats<'a>(
    f: &Fields<'a>,
    name: &str,
    slots: usize,
    steps: &[usize; 3],
) -> Result<[&'a [f32]; 3], ExampleError> {
    let mut parts: [&[f32]; 3] = [&[], &[], &[]];
    for (g, group) in TIME_GROUPS.iter().enumerate() {
        parts[g] = f.floats_n(&format!("state/{group}/{name}"), slots * steps[g])?;
    }
    Ok(parts)
}

/// The time group of global step `t` and the step within it.
fn group_of(t: usize, steps: &[usize; 3]) -> (usize, usize) {
    if t < steps[0] {
        (0, t)
    } else if t < steps[0] + steps[1] {
        (1, t - steps[0])
    } else {
        (2, t - steps[0] - steps[1])
    }
}

/// The roadgraph samples as polylines: runs of valid points with equal
/// (id, type), in file order, each point with the file's direction.
fn roadgraph(f: &Fields<'_>) -> Result<Vec<MapPolyline>, ExampleError> {
    let xyz = f.floats("roadgraph_samples/xyz")?;
    if xyz.len() % 3 != 0 {
        return Err(ExampleError::RoadgraphPoints(xyz.len()));
    }
    let n = xyz.len() / 3;
    let dir = f.floats_n("roadgraph_samples/dir", 3 * n)?;
    let types = f.ints_n("roadgraph_samples/type", n)?;
    let ids = f.ints_n("roadgraph_samples/id", n)?;
    let valid = f.ints_n("roadgraph_samples/valid", n)?;
    let mut out: Vec<MapPolyline> = Vec::new();
    let mut run: Option<(i64, i64)> = None;
    for k in 0..n {
        let (px, py) = (f64::from(xyz[3 * k]), f64::from(xyz[3 * k + 1]));
        let kind = u8::try_from(types[k]).map_or(MapFeatureKind::Unknown, MapFeatureKind::from_womd_code);
        if valid[k] == 0 || kind == MapFeatureKind::Unknown || !(is_plausible(px) && is_plausible(py)) {
            continue;
        }
        let key = (ids[k], types[k]);
        if run != Some(key) {
            out.push(MapPolyline::new(ids[k], kind, Vec::new()));
            run = Some(key);
        }
        if let Some(p) = out.last_mut() {
            p.points.push([px, py]);
            p.dirs.push([f64::from(dir[3 * k]), f64::from(dir[3 * k + 1])]);
        }
    }
    Ok(out)
}

/// One light per lane in order of first appearance (as the Scenario
/// reader): its state at each step (unknown where the lane is not listed
/// or the slot is invalid) and its first plausible stop point; a lane
/// never given a stop point has no light. Absent features: no lights.
fn traffic_lights(f: &Fields<'_>, steps: &[usize; 3]) -> Result<Vec<TrafficLight>, ExampleError> {
    if !f.has("traffic_light_state/current/state") {
        return Ok(Vec::new());
    }
    let slots = f.ints("traffic_light_state/current/state")?.len();
    let num_steps: usize = steps.iter().sum();
    let mut order: Vec<i64> = Vec::new();
    let mut by_lane: BTreeMap<i64, (Option<[f64; 2]>, Vec<SignalState>)> = BTreeMap::new();
    let mut t0 = 0;
    for (g, group) in TIME_GROUPS.iter().enumerate() {
        let n = slots * steps[g];
        let key = |name: &str| format!("traffic_light_state/{group}/{name}");
        let state = f.ints_n(&key("state"), n)?;
        let valid = f.ints_n(&key("valid"), n)?;
        let id = f.ints_n(&key("id"), n)?;
        let x = f.floats_n(&key("x"), n)?;
        let y = f.floats_n(&key("y"), n)?;
        for tt in 0..steps[g] {
            for j in 0..slots {
                let k = tt * slots + j;
                if valid[k] == 0 {
                    continue;
                }
                let lane = id[k];
                if !by_lane.contains_key(&lane) {
                    if (order.len() + 1).saturating_mul(num_steps) > MAX_SIGNAL_CELLS {
                        return Err(ExampleError::TooManySignals {
                            lanes: order.len(),
                            steps: num_steps,
                        });
                    }
                    order.push(lane);
                    by_lane.insert(lane, (None, vec![SignalState::Unknown; num_steps]));
                }
                let Some(entry) = by_lane.get_mut(&lane) else {
                    continue;
                };
                entry.1[t0 + tt] = signal_state(i32::try_from(state[k]).unwrap_or(-1));
                let (px, py) = (f64::from(x[k]), f64::from(y[k]));
                if entry.0.is_none() && is_plausible(px) && is_plausible(py) {
                    entry.0 = Some([px, py]);
                }
            }
        }
        t0 += steps[g];
    }
    Ok(order
        .into_iter()
        .filter_map(|lane_id| {
            let (stop_point, states) = by_lane.remove(&lane_id)?;
            Some(TrafficLight {
                lane_id,
                stop_point: stop_point?,
                states,
            })
        })
        .collect())
}

fn floats(v: Vec<f32>) -> Feature {
    Feature {
        kind: Some(Kind::FloatList(FloatList { value: v })),
    }
}

fn ints(v: Vec<i64>) -> Feature {
    Feature {
        kind: Some(Kind::Int64List(Int64List { value: v })),
    }
}

/// A scene as a WOMD tf.Example (see the module doc for the padding and
/// what is rounded or not stored).
pub fn scene_to_example(scene: &Scene) -> Result<Example, WriteError> {
    let unrepresentable = |message: String| WriteError::Unrepresentable {
        scene: scene.id.clone(),
        message,
    };
    scene.validate().map_err(|e| unrepresentable(e.to_string()))?;
    let n = scene.num_objects();
    if n > OBJECT_SLOTS {
        return Err(unrepresentable(format!(
            "{n} objects, a WOMD tf.Example holds {OBJECT_SLOTS}"
        )));
    }
    for (i, o) in scene.objects.iter().enumerate() {
        if !(0..=MAX_EXACT_ID).contains(&o.id) {
            return Err(unrepresentable(format!(
                "object {i} id {} is not in 0..={MAX_EXACT_ID} (a float `state/id` holds it exactly)",
                o.id
            )));
        }
    }
    let log = &scene.log;
    let steps = [scene.current_index, 1, scene.num_steps() - scene.current_index - 1];
    let mut feature: BTreeMap<String, Feature> = BTreeMap::new();
    let pad_f = |v: &mut Vec<f32>, to: usize| v.resize(to, -1.0);
    let mut ids: Vec<f32> = scene.objects.iter().map(|o| o.id as f32).collect();
    let mut types: Vec<f32> = scene
        .objects
        .iter()
        .map(|o| object_type_code(o.kind) as i32 as f32)
        .collect();
    pad_f(&mut ids, OBJECT_SLOTS);
    pad_f(&mut types, OBJECT_SLOTS);
    let pad_i = |mut v: Vec<i64>| {
        v.resize(OBJECT_SLOTS, -1);
        v
    };
    feature.insert("state/id".into(), floats(ids));
    feature.insert("state/type".into(), floats(types));
    feature.insert(
        "state/is_sdc".into(),
        ints(pad_i((0..n).map(|i| i64::from(i == scene.sdc)).collect())),
    );
    for key in ["state/tracks_to_predict", "state/objects_of_interest"] {
        feature.insert(key.into(), ints(pad_i(vec![0; n])));
    }
    let mut t0 = 0;
    for (g, group) in TIME_GROUPS.iter().enumerate() {
        let cells = OBJECT_SLOTS * steps[g];
        let names = [
            "x",
            "y",
            "z",
            "bbox_yaw",
            "length",
            "width",
            "height",
            "velocity_x",
            "velocity_y",
            "vel_yaw",
            "speed",
        ];
        let mut values: Vec<Vec<f32>> = vec![vec![-1.0; cells]; names.len()];
        let mut valid = vec![0i64; cells];
        let mut micros = vec![-1i64; cells];
        for (i, o) in scene.objects.iter().enumerate() {
            for tt in 0..steps[g] {
                let t = t0 + tt;
                let c = i * steps[g] + tt;
                micros[c] = t as i64 * STEP_MICROS;
                if !log.is_valid(i, t) {
                    continue;
                }
                let s = log.state(i, t);
                let row = [
                    s.x,
                    s.y,
                    0.0,
                    s.yaw,
                    o.length,
                    o.width,
                    o.height,
                    s.vx,
                    s.vy,
                    s.vy.atan2(s.vx),
                    s.vx.hypot(s.vy),
                ];
                for (v, r) in values.iter_mut().zip(row) {
                    v[c] = r as f32;
                }
                valid[c] = 1;
            }
        }
        for (name, v) in names.iter().zip(values) {
            feature.insert(format!("state/{group}/{name}"), floats(v));
        }
        feature.insert(format!("state/{group}/valid"), ints(valid));
        feature.insert(format!("state/{group}/timestamp_micros"), ints(micros));
        t0 += steps[g];
    }

    // Roadgraph samples, padded to WOMD's point count.
    let (mut xyz, mut dir, mut rg_type, mut rg_id, mut rg_valid) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (r, p) in scene.map.iter().enumerate() {
        if p.kind == MapFeatureKind::Unknown {
            return Err(unrepresentable(format!(
                "map polyline {r} (id {}): WOMD has no roadgraph type for an unknown feature",
                p.id
            )));
        }
        for (q, d) in p.points.iter().zip(p.point_dirs()) {
            xyz.extend([q[0] as f32, q[1] as f32, 0.0]);
            dir.extend([d[0] as f32, d[1] as f32, 0.0]);
            rg_type.push(i64::from(p.kind.womd_code()));
            rg_id.push(p.id);
            rg_valid.push(1);
        }
    }
    let points = rg_id.len().max(ROADGRAPH_POINTS);
    xyz.resize(3 * points, -1.0);
    dir.resize(3 * points, -1.0);
    rg_type.resize(points, -1);
    rg_id.resize(points, -1);
    rg_valid.resize(points, 0);
    feature.insert("roadgraph_samples/xyz".into(), floats(xyz));
    feature.insert("roadgraph_samples/dir".into(), floats(dir));
    feature.insert("roadgraph_samples/type".into(), ints(rg_type));
    feature.insert("roadgraph_samples/id".into(), ints(rg_id));
    feature.insert("roadgraph_samples/valid".into(), ints(rg_valid));

    // Traffic lights: slot j is light j at every step.
    let slots = scene.traffic_lights.len().max(SIGNAL_SLOTS);
    let mut t0 = 0;
    for (g, group) in TIME_GROUPS.iter().enumerate() {
        let cells = slots * steps[g];
        let (mut state, mut valid, mut id) = (vec![-1i64; cells], vec![0i64; cells], vec![-1i64; cells]);
        let (mut x, mut y, mut z) = (vec![-1.0f32; cells], vec![-1.0f32; cells], vec![-1.0f32; cells]);
        for tt in 0..steps[g] {
            for (j, light) in scene.traffic_lights.iter().enumerate() {
                let k = tt * slots + j;
                let s = light.states.get(t0 + tt).copied().unwrap_or(SignalState::Unknown);
                state[k] = signal_state_code(s) as i64;
                valid[k] = 1;
                id[k] = light.lane_id;
                (x[k], y[k], z[k]) = (light.stop_point[0] as f32, light.stop_point[1] as f32, 0.0);
            }
        }
        let key = |name: &str| format!("traffic_light_state/{group}/{name}");
        feature.insert(key("state"), ints(state));
        feature.insert(key("valid"), ints(valid));
        feature.insert(key("id"), ints(id));
        feature.insert(key("x"), floats(x));
        feature.insert(key("y"), floats(y));
        feature.insert(key("z"), floats(z));
        feature.insert(
            key("timestamp_micros"),
            ints((t0..t0 + steps[g]).map(|t| t as i64 * STEP_MICROS).collect()),
        );
        t0 += steps[g];
    }
    feature.insert(
        "scenario/id".into(),
        Feature {
            kind: Some(Kind::BytesList(BytesList {
                value: vec![scene.id.as_bytes().to_vec()],
            })),
        },
    );
    Ok(Example {
        features: Some(Features { feature }),
    })
}

/// Writes scenes to a stream as tf.Example records, in order; returns the
/// bytes written. `path` names the stream in errors.
pub fn write_scenes<'a, W: Write>(
    out: &mut W,
    scenes: impl IntoIterator<Item = &'a Scene>,
    path: &str,
) -> Result<u64, WriteError> {
    super::womd_tfrecord::write_encoded(out, scenes, path, |s| Ok(scene_to_example(s)?.encode_to_vec()))
}

/// Writes scenes to a tf.Example TFRecord file, replacing it only once
/// every scene is written (harness-core's atomic file).
pub fn write_file<'a>(path: &Path, scenes: impl IntoIterator<Item = &'a Scene>) -> Result<u64, WriteError> {
    super::womd_tfrecord::write_encoded_file(path, scenes, |s| Ok(scene_to_example(s)?.encode_to_vec()))
}

fn f32_of(v: f64) -> f64 {
    f64::from(v as f32)
}

/// The scene the reader returns for `scene` after a write, less what the
/// format does not store (id, source, tags, route): positions, headings
/// (wrapped), velocities, sizes, map points, directions and stop points
/// in f32; invalid steps zeroed; the lane graph re-inferred from the
/// rounded geometry; no speed limits; one signal state per step.
pub fn as_stored(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    for (i, o) in s.objects.iter_mut().enumerate() {
        // Sizes are stored per valid step: a never-valid object has none.
        if !(0..scene.log.num_steps).any(|t| scene.log.is_valid(i, t)) {
            (o.length, o.width, o.height) = (0.0, 0.0, 0.0);
        }
        o.length = f32_of(o.length);
        o.width = f32_of(o.width);
        o.height = f32_of(o.height);
        if !o.height.is_finite() {
            o.height = 0.0;
        }
    }
    let log = &mut s.log;
    for k in 0..log.valid.len() {
        if log.valid[k] {
            log.x[k] = f32_of(log.x[k]);
            log.y[k] = f32_of(log.y[k]);
            log.yaw[k] = wrap_angle(f32_of(log.yaw[k]));
            log.vx[k] = f32_of(log.vx[k]);
            log.vy[k] = f32_of(log.vy[k]);
        } else {
            (log.x[k], log.y[k], log.yaw[k], log.vx[k], log.vy[k]) = (0.0, 0.0, 0.0, 0.0, 0.0);
        }
    }
    for p in &mut s.map {
        let dirs = p.point_dirs();
        p.dirs = dirs.iter().map(|d| [f32_of(d[0]), f32_of(d[1])]).collect();
        for q in &mut p.points {
            *q = [f32_of(q[0]), f32_of(q[1])];
        }
        p.speed_limit = None;
        p.entry_lanes.clear();
        p.exit_lanes.clear();
        p.left_neighbors.clear();
        p.right_neighbors.clear();
    }
    s.map.retain(|p| !p.points.is_empty());
    connect_lanes_by_endpoints(&mut s.map, LANE_JOIN_TOLERANCE_M);
    infer_lane_neighbors(&mut s.map);
    orient_road_edges(&mut s.map);
    for light in &mut s.traffic_lights {
        light.states.resize(s.log.num_steps, SignalState::Unknown);
        light.stop_point = [f32_of(light.stop_point[0]), f32_of(light.stop_point[1])];
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example(features: Vec<(&str, Feature)>) -> Example {
        Example {
            features: Some(Features {
                feature: features.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
            }),
        }
    }

    #[test]
    fn missing_and_mistyped_features_are_named() {
        let e = example_to_recording(&Example::default(), "x", true).unwrap_err();
        assert_eq!(e, ExampleError::Missing("state/id".into()));
        assert!(e.to_string().contains("missing feature `state/id`"), "{e}");
        let e = example_to_recording(
            &example(vec![("state/id", ints(vec![1])), ("state/type", floats(vec![1.0]))]),
            "x",
            true,
        )
        .unwrap_err();
        assert!(e.to_string().contains("`state/id` is not a float list"), "{e}");
        let e = example_to_recording(
            &example(vec![
                ("state/id", floats(vec![1.0, 2.0])),
                ("state/type", floats(vec![1.0])),
            ]),
            "x",
            true,
        )
        .unwrap_err();
        assert!(e.to_string().contains("`state/type` has 1 values, expected 2"), "{e}");
    }

    #[test]
    fn group_of_splits_past_current_future() {
        let steps = [10, 1, 80];
        assert_eq!(group_of(0, &steps), (0, 0));
        assert_eq!(group_of(9, &steps), (0, 9));
        assert_eq!(group_of(10, &steps), (1, 0));
        assert_eq!(group_of(11, &steps), (2, 0));
        assert_eq!(group_of(90, &steps), (2, 79));
    }

    #[test]
    fn encoding_is_deterministic_and_decodes() {
        let mut f = BTreeMap::new();
        f.insert("b".to_string(), floats(vec![1.5, -2.0]));
        f.insert("a".to_string(), ints(vec![3, -1]));
        let e = Example {
            features: Some(Features { feature: f }),
        };
        let bytes = e.encode_to_vec();
        assert_eq!(bytes, e.clone().encode_to_vec());
        assert_eq!(Example::decode(bytes.as_slice()).unwrap(), e);
    }
}
