//! Training the BC network inside harness: examples from procedural scenes
//! or from recorded logs (`train.data`: the recordings a `log_replay`
//! source selects, e.g. NGSIM in CommonRoad XML): every logged vehicle with
//! a full valid future, at decision steps every `step_stride` steps from
//! the current index, seen in its own frame. Winner-takes-all regression
//! (smooth L1 on the mode closest to the log by ADE) plus cross-entropy on
//! the winner's logit (MultiPath/MTR style), Adam, a train/validation split
//! by scene (procedural) or recording (logs) and open-loop minADE / minFDE
//! / miss rate on validation. Everything random (weights, batch
//! order) comes from `harness_core::rng` keyed by the config's seed, so a
//! config fixes the checkpoint bytes. Checkpoints are cached under a key
//! hashing (training config, data content, code version), written
//! atomically, with the learning curve (CSV) and the metrics (JSON) beside
//! them; a cached checkpoint is reused unless `retrain` is set.
//!
//! # Resuming
//! Training has no epochs (it runs `steps` optimiser steps over a reshuffled
//! stream of examples), so the unit of resumption is the learning-curve
//! point: every `eval_every` steps a **partial checkpoint**
//! (`<checkpoint>.partial`, e.g. `bc-<key>.bpk.partial`) is written
//! atomically with the weights, the Adam state (burn's `OptimizerRecord`:
//! both moments and the step count per parameter), the step reached, the
//! curve so far and the config key. A run that finds a partial of its own
//! key continues from it; the final checkpoint is then bit-identical to an
//! uninterrupted run's (tested). The batch-order RNG is not stored: it is
//! only consumed by reshuffles, which happen at steps fixed by (examples,
//! batch), so resuming replays the shuffles up to the step reached (cheap:
//! index permutations, no training). A partial of another key, or one that
//! cannot be read, is ignored with a notice and training starts over;
//! `retrain` discards it; a finished run removes it.
//!
//! # Shapes
//! Targets: `[B, 1, T, 2]` logged future positions in the ego frame; the
//! per-mode ADE `[B, M]` picks the winner (one-hot `[B, M]`), the loss is
//! a scalar.

use crate::artifacts::{Artifacts, cached_checkpoint};
pub use crate::artifacts::{cache_dir, partial_path, write_atomic};
use crate::bc::model::{BcInput, BcModel, BcModelConfig};
use crate::encoding::{EgoView, Encoded, encode, logged_route};
use crate::error::LearnError;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::store::{BurnpackStore, ModuleSnapshot};
use burn::tensor::activation::log_softmax;
use harness_core::rng::{HarnessRng, rng_from_seed};
use harness_core::roadgraph::ArcPolyline;
use harness_core::{ObjectType, Scene};
use harness_scenarios::readers::log_replay::{self, LogFormat, LogReplayParams, LogReplaySource};
use harness_scenarios::readers::route::{ROUTE_EXTENSION_M, ego_route};
use harness_scenarios::readers::{Recording, commonroad, womd_json, womd_tf_example, womd_tfrecord};
use harness_scenarios::{ProceduralParams, ScenarioSource, SourceContext, generate_scene};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Bump when a change to the encoding, model or training changes what a
/// config produces: it is part of every checkpoint key.
pub const CODE_VERSION: &str = "bc-1";

/// A miss: the best mode's final error above this, m.
pub const MISS_THRESHOLD: f64 = 2.0;

/// How to train (suite `params.train:` of the BC agents).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Procedural scenes generated for training and validation.
    pub scenes: u64,
    /// Seed of the training scenes, the weights and the batch order. Keep
    /// it different from the evaluation suite's seed.
    pub seed: u64,
    /// Optimiser steps.
    pub steps: usize,
    /// Examples per step.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Decision steps of the examples: every `step_stride` steps from the
    /// scene's current index.
    pub step_stride: usize,
    /// Scene `i` is validation iff `i % validation_every == validation_every - 1`.
    pub validation_every: u64,
    /// Steps between validation points of the learning curve.
    pub eval_every: usize,
    /// The generator's parameters for the training scenes.
    pub procedural: ProceduralParams,
    pub model: BcModelConfig,
    /// Train on recorded logs instead of the procedural corpus (`scenes`
    /// and `procedural` are then unused). Absent by default, and then not
    /// serialized, so the default config keeps its checkpoint key.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub data: Option<TrainData>,
}

/// Recorded training data (`train.data:`): the recordings a scenario
/// source of real logs selects.
///
/// ```yaml
/// data:
///   kind: log_replay           # the only kind so far
///   params:                    # a log_replay source's params, every filter
///     format: commonroad
///     data_root: ../shared/data/commonroad
///     files: [ngsim/USA_US101-1*]
///     ego: every_vehicle
///     min_length: 40
///     limit: 500
///   examples: every_vehicle    # or source_egos
/// ```
///
/// Relative `data_root`s resolve against the suite folder of the build's
/// `DataContext` (see `with_data_context`), else the current directory;
/// its override (the CLI's `--data-root`), else `HARNESS_DATA_ROOT` from
/// the environment, replaces `data_root` as for sources.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainData {
    pub kind: String,
    pub params: serde_json::Value,
    #[serde(default)]
    pub examples: ExampleVehicles,
}

