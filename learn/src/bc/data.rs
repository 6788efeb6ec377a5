//! The BC training examples: every logged vehicle with a full valid
//! future, at decision steps every `step_stride` steps from the current
//! index, seen in its own frame, from procedural scenes or from recorded
//! logs (`train.data`), split into training and validation by scene or by
//! recording. Also where recorded data resolves (`DataContext`,
//! `resolve_data`) and its content fingerprint.

use super::config::*;
use crate::bc::model::BcModelConfig;
use crate::encoding::{EgoView, Encoded, encode, logged_route};
use crate::error::{ConfigError, DataError, LearnError};
use harness_core::roadgraph::ArcPolyline;
use harness_core::{ObjectType, Scene};
use harness_scenarios::readers::log_replay::{self, LogFormat, LogReplayParams, LogReplaySource};
use harness_scenarios::readers::route::{ROUTE_EXTENSION_M, ego_route};
use harness_scenarios::readers::{Recording, commonroad, womd_json, womd_tf_example, womd_tfrecord};
use harness_scenarios::{ScenarioSource, SourceContext, generate_scene};
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Encoded examples with their targets.
#[derive(Default)]
pub struct Dataset {
    pub examples: Vec<Encoded>,
    /// `T * 2` floats per example (x, y per future step, ego frame, m).
    pub targets: Vec<Vec<f32>>,
}

impl Dataset {
    pub fn len(&self) -> usize {
        self.examples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.examples.is_empty()
    }
}

/// Every (vehicle, decision step) of `scene` with a full valid future.
pub fn scene_examples(cfg: &BcModelConfig, scene: &Scene, step_stride: usize) -> Dataset {
    let sdc_route = ArcPolyline::new(&scene.route);
    let mut out = Dataset::default();
    for j in 0..scene.num_objects() {
        if scene.objects[j].kind != ObjectType::Vehicle {
            continue;
        }
        let own_route;
        let route = if j == scene.sdc {
            &sdc_route
        } else {
            own_route = logged_route(scene, j);
            &own_route
        };
        push_examples(cfg, scene, step_stride, j, route, &mut out);
    }
    out
}

/// The examples of object `j` of `scene` seen as the ego with `route`:
/// every `step_stride`-th step from the current index with a full valid
/// future.
fn push_examples(
    cfg: &BcModelConfig,
    scene: &Scene,
    step_stride: usize,
    j: usize,
    route: &ArcPolyline,
    out: &mut Dataset,
) {
    let horizon = cfg.horizon;
    let log = &scene.log;
    let mut t = scene.current_index;
    while t + horizon < log.num_steps {
        if (t..=t + horizon).all(|k| log.is_valid(j, k)) {
            let view = EgoView {
                scene,
                traj: log,
                step: t,
                ego: j,
                route,
            };
            let me = log.state(j, t);
            let (s, c) = me.yaw.sin_cos();
            let mut target = Vec::with_capacity(horizon * 2);
            for k in t + 1..=t + horizon {
                let st = log.state(j, k);
                let (dx, dy) = (st.x - me.x, st.y - me.y);
                target.push((c * dx + s * dy) as f32);
                target.push((-s * dx + c * dy) as f32);
            }
            if target.iter().all(|v| v.is_finite()) {
                out.examples.push(encode(&cfg.encoder, &view));
                out.targets.push(target);
            }
        }
        t += step_stride;
    }
}

