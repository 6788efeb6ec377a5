//! The WOMD-shaped scene model every source converts into and the simulator
//! reads: objects with type and size, their logged states as a struct of
//! arrays shaped (num_objects, num_steps) with a validity mask, the SDC, the
//! current index, map polylines with WOMD feature types and lane
//! connectivity, traffic-light states per lane per step and the ego route.
//! Invalid steps are masked, never zero-filled into metrics.

use crate::geometry::OrientedBox;
use serde::{Deserialize, Serialize};

/// WOMD object type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectType {
    Vehicle,
    Pedestrian,
    Cyclist,
    Other,
}

impl ObjectType {
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectType::Vehicle => "vehicle",
            ObjectType::Pedestrian => "pedestrian",
            ObjectType::Cyclist => "cyclist",
            ObjectType::Other => "other",
        }
    }

    /// A typical (length, width) of the type, m: what pictures draw for an
    /// object logged with a zero size. Never used by a metric.
    pub fn typical_size(self) -> (f64, f64) {
        match self {
            ObjectType::Vehicle => (4.5, 2.0),
            ObjectType::Pedestrian => (0.8, 0.8),
            ObjectType::Cyclist => (1.8, 0.7),
            ObjectType::Other => (1.0, 1.0),
        }
    }
}

/// Static per-object information. `length` and `width` are the logged
/// size as it is, zero included (GPUDrive/Nocturne conversions lost the
/// size of some objects): the overlap metric uses them, and under its
/// separating-axis rule a zero-length or zero-width box never overlaps, as
/// in Waymax. Pictures use [`ObjectInfo::display_size`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectInfo {
    pub id: i64,
    pub kind: ObjectType,
    pub length: f64,
    pub width: f64,
    pub height: f64,
}

impl ObjectInfo {
    /// The size to draw: the logged one, or the type's typical size when
    /// the log has a zero length or width (so the object stays visible).
    /// Display only; metrics and planners use `length` and `width`.
    pub fn display_size(&self) -> (f64, f64) {
        if self.length > 0.0 && self.width > 0.0 {
            (self.length, self.width)
        } else {
            self.kind.typical_size()
        }
    }
}

/// Logged (or simulated) states as a struct of arrays, row-major:
/// element (object i, step t) is at `i * num_steps + t`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectories {
    pub num_objects: usize,
    pub num_steps: usize,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub yaw: Vec<f64>,
    pub vx: Vec<f64>,
    pub vy: Vec<f64>,
    pub valid: Vec<bool>,
}

impl Trajectories {
    /// All-invalid trajectories of shape (num_objects, num_steps).
    pub fn new(num_objects: usize, num_steps: usize) -> Self {
        let n = num_objects * num_steps;
        Self {
            num_objects,
            num_steps,
            x: vec![0.0; n],
            y: vec![0.0; n],
            yaw: vec![0.0; n],
            vx: vec![0.0; n],
            vy: vec![0.0; n],
            valid: vec![false; n],
        }
    }

    #[inline]
    pub fn idx(&self, object: usize, step: usize) -> usize {
        object * self.num_steps + step
    }

    #[inline]
    pub fn is_valid(&self, object: usize, step: usize) -> bool {
        step < self.num_steps && self.valid[self.idx(object, step)]
    }

    /// State of one object at one step (whatever its validity).
    #[inline]
    pub fn state(&self, object: usize, step: usize) -> crate::ObjectState {
        let i = self.idx(object, step);
        crate::ObjectState {
            x: self.x[i],
            y: self.y[i],
            yaw: self.yaw[i],
            vx: self.vx[i],
            vy: self.vy[i],
        }
    }

    /// Writes a valid state.
    #[inline]
    pub fn set(&mut self, object: usize, step: usize, s: crate::ObjectState) {
        let i = self.idx(object, step);
        self.x[i] = s.x;
        self.y[i] = s.y;
        self.yaw[i] = s.yaw;
        self.vx[i] = s.vx;
        self.vy[i] = s.vy;
        self.valid[i] = true;
    }
}

/// WOMD map feature types (the numeric codes of the WOMD roadgraph).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapFeatureKind {
    LaneFreeway,
    LaneSurfaceStreet,
    LaneBikeLane,
    RoadLineBrokenSingleWhite,
    RoadLineSolidSingleWhite,
    RoadLineSolidDoubleWhite,
    RoadLineBrokenSingleYellow,
    RoadLineBrokenDoubleYellow,
    RoadLineSolidSingleYellow,
    RoadLineSolidDoubleYellow,
    RoadLinePassingDoubleYellow,
    RoadEdgeBoundary,
    RoadEdgeMedian,
    StopSign,
    Crosswalk,
    SpeedBump,
    Driveway,
    Unknown,
}