/// Which vehicles of the selected recordings become training examples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExampleVehicles {
    /// Every recorded vehicle of every recording that has a source scene
    /// (as for procedural scenes), each with the route the log_replay
    /// reader would give it as the ego, over the whole recording.
    #[default]
    EveryVehicle,
    /// Only the source's egos (its `ego`, `object_types` and `min_length`
    /// filters pick them), each in its own scene.
    SourceEgos,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            scenes: 200,
            seed: 7,
            steps: 1500,
            batch: 64,
            lr: 1e-3,
            step_stride: 10,
            validation_every: 10,
            eval_every: 250,
            procedural: ProceduralParams::default(),
            model: BcModelConfig::default(),
            data: None,
        }
    }
}

impl TrainConfig {
    pub fn validate(&self) -> Result<(), String> {
        self.model.validate()?;
        self.procedural
            .validate()
            .map_err(|e| format!("train.procedural: {e}"))?;
        if self.scenes < 2 || self.scenes > 100_000 {
            return Err("train.scenes must be in 2..=100000".into());
        }
        if self.batch == 0 || self.batch > 4096 || self.step_stride == 0 || self.eval_every == 0 {
            return Err("train.batch in 1..=4096, train.step_stride and train.eval_every > 0".into());
        }
        if self.validation_every < 2 {
            return Err("train.validation_every must be >= 2".into());
        }
        if !(self.lr.is_finite() && self.lr > 0.0 && self.lr < 1.0) {
            return Err("train.lr must be in (0, 1)".into());
        }
        if let Some(data) = &self.data {
            resolve_data(data).map_err(|e| format!("train.data: {e}"))?;
        }
        Ok(())
    }

    /// The checkpoint key: SHA-256 of (this config, the code version, the
    /// burn version), hex; with recorded `data`, also of the data's content
    /// (every selected file's relative path, size and bytes), so changed
    /// data retrains, while `data_root` itself is left out (the same files
    /// elsewhere, or through `--data-root`, share the checkpoint).
    pub fn key(&self) -> String {
        let json = match &self.data {
            None => serde_json::to_string(&(self, CODE_VERSION, "burn-0.22.1")),
            Some(data) => {
                let mut cfg = self.clone();
                if let Some(TrainData {
                    params: serde_json::Value::Object(m),
                    ..
                }) = &mut cfg.data
                {
                    m.remove("data_root");
                }
                let content = resolve_data(data).map_or_else(|e| format!("unresolved: {e}"), |r| r.fingerprint.clone());
                serde_json::to_string(&(cfg, CODE_VERSION, "burn-0.22.1", content))
            }
        }
        .unwrap_or_default();
        let digest = Sha256::digest(json.as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }

    fn is_validation(&self, index: u64) -> bool {
        index % self.validation_every == self.validation_every - 1
    }
}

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
            (i, scene_examples(&cfg.model, &scene, cfg.step_stride))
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
    let resolved = resolve_data(data).map_err(|e| LearnError::Config(format!("train.data: {e}")))?;
    let parts = match data.examples {
        ExampleVehicles::EveryVehicle => every_vehicle_parts(cfg, &resolved)?,
        ExampleVehicles::SourceEgos => source_ego_parts(cfg, &resolved)?,
    };
    Ok(split(cfg, parts))
}

fn data_error(e: impl std::fmt::Display) -> LearnError {
    LearnError::Config(format!("train.data: {e}"))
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

/// The context `resolve_data` uses while a `with_data_context` call runs.
/// It exists only for the RL trainers' checkpoint keys and scene sets,
/// which call `resolve_data` without a context (their signatures belong
/// to their modules); everything in `registry` passes its `BuildContext`
/// and scopes this from it, so no caller sets it directly.
static SCOPED_DATA_CONTEXT: Mutex<Option<DataContext>> = Mutex::new(None);

/// Runs `f` with relative `train.data` roots resolving in `ctx`; the
/// previous scope comes back afterwards (scopes nest).
pub fn with_data_context<T>(ctx: &DataContext, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<DataContext>);
    impl Drop for Restore {
        fn drop(&mut self) {
            *SCOPED_DATA_CONTEXT.lock().unwrap_or_else(|e| e.into_inner()) = self.0.take();
        }
    }
    let previous = SCOPED_DATA_CONTEXT
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .replace(ctx.clone());
    let _restore = Restore(previous);
    f()
}