/// The perturbed copies of `scene`'s examples (`Perturb`), vehicle by
/// vehicle and step by step as `scene_examples` takes them.
pub fn perturbed_examples(cfg: &TrainConfig, p: &Perturb, scene: &Scene) -> Dataset {
    let sdc_route = ArcPolyline::new(&scene.route);
    let horizon = cfg.model.horizon;
    // One working copy of the log; each example displaces its vehicle's
    // states up to its step and puts them back afterwards.
    let mut traj = scene.log.clone();
    let mut out = Dataset::default();
    for j in 0..scene.num_objects() {
        if scene.objects[j].kind != ObjectType::Vehicle {
            continue;
        }
        let own_route;
        let route = if j == scene.sdc {
            &sdc_route
        } else {
            own_route = logged_route(scene, j);
            &own_route
        };
        let log = &scene.log;
        let mut t = scene.current_index;
        while t + horizon < log.num_steps {
            if (t..=t + horizon).all(|k| log.is_valid(j, k)) {
                for copy in 0..p.copies {
                    let index = ((j as u64) << 32) | ((t as u64) << 8) | copy as u64;
                    let mut rng = harness_core::rng::derive_rng(cfg.seed, &scene.id, index, "bc-perturb");
                    let mut draw = || 2.0 * harness_core::rng::unit_f64(&mut rng) - 1.0;
                    let (d, dyaw, sf) = (p.lateral_m * draw(), p.yaw_rad * draw(), 1.0 + p.speed_frac * draw());
                    let me = log.state(j, t);
                    let (s, c) = me.yaw.sin_cos();
                    let (ox, oy) = (-s * d, c * d);
                    for k in 0..=t {
                        let i = traj.idx(j, k);
                        traj.x[i] += ox;
                        traj.y[i] += oy;
                    }
                    let i = traj.idx(j, t);
                    let (vs, vc) = dyaw.sin_cos();
                    traj.yaw[i] = me.yaw + dyaw;
                    traj.vx[i] = sf * (vc * me.vx - vs * me.vy);
                    traj.vy[i] = sf * (vs * me.vx + vc * me.vy);
                    let view = EgoView {
                        scene,
                        traj: &traj,
                        step: t,
                        ego: j,
                        route,
                    };
                    let (px, py, pyaw) = (me.x + ox, me.y + oy, me.yaw + dyaw);
                    let (ps, pc) = pyaw.sin_cos();
                    let mut target = Vec::with_capacity(horizon * 2);
                    for k in 1..=horizon {
                        let st = log.state(j, t + k);
                        let fade = (1.0 - k as f64 * harness_core::DT / p.return_s).max(0.0);
                        let (dx, dy) = (st.x + ox * fade - px, st.y + oy * fade - py);
                        target.push((pc * dx + ps * dy) as f32);
                        target.push((-ps * dx + pc * dy) as f32);
                    }
                    if target.iter().all(|v| v.is_finite()) {
                        out.examples.push(encode(&cfg.model.encoder, &view));
                        out.targets.push(target);
                    }
                    for k in 0..=t {
                        let i = traj.idx(j, k);
                        let orig = log.idx(j, k);
                        traj.x[i] = log.x[orig];
                        traj.y[i] = log.y[orig];
                        traj.yaw[i] = log.yaw[orig];
                        traj.vx[i] = log.vx[orig];
                        traj.vy[i] = log.vy[orig];
                    }
                }
            }
            t += cfg.step_stride;
        }
    }
    out
}

impl Dataset {
    fn extend(&mut self, other: Dataset) {
        self.examples.extend(other.examples);
        self.targets.extend(other.targets);
    }
}

/// Splits `(group, examples)` parts into training and validation by group
/// (a procedural scene or a recording): group `g` is validation iff
/// `cfg.is_validation(g)`.
fn split(cfg: &TrainConfig, parts: Vec<(u64, Dataset)>) -> (Dataset, Dataset) {
    let (mut train, mut val) = (Dataset::default(), Dataset::default());
    for (group, d) in parts {
        if cfg.is_validation(group) {
            val.extend(d);
        } else {
            train.extend(d);
        }
    }
    (train, val)
}

/// The training and validation sets of a procedural config (scenes in
/// parallel, collected in scene order, so the sets do not depend on thread
/// count). A config with `data` reads its recordings instead (see
/// `datasets`); here it gets the procedural corpus.
pub fn build_datasets(cfg: &TrainConfig) -> (Dataset, Dataset) {
    let parts: Vec<(u64, Dataset)> = (0..cfg.scenes)
        .into_par_iter()
        .map(|i| {
            let scene = generate_scene(&cfg.procedural, cfg.seed, i);
            let mut d = scene_examples(&cfg.model, &scene, cfg.step_stride);
            if let Some(p) = cfg.perturb.as_ref().filter(|_| !cfg.is_validation(i)) {
                d.extend(perturbed_examples(cfg, p, &scene));
            }
            (i, d)
        })
        .collect();
    split(cfg, parts)
}

