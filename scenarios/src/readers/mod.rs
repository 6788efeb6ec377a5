//! Readers of recorded driving logs: the GPUDrive/Nocturne JSON conversions
//! of the Waymo Open Motion Dataset (`womd_json`) and CommonRoad XML
//! scenarios such as the NGSIM recordings (`commonroad`), and WOMD's own
//! `Scenario` TFRecord files (`womd_tfrecord`, many scenes a file; framing
//! in `tfrecord`, the protobuf in `womd_proto`) and WOMD's tf.Example
//! TFRecord files, Waymax's input (`womd_tf_example`, same framing). Each reader turns one
//! file (one record of a TFRecord file) into a [`Recording`]: the objects,
//! their logged states with a validity mask, the map in WOMD feature kinds
//! (road edges oriented with the road on their left) and traffic lights.
//! Which object becomes the ego is not the file's decision but the suite's
//! (`ego:` of a `log_replay` source, see `log_replay`);
//! [`Recording::into_scene`] makes the scene for one chosen ego, with its
//! route (`route`).

pub mod commonroad;
pub mod log_replay;
pub mod road_raster;
pub mod route;
pub mod tfrecord;
pub mod womd_json;
pub mod womd_proto;
pub mod womd_tf_example;
pub mod womd_tfrecord;

use harness_core::{MapPolyline, ObjectInfo, Scene, TrafficLight, Trajectories};

/// Why a log file could not be read. Every variant names the file; JSON
/// errors carry serde_json's line and column.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{path}: cannot read the file: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}:{column}: {message}")]
    Json {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: malformed XML: {message}")]
    Xml { path: String, message: String },
    /// Well-formed but not a usable recording (inconsistent arrays, no
    /// objects, missing elements).
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    /// A valid file of a kind the reader does not replay (set-based
    /// CommonRoad scenarios: occupancy sets instead of trajectories).
    #[error("{path}: unsupported: {message}")]
    Unsupported { path: String, message: String },
    /// A record of a TFRecord file that could not be read (framing, CRC,
    /// protobuf or content), named by its index and byte offset.
    #[error("{path}: record {index} at byte {offset}: {problem}")]
    Record {
        path: String,
        index: u64,
        offset: u64,
        #[source]
        problem: womd_tfrecord::RecordProblem,
    },
}

impl ReadError {
    pub fn path(&self) -> &str {
        match self {
            ReadError::Io { path, .. }
            | ReadError::Json { path, .. }
            | ReadError::Xml { path, .. }
            | ReadError::Invalid { path, .. }
            | ReadError::Unsupported { path, .. }
            | ReadError::Record { path, .. } => path,
        }
    }
}

/// The largest coordinate (or other value) a reader accepts, in the file's
/// unit (m, m/s, s): ten thousand km, beyond any map frame, yet small
/// enough that harness-core's road-edge grid stays in range (a map point at
/// 1e20 m, one flipped exponent bit away from a real one, wrapped its cell
/// count to zero and panicked). Larger values read like non-finite ones.
pub const MAX_ABS_VALUE: f64 = 1e7;

/// Finite and within [`MAX_ABS_VALUE`].
pub(crate) fn is_plausible(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_ABS_VALUE
}

/// One recorded file, before an ego is chosen.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// The file's stem (scene ids are built from it).
    pub name: String,
    pub objects: Vec<ObjectInfo>,
    /// Logged states, shape (objects.len(), num_steps).
    pub log: Trajectories,
    /// Step at which the closed loop starts.
    pub current_index: usize,
    /// The recording's own self-driving car, when the file names one.
    pub sdc: Option<usize>,
    pub map: Vec<MapPolyline>,
    pub traffic_lights: Vec<TrafficLight>,
    /// Tags copied to every scene (format, schema variant).
    pub tags: Vec<String>,
}

impl Recording {
    pub fn num_steps(&self) -> usize {
        self.log.num_steps
    }

    /// Valid steps of object `i` from the current index on (inclusive).
    pub fn valid_future_steps(&self, i: usize) -> usize {
        (self.current_index..self.log.num_steps)
            .filter(|&t| self.log.is_valid(i, t))
            .count()
    }

