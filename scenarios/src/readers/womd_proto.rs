//! The WOMD `Scenario` protobuf (waymo.open_dataset, proto2), hand-written
//! as prost messages from the field numbers of
//! shared/design/WOMD_FORMAT.md, so no protoc runs at build time. Only the
//! fields the harness reads or writes are declared: prost skips unknown
//! fields on decode, so the lidar and camera fields (12, 13) and a map
//! feature's lane boundaries pass through a read unharmed.
//!
//! proto2 presence matters for a few fields (a missing `sdc_track_index`
//! is not track 0, a missing speed limit is not 0 mph): those are
//! `Option`s. Other scalars use prost's plain form, which writes nothing
//! for a default value — the same bytes a proto2 reader decodes to that
//! default. Repeated scalars follow proto2's packing (unpacked unless the
//! .proto says `packed = true`); prost decodes either form.

/// One WOMD scene: 9.1 s of tracks at 10 Hz, the map and signal states.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Scenario {
    #[prost(string, tag = "5")]
    pub scenario_id: String,
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub timestamps_seconds: Vec<f64>,
    #[prost(int32, optional, tag = "10")]
    pub current_time_index: Option<i32>,
    #[prost(message, repeated, tag = "2")]
    pub tracks: Vec<Track>,
    #[prost(message, repeated, tag = "7")]
    pub dynamic_map_states: Vec<DynamicMapState>,
    #[prost(message, repeated, tag = "8")]
    pub map_features: Vec<MapFeature>,
    #[prost(int32, optional, tag = "6")]
    pub sdc_track_index: Option<i32>,
    #[prost(int32, repeated, packed = "false", tag = "4")]
    pub objects_of_interest: Vec<i32>,
    #[prost(message, repeated, tag = "11")]
    pub tracks_to_predict: Vec<RequiredPrediction>,
}

/// The states of one object at every step.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Track {
    #[prost(int32, tag = "1")]
    pub id: i32,
    #[prost(enumeration = "TrackObjectType", tag = "2")]
    pub object_type: i32,
    #[prost(message, repeated, tag = "3")]
    pub states: Vec<ObjectState>,
}

/// `Track.ObjectType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum TrackObjectType {
    TypeUnset = 0,
    TypeVehicle = 1,
    TypePedestrian = 2,
    TypeCyclist = 3,
    TypeOther = 4,
}

/// One object at one step. Position is double; size, heading and velocity
/// are float (f32) in WOMD.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ObjectState {
    #[prost(double, tag = "2")]
    pub center_x: f64,
    #[prost(double, tag = "3")]
    pub center_y: f64,
    #[prost(double, tag = "4")]
    pub center_z: f64,
    #[prost(float, tag = "5")]
    pub length: f32,
    #[prost(float, tag = "6")]
    pub width: f32,
    #[prost(float, tag = "7")]
    pub height: f32,
    #[prost(float, tag = "8")]
    pub heading: f32,
    #[prost(float, tag = "9")]
    pub velocity_x: f32,
    #[prost(float, tag = "10")]
    pub velocity_y: f32,
    #[prost(bool, tag = "11")]
    pub valid: bool,
}

/// A track the WOMD motion-prediction challenge scores.
#[derive(Clone, PartialEq, prost::Message)]
pub struct RequiredPrediction {
    #[prost(int32, tag = "1")]
    pub track_index: i32,
    #[prost(int32, tag = "2")]
    pub difficulty: i32,
}

/// Signal states at one step.
#[derive(Clone, PartialEq, prost::Message)]
pub struct DynamicMapState {
    #[prost(message, repeated, tag = "1")]
    pub lane_states: Vec<TrafficSignalLaneState>,
}

/// The signal controlling one lane at one step.
#[derive(Clone, PartialEq, prost::Message)]
pub struct TrafficSignalLaneState {
    #[prost(int64, tag = "1")]
    pub lane: i64,
    #[prost(enumeration = "LaneSignalState", tag = "2")]
    pub state: i32,
    #[prost(message, optional, tag = "3")]
    pub stop_point: Option<MapPoint>,
}

/// `TrafficSignalLaneState.State`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum LaneSignalState {
    LaneStateUnknown = 0,
    LaneStateArrowStop = 1,
    LaneStateArrowCaution = 2,
    LaneStateArrowGo = 3,
    LaneStateStop = 4,
    LaneStateCaution = 5,
    LaneStateGo = 6,
    LaneStateFlashingStop = 7,
    LaneStateFlashingCaution = 8,
}

