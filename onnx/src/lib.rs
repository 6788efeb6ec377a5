//! harness-onnx: `kind: onnx` agents, so a policy trained in PyTorch or JAX
//! runs in a suite as it is, exported to ONNX, with no Python in the loop.
//! The model sees exactly what `harness.VecEnv` and `harness.evaluate`
//! give Python policies: learn's encoding (`harness_learn::encoding`) of
//! one decision, batch size 1, float32 inputs named by the observation keys
//! it wants (`ego (1, 129)`, `agents (1, 16, 83)`, `agent_mask (1, 16)`,
//! `map (1, 64, 42)`, `map_mask (1, 64)`, `cv (1, 2)` with the default
//! encoder; any subset), and its first output is either `(1, 2)`
//! [acceleration m/s^2, curvature 1/m] or `(1, K, 3)` ego-frame waypoints
//! (batch `N` for a dynamic-batch model, below)
//! [x, y, yaw] at 0.1 s spacing. Layout mismatches are found when the
//! suite loads, not mid-run.
//!
//! The runtime is tract (pure Rust: nothing to download or link, builds
//! with the workspace; `docs/dependencies.md` has the choice and its
//! cost).
//!
//! Batching: a model whose inputs declare a dynamic first dimension (an
//! ONNX `dim_param`, as `torch.onnx.export(..., dynamic_axes=...)` writes)
//! is optimised once for a fixed batch of `BATCH` rows and runs the
//! decisions of an `act` call `BATCH` at a time, the last group padded with
//! zero rows (whose outputs are dropped). The batch size tract sees never
//! changes, so its kernels and their summation order are the same for every
//! row whatever the other rows hold: an action never depends on the other
//! decisions of a batch (the agent contract, bit for bit) and the results
//! are the same at any thread count. A model with a fixed batch of 1 is
//! optimised for batch 1 and run once per decision, as before.
//! tract is kept out of harness-core and harness-agents: only the suite
//! resolver (harness) reaches this crate, through `build_onnx_agent`.

use harness_core::{Action, Agent, AgentError, BicycleAction, Decision};
use harness_learn::encoding::{Encoded, EncoderConfig, encode_observation};
use serde::Deserialize;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use tract_onnx::prelude::*;

/// The agent kind this crate provides.
pub const KIND: &str = "onnx";

/// Rows per inference of a dynamic-batch model (the runner's largest
/// agent batch, `harness::runner::SCENES_PER_CHUNK`, is 8).
pub const BATCH: usize = 8;

/// The observation keys a model input may be named by.
pub const OBS_KEYS: [&str; 6] = ["ego", "agents", "agent_mask", "map", "map_mask", "cv"];

/// Why a `kind: onnx` agent cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    #[error("{0}")]
    Params(String),
    #[error("cannot read ONNX model {path}: {message}")]
    Load { path: String, message: String },
    #[error("ONNX model {path}: input `{input}` is not an observation key (expected one of {keys})", keys = OBS_KEYS.join(", "))]
    UnknownInput { path: String, input: String },
    #[error("ONNX model {path}: {message}")]
    Layout { path: String, message: String },
    /// Inference failed (a tract error, or a caught tract panic).
    #[error("{path}: {message}")]
    Run { path: String, message: String },
    #[error("{path}: output value {index} is {value} (actions must be finite)")]
    NonFiniteOutput { path: String, index: usize, value: f32 },
}

/// Suite `params:` of `kind: onnx`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnnxParams {
    /// The .onnx file, relative to the suite file's folder.
    pub model: PathBuf,
}

/// What the model's first output is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputKind {
    /// (1, 2) [acceleration, curvature].
    Bicycle,
    /// (1, K, 3) waypoints.
    Trajectory(usize),
}

type Plan = TypedRunnableModel<TypedModel>;

/// An ONNX policy.
pub struct OnnxAgent {
    name: String,
    path: String,
    plan: Plan,
    /// Index into `OBS_KEYS` of each model input, in input order.
    inputs: Vec<usize>,
    output: OutputKind,
    /// Rows per inference: `BATCH` for a dynamic-batch model, else 1.
    batch: usize,
    enc: EncoderConfig,
}