    /// Consecutive valid steps of object `i` from the current index on.
    pub fn valid_run_from_current(&self, i: usize) -> usize {
        (self.current_index..self.log.num_steps)
            .take_while(|&t| self.log.is_valid(i, t))
            .count()
    }

    /// Path length object `i` drives over its valid steps from the current index on.
    pub fn future_path_length(&self, i: usize) -> f64 {
        let log = &self.log;
        let mut last: Option<[f64; 2]> = None;
        let mut length = 0.0;
        for t in self.current_index..log.num_steps {
            if log.is_valid(i, t) {
                let k = log.idx(i, t);
                let p = [log.x[k], log.y[k]];
                if let Some(l) = last {
                    length += (p[0] - l[0]).hypot(p[1] - l[1]);
                }
                last = Some(p);
            }
        }
        length
    }

    /// The scene with object `ego` as the SDC and its route, ending at the
    /// ego's last logged step; validated.
    pub fn into_scene(&self, ego: usize, id: String, source: String) -> Result<Scene, IntoSceneError> {
        if ego >= self.objects.len() {
            return Err(IntoSceneError::EgoOutOfRange {
                ego,
                objects: self.objects.len(),
            });
        }
        let route = route::ego_route(&self.log, ego, self.current_index, &self.map, route::ROUTE_EXTENSION_M);
        // The episode lasts while its ego is logged: past its last logged
        // step (an NGSIM car leaving the recorded stretch) there is nothing
        // to compare with, and a replayed ego would coast off the map.
        let last = (self.current_index..self.log.num_steps)
            .rev()
            .find(|&t| self.log.is_valid(ego, t))
            .unwrap_or(self.current_index);
        let num_steps = (last + 1).max(self.current_index + 1);
        let mut traffic_lights = self.traffic_lights.clone();
        for light in &mut traffic_lights {
            light.states.truncate(num_steps);
        }
        let scene = Scene {
            id,
            source,
            objects: self.objects.clone(),
            log: truncate_steps(&self.log, num_steps),
            sdc: ego,
            current_index: self.current_index,
            map: self.map.clone(),
            traffic_lights,
            route,
            tags: self.tags.clone(),
        };
        scene.validate()?;
        Ok(scene)
    }
}

/// Why a recording did not become a scene (`Recording::into_scene`).
#[derive(Debug, thiserror::Error)]
pub enum IntoSceneError {
    #[error("ego index {ego} out of range ({objects} objects)")]
    EgoOutOfRange { ego: usize, objects: usize },
    #[error(transparent)]
    Invalid(#[from] harness_core::scene::SceneError),
}

/// The first `num_steps` steps of every object.
fn truncate_steps(log: &Trajectories, num_steps: usize) -> Trajectories {
    if num_steps >= log.num_steps {
        return log.clone();
    }
    let mut out = Trajectories::new(log.num_objects, num_steps);
    for i in 0..log.num_objects {
        let (from, to) = (log.idx(i, 0), out.idx(i, 0));
        out.x[to..to + num_steps].copy_from_slice(&log.x[from..from + num_steps]);
        out.y[to..to + num_steps].copy_from_slice(&log.y[from..from + num_steps]);
        out.yaw[to..to + num_steps].copy_from_slice(&log.yaw[from..from + num_steps]);
        out.vx[to..to + num_steps].copy_from_slice(&log.vx[from..from + num_steps]);
        out.vy[to..to + num_steps].copy_from_slice(&log.vy[from..from + num_steps]);
        out.valid[to..to + num_steps].copy_from_slice(&log.valid[from..from + num_steps]);
    }
    out
}

/// A file's text and its stem (the scene name), or an I/O error naming it
/// (also for a file larger than `harness_core::fsio::MAX_LOG_FILE_BYTES`).
pub(crate) fn read_named(path: &std::path::Path) -> Result<(String, String), ReadError> {
    let text =
        harness_core::fsio::read_to_string_bounded(path, harness_core::fsio::MAX_LOG_FILE_BYTES).map_err(|source| {
            ReadError::Io {
                path: path.display().to_string(),
                source,
            }
        })?;
    let name = path
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    Ok((text, name))
}
