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

use super::{eval::*, partial::*};
pub use crate::artifacts::{cache_dir, partial_path, write_atomic};
use crate::bc::model::{BcInput, BcModel, BcModelConfig};
use crate::encoding::Encoded;
use crate::error::LearnError;
use crate::progress::ProgressSink;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use harness_core::rng::{HarnessRng, rng_from_seed};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

// The old paths of everything that moved out of this file.
pub use super::checkpoint::{Loaded, TrainReport, checkpoint_bytes, curve_png, load_checkpoint, train_or_load};
pub use super::config::{CODE_VERSION, ExampleVehicles, MISS_THRESHOLD, Perturb, TrainConfig, TrainData};
pub use super::data::{
    DataContext, Dataset, ResolvedData, build_datasets, datasets, perturbed_examples, resolve_data, scene_examples,
};
pub use super::eval::{OpenLoopMetrics, argmax, evaluate};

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

/// The WTA + classification loss (scalar, `[1]`) of the examples `idx`
/// as their part of a batch of `batch` examples: the whole batch when
/// `batch == idx.len()`; the parts of a split batch sum to its loss.
fn wta_loss(
    model: &BcModel,
    cfg: &BcModelConfig,
    data: &Dataset,
    idx: &[usize],
    batch: usize,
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
    let reg = (reg * onehot.clone()).sum().div_scalar(batch as f64);
    let ce = (log_softmax(out.logits, 1) * onehot).sum().div_scalar(-(batch as f64));
    Ok(reg + ce)
}

/// One step's loss and gradients with the batch split into `cfg.shards`
/// fixed groups (by position in the batch, never by thread count), each
/// on a fork of the model (its own autodiff graph) in a one-thread pool
/// of its own, the gradients summed in group order.
fn sharded_step(
    model: &BcModel,
    cfg: &TrainConfig,
    data: &Dataset,
    idx: &[usize],
    device: &Device,
    step: usize,
) -> Result<(f64, GradientsParams), LearnError> {
    use rayon::prelude::*;
    let n = idx.len();
    let s = cfg.shards.clamp(1, n.max(1));
    let groups: Vec<&[usize]> = (0..s)
        .map(|k| &idx[k * n / s..(k + 1) * n / s])
        .filter(|g| !g.is_empty())
        .collect();
    let parts: Vec<Result<(f64, GradientsParams), LearnError>> = groups
        .par_iter()
        .enumerate()
        .map(|(k, g)| {
            crate::pools::in_group(k, || {
                let net = model.clone().fork(device);
                let loss = wta_loss(&net, &cfg.model, data, g, n, device)?;
                let value = tensor_vec(loss.clone())?.first().copied().unwrap_or(f32::NAN) as f64;
                Ok((value, GradientsParams::from_grads(loss.backward(), &net)))
            })
        })
        .collect();
    let mut acc = burn::optim::GradientsAccumulator::<BcModel>::new();
    let mut value = 0.0;
    for part in parts {
        let (v, grads) = part?;
        value += v;
        acc.accumulate(model, grads);
    }
    if !value.is_finite() {
        return Err(LearnError::NonFiniteLoss { step });
    }
    Ok((value, acc.grads()))
}