/// The shape of observation key `k` for a batch of `b`.
fn key_shape_n(cfg: &EncoderConfig, k: usize, b: usize) -> Vec<usize> {
    match k {
        0 => vec![b, cfg.ego_dim()],
        1 => vec![b, cfg.max_agents, cfg.agent_dim()],
        2 => vec![b, cfg.max_agents],
        3 => vec![b, cfg.max_polylines, cfg.map_dim()],
        4 => vec![b, cfg.max_polylines],
        _ => vec![b, 2],
    }
}

fn key_data(e: &Encoded, k: usize) -> &[f32] {
    match k {
        0 => &e.ego,
        1 => &e.agents,
        2 => &e.agent_mask,
        3 => &e.map,
        4 => &e.map_mask,
        _ => &e.cv,
    }
}

/// tract reports errors as values, but a malformed file should never take
/// the process down even where a parser asserts: panics become errors too.
fn guarded<T>(f: impl FnOnce() -> TractResult<T>) -> Result<T, String> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(format!("{e:#}")),
        Err(p) => Err(format!(
            "the ONNX runtime failed: {}",
            p.downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| p.downcast_ref::<&str>().copied())
                .unwrap_or("panic")
        )),
    }
}

/// Checks, before tract builds anything, that every initializer holds as
/// many values as its dims say: tract trusts the dims and panicked (caught,
/// but the message was the panic's) on a file whose weights lie about
/// their size. External data and complex numbers are left to tract.
fn check_initializers(proto: &tract_onnx::pb::ModelProto) -> Result<(), String> {
    let Some(graph) = proto.graph.as_ref() else {
        return Ok(());
    };
    for t in &graph.initializer {
        let name = if t.name.is_empty() {
            "(unnamed)"
        } else {
            t.name.as_str()
        };
        let mut count: u64 = 1;
        for &d in &t.dims {
            let d = u64::try_from(d).map_err(|_| format!("initializer `{name}` has a negative dimension ({d})"))?;
            count = count
                .checked_mul(d)
                .ok_or_else(|| format!("initializer `{name}`: dims {:?} overflow", t.dims))?;
        }
        if t.data_location == Some(1) {
            continue;
        }
        // (bytes per value in raw_data, values in the typed field)
        let (size, typed) = match t.data_type {
            1 => (4, t.float_data.len()),
            2 | 3 | 9 => (1, t.int32_data.len()),
            4 | 5 | 10 | 16 => (2, t.int32_data.len()),
            6 => (4, t.int32_data.len()),
            7 => (8, t.int64_data.len()),
            11 => (8, t.double_data.len()),
            12 => (4, t.uint64_data.len()),
            13 => (8, t.uint64_data.len()),
            8 => (0, t.string_data.len()),
            _ => continue,
        };
        let holds = if !t.raw_data.is_empty() && size > 0 {
            if t.raw_data.len() as u64 % size != 0 {
                return Err(format!(
                    "initializer `{name}`: {} bytes of raw data is not a whole number of {size}-byte values",
                    t.raw_data.len()
                ));
            }
            t.raw_data.len() as u64 / size
        } else {
            typed as u64
        };
        if holds != count {
            return Err(format!(
                "initializer `{name}` says dims {:?} ({count} values) but holds {holds}: the file is damaged",
                t.dims
            ));
        }
    }
    Ok(())
}