/// The scoped context as a source context; the environment's
/// `HARNESS_DATA_ROOT` stands in for a missing override (as for sources).
fn data_context() -> SourceContext {
    let scoped = SCOPED_DATA_CONTEXT.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let DataContext { suite_dir, data_root } = scoped.unwrap_or_default();
    let env_root = std::env::var_os("HARNESS_DATA_ROOT")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from);
    SourceContext {
        seed: 0,
        suite_dir,
        data_root: data_root.or(env_root),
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

/// Resolves `data` (errors are messages: bad params, missing data).
pub fn resolve_data(data: &TrainData) -> Result<Arc<ResolvedData>, String> {
    if data.kind != "log_replay" {
        return Err(format!("unknown data kind `{}`; known kinds: log_replay", data.kind));
    }
    let ctx = data_context();
    let memo_key = serde_json::to_string(&(data, &ctx.suite_dir, &ctx.data_root)).unwrap_or_default();
    let mut memo = RESOLVED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(r) = memo.get(&memo_key) {
        return Ok(r.clone());
    }
    let params: LogReplayParams = serde_json::from_value(data.params.clone()).map_err(|e| format!("params: {e}"))?;
    let source = log_replay::build(None, &data.params, &ctx).map_err(|e| e.to_string())?;
    let mut hasher = Sha256::new();
    for path in source.files() {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let rel = path.strip_prefix(source.root()).unwrap_or(path);
        hasher.update(rel.to_string_lossy().replace('\\', "/").as_bytes());
        hasher.update([0u8]);
        hasher.update((bytes.len() as u64).to_le_bytes());
        hasher.update(&bytes);
    }
    let fingerprint = hasher.finalize().iter().map(|b| format!("{b:02x}")).collect();
    let resolved = Arc::new(ResolvedData {
        source,
        format: params.format,
        fingerprint,
    });
    memo.insert(memo_key, resolved.clone());
    Ok(resolved)
}

/// Open-loop quality on a dataset.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopMetrics {
    pub examples: usize,
    /// Mean over examples of the best mode's ADE, m.
    pub min_ade: f64,
    /// Mean over examples of the best mode's FDE, m.
    pub min_fde: f64,
    /// Fraction of examples whose best FDE exceeds `MISS_THRESHOLD`.
    pub miss_rate: f64,
    /// Mean ADE of the most probable mode, m.
    pub top1_ade: f64,
}

/// Per-mode ADE and FDE of one example (`traj`: `M * T * 2`, `target`: `T * 2`).
fn mode_errors(traj: &[f32], target: &[f32], modes: usize, horizon: usize) -> Vec<(f64, f64)> {
    (0..modes)
        .map(|m| {
            let mut ade = 0.0;
            let mut fde = 0.0;
            for k in 0..horizon {
                let p = &traj[(m * horizon + k) * 2..(m * horizon + k) * 2 + 2];
                let q = &target[k * 2..k * 2 + 2];
                let d = ((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64);
                ade += d;
                fde = d;
            }
            (ade / horizon as f64, fde)
        })
        .collect()
}

fn tensor_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, LearnError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| LearnError::Tensor(format!("{e:?}")))
}

/// Open-loop metrics of `model` (on its own device) over `data`.
pub fn evaluate(
    model: &BcModel,
    cfg: &BcModelConfig,
    data: &Dataset,
    device: &Device,
) -> Result<OpenLoopMetrics, LearnError> {
    let (m, t) = (cfg.modes, cfg.horizon);
    let mut sum = OpenLoopMetrics::default();
    for chunk in (0..data.len()).collect::<Vec<_>>().chunks(256) {
        let refs: Vec<&Encoded> = chunk.iter().map(|&i| &data.examples[i]).collect();
        let out = model.forward(BcInput::from_encoded(&cfg.encoder, &refs, device));
        let traj = tensor_vec(out.traj)?;
        let logits = tensor_vec(out.logits)?;
        for (r, &i) in chunk.iter().enumerate() {
            let errs = mode_errors(&traj[r * m * t * 2..(r + 1) * m * t * 2], &data.targets[i], m, t);
            let best = errs
                .iter()
                .copied()
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap_or((f64::NAN, f64::NAN));
            let min_fde = errs.iter().map(|e| e.1).fold(f64::INFINITY, f64::min);
            let top = argmax(&logits[r * m..(r + 1) * m]);
            sum.examples += 1;
            sum.min_ade += best.0;
            sum.min_fde += min_fde;
            sum.miss_rate += f64::from(u8::from(min_fde > MISS_THRESHOLD));
            sum.top1_ade += errs[top].0;
        }
    }
    let n = sum.examples.max(1) as f64;
    Ok(OpenLoopMetrics {
        examples: sum.examples,
        min_ade: sum.min_ade / n,
        min_fde: sum.min_fde / n,
        miss_rate: sum.miss_rate / n,
        top1_ade: sum.top1_ade / n,
    })
}

/// Index of the largest finite value (the first on ties; 0 when none).
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if x.is_finite() && (!v[best].is_finite() || *x > v[best]) {
            best = i;
        }
    }
    best
}

/// One row of the learning curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub step: usize,
    /// Mean training loss since the previous row.
    pub train_loss: f64,
    /// Validation minADE at this step (at `eval_every` points), m.
    pub val_min_ade: Option<f64>,
}

/// What a training run produced.
pub struct Trained {
    /// On the inference (non-autodiff) device.
    pub model: BcModel,
    pub curve: Vec<CurvePoint>,
    pub validation: OpenLoopMetrics,
    pub train_examples: usize,
    /// Training throughput, examples per second (optimiser steps only).
    pub samples_per_second: f64,
    /// The step a partial checkpoint resumed this run from (0: from scratch).
    pub resumed_from: usize,
}

