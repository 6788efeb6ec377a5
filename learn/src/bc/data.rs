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
    let mut out = Dataset::default();
    each_vehicle(scene, |j, route| {
        push_examples(cfg, scene, step_stride, j, route, &mut out)
    });
    out
}

/// Calls `f` with every vehicle of `scene` and the route it drives as the
/// ego: the scene's route for the SDC, its own logged path for the others.
fn each_vehicle(scene: &Scene, mut f: impl FnMut(usize, &ArcPolyline)) {
    let sdc_route = ArcPolyline::new(&scene.route);
    for j in 0..scene.num_objects() {
        if scene.objects[j].kind != ObjectType::Vehicle {
            continue;
        }
        if j == scene.sdc {
            f(j, &sdc_route);
        } else {
            f(j, &logged_route(scene, j));
        }
    }
}

/// The example steps of object `j`: every `step_stride`-th step from the
/// current index whose next `horizon` steps are all valid.
fn example_steps(scene: &Scene, j: usize, horizon: usize, step_stride: usize) -> impl Iterator<Item = usize> + '_ {
    let log = &scene.log;
    (scene.current_index..)
        .step_by(step_stride)
        .take_while(move |t| t + horizon < log.num_steps)
        .filter(move |&t| (t..=t + horizon).all(|k| log.is_valid(j, k)))
}

/// The label of object `j` at step `t`: its logged next `horizon`
/// positions, each moved by `offset` times a weight fading from 1 at `t`
/// to 0 after `return_s`, in the frame of the pose `(x, y, yaw)`; None
/// when a value is not finite. A zero offset gives the logged future
/// itself, bit for bit.
fn future_label(
    log: &harness_core::Trajectories,
    j: usize,
    t: usize,
    horizon: usize,
    (x, y, yaw): (f64, f64, f64),
    (ox, oy): (f64, f64),
    return_s: f64,
) -> Option<Vec<f32>> {
    let (s, c) = yaw.sin_cos();
    let mut target = Vec::with_capacity(horizon * 2);
    for k in 1..=horizon {
        let st = log.state(j, t + k);
        let fade = (1.0 - k as f64 * harness_core::DT / return_s).max(0.0);
        let (dx, dy) = (st.x + ox * fade - x, st.y + oy * fade - y);
        target.push((c * dx + s * dy) as f32);
        target.push((-s * dx + c * dy) as f32);
    }
    target.iter().all(|v| v.is_finite()).then_some(target)
}

/// The examples of object `j` of `scene` seen as the ego with `route`
/// (`example_steps`).
fn push_examples(
    cfg: &BcModelConfig,
    scene: &Scene,
    step_stride: usize,
    j: usize,
    route: &ArcPolyline,
    out: &mut Dataset,
) {
    let log = &scene.log;
    for t in example_steps(scene, j, cfg.horizon, step_stride) {
        let me = log.state(j, t);
        if let Some(target) = future_label(log, j, t, cfg.horizon, (me.x, me.y, me.yaw), (0.0, 0.0), 1.0) {
            let view = EgoView {
                scene,
                traj: log,
                step: t,
                ego: j,
                route,
            };
            out.examples.push(encode(&cfg.encoder, &view));
            out.targets.push(target);
        }
    }
}

/// The perturbed copies of `scene`'s examples (`Perturb`), vehicle by
/// vehicle and step by step as `scene_examples` takes them.
pub fn perturbed_examples(cfg: &TrainConfig, p: &Perturb, scene: &Scene) -> Dataset {
    let log = &scene.log;
    let horizon = cfg.model.horizon;
    // One working copy of the log; each example displaces its vehicle's
    // states up to its step and puts them back afterwards.
    let mut traj = log.clone();
    let mut out = Dataset::default();
    each_vehicle(scene, |j, route| {
        for t in example_steps(scene, j, horizon, cfg.step_stride) {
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
                let pose = (me.x + ox, me.y + oy, me.yaw + dyaw);
                if let Some(target) = future_label(log, j, t, horizon, pose, (ox, oy), p.return_s) {
                    let view = EgoView {
                        scene,
                        traj: &traj,
                        step: t,
                        ego: j,
                        route,
                    };
                    out.examples.push(encode(&cfg.model.encoder, &view));
                    out.targets.push(target);
                }
                // Only the positions up to `t` and the state at `t` moved.
                for k in 0..=t {
                    let i = traj.idx(j, k);
                    traj.x[i] = log.x[i];
                    traj.y[i] = log.y[i];
                }
                traj.yaw[i] = log.yaw[i];
                traj.vx[i] = log.vx[i];
                traj.vy[i] = log.vy[i];
            }
        }
    });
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