impl MapFeatureKind {
    /// The WOMD roadgraph type code.
    pub fn womd_code(self) -> u8 {
        use MapFeatureKind::*;
        match self {
            Unknown => 0,
            LaneFreeway => 1,
            LaneSurfaceStreet => 2,
            LaneBikeLane => 3,
            RoadLineBrokenSingleWhite => 6,
            RoadLineSolidSingleWhite => 7,
            RoadLineSolidDoubleWhite => 8,
            RoadLineBrokenSingleYellow => 9,
            RoadLineBrokenDoubleYellow => 10,
            RoadLineSolidSingleYellow => 11,
            RoadLineSolidDoubleYellow => 12,
            RoadLinePassingDoubleYellow => 13,
            RoadEdgeBoundary => 15,
            RoadEdgeMedian => 16,
            StopSign => 17,
            Crosswalk => 18,
            SpeedBump => 19,
            Driveway => 20,
        }
    }

    pub fn from_womd_code(code: u8) -> Self {
        use MapFeatureKind::*;
        match code {
            1 => LaneFreeway,
            2 => LaneSurfaceStreet,
            3 => LaneBikeLane,
            6 => RoadLineBrokenSingleWhite,
            7 => RoadLineSolidSingleWhite,
            8 => RoadLineSolidDoubleWhite,
            9 => RoadLineBrokenSingleYellow,
            10 => RoadLineBrokenDoubleYellow,
            11 => RoadLineSolidSingleYellow,
            12 => RoadLineSolidDoubleYellow,
            13 => RoadLinePassingDoubleYellow,
            15 => RoadEdgeBoundary,
            16 => RoadEdgeMedian,
            17 => StopSign,
            18 => Crosswalk,
            19 => SpeedBump,
            20 => Driveway,
            _ => Unknown,
        }
    }

    pub fn is_lane(self) -> bool {
        matches!(
            self,
            MapFeatureKind::LaneFreeway | MapFeatureKind::LaneSurfaceStreet | MapFeatureKind::LaneBikeLane
        )
    }

    /// Road edges are what the offroad metric measures against.
    pub fn is_road_edge(self) -> bool {
        matches!(self, MapFeatureKind::RoadEdgeBoundary | MapFeatureKind::RoadEdgeMedian)
    }
}

/// One map polyline. Lanes carry a speed limit and their connectivity (by
/// polyline id); road edges are oriented with the road on their left
/// (negative side of the SPEC offroad sign).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapPolyline {
    pub id: i64,
    pub kind: MapFeatureKind,
    pub points: Vec<[f64; 2]>,
    /// Lane speed limit in m/s.
    pub speed_limit: Option<f64>,
    pub entry_lanes: Vec<i64>,
    pub exit_lanes: Vec<i64>,
    pub left_neighbors: Vec<i64>,
    pub right_neighbors: Vec<i64>,
    /// Per-point directions as the source stored them (WOMD tf.Example's
    /// `roadgraph_samples/dir`), one per point; empty when the source has
    /// none and they derive from the points (`RoadEdgeIndex`). Offroad
    /// signs use the stored ones, as Waymax does.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dirs: Vec<[f64; 2]>,
}

impl MapPolyline {
    pub fn new(id: i64, kind: MapFeatureKind, points: Vec<[f64; 2]>) -> Self {
        Self {
            id,
            kind,
            points,
            speed_limit: None,
            entry_lanes: Vec::new(),
            exit_lanes: Vec::new(),
            left_neighbors: Vec::new(),
            right_neighbors: Vec::new(),
            dirs: Vec::new(),
        }
    }

    /// The direction of each point: the stored ones when there is one per
    /// point, else the unit vector to the next point (the last point
    /// repeats the last segment's; a zero-length segment gives [0, 0]).
    pub fn point_dirs(&self) -> Vec<[f64; 2]> {
        if self.dirs.len() == self.points.len() {
            return self.dirs.clone();
        }
        self.derived_dirs()
    }

    /// The directions derived from the points alone (see `point_dirs`).
    pub fn derived_dirs(&self) -> Vec<[f64; 2]> {
        let pts = &self.points;
        (0..pts.len())
            .map(|k| {
                let (a, b) = match (k.checked_sub(1), k + 1 < pts.len()) {
                    (_, true) => (pts[k], pts[k + 1]),
                    (Some(j), false) => (pts[j], pts[k]),
                    (None, false) => return [0.0, 0.0],
                };
                let d = [b[0] - a[0], b[1] - a[1]];
                let n = d[0].hypot(d[1]);
                if n > 0.0 { [d[0] / n, d[1] / n] } else { [0.0, 0.0] }
            })
            .collect()
    }
}