/// The WTA + classification loss of one batch (scalar, `[1]`).
fn wta_loss(
    model: &BcModel,
    cfg: &BcModelConfig,
    data: &Dataset,
    idx: &[usize],
    device: &Device,
) -> Result<Tensor<1>, LearnError> {
    let (m, t) = (cfg.modes, cfg.horizon);
    let b = idx.len();
    let refs: Vec<&Encoded> = idx.iter().map(|&i| &data.examples[i]).collect();
    let out = model.forward(BcInput::from_encoded(&cfg.encoder, &refs, device));
    let target: Vec<f32> = idx.iter().flat_map(|&i| data.targets[i].iter().copied()).collect();
    let target = Tensor::<4>::from_data(TensorData::new(target.clone(), [b, 1, t, 2]), device);
    // Winner by ADE, on detached values.
    let traj_v = tensor_vec(out.traj.clone())?;
    let mut onehot = vec![0.0f32; b * m];
    let flat_targets: Vec<&Vec<f32>> = idx.iter().map(|&i| &data.targets[i]).collect();
    for r in 0..b {
        let errs = mode_errors(&traj_v[r * m * t * 2..(r + 1) * m * t * 2], flat_targets[r], m, t);
        let w = errs
            .iter()
            .enumerate()
            .min_by(|a, c| a.1.0.total_cmp(&c.1.0))
            .map_or(0, |(k, _)| k);
        onehot[r * m + w] = 1.0;
    }
    let onehot = Tensor::<2>::from_data(TensorData::new(onehot, [b, m]), device);
    // Smooth L1 per coordinate: q (|d| - q / 2) with q = min(|d|, 1).
    let a = (out.traj - target).abs();
    let q = a.clone().clamp_max(1.0);
    let huber = q.clone() * (a - q.mul_scalar(0.5));
    let reg = huber.sum_dim(3).mean_dim(2).reshape([b, m]);
    let reg = (reg * onehot.clone()).sum().div_scalar(b as f64);
    let ce = (log_softmax(out.logits, 1) * onehot).sum().div_scalar(-(b as f64));
    Ok(reg + ce)
}

fn shuffle(order: &mut [usize], rng: &mut HarnessRng) {
    for i in (1..order.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
}

/// Trains from scratch (no cache, no partial checkpoint).
pub fn train(cfg: &TrainConfig, progress: bool) -> Result<Trained, LearnError> {
    match train_resumable(cfg, progress, None, None)? {
        TrainOutcome::Done(t) => Ok(*t),
        TrainOutcome::Stopped { step } => Err(LearnError::Checkpoint(format!("training stopped at step {step}"))),
    }
}

/// How `train_resumable` ended.
pub enum TrainOutcome {
    Done(Box<Trained>),
    /// Stopped on request after `step` (a partial checkpoint holds it).
    Stopped {
        step: usize,
    },
}

/// The resumable state at a curve point (`<checkpoint>.partial`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct PartialHeader {
    key: String,
    code_version: String,
    /// Optimiser steps done.
    step: usize,
    curve: Vec<CurvePoint>,
    /// Seconds spent in optimiser steps so far (for the throughput figure).
    train_secs: f64,
}

const PARTIAL_MAGIC: &[u8; 8] = b"HBCPART1";

fn encode_partial(header: &PartialHeader, weights: &[u8], optim: &[u8]) -> Result<Vec<u8>, LearnError> {
    let json = serde_json::to_vec(header).map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    let mut out = Vec::with_capacity(8 + 24 + json.len() + weights.len() + optim.len());
    out.extend_from_slice(PARTIAL_MAGIC);
    for part in [json.as_slice(), weights, optim] {
        out.extend_from_slice(&(part.len() as u64).to_le_bytes());
        out.extend_from_slice(part);
    }
    Ok(out)
}

/// (header, weights, optimiser state) of a partial checkpoint's bytes.
fn decode_partial(bytes: &[u8]) -> Result<(PartialHeader, Vec<u8>, Vec<u8>), String> {
    let rest = bytes
        .strip_prefix(PARTIAL_MAGIC.as_slice())
        .ok_or("not a partial checkpoint (bad magic)")?;
    let mut parts = Vec::with_capacity(3);
    let mut at = 0usize;
    for _ in 0..3 {
        let len_bytes: [u8; 8] = rest
            .get(at..at + 8)
            .and_then(|b| b.try_into().ok())
            .ok_or("truncated partial checkpoint")?;
        let len = u64::from_le_bytes(len_bytes) as usize;
        at += 8;
        let part = rest
            .get(at..at.saturating_add(len))
            .ok_or("truncated partial checkpoint")?;
        parts.push(part.to_vec());
        at += len;
    }
    if at != rest.len() {
        return Err("trailing bytes after the partial checkpoint".into());
    }
    let optim = parts.pop().unwrap_or_default();
    let weights = parts.pop().unwrap_or_default();
    let header: PartialHeader = serde_json::from_slice(&parts[0]).map_err(|e| e.to_string())?;
    Ok((header, weights, optim))
}

