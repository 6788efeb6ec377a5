//! WOMD `Scenario` TFRecord files, the form the Waymo Open Motion Dataset
//! ships in, read and written without TensorFlow: `tfrecord` frames the
//! records, `womd_proto` declares the protobuf, and this module converts
//! between a `Scenario` and the harness scene model. One file holds many
//! scenes; [`ScenarioReader`] streams them one record at a time, and
//! [`read_record_at`] reads one again by its byte offset (how `log_replay`
//! serves `scene(i)` without keeping files in memory).
//!
//! Reading follows the conventions of the GPUDrive/Nocturne JSON reader
//! (`womd_json`), so the same WOMD scene reads the same from either form:
//! tracks become objects (unset and other types read as other), a step is
//! valid when its `valid` bit is set and every value is finite and within
//! `MAX_ABS_VALUE` (map points likewise; invalid
//! steps stay zero, never filled), headings are wrapped to (-pi, pi], a
//! zero-size object keeps its zero size (no collision, as in Waymax; tag
//! `imputed-sizes-display-only:N`, pictures draw a typical size), lanes keep the file's graph (entry/exit lanes, neighbour ids), an
//! undefined lane type reads as surface street and an unknown road-line
//! type as broken single white, road edges are median or boundary and are
//! checked against the lanes beside them (`womd_json::orient_road_edges`,
//! tag `road-edges-reversed:N`), stop signs become one-point polylines, and
//! `dynamic_map_states` become one traffic light per lane (states per step,
//! the first stop point). `sdc_track_index` and `current_time_index` come
//! from the file (10 when absent). An object's size is its state's at the
//! current step (else at its first valid step): the scene model has one
//! size per object. `tracks_to_predict`, `objects_of_interest`, z, lane
//! boundaries and the stop sign's lanes are not modelled and are dropped.
//! A speed limit of 0 mph, or none, reads as no speed limit.
//!
//! Writing (`scene_to_scenario`, [`encode_scene`], [`write_file`]) stores a
//! scene so that reading it back gives the same scene except for what the
//! format rounds, which [`as_stored`] applies: heading, velocity and size
//! are f32 in WOMD, speed limits are stored in mph, and invalid steps
//! carry no values. Scene id, source and tags are not stored (the reader
//! names the scene by `scenario_id`, which the writer fills with the scene
//! id, and tags it `womd-tfrecord`), nor is the route (the reader's scene
//! gets the route `Recording::into_scene` computes). What the format cannot
//! hold is a [`WriteError`], never silently dropped: object ids beyond
//! int32, map features of unknown kind, stop signs that are not one point.

use super::tfrecord::{self, FrameError, FrameProblem, RecordReader};
use super::womd_json::{WOMD_CURRENT_INDEX, ZERO_SIZE_TAG, orient_road_edges};
use super::womd_proto::{
    DynamicMapState, FeatureData, LaneCenter, LaneNeighbor, LaneSignalState, LaneType, MapFeature, MapPoint,
    ObjectState, Polygon, ROAD_EDGE_BOUNDARY, ROAD_EDGE_MEDIAN, RoadEdge, RoadLine, Scenario, Track, TrackObjectType,
    TrafficSignalLaneState,
};
use super::{ReadError, Recording, is_plausible};
use harness_core::geometry::wrap_angle;
use harness_core::{
    MapFeatureKind, MapPolyline, ObjectInfo, ObjectType, Scene, SignalState, TrafficLight, Trajectories,
};
use prost::Message;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Seek, SeekFrom, Write};
use std::path::Path;

/// Metres per second in one mile per hour (exact by definition).
pub const MPS_PER_MPH: f64 = 0.44704;
/// Seconds between WOMD steps.
const STEP_SECONDS: f64 = 0.1;
/// The tag every scene read from a TFRecord carries.
pub const FORMAT_TAG: &str = "womd-tfrecord";
/// Most (signalled lane x step) cells a scenario may ask for. Each costs a
/// byte here but as little as two bytes of input across lanes and steps,
/// so a crafted record of a few MB could otherwise ask for gigabytes; real
/// scenes have tens of lanes x 91 steps.
pub(crate) const MAX_SIGNAL_CELLS: usize = 1 << 24;