impl OnnxAgent {
    /// Loads, checks and optimises the model at `path`.
    pub fn load(name: &str, path: &Path) -> Result<Self, OnnxError> {
        let shown = path.display().to_string();
        let enc = EncoderConfig::default();
        let bytes = harness_core::fsio::read_bounded(path, harness_core::fsio::MAX_CHECKPOINT_BYTES).map_err(|e| {
            OnnxError::Load {
                path: shown.clone(),
                message: e.to_string(),
            }
        })?;
        let load_err = |message: String| OnnxError::Load {
            path: shown.clone(),
            message,
        };
        // Parsed once: the initializers are checked on the proto, then
        // tract builds the model from it.
        let onnx = tract_onnx::onnx();
        let proto = guarded(|| onnx.proto_model_for_read(&mut bytes.as_slice())).map_err(load_err)?;
        check_initializers(&proto).map_err(|message| OnnxError::Layout {
            path: shown.clone(),
            message,
        })?;
        let model = guarded(|| onnx.model_for_proto_model(&proto)).map_err(load_err)?;
        let names: Vec<String> = guarded(|| {
            Ok(model
                .input_outlets()?
                .iter()
                .map(|o| model.node(o.node).name.clone())
                .collect())
        })
        .map_err(load_err)?;
        if names.is_empty() {
            return Err(OnnxError::Layout {
                path: shown,
                message: "the model has no inputs".into(),
            });
        }
        // Checked before tract types the graph: with no output it panics.
        let outputs = guarded(|| Ok(model.output_outlets()?.len())).map_err(load_err)?;
        if outputs == 0 {
            return Err(OnnxError::Layout {
                path: shown,
                message: "the model has no outputs (it needs one: (1, 2) actions or (1, K, 3) waypoints)".into(),
            });
        }
        let mut inputs = Vec::with_capacity(names.len());
        for n in &names {
            let k = OBS_KEYS
                .iter()
                .position(|k| k == n)
                .ok_or_else(|| OnnxError::UnknownInput {
                    path: shown.clone(),
                    input: n.clone(),
                })?;
            if inputs.contains(&k) {
                return Err(OnnxError::Layout {
                    path: shown,
                    message: format!("input `{n}` appears twice"),
                });
            }
            inputs.push(k);
        }
        let layout_err = |message: String| OnnxError::Layout {
            path: shown.clone(),
            message,
        };
        // Dynamic batch: every input's first dimension is a symbol (or
        // unknown); a fixed 1 anywhere keeps batch 1.
        let dynamic = guarded(|| {
            let mut all = true;
            for i in 0..inputs.len() {
                let first = model.input_fact(i)?.shape.dim(0);
                let fixed = matches!(first, Some(tract_onnx::tract_hir::infer::GenericFactoid::Only(ref d)) if d.to_i64().is_ok());
                all &= !fixed;
            }
            Ok(all)
        })
        .map_err(load_err)?;
        // A dynamic-batch model that cannot be typed for BATCH rows (a
        // Reshape to a fixed batch of 1, say) runs one row at a time.
        let batched_ok = dynamic
            && guarded(|| {
                let mut m = model.clone();
                for (i, &k) in inputs.iter().enumerate() {
                    m = m.with_input_fact(i, f32::fact(key_shape_n(&enc, k, BATCH)).into())?;
                }
                let t = m.into_optimized()?;
                let f = t.output_fact(0)?;
                Ok(f.shape.as_concrete().is_some_and(|s| s.first() == Some(&BATCH)))
            })
            .unwrap_or(false);
        let batch = if batched_ok { BATCH } else { 1 };
        let typed = guarded(|| {
            let mut m = model;
            for (i, &k) in inputs.iter().enumerate() {
                m = m.with_input_fact(i, f32::fact(key_shape_n(&enc, k, batch)).into())?;
            }
            m.into_optimized()
        })
        .map_err(|m| {
            layout_err(format!(
                "does not accept the observation layout (input shapes {}): {m}",
                {
                    inputs
                        .iter()
                        .map(|&k| format!("{} {:?}", OBS_KEYS[k], key_shape_n(&enc, k, batch)))
                        .collect::<Vec<_>>()
                        .join(", ")
                }
            ))
        })?;
        let (dt, shape) = guarded(|| {
            let f = typed.output_fact(0)?;
            Ok((f.datum_type, f.shape.as_concrete().map(|s| s.to_vec())))
        })
        .map_err(layout_err)?;
        if dt != f32::datum_type() {
            return Err(layout_err(format!("output 0 is {dt:?}, expected float32")));
        }
        let output = match shape.as_deref() {
            Some([b, 2]) if *b == batch => OutputKind::Bicycle,
            Some([b, k, 3]) if *b == batch && *k >= 1 => OutputKind::Trajectory(*k),
            other => {
                return Err(layout_err(format!(
                    "output 0 has shape {other:?} for a batch of {batch}; expected ({batch}, 2) [accel, curvature] or ({batch}, K, 3) waypoints"
                )));
            }
        };
        let plan = guarded(|| typed.into_runnable()).map_err(layout_err)?;
        Ok(Self {
            name: name.to_string(),
            path: shown,
            plan,
            inputs,
            output,
            batch,
            enc,
        })
    }