/// The training and validation sets of `cfg`: the procedural corpus, or
/// with `data` the selected recordings, split by recording (the n-th
/// recording in file order is validation iff `n % validation_every ==
/// validation_every - 1`), so no recording feeds both sets.
pub fn datasets(cfg: &TrainConfig) -> Result<(Dataset, Dataset), LearnError> {
    let Some(data) = &cfg.data else {
        return Ok(build_datasets(cfg));
    };
    let resolved = resolve_data(data).map_err(ConfigError::Data)?;
    let parts = match data.examples {
        ExampleVehicles::EveryVehicle => every_vehicle_parts(cfg, &resolved)?,
        ExampleVehicles::SourceEgos => source_ego_parts(cfg, &resolved)?,
    };
    Ok(split(cfg, parts))
}

fn data_error(e: impl Into<DataError>) -> LearnError {
    ConfigError::Data(e.into()).into()
}

/// The recordings of one file (several for TFRecord), with their map.
fn read_recordings(format: LogFormat, path: &Path) -> Result<Vec<Recording>, LearnError> {
    match format {
        LogFormat::Commonroad => commonroad::read_file(path, true).map(|r| vec![r]),
        LogFormat::WomdJson => womd_json::read_file(path).map(|r| vec![r]),
        LogFormat::WomdTfrecord => womd_tfrecord::read_file(path),
        LogFormat::WomdTfExample => womd_tf_example::read_file(path),
    }
    .map_err(data_error)
}

/// `ExampleVehicles::EveryVehicle`: each selected file read once (files
/// in parallel, collected in file order), every vehicle of each recording
/// over its whole log, routed as the reader would route it as the ego.
fn every_vehicle_parts(cfg: &TrainConfig, data: &ResolvedData) -> Result<Vec<(u64, Dataset)>, LearnError> {
    let root = data.source.root();
    let per_file: Vec<Result<Vec<Dataset>, LearnError>> = data
        .source
        .files()
        .par_iter()
        .map(|path| {
            let rel = path.strip_prefix(root).unwrap_or(path).display().to_string();
            let recordings = read_recordings(data.format, path)?;
            Ok(recordings
                .into_iter()
                .enumerate()
                .map(|(r, rec)| recording_examples(cfg, rec, format!("{rel}#{r}")))
                .collect())
        })
        .collect();
    let mut parts = Vec::new();
    for file in per_file {
        for d in file? {
            parts.push((parts.len() as u64, d));
        }
    }
    Ok(parts)
}

fn recording_examples(cfg: &TrainConfig, rec: Recording, source: String) -> Dataset {
    let routes: Vec<ArcPolyline> = (0..rec.objects.len())
        .map(|j| ArcPolyline::new(&ego_route(&rec.log, j, rec.current_index, &rec.map, ROUTE_EXTENSION_M)))
        .collect();
    let scene = Scene {
        id: format!("{source}/{}", rec.name),
        source,
        objects: rec.objects,
        log: rec.log,
        // Unused: every vehicle is an ego with its own route.
        sdc: 0,
        current_index: rec.current_index,
        map: rec.map,
        traffic_lights: rec.traffic_lights,
        route: Vec::new(),
        tags: rec.tags,
    };
    let mut out = Dataset::default();
    for (j, route) in routes.iter().enumerate() {
        if scene.objects[j].kind == ObjectType::Vehicle {
            push_examples(&cfg.model, &scene, cfg.step_stride, j, route, &mut out);
        }
    }
    out
}

/// Source scenes per parallel task: fixed, so the work split (and the
/// result) does not depend on the thread count.
const SCENES_PER_TASK: u64 = 16;