/// What is wrong with one record of a TFRecord file (see
/// `ReadError::Record`, which names the file and the record's offset).
#[derive(Debug, thiserror::Error)]
pub enum RecordProblem {
    #[error(transparent)]
    Frame(#[from] FrameProblem),
    #[error("not a WOMD Scenario: {0}")]
    Decode(#[from] prost::DecodeError),
    /// Not a protobuf `tf.Example` (the `womd_tf_example` format).
    #[error("not a tf.Example: {0}")]
    DecodeExample(#[source] prost::DecodeError),
    /// A Scenario, but not a usable recording (inconsistent tracks, an
    /// out-of-range SDC or current index, no tracks).
    #[error(transparent)]
    InvalidScenario(#[from] ScenarioError),
    /// A tf.Example, but not a usable recording (a missing or inconsistent
    /// feature).
    #[error(transparent)]
    InvalidExample(#[from] crate::readers::womd_tf_example::ExampleError),
}

/// Why a decoded `Scenario` is not a usable recording.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("the scenario has no tracks")]
    NoTracks,
    #[error("track 0 has no states")]
    NoStates,
    #[error("{timestamps} timestamps but track 0 has {steps} states")]
    Timestamps { timestamps: usize, steps: usize },
    #[error("current_time_index {index} out of range ({steps} steps)")]
    CurrentIndex { index: i32, steps: usize },
    #[error("track {track} (id {id}) has {states} states, the scenario {steps}")]
    TrackLength {
        track: usize,
        id: i32,
        states: usize,
        steps: usize,
    },
    #[error("track {track} (id {id}): invalid size {length} x {width}")]
    InvalidSize {
        track: usize,
        id: i32,
        length: f64,
        width: f64,
    },
    #[error("sdc_track_index {index} out of range ({tracks} tracks)")]
    SdcIndex { index: i32, tracks: usize },
    #[error("more than {lanes} signalled lanes over {steps} steps")]
    TooManySignals { lanes: usize, steps: usize },
}

/// Why a scene could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{path}: cannot write: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The scene holds something the WOMD proto has no field for.
    #[error("scene {scene}: cannot be stored as a WOMD Scenario: {message}")]
    Unrepresentable { scene: String, message: String },
}

pub(crate) fn record_error(path: &str, index: u64, offset: u64, problem: RecordProblem) -> ReadError {
    ReadError::Record {
        path: path.to_string(),
        index,
        offset,
        problem,
    }
}

pub(crate) fn from_frame(path: &str, e: FrameError) -> ReadError {
    record_error(path, e.index, e.offset, RecordProblem::Frame(e.problem))
}

/// Whether a file name is a TFRecord file: `*.tfrecord`, or WOMD's sharded
/// `*.tfrecord-00000-of-01000`.
pub fn is_tfrecord_name(name: &str) -> bool {
    let Some(at) = name.rfind(".tfrecord") else {
        return false;
    };
    let rest = &name[at + ".tfrecord".len()..];
    if rest.is_empty() {
        return true;
    }
    // -NNNNN-of-NNNNN
    let Some(shard) = rest.strip_prefix('-') else {
        return false;
    };
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    match shard.split_once("-of-") {
        Some((k, n)) => digits(k) && digits(n),
        None => false,
    }
}

/// One scene of a TFRecord file with its place in the file.
#[derive(Clone, Debug)]
pub struct ScenarioEntry {
    /// Position of the record in the file (0-based).
    pub index: u64,
    /// Byte offset of the record (for [`read_record_at`]).
    pub offset: u64,
    pub recording: Recording,
}

/// Turns one record's payload into a recording: `(data, file name, record
/// index, with_map)`. [`decode_record`] reads a `Scenario`;
/// `womd_tf_example` plugs in its tf.Example decoder, so both formats share
/// the framing, the CRC checks and the byte-offset errors.
pub type RecordDecoder = fn(&[u8], &str, u64, bool) -> Result<Recording, RecordProblem>;

/// Streams the scenes of a TFRecord file, one record in memory at a time.
/// A record that does not decode or convert is an error item and the
/// stream goes on (its framing was sound); after a framing error (bad CRC,
/// truncation) it ends.
pub struct ScenarioReader<R> {
    records: RecordReader<R>,
    path: String,
    /// Names scenes without a `scenario_id`: `<file name>-<record index>`.
    file_name: String,
    with_map: bool,
    decode: RecordDecoder,
}

impl ScenarioReader<BufReader<File>> {
    /// Opens a file; `with_map: false` skips converting the map (listing).
    pub fn open(path: &Path, with_map: bool) -> Result<Self, ReadError> {
        Self::open_with(path, with_map, decode_record)
    }

    /// Opens a file whose records `decode` reads.
    pub fn open_with(path: &Path, with_map: bool, decode: RecordDecoder) -> Result<Self, ReadError> {
        let io = |source| ReadError::Io {
            path: path.display().to_string(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let size = file.metadata().map_err(io)?.len();
        let records = RecordReader::new(BufReader::with_capacity(1 << 16, file)).with_remaining(size);
        Ok(Self::from_records(records, path, with_map).decoding(decode))
    }
}

impl<R: BufRead> ScenarioReader<R> {
    /// Reads from any stream; `path` names it in errors and scene names.
    pub fn new(inner: R, path: &Path, with_map: bool) -> Self {
        Self::from_records(RecordReader::new(inner), path, with_map)
    }

    pub(crate) fn from_records(records: RecordReader<R>, path: &Path, with_map: bool) -> Self {
        Self {
            records,
            path: path.display().to_string(),
            file_name: file_name_of(path),
            with_map,
            decode: decode_record,
        }
    }

    /// The same reader with another record decoder.
    pub fn decoding(mut self, decode: RecordDecoder) -> Self {
        self.decode = decode;
        self
    }
}

impl<R: BufRead> Iterator for ScenarioReader<R> {
    type Item = Result<ScenarioEntry, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        let record = match self.records.next()? {
            Ok(r) => r,
            Err(e) => return Some(Err(from_frame(&self.path, e))),
        };
        Some(
            (self.decode)(&record.data, &self.file_name, record.index, self.with_map)
                .map(|recording| ScenarioEntry {
                    index: record.index,
                    offset: record.offset,
                    recording,
                })
                .map_err(|problem| record_error(&self.path, record.index, record.offset, problem)),
        )
    }
}

pub(crate) fn file_name_of(path: &Path) -> String {
    path.file_name()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned())
}

/// One record's bytes (a `Scenario`) to a recording.
pub fn decode_record(data: &[u8], file_name: &str, index: u64, with_map: bool) -> Result<Recording, RecordProblem> {
    let scenario = Scenario::decode(data)?;
    let fallback = format!("{file_name}-{index:05}");
    Ok(scenario_to_recording(&scenario, &fallback, with_map)?)
}

/// Every scene of a file, in order (the whole file's recordings in memory:
/// for small files; stream with [`ScenarioReader`] otherwise).
pub fn read_file(path: &Path) -> Result<Vec<Recording>, ReadError> {
    ScenarioReader::open(path, true)?
        .map(|r| r.map(|e| e.recording))
        .collect()
}

/// Every scene of in-memory TFRecord bytes; `path` names them in errors.
pub fn parse_bytes(bytes: &[u8], path: &Path) -> Result<Vec<Recording>, ReadError> {
    let records = RecordReader::new(bytes).with_remaining(bytes.len() as u64);
    ScenarioReader::from_records(records, path, true)
        .map(|r| r.map(|e| e.recording))
        .collect()
}

/// The record at `offset` (found by an earlier pass; `index` is its
/// position, for error messages and the fallback name).
pub fn read_record_at(path: &Path, offset: u64, index: u64, with_map: bool) -> Result<Recording, ReadError> {
    read_record_at_with(path, offset, index, with_map, decode_record)
}

/// [`read_record_at`] for records that `decode` reads.
pub fn read_record_at_with(
    path: &Path,
    offset: u64,
    index: u64,
    with_map: bool,
    decode: RecordDecoder,
) -> Result<Recording, ReadError> {
    let name = path.display().to_string();
    let io = |source| ReadError::Io {
        path: name.clone(),
        source,
    };
    let mut file = File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    file.seek(SeekFrom::Start(offset)).map_err(io)?;
    let mut records = RecordReader::new(BufReader::with_capacity(1 << 16, file))
        .starting_at(offset, index)
        .with_remaining(size.saturating_sub(offset));
    let record = match records.next() {
        Some(Ok(r)) => r,
        Some(Err(e)) => return Err(from_frame(&name, e)),
        None => {
            return Err(record_error(
                &name,
                index,
                offset,
                RecordProblem::Frame(FrameProblem::Truncated {
                    part: tfrecord::RecordPart::Header,
                    missing: tfrecord::HEADER_BYTES,
                }),
            ));
        }
    };
    decode(&record.data, &file_name_of(path), index, with_map).map_err(|p| record_error(&name, index, offset, p))
}

pub(crate) fn object_type(code: i32) -> ObjectType {
    match TrackObjectType::try_from(code) {
        Ok(TrackObjectType::TypeVehicle) => ObjectType::Vehicle,
        Ok(TrackObjectType::TypePedestrian) => ObjectType::Pedestrian,
        Ok(TrackObjectType::TypeCyclist) => ObjectType::Cyclist,
        _ => ObjectType::Other,
    }
}

pub(crate) fn object_type_code(kind: ObjectType) -> TrackObjectType {
    match kind {
        ObjectType::Vehicle => TrackObjectType::TypeVehicle,
        ObjectType::Pedestrian => TrackObjectType::TypePedestrian,
        ObjectType::Cyclist => TrackObjectType::TypeCyclist,
        ObjectType::Other => TrackObjectType::TypeOther,
    }
}

pub(crate) fn signal_state(code: i32) -> SignalState {
    use LaneSignalState::*;
    match LaneSignalState::try_from(code) {
        Ok(LaneStateStop | LaneStateArrowStop | LaneStateFlashingStop) => SignalState::Stop,
        Ok(LaneStateCaution | LaneStateArrowCaution | LaneStateFlashingCaution) => SignalState::Caution,
        Ok(LaneStateGo | LaneStateArrowGo) => SignalState::Go,
        _ => SignalState::Unknown,
    }
}

pub(crate) fn signal_state_code(state: SignalState) -> LaneSignalState {
    match state {
        SignalState::Unknown => LaneSignalState::LaneStateUnknown,
        SignalState::Stop => LaneSignalState::LaneStateStop,
        SignalState::Caution => LaneSignalState::LaneStateCaution,
        SignalState::Go => LaneSignalState::LaneStateGo,
    }
}

/// A speed limit as the reader returns it from stored mph (0 or no value:
/// none).
pub fn speed_limit_from_mph(mph: Option<f64>) -> Option<f64> {
    mph.filter(|m| m.is_finite() && *m > 0.0).map(|m| m * MPS_PER_MPH)
}

/// A lane speed limit as stored, mph.
pub fn speed_limit_to_mph(mps: Option<f64>) -> Option<f64> {
    mps.map(|v| v / MPS_PER_MPH)
}

/// A heading as stored (f32) and read back (wrapped).
pub fn stored_heading(yaw: f64) -> f64 {
    wrap_angle(f64::from(yaw as f32))
}

/// A float field as stored (f32) and read back.
pub fn stored_f32(v: f64) -> f64 {
    f64::from(v as f32)
}

fn points_of(points: &[MapPoint]) -> Vec<[f64; 2]> {
    points
        .iter()
        .filter(|p| is_plausible(p.x) && is_plausible(p.y))
        .map(|p| [p.x, p.y])
        .collect()
}

fn map_point(p: [f64; 2]) -> MapPoint {
    MapPoint {
        x: p[0],
        y: p[1],
        z: 0.0,
    }
}

/// A decoded `Scenario` as a recording named by its `scenario_id` (or
/// `fallback_name` when it has none); `with_map: false` leaves the map
/// empty. Errors say what is inconsistent.
pub fn scenario_to_recording(s: &Scenario, fallback_name: &str, with_map: bool) -> Result<Recording, ScenarioError> {
    if s.tracks.is_empty() {
        return Err(ScenarioError::NoTracks);
    }
    let num_steps = s.tracks[0].states.len();
    if num_steps == 0 {
        return Err(ScenarioError::NoStates);
    }
    if !s.timestamps_seconds.is_empty() && s.timestamps_seconds.len() != num_steps {
        return Err(ScenarioError::Timestamps {
            timestamps: s.timestamps_seconds.len(),
            steps: num_steps,
        });
    }
    let current_index = match s.current_time_index {
        None => WOMD_CURRENT_INDEX.min(num_steps - 1),
        Some(k) if k >= 0 && (k as usize) < num_steps => k as usize,
        Some(k) => {
            return Err(ScenarioError::CurrentIndex {
                index: k,
                steps: num_steps,
            });
        }
    };
    let mut objects = Vec::with_capacity(s.tracks.len());
    let mut log = Trajectories::new(s.tracks.len(), num_steps);
    let mut zero_sizes = 0usize;
    for (i, track) in s.tracks.iter().enumerate() {
        if track.states.len() != num_steps {
            return Err(ScenarioError::TrackLength {
                track: i,
                id: track.id,
                states: track.states.len(),
                steps: num_steps,
            });
        }
        for (t, st) in track.states.iter().enumerate() {
            let values = [
                st.center_x,
                st.center_y,
                f64::from(st.heading),
                f64::from(st.velocity_x),
                f64::from(st.velocity_y),
            ];
            if st.valid && values.iter().all(|&v| is_plausible(v)) {
                log.set(
                    i,
                    t,
                    harness_core::ObjectState {
                        x: st.center_x,
                        y: st.center_y,
                        yaw: wrap_angle(f64::from(st.heading)),
                        vx: f64::from(st.velocity_x),
                        vy: f64::from(st.velocity_y),
                    },
                );
            }
        }
        let kind = object_type(track.object_type);
        let sized = if log.is_valid(i, current_index) {
            Some(current_index)
        } else {
            (0..num_steps).find(|&t| log.is_valid(i, t))
        };
        let ever_valid = sized.is_some();
        let size_state = &track.states[sized.unwrap_or(0)];
        let (length, width) = (f64::from(size_state.length), f64::from(size_state.width));
        if ever_valid && !(length.is_finite() && width.is_finite() && length >= 0.0 && width >= 0.0) {
            return Err(ScenarioError::InvalidSize {
                track: i,
                id: track.id,
                length,
                width,
            });
        }
        // As in womd_json: a zero size stays zero (Waymax's overlap never
        // counts such a box); only pictures impute one.
        if ever_valid && (length == 0.0 || width == 0.0) {
            zero_sizes += 1;
        }
        let height = f64::from(size_state.height);
        objects.push(ObjectInfo {
            id: i64::from(track.id),
            kind,
            // NaN sizes of never-valid objects become 0 (`max` drops NaN).
            length: length.max(0.0),
            width: width.max(0.0),
            height: if height.is_finite() { height } else { 0.0 },
        });
    }
    let sdc = match s.sdc_track_index {
        Some(k) if k >= 0 && (k as usize) < objects.len() => Some(k as usize),
        Some(k) => {
            return Err(ScenarioError::SdcIndex {
                index: k,
                tracks: objects.len(),
            });
        }
        None => None,
    };
    let mut map = Vec::new();
    let mut flipped = 0;
    if with_map {
        map = s.map_features.iter().filter_map(map_polyline).collect();
        flipped = orient_road_edges(&mut map);
    }
    let traffic_lights = traffic_lights(&s.dynamic_map_states, num_steps)?;
    let mut tags = vec![FORMAT_TAG.to_string()];
    if flipped > 0 {
        tags.push(format!("road-edges-reversed:{flipped}"));
    }
    if zero_sizes > 0 {
        tags.push(format!("{ZERO_SIZE_TAG}:{zero_sizes}"));
    }
    let name = if s.scenario_id.is_empty() {
        fallback_name.to_string()
    } else {
        s.scenario_id.clone()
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

/// One map feature as a polyline; None for features without points or of
/// no known kind.
fn map_polyline(f: &MapFeature) -> Option<MapPolyline> {
    let (kind, points) = match f.feature_data.as_ref()? {
        FeatureData::Lane(lane) => {
            let kind = match LaneType::try_from(lane.r#type) {
                Ok(LaneType::TypeFreeway) => MapFeatureKind::LaneFreeway,
                Ok(LaneType::TypeBikeLane) => MapFeatureKind::LaneBikeLane,
                _ => MapFeatureKind::LaneSurfaceStreet,
            };
            (kind, &lane.polyline)
        }
        FeatureData::RoadLine(line) => {
            // Roadgraph codes 6..13 are the RoadLineType values 1..8.
            let kind = match u8::try_from(line.r#type) {
                Ok(code @ 1..=8) => MapFeatureKind::from_womd_code(code + 5),
                _ => MapFeatureKind::RoadLineBrokenSingleWhite,
            };
            (kind, &line.polyline)
        }
        FeatureData::RoadEdge(edge) => {
            let kind = if edge.r#type == ROAD_EDGE_MEDIAN {
                MapFeatureKind::RoadEdgeMedian
            } else {
                MapFeatureKind::RoadEdgeBoundary
            };
            (kind, &edge.polyline)
        }
        FeatureData::StopSign(sign) => {
            let points = points_of(sign.position.as_slice());
            return (!points.is_empty()).then(|| MapPolyline::new(f.id, MapFeatureKind::StopSign, points));
        }
        FeatureData::Crosswalk(p) => (MapFeatureKind::Crosswalk, &p.polygon),
        FeatureData::SpeedBump(p) => (MapFeatureKind::SpeedBump, &p.polygon),
        FeatureData::Driveway(p) => (MapFeatureKind::Driveway, &p.polygon),
    };
    let points = points_of(points);
    if points.is_empty() {
        return None;
    }
    let mut polyline = MapPolyline::new(f.id, kind, points);
    if let Some(FeatureData::Lane(lane)) = &f.feature_data {
        polyline.speed_limit = speed_limit_from_mph(lane.speed_limit_mph);
        polyline.entry_lanes = lane.entry_lanes.clone();
        polyline.exit_lanes = lane.exit_lanes.clone();
        polyline.left_neighbors = lane.left_neighbors.iter().map(|n| n.feature_id).collect();
        polyline.right_neighbors = lane.right_neighbors.iter().map(|n| n.feature_id).collect();
    }
    Some(polyline)
}

/// One light per lane, in order of first appearance: its state at each
/// step (unknown where the lane is not listed) and its first finite stop
/// point; a lane never given a stop point has no light (as in womd_json).
fn traffic_lights(states: &[DynamicMapState], num_steps: usize) -> Result<Vec<TrafficLight>, ScenarioError> {
    let mut order: Vec<i64> = Vec::new();
    let mut by_lane: BTreeMap<i64, (Option<[f64; 2]>, Vec<SignalState>)> = BTreeMap::new();
    for (t, step) in states.iter().enumerate().take(num_steps) {
        for lane_state in &step.lane_states {
            if !by_lane.contains_key(&lane_state.lane) {
                if (order.len() + 1).saturating_mul(num_steps) > MAX_SIGNAL_CELLS {
                    return Err(ScenarioError::TooManySignals {
                        lanes: order.len(),
                        steps: num_steps,
                    });
                }
                order.push(lane_state.lane);
                by_lane.insert(lane_state.lane, (None, vec![SignalState::Unknown; num_steps]));
            }
            let Some(entry) = by_lane.get_mut(&lane_state.lane) else {
                continue;
            };
            entry.1[t] = signal_state(lane_state.state);
            if entry.0.is_none()
                && let Some(p) = lane_state.stop_point
                && is_plausible(p.x)
                && is_plausible(p.y)
            {
                entry.0 = Some([p.x, p.y]);
            }
        }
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

/// A scene as a WOMD `Scenario` (see the module doc for what is rounded
/// and what is not stored).
pub fn scene_to_scenario(scene: &Scene) -> Result<Scenario, WriteError> {
    let unrepresentable = |message: String| WriteError::Unrepresentable {
        scene: scene.id.clone(),
        message,
    };
    scene.validate().map_err(|e| unrepresentable(e.to_string()))?;
    let num_steps = scene.num_steps();
    let log = &scene.log;
    let mut tracks = Vec::with_capacity(scene.objects.len());
    for (i, o) in scene.objects.iter().enumerate() {
        let id = i32::try_from(o.id)
            .map_err(|_| unrepresentable(format!("object {i} id {} does not fit WOMD's int32 track id", o.id)))?;
        let (length, width, height) = (o.length as f32, o.width as f32, o.height as f32);
        let states = (0..num_steps)
            .map(|t| {
                // Every state carries the object's size (so a never-valid
                // object keeps it); invalid states carry nothing else.
                let mut state = ObjectState {
                    length,
                    width,
                    height,
                    ..ObjectState::default()
                };
                if log.is_valid(i, t) {
                    let k = log.idx(i, t);
                    state.center_x = log.x[k];
                    state.center_y = log.y[k];
                    state.heading = log.yaw[k] as f32;
                    state.velocity_x = log.vx[k] as f32;
                    state.velocity_y = log.vy[k] as f32;
                    state.valid = true;
                }
                state
            })
            .collect();
        tracks.push(Track {
            id,
            object_type: object_type_code(o.kind) as i32,
            states,
        });
    }
    let lengths: BTreeMap<i64, usize> = scene.map.iter().map(|p| (p.id, p.points.len())).collect();
    let mut map_features = Vec::with_capacity(scene.map.len());
    for (r, p) in scene.map.iter().enumerate() {
        map_features.push(
            map_feature(p, &lengths).map_err(|m| unrepresentable(format!("map polyline {r} (id {}): {m}", p.id)))?,
        );
    }
    let dynamic_map_states = (0..num_steps)
        .map(|t| DynamicMapState {
            lane_states: scene
                .traffic_lights
                .iter()
                .map(|light| TrafficSignalLaneState {
                    lane: light.lane_id,
                    state: signal_state_code(light.states.get(t).copied().unwrap_or(SignalState::Unknown)) as i32,
                    stop_point: Some(map_point(light.stop_point)),
                })
                .collect(),
        })
        .collect();
    Ok(Scenario {
        scenario_id: scene.id.clone(),
        timestamps_seconds: (0..num_steps).map(|t| t as f64 * STEP_SECONDS).collect(),
        current_time_index: Some(scene.current_index as i32),
        tracks,
        dynamic_map_states,
        map_features,
        sdc_track_index: Some(scene.sdc as i32),
        objects_of_interest: Vec::new(),
        tracks_to_predict: Vec::new(),
    })
}

fn map_feature(p: &MapPolyline, lengths: &BTreeMap<i64, usize>) -> Result<MapFeature, String> {
    use MapFeatureKind::*;
    let polyline = || p.points.iter().copied().map(map_point).collect::<Vec<_>>();
    let neighbours = |ids: &[i64]| {
        ids.iter()
            .map(|&id| LaneNeighbor {
                feature_id: id,
                self_start_index: 0,
                self_end_index: p.points.len().saturating_sub(1) as i32,
                neighbor_start_index: 0,
                neighbor_end_index: lengths.get(&id).map_or(0, |n| n.saturating_sub(1)) as i32,
            })
            .collect()
    };
    let data = match p.kind {
        LaneFreeway | LaneSurfaceStreet | LaneBikeLane => FeatureData::Lane(LaneCenter {
            speed_limit_mph: speed_limit_to_mph(p.speed_limit),
            r#type: match p.kind {
                LaneFreeway => LaneType::TypeFreeway,
                LaneBikeLane => LaneType::TypeBikeLane,
                _ => LaneType::TypeSurfaceStreet,
            } as i32,
            interpolating: false,
            polyline: polyline(),
            entry_lanes: p.entry_lanes.clone(),
            exit_lanes: p.exit_lanes.clone(),
            left_neighbors: neighbours(&p.left_neighbors),
            right_neighbors: neighbours(&p.right_neighbors),
        }),
        RoadLineBrokenSingleWhite
        | RoadLineSolidSingleWhite
        | RoadLineSolidDoubleWhite
        | RoadLineBrokenSingleYellow
        | RoadLineBrokenDoubleYellow
        | RoadLineSolidSingleYellow
        | RoadLineSolidDoubleYellow
        | RoadLinePassingDoubleYellow => FeatureData::RoadLine(RoadLine {
            r#type: i32::from(p.kind.womd_code()) - 5,
            polyline: polyline(),
        }),
        RoadEdgeBoundary | RoadEdgeMedian => FeatureData::RoadEdge(RoadEdge {
            r#type: if p.kind == RoadEdgeMedian {
                ROAD_EDGE_MEDIAN
            } else {
                ROAD_EDGE_BOUNDARY
            },
            polyline: polyline(),
        }),
        StopSign => match p.points.as_slice() {
            [point] => FeatureData::StopSign(super::womd_proto::StopSign {
                lane: Vec::new(),
                position: Some(map_point(*point)),
            }),
            points => {
                return Err(format!(
                    "a stop sign is one point in WOMD, this one has {}",
                    points.len()
                ));
            }
        },
        Crosswalk => FeatureData::Crosswalk(Polygon { polygon: polyline() }),
        SpeedBump => FeatureData::SpeedBump(Polygon { polygon: polyline() }),
        Driveway => FeatureData::Driveway(Polygon { polygon: polyline() }),
        Unknown => return Err("WOMD has no map feature of unknown kind".into()),
    };
    Ok(MapFeature {
        id: p.id,
        feature_data: Some(data),
    })
}

/// One scene as a framed TFRecord record.
pub fn encode_scene(scene: &Scene) -> Result<Vec<u8>, WriteError> {
    let data = scene_to_scenario(scene)?.encode_to_vec();
    let mut out = Vec::with_capacity(tfrecord::framed_len(data.len() as u64) as usize);
    tfrecord::write_record(&mut out, &data).map_err(|source| WriteError::Io {
        path: "<memory>".into(),
        source,
    })?;
    Ok(out)
}

/// Writes scenes to a stream, one record each, in order; returns the bytes
/// written. `path` names the stream in errors.
pub fn write_scenes<'a, W: Write>(
    out: &mut W,
    scenes: impl IntoIterator<Item = &'a Scene>,
    path: &str,
) -> Result<u64, WriteError> {
    write_encoded(out, scenes, path, |s| Ok(scene_to_scenario(s)?.encode_to_vec()))
}

/// Frames each scene's encoding (`encode`) as one TFRecord record; returns
/// the bytes written. Shared by the Scenario and tf.Example writers.
pub(crate) fn write_encoded<'a, W: Write>(
    out: &mut W,
    scenes: impl IntoIterator<Item = &'a Scene>,
    path: &str,
    encode: impl Fn(&Scene) -> Result<Vec<u8>, WriteError>,
) -> Result<u64, WriteError> {
    let mut written = 0;
    for scene in scenes {
        let data = encode(scene)?;
        tfrecord::write_record(out, &data).map_err(|source| WriteError::Io {
            path: path.to_string(),
            source,
        })?;
        written += tfrecord::framed_len(data.len() as u64);
    }
    Ok(written)
}

/// Writes scenes to a TFRecord file, replacing it only once every scene
/// is written (a temporary file beside it is renamed); returns its size.
pub fn write_file<'a>(path: &Path, scenes: impl IntoIterator<Item = &'a Scene>) -> Result<u64, WriteError> {
    write_encoded_file(path, scenes, |s| Ok(scene_to_scenario(s)?.encode_to_vec()))
}

/// `write_encoded` into `path` through harness-core's atomic file.
pub(crate) fn write_encoded_file<'a>(
    path: &Path,
    scenes: impl IntoIterator<Item = &'a Scene>,
    encode: impl Fn(&Scene) -> Result<Vec<u8>, WriteError>,
) -> Result<u64, WriteError> {
    let name = path.display().to_string();
    let io = |source| WriteError::Io {
        path: name.clone(),
        source,
    };
    // harness-core's atomic file: dropped on an error, it removes itself.
    let mut out = harness_core::fsio::AtomicFile::create(path).map_err(io)?;
    let written = write_encoded(&mut out, scenes, &name, encode)?;
    out.commit().map_err(io)?;
    Ok(written)
}