    pub fn output(&self) -> OutputKind {
        self.output
    }

    /// Rows per inference: `BATCH` for a dynamic-batch model, else 1.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The model's action for one encoded decision.
    pub fn run_encoded(&self, e: &Encoded) -> Result<Action, OnnxError> {
        Ok(self.run_batch(std::slice::from_ref(e))?.remove(0))
    }

    /// The model's actions for encoded decisions, `self.batch` per
    /// inference (module doc: the last group padded with zero rows).
    pub fn run_batch(&self, encoded: &[Encoded]) -> Result<Vec<Action>, OnnxError> {
        let mut actions = Vec::with_capacity(encoded.len());
        for group in encoded.chunks(self.batch) {
            let out = guarded(|| {
                let mut tv: TVec<TValue> = tvec![];
                for &k in &self.inputs {
                    let shape = key_shape_n(&self.enc, k, self.batch);
                    let row: usize = shape[1..].iter().product();
                    let mut data = Vec::with_capacity(row * self.batch);
                    for e in group {
                        data.extend_from_slice(key_data(e, k));
                    }
                    data.resize(row * self.batch, 0.0);
                    tv.push(Tensor::from_shape(&shape, &data)?.into());
                }
                let out = self.plan.run(tv)?;
                Ok(out[0].as_slice::<f32>()?.to_vec())
            })
            .map_err(|message| OnnxError::Run {
                path: self.path.clone(),
                message,
            })?;
            let per_row = out.len() / self.batch;
            for r in 0..group.len() {
                let row = &out[r * per_row..(r + 1) * per_row];
                if let Some(i) = row.iter().position(|v| !v.is_finite()) {
                    return Err(OnnxError::NonFiniteOutput {
                        path: self.path.clone(),
                        index: i,
                        value: row[i],
                    });
                }
                actions.push(match self.output {
                    OutputKind::Bicycle => Action::Bicycle(BicycleAction {
                        accel: row[0] as f64,
                        curvature: row[1] as f64,
                    }),
                    OutputKind::Trajectory(_) => Action::Trajectory(
                        row.chunks_exact(3)
                            .map(|w| [w[0] as f64, w[1] as f64, w[2] as f64])
                            .collect(),
                    ),
                });
            }
        }
        Ok(actions)
    }
}

impl Agent for OnnxAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        let encoded: Vec<Encoded> = batch.iter().map(|d| encode_observation(&self.enc, &d.obs)).collect();
        self.run_batch(&encoded).map_err(|e| AgentError::Failed {
            agent: self.name.clone(),
            message: e.to_string(),
        })
    }
}

/// The suite resolver's hook: a `kind: onnx` agent from its `params`
/// (`{model: PATH}`, PATH relative to `suite_dir`).
pub fn build_onnx_agent(name: &str, params: &serde_json::Value, suite_dir: &Path) -> Result<Box<dyn Agent>, OnnxError> {
    let p: OnnxParams = serde_json::from_value(if params.is_null() {
        serde_json::json!({})
    } else {
        params.clone()
    })
    .map_err(|e| OnnxError::Params(format!("kind `onnx` needs params {{model: PATH}}: {e}")))?;
    let path = if p.model.is_absolute() {
        p.model
    } else {
        suite_dir.join(p.model)
    };
    Ok(Box::new(OnnxAgent::load(name, &path)?))
}