fn shuffle(order: &mut [usize], rng: &mut HarnessRng) {
    for i in (1..order.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
}

/// Trains from scratch (no cache, no partial checkpoint).
pub fn train(cfg: &TrainConfig, progress: Option<&dyn ProgressSink>) -> Result<Trained, LearnError> {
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

/// Trains `cfg`; with `partial`, writes the resumable state there at every
/// curve point and first continues from it when it holds this config's
/// key. `stop_after` stops (as a kill would, but on a checkpoint) after
/// the first curve point at or beyond that step: for tests and tools.
pub fn train_resumable(
    cfg: &TrainConfig,
    progress: Option<&dyn ProgressSink>,
    partial: Option<&Path>,
    stop_after: Option<usize>,
) -> Result<TrainOutcome, LearnError> {
    cfg.validate()?;
    let key = cfg.key();
    crate::allocator::tune_allocator();
    let (train_set, val_set) = datasets(cfg)?;
    if train_set.is_empty() {
        return Err(LearnError::NoExamples);
    }
    let device = Device::flex().autodiff();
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
    if let Some(resumed) = partial.and_then(|p| read_partial(p, &key, cfg.steps, progress)) {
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
        if let Some(sink) = progress {
            sink.line(&format!("resuming bc training at step {done}/{}", cfg.steps));
        }
    }
    let bar = progress.map_or_else(indicatif::ProgressBar::hidden, |p| p.bar(cfg.steps as u64));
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
        let (value, grads) = if cfg.shards <= 1 {
            let loss = wta_loss(&model, &cfg.model, &train_set, idx, idx.len(), &device)?;
            let value = tensor_vec(loss.clone())?.first().copied().unwrap_or(f32::NAN) as f64;
            if !value.is_finite() {
                return Err(LearnError::NonFiniteLoss { step });
            }
            (value, GradientsParams::from_grads(loss.backward(), &model))
        } else {
            sharded_step(&model, cfg, &train_set, idx, &device, step)?
        };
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
                Some(evaluate(&model.valid(), &cfg.model, &val_set)?.min_ade)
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
    let validation = evaluate(&model, &cfg.model, &val_set)?;
    Ok(TrainOutcome::Done(Box::new(Trained {
        model,
        curve,
        validation,
        train_examples: train_set.len(),
        samples_per_second: (cfg.steps * batch) as f64 / train_secs.max(1e-9),
        resumed_from: resumed_from.unwrap_or(0),
    })))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bc::checkpoint::curve_csv;
    use harness_scenarios::generate_scene;
    use sha2::{Digest, Sha256};
    use std::path::PathBuf;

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
        harness_core::fsio::hex(&Sha256::digest(bytes))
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
    fn perturbed_copies_return_to_the_log_and_are_the_clean_ones_without_noise() {
        let cfg = tiny();
        let scene = generate_scene(&cfg.procedural, 3, 0);
        let clean = scene_examples(&cfg.model, &scene, cfg.step_stride);
        let none = Perturb {
            copies: 2,
            lateral_m: 0.0,
            yaw_rad: 0.0,
            speed_frac: 0.0,
            ..Perturb::default()
        };
        let same = perturbed_examples(&cfg, &none, &scene);
        assert_eq!(same.len(), 2 * clean.len());
        for (k, t) in same.targets.iter().enumerate() {
            assert_eq!(t, &clean.targets[k / 2]);
            assert_eq!(same.examples[k].flat(), clean.examples[k / 2].flat());
        }
        // Sideways only (d): seen from the displaced pose the label starts
        // beside it (0.05 d back after 0.1 s) and from 2 s on is the logged
        // future itself, d across.
        let side = Perturb {
            copies: 1,
            yaw_rad: 0.0,
            speed_frac: 0.0,
            lateral_m: 1.5,
            return_s: 2.0,
        };
        let moved = perturbed_examples(&cfg, &side, &scene);
        assert_eq!(moved.len(), clean.len());
        let mut shifted = 0;
        for (m, c) in moved.targets.iter().zip(&clean.targets) {
            let dy = |k: usize| m[2 * k + 1] - c[2 * k + 1];
            let late = dy(25);
            assert!((late - dy(29)).abs() < 1e-3 && late.abs() <= 1.5 + 1e-3);
            assert!((dy(0) - 0.05 * late).abs() < 1e-3, "{} vs {late}", dy(0));
            assert!((m[0] - c[0]).abs() < 1e-3 && (m[40] - c[40]).abs() < 1e-3);
            shifted += (late.abs() > 0.05) as usize;
        }
        assert!(shifted * 2 > moved.len(), "{shifted} of {} moved", moved.len());
        // The same draws every time.
        assert_eq!(perturbed_examples(&cfg, &side, &scene).targets, moved.targets);
    }

    #[test]
    fn loss_goes_down_and_training_is_bit_reproducible() {
        let cfg = tiny();
        let a = train(&cfg, None).unwrap();
        let first = a.curve.first().unwrap().train_loss;
        let last = a.curve.last().unwrap().train_loss;
        assert!(last < first, "loss {first} -> {last}");
        let b = train(&cfg, None).unwrap();
        let (ha, hb) = (
            hash(&checkpoint_bytes(&a.model).unwrap()),
            hash(&checkpoint_bytes(&b.model).unwrap()),
        );
        assert_eq!(ha, hb, "same config, different weights");
        let other = train(&TrainConfig { seed: 8, ..cfg }, None).unwrap();
        assert_ne!(ha, hash(&checkpoint_bytes(&other.model).unwrap()));
    }

    #[test]
    fn checkpoint_round_trip_and_cache_reuse() {
        let dir = std::env::temp_dir().join(format!("harness-learn-test-{}", std::process::id()));
        let path = dir.join("bc.bpk");
        let cfg = TrainConfig { steps: 5, ..tiny() };
        let first = train_or_load(&cfg, Some(&path), false, None).unwrap();
        assert!(!first.reused && path.exists() && path.with_extension("curve.csv").exists());
        assert!(path.with_extension("curve.png").exists() && !partial_path(&path).exists());
        let second = train_or_load(&cfg, Some(&path), false, None).unwrap();
        assert!(second.reused);
        assert_eq!(second.report.validation, first.report.validation);
        let (b1, b2) = (
            checkpoint_bytes(&first.model).unwrap(),
            checkpoint_bytes(&second.model).unwrap(),
        );
        assert_eq!(hash(&b1), hash(&b2), "loaded weights differ");
        let third = train_or_load(&cfg, Some(&path), true, None).unwrap();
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
        let straight = train(&cfg, None).unwrap();
        let stopped = train_resumable(&cfg, None, Some(&partial), Some(20)).unwrap();
        assert!(matches!(stopped, TrainOutcome::Stopped { step: 20 }));
        assert!(partial.exists() && !path.exists());
        let TrainOutcome::Done(direct) = train_resumable(&cfg, None, Some(&partial), None).unwrap() else {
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
        train_resumable(&cfg, None, Some(&partial), Some(30)).unwrap();
        let resumed = train_or_load(&cfg, Some(&path), false, None).unwrap();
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
        train_resumable(&other, None, Some(&partial), Some(10)).unwrap();
        let _ = std::fs::remove_file(&path);
        train_or_load(&cfg, Some(&path), false, None).unwrap();
        assert_eq!(
            hash(&checkpoint_bytes(&straight.model).unwrap()),
            hash(&std::fs::read(&path).unwrap())
        );
        // A partial with one flipped byte (reliability item 6), and a corrupt
        // one, too.
        train_resumable(&cfg, None, Some(&partial), Some(10)).unwrap();
        let mut bytes = std::fs::read(&partial).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 1;
        let flipped = bytes.clone();
        let notice = super::super::partial::read_partial(&partial, &cfg.key(), cfg.steps, None);
        assert!(notice.is_some(), "the intact partial is read");
        std::fs::write(&partial, &flipped).unwrap();
        assert!(super::super::partial::read_partial(&partial, &cfg.key(), cfg.steps, None).is_none());
        std::fs::write(&partial, b"HBCPART2garbage").unwrap();
        let _ = std::fs::remove_file(&path);
        train_or_load(&cfg, Some(&path), false, None).unwrap();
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
            data: Some(TrainData::new(
                "log_replay",
                serde_json::json!({"format": "commonroad", "data_root": root, "files": files}),
                ExampleVehicles::EveryVehicle,
            )),
            ..tiny()
        }
    }

    #[test]
    fn a_sharded_training_matches_the_single_pass_up_to_float_order() {
        let single = TrainConfig { steps: 10, ..tiny() };
        let sharded = TrainConfig {
            shards: 2,
            ..single.clone()
        };
        let run = |cfg: &TrainConfig, threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| train(cfg, None)).unwrap()
        };
        let (a, b1, b2) = (run(&single, 2), run(&sharded, 1), run(&sharded, 2));
        let h = |t: &Trained| hash(&checkpoint_bytes(&t.model).unwrap());
        assert_eq!(h(&b1), h(&b2), "the groups depend on the batch, not on the pool");
        assert_ne!(h(&a), h(&b1), "another summation order");
        // The same objective: the learning curves agree to float error.
        for (p, q) in a.curve.iter().zip(&b1.curve) {
            assert!(
                (p.train_loss - q.train_loss).abs() < 1e-3 * (1.0 + p.train_loss.abs()),
                "{p:?} vs {q:?}"
            );
        }
        let json = serde_json::to_value(&sharded).unwrap();
        assert_eq!(json["shards"], 2);
        assert!(serde_json::to_value(&single).unwrap().get("shards").is_none());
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
    fn relative_data_roots_resolve_in_the_bound_context_only() {
        let dir = std::env::temp_dir().join(format!("harness-bc-data-ctx-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("logs-here")).unwrap();
        let mut cfg = TrainConfig {
            data: Some(TrainData::new(
                "log_replay",
                serde_json::json!({"format": "commonroad", "data_root": "logs-here"}),
                ExampleVehicles::EveryVehicle,
            )),
            ..tiny()
        };
        if std::env::var_os("HARNESS_DATA_ROOT").is_none() {
            // Unbound: the working directory, which has no `logs-here`.
            let err = cfg.validate().unwrap_err().to_string();
            assert!(err.contains("data folder is missing"), "{err}");
            cfg.set_data_context(&DataContext {
                suite_dir: dir.clone(),
                data_root: None,
            });
            // Bound: the folder is found (and holds no recording).
            let err = cfg.validate().unwrap_err().to_string();
            assert!(err.contains("matches the selection"), "{err}");
            // The context is not part of the key or the serialization.
            let mut unbound = cfg.clone();
            unbound.set_data_context(&DataContext::default());
            assert_eq!(
                serde_json::to_string(&cfg).unwrap(),
                serde_json::to_string(&unbound).unwrap()
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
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
        assert!(other.validate().unwrap_err().to_string().contains("unknown data kind"));
        let missing = TrainConfig {
            data: Some(TrainData {
                params: serde_json::json!({"format": "commonroad", "data_root": "/nonexistent/harness-data"}),
                ..data.clone()
            }),
            ..cfg.clone()
        };
        let err = missing.validate().unwrap_err().to_string();
        assert!(err.contains("data folder is missing"), "{err}");
        assert!(matches!(
            datasets(&missing),
            Err(LearnError::InvalidConfig(crate::error::ConfigError::Data(_)))
        ));
        let bad = TrainConfig {
            data: Some(TrainData {
                params: serde_json::json!({"format": "commonroad", "data_root": "/tmp", "min_lenght": 3}),
                ..data.clone()
            }),
            ..cfg
        };
        assert!(bad.validate().unwrap_err().to_string().contains("min_lenght"));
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
        let t = train(&cfg, None).unwrap();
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