/// `ExampleVehicles::SourceEgos`: each source scene's ego in its own scene
/// (the source's route and log), grouped by recording for the split.
fn source_ego_parts(cfg: &TrainConfig, data: &ResolvedData) -> Result<Vec<(u64, Dataset)>, LearnError> {
    let n = data.source.len();
    let tasks: Vec<u64> = (0..n.div_ceil(SCENES_PER_TASK)).collect();
    let per_task: Vec<Result<Vec<(String, Dataset)>, LearnError>> = tasks
        .par_iter()
        .map(|&k| {
            (k * SCENES_PER_TASK..((k + 1) * SCENES_PER_TASK).min(n))
                .map(|i| {
                    let scene = data.source.scene(i).map_err(data_error)?;
                    let route = ArcPolyline::new(&scene.route);
                    let mut d = Dataset::default();
                    push_examples(&cfg.model, &scene, cfg.step_stride, scene.sdc, &route, &mut d);
                    Ok((scene.source.clone(), d))
                })
                .collect()
        })
        .collect();
    let mut groups: Vec<String> = Vec::new();
    let mut parts = Vec::new();
    for task in per_task {
        for (source, d) in task? {
            // Scenes of one recording are consecutive in a source.
            if groups.last() != Some(&source) {
                groups.push(source);
            }
            parts.push((groups.len() as u64 - 1, d));
        }
    }
    Ok(parts)
}

/// Where relative `train.data` roots resolve, and the `--data-root`
/// override: what a suite gives its sources, for training data.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DataContext {
    /// The suite file's folder (empty: the current directory).
    pub suite_dir: PathBuf,
    /// Replaces every `data_root` (the CLI's `--data-root`).
    pub data_root: Option<PathBuf>,
}

/// `ctx` as a source context; the environment's `HARNESS_DATA_ROOT`
/// stands in for a missing override (as for sources).
fn source_context(ctx: &DataContext) -> SourceContext {
    let env_root = std::env::var_os("HARNESS_DATA_ROOT")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from);
    SourceContext {
        seed: 0,
        suite_dir: ctx.suite_dir.clone(),
        data_root: ctx.data_root.clone().or(env_root),
    }
}

/// A `TrainData` resolved: its source (selection and egos) and the
/// fingerprint of its files' content.
pub struct ResolvedData {
    pub source: LogReplaySource,
    pub format: LogFormat,
    /// SHA-256 (hex) over every selected file's relative path, size and bytes.
    pub fingerprint: String,
}

/// Resolutions of this process by (data, context): the source indexes and
/// hashes its files once however often the key is asked for.
static RESOLVED: Mutex<BTreeMap<String, Arc<ResolvedData>>> = Mutex::new(BTreeMap::new());

/// Resolves `data` in its own `data.context` (see `TrainData::context`).
pub fn resolve_data(data: &TrainData) -> Result<Arc<ResolvedData>, DataError> {
    if data.kind != "log_replay" {
        return Err(DataError::UnknownKind(data.kind.clone()));
    }
    let ctx = source_context(&data.context);
    let memo_key = serde_json::to_string(&(data, &ctx.suite_dir, &ctx.data_root)).unwrap_or_default();
    let mut memo = RESOLVED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(r) = memo.get(&memo_key) {
        return Ok(r.clone());
    }
    let params: LogReplayParams = serde_json::from_value(data.params.clone()).map_err(DataError::Params)?;
    let source = log_replay::build(None, &data.params, &ctx)?;
    let mut hasher = Sha256::new();
    for path in source.files() {
        let bytes = std::fs::read(path).map_err(|source| DataError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let rel = path.strip_prefix(source.root()).unwrap_or(path);
        hasher.update(rel.to_string_lossy().replace('\\', "/").as_bytes());
        hasher.update([0u8]);
        hasher.update((bytes.len() as u64).to_le_bytes());
        hasher.update(&bytes);
    }
    let fingerprint = harness_core::fsio::hex(&hasher.finalize());
    let resolved = Arc::new(ResolvedData {
        source,
        format: params.format,
        fingerprint,
    });
    memo.insert(memo_key, resolved.clone());
    Ok(resolved)
}