/// Trains `cfg`; with `partial`, writes the resumable state there at every
/// curve point and first continues from it when it holds this config's
/// key. `stop_after` stops (as a kill would, but on a checkpoint) after
/// the first curve point at or beyond that step: for tests and tools.
pub fn train_resumable(
    cfg: &TrainConfig,
    progress: bool,
    partial: Option<&Path>,
    stop_after: Option<usize>,
) -> Result<TrainOutcome, LearnError> {
    cfg.validate().map_err(LearnError::Config)?;
    let key = cfg.key();
    let (train_set, val_set) = datasets(cfg)?;
    if train_set.is_empty() {
        return Err(LearnError::NoExamples);
    }
    let device = Device::flex().autodiff();
    let inner = Device::flex();
    let mut model = cfg.model.init(cfg.seed, &device);
    let mut optim = AdamConfig::new().init();
    let mut rng = rng_from_seed(harness_core::rng::mix(&[cfg.seed, 0xB47C]));
    let mut order: Vec<usize> = (0..train_set.len()).collect();
    shuffle(&mut order, &mut rng);
    let mut cursor = 0;
    let batch = cfg.batch.min(train_set.len());
    let mut curve = Vec::new();
    let mut train_secs = 0.0;
    let mut done = 0usize;
    let mut resumed_from = None;
    if let Some(resumed) = partial.and_then(|p| read_partial(p, &key, cfg.steps)) {
        let (header, weights, optim_bytes) = resumed;
        model = load_checkpoint(&cfg.model, weights, &device)?;
        optim = optim
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(optim_bytes))
            .map_err(|e| LearnError::Checkpoint(format!("optimizer state: {e}")))?;
        // Replay the batch order: the RNG is consumed only by reshuffles.
        for _ in 0..header.step {
            if cursor + batch > order.len() {
                shuffle(&mut order, &mut rng);
                cursor = 0;
            }
            cursor += batch;
        }
        done = header.step;
        resumed_from = Some(done);
        curve = header.curve;
        train_secs = header.train_secs;
        if progress {
            eprintln!("resuming bc training at step {done}/{}", cfg.steps);
        }
    }
    let bar = if progress {
        indicatif::ProgressBar::new(cfg.steps as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("training bc {bar:30} {pos}/{len} steps {msg} [{elapsed}<{eta}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(done as u64);
    let (mut window, mut window_n) = (0.0, 0usize);
    for step in done + 1..=cfg.steps {
        let started = Instant::now();
        if cursor + batch > order.len() {
            shuffle(&mut order, &mut rng);
            cursor = 0;
        }
        let idx = &order[cursor..cursor + batch];
        cursor += batch;
        let loss = wta_loss(&model, &cfg.model, &train_set, idx, &device)?;
        let value = tensor_vec(loss.clone())?.first().copied().unwrap_or(f32::NAN) as f64;
        if !value.is_finite() {
            return Err(LearnError::NonFiniteLoss { step });
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(cfg.lr, model, grads);
        train_secs += started.elapsed().as_secs_f64();
        window += value;
        window_n += 1;
        bar.set_position(step as u64);
        bar.set_message(format!("loss {value:.3}"));
        if step % cfg.eval_every == 0 || step == cfg.steps {
            let val = if val_set.is_empty() {
                None
            } else {
                Some(evaluate(&model.valid(), &cfg.model, &val_set, &inner)?.min_ade)
            };
            curve.push(CurvePoint {
                step,
                train_loss: window / window_n.max(1) as f64,
                val_min_ade: val,
            });
            (window, window_n) = (0.0, 0);
            if let Some(p) = partial.filter(|_| step < cfg.steps) {
                let header = PartialHeader {
                    key: key.clone(),
                    code_version: CODE_VERSION.into(),
                    step,
                    curve: curve.clone(),
                    train_secs,
                };
                let optim_bytes = optim
                    .into_bytes()
                    .map_err(|e| LearnError::Checkpoint(format!("optimizer state: {e}")))?;
                write_atomic(p, &encode_partial(&header, &checkpoint_bytes(&model)?, &optim_bytes)?)?;
            }
            if stop_after.is_some_and(|s| step >= s) && step < cfg.steps {
                bar.finish_and_clear();
                return Ok(TrainOutcome::Stopped { step });
            }
        }
    }
    bar.finish_and_clear();
    let model = model.valid();
    let validation = evaluate(&model, &cfg.model, &val_set, &inner)?;
    Ok(TrainOutcome::Done(Box::new(Trained {
        model,
        curve,
        validation,
        train_examples: train_set.len(),
        samples_per_second: (cfg.steps * batch) as f64 / train_secs.max(1e-9),
        resumed_from: resumed_from.unwrap_or(0),
    })))
}

/// The partial checkpoint at `path` when it is readable and of `key`
/// (else a notice on stderr, and `None`: training starts over).
fn read_partial(path: &Path, key: &str, steps: usize) -> Option<(PartialHeader, Vec<u8>, Vec<u8>)> {
    let bytes = std::fs::read(path).ok()?;
    match decode_partial(&bytes) {
        Ok((h, w, o)) if h.key == key && h.code_version == CODE_VERSION && h.step < steps => Some((h, w, o)),
        Ok(_) => {
            eprintln!(
                "notice: {} belongs to another training config: ignored, training from scratch",
                path.display()
            );
            None
        }
        Err(e) => {
            eprintln!("notice: {}: {e}: ignored, training from scratch", path.display());
            None
        }
    }
}

/// The checkpoint as bytes (burnpack).
pub fn checkpoint_bytes(model: &BcModel) -> Result<Vec<u8>, LearnError> {
    let mut store = BurnpackStore::from_bytes(None);
    model
        .save_into(&mut store)
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    let bytes = store.get_bytes().map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    Ok(bytes.to_vec())
}

/// A model of `cfg`'s shape with the weights of a checkpoint.
pub fn load_checkpoint(cfg: &BcModelConfig, bytes: Vec<u8>, device: &Device) -> Result<BcModel, LearnError> {
    let mut model = cfg.init(0, device);
    let mut store = BurnpackStore::from_bytes(Some(burn::tensor::Bytes::from_bytes_vec(bytes)));
    model
        .load_from(&mut store)
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    Ok(model)
}

/// What `train_or_load` returns.
pub struct Loaded {
    pub model: BcModel,
    pub path: PathBuf,
    /// The validation metrics recorded when it was trained.
    pub report: TrainReport,
    /// True when the checkpoint came from the cache.
    pub reused: bool,
}

/// The sidecar JSON beside a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    pub key: String,
    pub config: TrainConfig,
    pub validation: OpenLoopMetrics,
    pub train_examples: usize,
    pub samples_per_second: f64,
    pub code_version: String,
}

fn curve_csv(curve: &[CurvePoint]) -> String {
    let mut s = String::from("step,train_loss,val_min_ade\n");
    for p in curve {
        let v = p.val_min_ade.map_or(String::new(), |v| format!("{v:.6}"));
        s.push_str(&format!("{},{:.6},{}\n", p.step, p.train_loss, v));
    }
    s
}

/// The learning curve as PNG (training loss and validation minADE against
/// the step), beside the CSV.
pub fn curve_png(path: &Path, curve: &[CurvePoint]) -> Result<(), LearnError> {
    let loss = harness_plots::Series::new(
        "train loss (WTA smooth L1 + CE)",
        curve.iter().map(|p| (p.step as f64, p.train_loss)).collect(),
    );
    let ade = harness_plots::Series::new(
        "validation minADE (m)",
        curve
            .iter()
            .filter_map(|p| p.val_min_ade.map(|v| (p.step as f64, v)))
            .collect(),
    );
    harness_plots::learning_curve_png(path, "BC learning curve", &[loss, ade]).map_err(|e| match e {
        harness_plots::PlotError::Io { path, source } => LearnError::Io { path, source },
        other => LearnError::Checkpoint(format!("learning curve plot: {other}")),
    })
}

/// Loads the cached checkpoint of `cfg` (at `checkpoint` or under the
/// cache dir by key) or trains and writes it (checkpoint, `.json` report,
/// `.curve.csv`, `.curve.png`), resuming from `<checkpoint>.partial` when
/// an interrupted run of the same key left one. `retrain` forces training
/// from scratch.
pub fn train_or_load(
    cfg: &TrainConfig,
    checkpoint: Option<&Path>,
    retrain: bool,
    progress: bool,
) -> Result<Loaded, LearnError> {
    cfg.validate().map_err(LearnError::Config)?;
    let key = cfg.key();
    let path = checkpoint
        .map(Path::to_path_buf)
        .unwrap_or_else(|| cached_checkpoint(&cache_dir(), "bc", &key));
    let report_path = path.with_extension("json");
    let device = Device::flex();
    if !retrain && path.exists() {
        let bytes = std::fs::read(&path).map_err(|e| LearnError::Io {
            path: path.clone(),
            source: e,
        })?;
        let model = load_checkpoint(&cfg.model, bytes, &device)?;
        let report = std::fs::read_to_string(&report_path)
            .ok()
            .and_then(|s| serde_json::from_str::<TrainReport>(&s).ok())
            .filter(|r| r.key == key || checkpoint.is_some())
            .unwrap_or(TrainReport {
                key: key.clone(),
                config: cfg.clone(),
                validation: OpenLoopMetrics::default(),
                train_examples: 0,
                samples_per_second: 0.0,
                code_version: CODE_VERSION.into(),
            });
        return Ok(Loaded {
            model,
            path,
            report,
            reused: true,
        });
    }
    let partial = partial_path(&path);
    if retrain {
        // `retrain` is the escape hatch for a cache that should not be
        // trusted, so it does not trust an interrupted run either.
        let _ = std::fs::remove_file(&partial);
    }
    let trained = match train_resumable(cfg, progress, Some(&partial), None)? {
        TrainOutcome::Done(t) => t,
        TrainOutcome::Stopped { step } => {
            return Err(LearnError::Checkpoint(format!("training stopped at step {step}")));
        }
    };
    let report = TrainReport {
        key,
        config: cfg.clone(),
        validation: trained.validation.clone(),
        train_examples: trained.train_examples,
        samples_per_second: trained.samples_per_second,
        code_version: CODE_VERSION.into(),
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    curve_png(&path.with_extension("curve.png"), &trained.curve)?;
    Artifacts {
        checkpoint: &path,
        sidecars: vec![
            (report_path, json.into_bytes()),
            (path.with_extension("curve.csv"), curve_csv(&trained.curve).into_bytes()),
        ],
        checkpoint_bytes: checkpoint_bytes(&trained.model)?,
    }
    .write()?;
    Ok(Loaded {
        model: trained.model,
        path,
        report,
        reused: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> TrainConfig {
        TrainConfig {
            scenes: 6,
            steps: 30,
            batch: 16,
            eval_every: 10,
            validation_every: 3,
            step_stride: 20,
            model: BcModelConfig {
                hidden: 32,
                ..BcModelConfig::default()
            },
            ..TrainConfig::default()
        }
    }

    fn hash(bytes: &[u8]) -> String {
        Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
    }

    #[test]
    fn examples_have_full_futures_in_the_ego_frame() {
        let cfg = tiny();
        let scene = generate_scene(&cfg.procedural, 3, 0);
        let d = scene_examples(&cfg.model, &scene, 10);
        assert!(d.len() > 5, "{} examples", d.len());
        for t in &d.targets {
            assert_eq!(t.len(), cfg.model.horizon * 2);
        }
    }

    #[test]
    fn loss_goes_down_and_training_is_bit_reproducible() {
        let cfg = tiny();
        let a = train(&cfg, false).unwrap();
        let first = a.curve.first().unwrap().train_loss;
        let last = a.curve.last().unwrap().train_loss;
        assert!(last < first, "loss {first} -> {last}");
        let b = train(&cfg, false).unwrap();
        let (ha, hb) = (
            hash(&checkpoint_bytes(&a.model).unwrap()),
            hash(&checkpoint_bytes(&b.model).unwrap()),
        );
        assert_eq!(ha, hb, "same config, different weights");
        let other = train(&TrainConfig { seed: 8, ..cfg }, false).unwrap();
        assert_ne!(ha, hash(&checkpoint_bytes(&other.model).unwrap()));
    }

    #[test]
    fn checkpoint_round_trip_and_cache_reuse() {
        let dir = std::env::temp_dir().join(format!("harness-learn-test-{}", std::process::id()));
        let path = dir.join("bc.bpk");
        let cfg = TrainConfig { steps: 5, ..tiny() };
        let first = train_or_load(&cfg, Some(&path), false, false).unwrap();
        assert!(!first.reused && path.exists() && path.with_extension("curve.csv").exists());
        assert!(path.with_extension("curve.png").exists() && !partial_path(&path).exists());
        let second = train_or_load(&cfg, Some(&path), false, false).unwrap();
        assert!(second.reused);
        assert_eq!(second.report.validation, first.report.validation);
        let (b1, b2) = (
            checkpoint_bytes(&first.model).unwrap(),
            checkpoint_bytes(&second.model).unwrap(),
        );
        assert_eq!(hash(&b1), hash(&b2), "loaded weights differ");
        let third = train_or_load(&cfg, Some(&path), true, false).unwrap();
        assert!(!third.reused);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_stopped_run_resumes_to_the_uninterrupted_result() {
        let dir = std::env::temp_dir().join(format!("harness-learn-resume-{}", std::process::id()));
        let path = dir.join("bc.bpk");
        let partial = partial_path(&path);
        // 4 curve points (the resumption unit) of 10 steps; stop after 2.
        let cfg = TrainConfig { steps: 40, ..tiny() };
        let straight = train(&cfg, false).unwrap();
        let stopped = train_resumable(&cfg, false, Some(&partial), Some(20)).unwrap();
        assert!(matches!(stopped, TrainOutcome::Stopped { step: 20 }));
        assert!(partial.exists() && !path.exists());
        let TrainOutcome::Done(direct) = train_resumable(&cfg, false, Some(&partial), None).unwrap() else {
            panic!("not finished");
        };
        assert_eq!(direct.resumed_from, 20, "did not resume from the partial");
        assert_eq!(
            hash(&checkpoint_bytes(&straight.model).unwrap()),
            hash(&checkpoint_bytes(&direct.model).unwrap())
        );
        assert_eq!(direct.curve, straight.curve);
        // Through the cache: stop again, then `train_or_load` finishes it.
        std::fs::remove_file(&partial).unwrap();
        train_resumable(&cfg, false, Some(&partial), Some(30)).unwrap();
        let resumed = train_or_load(&cfg, Some(&path), false, false).unwrap();
        assert!(!resumed.reused && !partial.exists());
        assert_eq!(
            hash(&checkpoint_bytes(&straight.model).unwrap()),
            hash(&std::fs::read(&path).unwrap()),
            "resumed weights differ from an uninterrupted run"
        );
        assert_eq!(resumed.report.validation, straight.validation);
        let csv = std::fs::read_to_string(path.with_extension("curve.csv")).unwrap();
        assert_eq!(csv, curve_csv(&straight.curve), "resumed learning curve differs");

        // A partial of another config is ignored (training starts over).
        let other = TrainConfig { seed: 9, ..cfg.clone() };
        train_resumable(&other, false, Some(&partial), Some(10)).unwrap();
        let _ = std::fs::remove_file(&path);
        train_or_load(&cfg, Some(&path), false, false).unwrap();
        assert_eq!(
            hash(&checkpoint_bytes(&straight.model).unwrap()),
            hash(&std::fs::read(&path).unwrap())
        );
        // A corrupt partial too.
        std::fs::write(&partial, b"HBCPART1garbage").unwrap();
        let _ = std::fs::remove_file(&path);
        train_or_load(&cfg, Some(&path), false, false).unwrap();
        assert!(!partial.exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The NGSIM folder of the shared data, or `None` with a notice.
    fn ngsim() -> Option<PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/commonroad");
        if root.join("ngsim").is_dir() {
            Some(root)
        } else {
            eprintln!("notice: {} is absent: NGSIM training tests skipped", root.display());
            None
        }
    }

    fn ngsim_config(root: &Path, files: serde_json::Value) -> TrainConfig {
        TrainConfig {
            data: Some(TrainData {
                kind: "log_replay".into(),
                params: serde_json::json!({"format": "commonroad", "data_root": root, "files": files}),
                examples: ExampleVehicles::EveryVehicle,
            }),
            ..tiny()
        }
    }

    #[test]
    fn the_default_config_keeps_its_key_and_serialization() {
        // suites/waymax.yaml's BC checkpoint is cached under this key.
        assert_eq!(
            TrainConfig::default().key(),
            "e07969210b3bf19d9c2d5320b1ceb565631441bffa054d1f6ed367bf56a8cee8"
        );
        let json = serde_json::to_value(TrainConfig::default()).unwrap();
        assert!(json.get("data").is_none(), "{json}");
    }

    #[test]
    fn data_configs_round_trip_and_validate() {
        let yaml = serde_json::json!({
            "steps": 10,
            "data": {"kind": "log_replay", "params": {"format": "commonroad", "data_root": "x", "files": ["a*"]},
                     "examples": "source_egos"}
        });
        let cfg: TrainConfig = serde_json::from_value(yaml).unwrap();
        let data = cfg.data.as_ref().unwrap();
        assert_eq!(data.examples, ExampleVehicles::SourceEgos);
        let back: TrainConfig = serde_json::from_value(serde_json::to_value(&cfg).unwrap()).unwrap();
        assert_eq!(back, cfg);
        // Strict fields, known kinds, a clear error for a missing folder.
        let typo = serde_json::json!({"data": {"kind": "log_replay", "params": {}, "exmaples": "x"}});
        assert!(serde_json::from_value::<TrainConfig>(typo).is_err());
        let other = TrainConfig {
            data: Some(TrainData {
                kind: "procedural".into(),
                ..data.clone()
            }),
            ..cfg.clone()
        };
        assert!(other.validate().unwrap_err().contains("unknown data kind"));
        let missing = TrainConfig {
            data: Some(TrainData {
                params: serde_json::json!({"format": "commonroad", "data_root": "/nonexistent/harness-data"}),
                ..data.clone()
            }),
            ..cfg.clone()
        };
        let err = missing.validate().unwrap_err();
        assert!(err.contains("data folder is missing"), "{err}");
        assert!(matches!(datasets(&missing), Err(LearnError::Config(_))));
        let bad = TrainConfig {
            data: Some(TrainData {
                params: serde_json::json!({"format": "commonroad", "data_root": "/tmp", "min_lenght": 3}),
                ..data.clone()
            }),
            ..cfg
        };
        assert!(bad.validate().unwrap_err().contains("min_lenght"));
    }

    #[test]
    fn keys_change_with_the_data_selection() {
        let Some(root) = ngsim() else { return };
        let a = ngsim_config(&root, serde_json::json!(["ngsim/USA_US101-1_1_T-1.xml"]));
        let b = ngsim_config(&root, serde_json::json!(["ngsim/USA_US101-1_2_T-1.xml"]));
        a.validate().unwrap();
        assert_ne!(a.key(), b.key());
        assert_ne!(
            a.key(),
            TrainConfig {
                data: None,
                ..a.clone()
            }
            .key()
        );
        let egos = TrainConfig {
            data: a.data.clone().map(|d| TrainData {
                examples: ExampleVehicles::SourceEgos,
                ..d
            }),
            ..a.clone()
        };
        assert_ne!(a.key(), egos.key());
        // The same files through another path to the root: the same key.
        let other_root = root.join("ngsim/..");
        assert_eq!(
            a.key(),
            ngsim_config(&other_root, serde_json::json!(["ngsim/USA_US101-1_1_T-1.xml"])).key()
        );
    }

    #[test]
    fn a_tiny_ngsim_run_learns() {
        let Some(root) = ngsim() else { return };
        let cfg = TrainConfig {
            steps: 40,
            validation_every: 2,
            step_stride: 10,
            ..ngsim_config(
                &root,
                serde_json::json!(["ngsim/USA_US101-1_1_T-1.xml", "ngsim/USA_Lanker-1_2_T-1.xml"]),
            )
        };
        let (train_set, val_set) = datasets(&cfg).unwrap();
        assert!(
            train_set.len() > 50 && !val_set.is_empty(),
            "{} / {}",
            train_set.len(),
            val_set.len()
        );
        let t = train(&cfg, false).unwrap();
        let (first, last) = (t.curve.first().unwrap().train_loss, t.curve.last().unwrap().train_loss);
        assert!(last < first, "loss {first} -> {last}");
        assert!(t.validation.examples == val_set.len() && t.validation.min_ade.is_finite());
        // Source egos only: fewer examples, the same recordings.
        let egos = TrainConfig {
            data: cfg.data.clone().map(|d| TrainData {
                examples: ExampleVehicles::SourceEgos,
                ..d
            }),
            ..cfg.clone()
        };
        let (egos_train, _) = datasets(&egos).unwrap();
        assert!(!egos_train.is_empty() && egos_train.len() < train_set.len());
    }

    #[test]
    fn keys_change_with_the_config() {
        let a = TrainConfig::default();
        let b = TrainConfig {
            lr: 2e-3,
            ..TrainConfig::default()
        };
        assert_ne!(a.key(), b.key());
        assert_eq!(a.key(), TrainConfig::default().key());
    }
}