/// One map element.
#[derive(Clone, PartialEq, prost::Message)]
pub struct MapFeature {
    #[prost(int64, tag = "1")]
    pub id: i64,
    #[prost(oneof = "FeatureData", tags = "3, 4, 5, 7, 8, 9, 10")]
    pub feature_data: Option<FeatureData>,
}

/// `MapFeature.feature_data`.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum FeatureData {
    #[prost(message, tag = "3")]
    Lane(LaneCenter),
    #[prost(message, tag = "4")]
    RoadLine(RoadLine),
    #[prost(message, tag = "5")]
    RoadEdge(RoadEdge),
    #[prost(message, tag = "7")]
    StopSign(StopSign),
    #[prost(message, tag = "8")]
    Crosswalk(Polygon),
    #[prost(message, tag = "9")]
    SpeedBump(Polygon),
    #[prost(message, tag = "10")]
    Driveway(Polygon),
}

#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct MapPoint {
    #[prost(double, tag = "1")]
    pub x: f64,
    #[prost(double, tag = "2")]
    pub y: f64,
    #[prost(double, tag = "3")]
    pub z: f64,
}

/// A lane centre line with its graph.
#[derive(Clone, PartialEq, prost::Message)]
pub struct LaneCenter {
    #[prost(double, optional, tag = "1")]
    pub speed_limit_mph: Option<f64>,
    #[prost(enumeration = "LaneType", tag = "2")]
    pub r#type: i32,
    #[prost(bool, tag = "3")]
    pub interpolating: bool,
    #[prost(message, repeated, tag = "8")]
    pub polyline: Vec<MapPoint>,
    #[prost(int64, repeated, packed = "true", tag = "9")]
    pub entry_lanes: Vec<i64>,
    #[prost(int64, repeated, packed = "true", tag = "10")]
    pub exit_lanes: Vec<i64>,
    #[prost(message, repeated, tag = "11")]
    pub left_neighbors: Vec<LaneNeighbor>,
    #[prost(message, repeated, tag = "12")]
    pub right_neighbors: Vec<LaneNeighbor>,
}

/// `LaneCenter.LaneType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum LaneType {
    TypeUndefined = 0,
    TypeFreeway = 1,
    TypeSurfaceStreet = 2,
    TypeBikeLane = 3,
}

/// A lane beside another, over index ranges of both polylines.
#[derive(Clone, PartialEq, prost::Message)]
pub struct LaneNeighbor {
    #[prost(int64, tag = "1")]
    pub feature_id: i64,
    #[prost(int32, tag = "2")]
    pub self_start_index: i32,
    #[prost(int32, tag = "3")]
    pub self_end_index: i32,
    #[prost(int32, tag = "4")]
    pub neighbor_start_index: i32,
    #[prost(int32, tag = "5")]
    pub neighbor_end_index: i32,
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct RoadLine {
    /// WOMD `RoadLine.RoadLineType`: 0 unknown, 1..8 broken single white
    /// .. passing double yellow (the roadgraph codes 6..13 minus 5).
    #[prost(int32, tag = "1")]
    pub r#type: i32,
    #[prost(message, repeated, tag = "2")]
    pub polyline: Vec<MapPoint>,
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct RoadEdge {
    /// WOMD `RoadEdge.RoadEdgeType`: 0 unknown, 1 boundary, 2 median.
    #[prost(int32, tag = "1")]
    pub r#type: i32,
    #[prost(message, repeated, tag = "2")]
    pub polyline: Vec<MapPoint>,
}

#[derive(Clone, PartialEq, prost::Message)]
pub struct StopSign {
    #[prost(int64, repeated, packed = "false", tag = "1")]
    pub lane: Vec<i64>,
    #[prost(message, optional, tag = "2")]
    pub position: Option<MapPoint>,
}

/// Crosswalk, speed bump and driveway: a polygon.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Polygon {
    #[prost(message, repeated, tag = "1")]
    pub polygon: Vec<MapPoint>,
}

/// `RoadEdge.RoadEdgeType` median.
pub const ROAD_EDGE_MEDIAN: i32 = 2;
/// `RoadEdge.RoadEdgeType` boundary.
pub const ROAD_EDGE_BOUNDARY: i32 = 1;