/// The scene the reader returns for `scene` after a write, less what the
/// format does not store (id, source, tags, route): f32 headings (wrapped),
/// velocities and sizes, speed limits through mph, invalid steps zeroed,
/// traffic-light states one per step.
pub fn as_stored(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    for o in s.objects.iter_mut() {
        o.length = stored_f32(o.length).max(0.0);
        o.width = stored_f32(o.width).max(0.0);
        o.height = stored_f32(o.height);
    }
    let log = &mut s.log;
    for k in 0..log.valid.len() {
        if log.valid[k] {
            log.yaw[k] = stored_heading(log.yaw[k]);
            log.vx[k] = stored_f32(log.vx[k]);
            log.vy[k] = stored_f32(log.vy[k]);
        } else {
            (log.x[k], log.y[k], log.yaw[k], log.vx[k], log.vy[k]) = (0.0, 0.0, 0.0, 0.0, 0.0);
        }
    }
    for p in &mut s.map {
        p.speed_limit = speed_limit_from_mph(speed_limit_to_mph(p.speed_limit));
    }
    for light in &mut s.traffic_lights {
        light.states.resize(s.log.num_steps, SignalState::Unknown);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tfrecord_names() {
        for ok in [
            "a.tfrecord",
            "training.tfrecord-00000-of-01000",
            "validation_interactive.tfrecord-00149-of-00150",
        ] {
            assert!(is_tfrecord_name(ok), "{ok}");
        }
        for no in [
            "tfrecord-00000-of-01000_325.json",
            "a.tfrecord.json",
            "a.tfrecord-1",
            "a.tfrecord-x-of-2",
            "a.tfrecords",
            "tfrecord",
        ] {
            assert!(!is_tfrecord_name(no), "{no}");
        }
    }

    #[test]
    fn too_many_signalled_lanes_are_refused_not_allocated() {
        let track = Track {
            id: 1,
            object_type: TrackObjectType::TypeVehicle as i32,
            states: vec![ObjectState::default(); 1000],
        };
        let lanes = (0..20_000)
            .map(|lane| TrafficSignalLaneState {
                lane,
                state: 0,
                stop_point: None,
            })
            .collect();
        let s = Scenario {
            tracks: vec![track],
            dynamic_map_states: vec![DynamicMapState { lane_states: lanes }],
            ..Scenario::default()
        };
        let e = scenario_to_recording(&s, "x", true).unwrap_err();
        assert!(matches!(e, ScenarioError::TooManySignals { .. }), "{e}");
        assert!(e.to_string().contains("signalled lanes"), "{e}");
    }

    #[test]
    fn speed_limits_and_types_map_both_ways() {
        assert_eq!(speed_limit_from_mph(Some(25.0)), Some(25.0 * 0.44704));
        assert_eq!(speed_limit_from_mph(Some(0.0)), None);
        assert_eq!(speed_limit_from_mph(None), None);
        for kind in [
            ObjectType::Vehicle,
            ObjectType::Pedestrian,
            ObjectType::Cyclist,
            ObjectType::Other,
        ] {
            assert_eq!(object_type(object_type_code(kind) as i32), kind);
        }
        assert_eq!(object_type(0), ObjectType::Other);
        assert_eq!(object_type(99), ObjectType::Other);
        for s in [
            SignalState::Unknown,
            SignalState::Stop,
            SignalState::Caution,
            SignalState::Go,
        ] {
            assert_eq!(signal_state(signal_state_code(s) as i32), s);
        }
        assert_eq!(
            signal_state(LaneSignalState::LaneStateArrowStop as i32),
            SignalState::Stop
        );
        assert_eq!(
            signal_state(LaneSignalState::LaneStateFlashingCaution as i32),
            SignalState::Caution
        );
        assert_eq!(signal_state(LaneSignalState::LaneStateArrowGo as i32), SignalState::Go);
    }
}
