//! The road model shared by the family builders and the traffic model: a
//! lane graph (lane centres with speed limits, successors, neighbours,
//! signals), the static map features that go into `Scene.map` (road lines,
//! road edges oriented with the road on their left, crosswalks), signal
//! timelines, and the plan of where traffic and the SDC start. Family
//! builders (`freeway`, `intersection`) produce a `Road`; `traffic` drives
//! on it; `assemble` turns it into WOMD polylines.

use crate::path::LanePath;
use harness_core::scene::{MapFeatureKind, MapPolyline, SignalState};

/// The road families of the corpus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    Straight,
    Curved,
    Merge,
    Intersection,
}

impl Family {
    pub fn tag(self) -> &'static str {
        match self {
            Family::Straight => "family:straight",
            Family::Curved => "family:curved",
            Family::Merge => "family:merge",
            Family::Intersection => "family:intersection",
        }
    }
}

/// What a lane does at an intersection (tags and route choice).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Movement {
    None,
    Straight,
    Left,
    Right,
}

/// A lane of the lane graph. Indices (`u32`) refer to `Road::lanes`.
#[derive(Clone, Debug)]
pub struct Lane {
    pub path: LanePath,
    pub kind: MapFeatureKind,
    /// m/s.
    pub speed_limit: f64,
    pub successors: Vec<u32>,
    pub predecessors: Vec<u32>,
    pub left: Option<u32>,
    pub right: Option<u32>,
    /// Traffic must leave this lane by a lane change before its end
    /// (acceleration lane): the end acts as a stationary obstacle.
    pub dead_end: bool,
    /// Vehicles may start lane changes out of this lane.
    pub changes_out: bool,
    /// Vehicles may change into this lane.
    pub changes_in: bool,
    /// Signal (index into `Road::signals`) controlling entry at its start.
    pub signal: Option<u32>,
    /// Index of the lane's first point in the samples of the reference
    /// curve it was offset from; neighbours share the reference, so this
    /// turns a segment index into a projection hint on a neighbour.
    pub ref_index0: i64,
    pub movement: Movement,
}

impl Lane {
    pub fn new(path: LanePath, kind: MapFeatureKind, speed_limit: f64) -> Self {
        Self {
            path,
            kind,
            speed_limit,
            successors: Vec::new(),
            predecessors: Vec::new(),
            left: None,
            right: None,
            dead_end: false,
            changes_out: true,
            changes_in: true,
            signal: None,
            ref_index0: 0,
            movement: Movement::None,
        }
    }
}

/// A traffic signal: the lane it controls, the stop point (the lane's
/// start, on the stop line) and its state at every simulated step.
#[derive(Clone, Debug)]
pub struct Signal {
    pub lane: u32,
    pub stop_point: [f64; 2],
    pub states: Vec<SignalState>,
}

/// Where initial traffic may be placed: arc-length interval of a lane.
#[derive(Clone, Copy, Debug)]
pub struct SpawnZone {
    pub lane: u32,
    pub s_lo: f64,
    pub s_hi: f64,
}

/// Where the planned SDC starts (at the beginning of burn-in) and which
/// lanes it will drive.
#[derive(Clone, Debug)]
pub struct SdcPlan {
    pub route: Vec<u32>,
    pub s: f64,
    pub speed: f64,
    /// Tags describing its manoeuvre ("maneuver:left_turn", ...).
    pub tags: Vec<&'static str>,
}

/// A generated road with its traffic plan.
#[derive(Clone, Debug)]
pub struct Road {
    pub family: Family,
    pub lanes: Vec<Lane>,
    /// Non-lane map features, ids already assigned after the lanes'.
    pub features: Vec<MapPolyline>,
    pub signals: Vec<Signal>,
    pub spawn: Vec<SpawnZone>,
    pub sdc: SdcPlan,
    /// Surface street (lower truck share, intersection behaviour).
    pub street: bool,
}

impl Road {
    /// Map id of lane `i` (lanes come first in the map, ids from 1).
    #[inline]
    pub fn lane_id(i: u32) -> i64 {
        i as i64 + 1
    }

    pub fn connect(lanes: &mut [Lane], from: u32, to: u32) {
        lanes[from as usize].successors.push(to);
        lanes[to as usize].predecessors.push(from);
    }

    pub fn neighbours(lanes: &mut [Lane], left: u32, right: u32) {
        lanes[left as usize].right = Some(right);
        lanes[right as usize].left = Some(left);
    }
}

/// Collects non-lane polylines with consecutive ids after the lanes'.
pub struct FeatureBuilder {
    next_id: i64,
    pub features: Vec<MapPolyline>,
}

impl FeatureBuilder {
    pub fn new(num_lanes: usize) -> Self {
        Self {
            next_id: num_lanes as i64 + 1,
            features: Vec::new(),
        }
    }

    pub fn push(&mut self, kind: MapFeatureKind, points: Vec<[f64; 2]>) {
        if points.len() >= 2 {
            self.features.push(MapPolyline::new(self.next_id, kind, points));
            self.next_id += 1;
        }
    }
}