/// Traffic signal state (WOMD lane states folded to what a planner needs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SignalState {
    Unknown,
    Stop,
    Caution,
    Go,
}

/// A signal controlling one lane, with its stop point and state per step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrafficLight {
    pub lane_id: i64,
    pub stop_point: [f64; 2],
    pub states: Vec<SignalState>,
}

/// A scene: one logged snippet of traffic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Stable, unique id (e.g. "procedural/s42/000017"); RNG streams derive from it.
    pub id: String,
    /// Where the scene came from (a source name or file).
    pub source: String,
    pub objects: Vec<ObjectInfo>,
    /// Logged states, shape (objects.len(), num_steps).
    pub log: Trajectories,
    /// Index of the ego (self-driving car) object.
    pub sdc: usize,
    /// Step at which the closed loop starts (10 in WOMD).
    pub current_index: usize,
    pub map: Vec<MapPolyline>,
    pub traffic_lights: Vec<TrafficLight>,
    /// The ego route: its logged xy from the current step on, extended along
    /// the lane graph when the log ends early.
    pub route: Vec<[f64; 2]>,
    /// Free-form tags (scene family, injected events) for report breakdowns.
    pub tags: Vec<String>,
}

impl Scene {
    pub fn num_steps(&self) -> usize {
        self.log.num_steps
    }

    pub fn num_objects(&self) -> usize {
        self.objects.len()
    }

    /// Logged box of object `i` at step `t`.
    pub fn log_box(&self, i: usize, t: usize) -> OrientedBox {
        let k = self.log.idx(i, t);
        let o = &self.objects[i];
        OrientedBox::new(self.log.x[k], self.log.y[k], o.length, o.width, self.log.yaw[k])
    }

    /// Checks the structural invariants a source must guarantee.
    pub fn validate(&self) -> Result<(), SceneError> {
        let n = self.objects.len();
        let t = self.log.num_steps;
        if self.log.num_objects != n {
            return Err(SceneError::ObjectCount {
                log: self.log.num_objects,
                scene: n,
            });
        }
        for v in [&self.log.x, &self.log.y, &self.log.yaw, &self.log.vx, &self.log.vy] {
            if v.len() != n * t {
                return Err(SceneError::LogShape);
            }
        }
        if self.log.valid.len() != n * t {
            return Err(SceneError::MaskShape);
        }
        if self.sdc >= n {
            return Err(SceneError::SdcOutOfRange {
                sdc: self.sdc,
                objects: n,
            });
        }
        if self.current_index >= t {
            return Err(SceneError::CurrentIndexOutOfRange {
                current_index: self.current_index,
                steps: t,
            });
        }
        // A closed loop that starts at the log's last step simulates
        // nothing, and its episode would count as clean.
        if self.current_index + 1 >= t {
            return Err(SceneError::NoClosedLoopSteps {
                current_index: self.current_index,
                steps: t,
            });
        }
        if !self.log.is_valid(self.sdc, self.current_index) {
            return Err(SceneError::SdcInvalidAtCurrentIndex);
        }
        for i in 0..n * t {
            if self.log.valid[i] {
                let finite = self.log.x[i].is_finite()
                    && self.log.y[i].is_finite()
                    && self.log.yaw[i].is_finite()
                    && self.log.vx[i].is_finite()
                    && self.log.vy[i].is_finite();
                if !finite {
                    return Err(SceneError::NonFiniteState {
                        object: i / t,
                        step: i % t,
                    });
                }
                // Finite but absurd values (1e308) overflow every distance
                // into inf metrics: refused with the bound in the message.
                let (pos, speed) = (
                    self.log.x[i].abs().max(self.log.y[i].abs()),
                    self.log.vx[i].hypot(self.log.vy[i]),
                );
                if pos > MAX_COORDINATE || speed > MAX_SPEED {
                    return Err(SceneError::StateOutOfRange {
                        object: i / t,
                        step: i % t,
                        what: if pos > MAX_COORDINATE {
                            format!(
                                "position ({:e}, {:e}) beyond +-{MAX_COORDINATE:e} m",
                                self.log.x[i], self.log.y[i]
                            )
                        } else {
                            format!("speed {speed} m/s above {MAX_SPEED} m/s")
                        },
                    });
                }
            }
        }
        for (object, o) in self.objects.iter().enumerate() {
            let ok = |v: f64| v.is_finite() && (0.0..=MAX_OBJECT_SIZE).contains(&v);
            if !(ok(o.length) && ok(o.width) && ok(o.height)) {
                return Err(SceneError::ObjectSize {
                    object,
                    size: format!("{} x {} x {}", o.length, o.width, o.height),
                });
            }
        }
        for m in &self.map {
            if let Some(p) = m
                .points
                .iter()
                .find(|p| !(p[0].is_finite() && p[1].is_finite()) || p[0].abs().max(p[1].abs()) > MAX_COORDINATE)
            {
                return Err(SceneError::MapPointOutOfRange {
                    id: m.id,
                    point: format!("({:e}, {:e})", p[0], p[1]),
                });
            }
        }
        Ok(())
    }
}

