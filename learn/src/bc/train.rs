//! Training the BC network inside harness: examples from procedural scenes
//! (every logged vehicle with a full valid future, at decision steps every
//! `step_stride` steps from the current index, seen in its own frame),
//! winner-takes-all regression (smooth L1 on the mode closest to the log
//! by ADE) plus cross-entropy on the winner's logit (MultiPath/MTR style),
//! Adam, a train/validation split by scene index and open-loop minADE /
//! minFDE / miss rate on validation. Everything random (weights, batch
//! order) comes from `harness_core::rng` keyed by the config's seed, so a
//! config fixes the checkpoint bytes. Checkpoints are cached under a key
//! hashing (training config, data config, code version), written
//! atomically, with the learning curve (CSV) and the metrics (JSON) beside
//! them; a cached checkpoint is reused unless `retrain` is set.
//!
//! # Shapes
//! Targets: `[B, 1, T, 2]` logged future positions in the ego frame; the
//! per-mode ADE `[B, M]` picks the winner (one-hot `[B, M]`), the loss is
//! a scalar.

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
use harness_scenarios::{ProceduralParams, generate_scene};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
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
        Ok(())
    }

    /// The checkpoint key: SHA-256 of (this config, the code version, the
    /// burn version), hex.
    pub fn key(&self) -> String {
        let json = serde_json::to_string(&(self, CODE_VERSION, "burn-0.22.1")).unwrap_or_default();
        let digest = Sha256::digest(json.as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }

    fn is_validation(&self, index: u64) -> bool {
        index % self.validation_every == self.validation_every - 1
    }
}

/// Encoded examples with their targets.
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
    let horizon = cfg.horizon;
    let log = &scene.log;
    let sdc_route = ArcPolyline::new(&scene.route);
    let mut out = Dataset {
        examples: Vec::new(),
        targets: Vec::new(),
    };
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
    out
}

/// The training and validation sets of a config (scenes in parallel,
/// collected in scene order, so the sets do not depend on thread count).
pub fn build_datasets(cfg: &TrainConfig) -> (Dataset, Dataset) {
    let parts: Vec<(bool, Dataset)> = (0..cfg.scenes)
        .into_par_iter()
        .map(|i| {
            let scene = generate_scene(&cfg.procedural, cfg.seed, i);
            (
                cfg.is_validation(i),
                scene_examples(&cfg.model, &scene, cfg.step_stride),
            )
        })
        .collect();
    let mut train = Dataset {
        examples: Vec::new(),
        targets: Vec::new(),
    };
    let mut val = Dataset {
        examples: Vec::new(),
        targets: Vec::new(),
    };
    for (is_val, d) in parts {
        let into = if is_val { &mut val } else { &mut train };
        into.examples.extend(d.examples);
        into.targets.extend(d.targets);
    }
    (train, val)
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

/// Trains from scratch (no cache): the core of `train_or_load`.
pub fn train(cfg: &TrainConfig, progress: bool) -> Result<Trained, LearnError> {
    cfg.validate().map_err(LearnError::Config)?;
    let (train_set, val_set) = build_datasets(cfg);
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
    let bar = if progress {
        indicatif::ProgressBar::new(cfg.steps as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("training bc {bar:30} {pos}/{len} steps {msg} [{elapsed}<{eta}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut curve = Vec::new();
    let (mut window, mut window_n) = (0.0, 0usize);
    let mut train_secs = 0.0;
    let batch = cfg.batch.min(train_set.len());
    for step in 1..=cfg.steps {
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
        }
    }
    bar.finish_and_clear();
    let model = model.valid();
    let validation = evaluate(&model, &cfg.model, &val_set, &inner)?;
    Ok(Trained {
        model,
        curve,
        validation,
        train_examples: train_set.len(),
        samples_per_second: (cfg.steps * batch) as f64 / train_secs.max(1e-9),
    })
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

/// Writes `bytes` to `path` atomically (temporary file + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let io = |e: std::io::Error| LearnError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// The cache directory: `$HARNESS_CACHE` or `target/harness-cache`.
pub fn cache_dir() -> PathBuf {
    std::env::var_os("HARNESS_CACHE")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("target/harness-cache"))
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

/// Loads the cached checkpoint of `cfg` (at `checkpoint` or under the
/// cache dir by key) or trains and writes it (checkpoint, `.json` report,
/// `.curve.csv`). `retrain` forces training.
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
        .unwrap_or_else(|| cache_dir().join(format!("bc-{}.bpk", &key[..16])));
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
    let trained = train(cfg, progress)?;
    let report = TrainReport {
        key,
        config: cfg.clone(),
        validation: trained.validation.clone(),
        train_examples: trained.train_examples,
        samples_per_second: trained.samples_per_second,
        code_version: CODE_VERSION.into(),
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    // Sidecars first, the checkpoint last: its presence marks a complete run.
    write_atomic(&report_path, json.as_bytes())?;
    write_atomic(&path.with_extension("curve.csv"), curve_csv(&trained.curve).as_bytes())?;
    write_atomic(&path, &checkpoint_bytes(&trained.model)?)?;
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