/// A structural invariant a scene breaks (see `Scene::validate`).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SceneError {
    #[error("log has {log} objects, scene lists {scene}")]
    ObjectCount { log: usize, scene: usize },
    #[error("log arrays do not match (num_objects, num_steps)")]
    LogShape,
    #[error("valid mask does not match (num_objects, num_steps)")]
    MaskShape,
    #[error("sdc index {sdc} out of range ({objects} objects)")]
    SdcOutOfRange { sdc: usize, objects: usize },
    #[error("current index {current_index} beyond {steps} steps")]
    CurrentIndexOutOfRange { current_index: usize, steps: usize },
    #[error(
        "the closed loop starts at step {current_index}, the last of the log's {steps} steps: the episode would \
         simulate no step (and count as clean)"
    )]
    NoClosedLoopSteps { current_index: usize, steps: usize },
    #[error("the sdc is not valid at the current index")]
    SdcInvalidAtCurrentIndex,
    #[error("non-finite valid state at object {object}, step {step}")]
    NonFiniteState { object: usize, step: usize },
    #[error("valid state at object {object}, step {step}: {what}")]
    StateOutOfRange { object: usize, step: usize, what: String },
    #[error("object {object} has size {size} m; sizes must be finite and in 0..={MAX_OBJECT_SIZE} m")]
    ObjectSize { object: usize, size: String },
    #[error("map polyline {id} has the point {point}, not finite or beyond +-{MAX_COORDINATE:e} m")]
    MapPointOutOfRange { id: i64, point: String },
}

/// Largest |x| or |y| of a logged state or map point, m: far beyond any
/// map frame (UTM northings stay below 1e7 m), far below where squared
/// distances lose meaning.
pub const MAX_COORDINATE: f64 = 1e8;
/// Largest logged speed, m/s.
pub const MAX_SPEED: f64 = 1000.0;
/// Largest object length, width or height, m.
pub const MAX_OBJECT_SIZE: f64 = 1000.0;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{SyntheticVehicle, straight_road_scene};

    fn scene() -> Scene {
        let v = SyntheticVehicle {
            lane: 0,
            x: 0.0,
            speed: 10.0,
            accel: 0.0,
        };
        straight_road_scene(2, 300.0, 1.0, &[v])
    }

    /// Reliability item 16: coordinates of 1e308 (finite) were accepted and
    /// turned every distance into inf; they, absurd speeds and sizes, and
    /// such map points are now refused, the bound named.
    #[test]
    fn absurd_finite_states_sizes_and_map_points_are_refused() {
        let ok = scene();
        assert!(ok.validate().is_ok());
        let at = ok.log.idx(ok.sdc, ok.current_index);
        let mut far = ok.clone();
        far.log.x[at] = 1e308;
        let e = far.validate().unwrap_err().to_string();
        assert!(e.contains("beyond +-1e8 m"), "{e}");
        let mut fast = ok.clone();
        fast.log.vx[at] = 5e3;
        assert!(fast.validate().unwrap_err().to_string().contains("above 1000 m/s"));
        let mut huge = ok.clone();
        huge.objects[0].length = f64::NAN;
        assert!(matches!(huge.validate(), Err(SceneError::ObjectSize { object: 0, .. })));
        let mut map = ok.clone();
        map.map[0].points[0] = [1e308, 0.0];
        assert!(matches!(map.validate(), Err(SceneError::MapPointOutOfRange { .. })));
    }

    /// Reliability item 15: a closed loop starting at the log's last step
    /// ran zero steps and counted as a clean episode; such a scene is
    /// refused, one step earlier is still a (one-step) episode.
    #[test]
    fn a_scene_without_closed_loop_steps_is_refused() {
        let mut last = scene();
        let t = last.log.num_steps;
        for k in 0..t {
            let i = last.log.idx(last.sdc, k);
            last.log.valid[i] = true;
        }
        last.current_index = t - 1;
        let e = last.validate().unwrap_err();
        assert!(matches!(e, SceneError::NoClosedLoopSteps { .. }), "{e}");
        assert!(e.to_string().contains("simulate no step"), "{e}");
        last.current_index = t - 2;
        assert!(last.validate().is_ok());
    }
}
