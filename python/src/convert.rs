//! The layouts Python sees, in one place: observation batches as a dict of
//! numpy arrays in learn's encoding (`harness_learn::encoding`, shapes
//! below), and actions read from numpy, either (N, 2) [acceleration m/s^2,
//! curvature 1/m] or (N, K, 3) ego-frame waypoints [x m, y m, yaw rad] at
//! 0.1 s spacing. VecEnv, `evaluate`'s Python policies and (with the same
//! names) the ONNX agent all use it, so a policy trained on VecEnv runs
//! unchanged in a suite.
//!
//! Observation dict (float32, batch first, `N` decisions):
//! `ego (N, EGO_DIM)`, `agents (N, K, AGENT_DIM)`, `agent_mask (N, K)`,
//! `map (N, L, MAP_DIM)`, `map_mask (N, L)`, `cv (N, 2)`; the dimensions
//! come from the `EncoderConfig` (defaults: EGO_DIM 129, K 16, AGENT_DIM
//! 83, L 64, MAP_DIM 42).

use harness_core::{Action, BicycleAction};
use harness_learn::encoding::{Encoded, EncoderConfig};
use numpy::ndarray::{ArrayD, ArrayViewD, Dimension, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The observation keys, in the order of the shapes above.
pub const OBS_KEYS: [&str; 6] = ["ego", "agents", "agent_mask", "map", "map_mask", "cv"];

/// Why a batch of actions cannot be executed (raised as ValueError; each
/// names the env, the row of the batch, it is about).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ActionError {
    #[error(
        "actions must have shape (N, 2) [accel, curvature] or (N, K, 3) [x, y, yaw] with N = {expected}, got {shape:?}"
    )]
    Shape { expected: usize, shape: Vec<usize> },
    #[error("env {env}: actions{index:?} is {value} (actions must be finite)", env = .index[0])]
    NotFinite { index: Vec<usize>, value: f64 },
    #[error("env {env}: {what} {value} is outside the action space [{lo}, {hi}] (actions[{env}, {col}])")]
    OutOfSpace {
        env: usize,
        col: usize,
        what: &'static str,
        value: f64,
        lo: f64,
        hi: f64,
    },
}

/// The box a (accel, curvature) action must lie in: |accel| <= `accel`,
/// |curvature| <= `curvature`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionBounds {
    pub accel: f64,
    pub curvature: f64,
}

impl ActionBounds {
    /// The simulator's own limits (`harness_core::dynamics`: it clips to
    /// them), so the action space is exactly what the sim executes.
    pub const SIM: ActionBounds = ActionBounds {
        accel: harness_core::dynamics::MAX_ACCEL,
        curvature: harness_core::dynamics::MAX_CURVATURE,
    };
}

/// The shape of each observation array for a batch of `n` (key order).
pub fn obs_shapes(cfg: &EncoderConfig, n: usize) -> [Vec<usize>; 6] {
    [
        vec![n, cfg.ego_dim()],
        vec![n, cfg.max_agents, cfg.agent_dim()],
        vec![n, cfg.max_agents],
        vec![n, cfg.max_polylines, cfg.map_dim()],
        vec![n, cfg.max_polylines],
        vec![n, 2],
    ]
}

/// The batch as six contiguous row-major buffers (key order).
pub fn stack<'e>(cfg: &EncoderConfig, encoded: impl ExactSizeIterator<Item = &'e Encoded>) -> [Vec<f32>; 6] {
    let n = encoded.len();
    let mut out: [Vec<f32>; 6] = [
        Vec::with_capacity(n * cfg.ego_dim()),
        Vec::with_capacity(n * cfg.max_agents * cfg.agent_dim()),
        Vec::with_capacity(n * cfg.max_agents),
        Vec::with_capacity(n * cfg.max_polylines * cfg.map_dim()),
        Vec::with_capacity(n * cfg.max_polylines),
        Vec::with_capacity(n * 2),
    ];
    for e in encoded {
        out[0].extend_from_slice(&e.ego);
        out[1].extend_from_slice(&e.agents);
        out[2].extend_from_slice(&e.agent_mask);
        out[3].extend_from_slice(&e.map);
        out[4].extend_from_slice(&e.map_mask);
        out[5].extend_from_slice(&e.cv);
    }
    out
}

/// Six zeroed buffers for `n` rows with the given rows filled in (the
/// final observations of the envs that finished a step).
pub fn stack_sparse<'e>(
    cfg: &EncoderConfig,
    n: usize,
    rows: impl Iterator<Item = (usize, &'e Encoded)>,
) -> [Vec<f32>; 6] {
    let shapes = obs_shapes(cfg, n);
    let mut out: [Vec<f32>; 6] = std::array::from_fn(|k| vec![0.0; shapes[k].iter().product()]);
    for (i, e) in rows {
        let parts: [&[f32]; 6] = [&e.ego, &e.agents, &e.agent_mask, &e.map, &e.map_mask, &e.cv];
        for (buf, part) in out.iter_mut().zip(parts) {
            buf[i * part.len()..(i + 1) * part.len()].copy_from_slice(part);
        }
    }
    out
}

/// A dict of numpy arrays from stacked buffers.
pub fn obs_dict<'py>(
    py: Python<'py>,
    cfg: &EncoderConfig,
    n: usize,
    bufs: [Vec<f32>; 6],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for ((key, shape), buf) in OBS_KEYS.iter().zip(obs_shapes(cfg, n)).zip(bufs) {
        d.set_item(*key, array(py, &shape, buf)?)?;
    }
    Ok(d)
}

/// A numpy array of `shape` owning `data`.
pub fn array<'py, T: numpy::Element>(
    py: Python<'py>,
    shape: &[usize],
    data: Vec<T>,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| pyo3::exceptions::PyValueError::new_err(format!("internal shape error: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// Actions from a float64 array of shape (n, 2) or (n, K, 3), K >= 1;
/// with `bounds`, (accel, curvature) actions outside them are refused (a
/// bound is compared as float32, so a float32 action space's own bound
/// passes).
pub fn parse_actions(
    a: ArrayViewD<'_, f64>,
    n: usize,
    bounds: Option<ActionBounds>,
) -> Result<Vec<Action>, ActionError> {
    let shape = a.shape().to_vec();
    let ok = match shape.as_slice() {
        [m, 2] => *m == n,
        [m, k, 3] => *m == n && *k >= 1,
        _ => false,
    };
    if !ok {
        return Err(ActionError::Shape { expected: n, shape });
    }
    if let Some((index, value)) = a.indexed_iter().find(|(_, v)| !v.is_finite()) {
        return Err(ActionError::NotFinite {
            index: index.slice().to_vec(),
            value: *value,
        });
    }
    if let (Some(b), 2) = (bounds, shape.len()) {
        for ((env, col), &value) in a.indexed_iter().map(|(i, v)| ((i[0], i[1]), v)) {
            let (what, lim) = if col == 0 {
                ("acceleration (m/s^2)", b.accel)
            } else {
                ("curvature (1/m)", b.curvature)
            };
            let lim32 = lim as f32 as f64;
            if value.abs() > lim.max(lim32) {
                return Err(ActionError::OutOfSpace {
                    env,
                    col,
                    what,
                    value,
                    lo: -lim,
                    hi: lim,
                });
            }
        }
    }
    let actions = (0..n)
        .map(|i| {
            let row = a.index_axis(numpy::ndarray::Axis(0), i);
            if shape.len() == 2 {
                Action::Bicycle(BicycleAction {
                    accel: row[[0]],
                    curvature: row[[1]],
                })
            } else {
                Action::Trajectory((0..shape[1]).map(|k| [row[[k, 0]], row[[k, 1]], row[[k, 2]]]).collect())
            }
        })
        .collect();
    Ok(actions)
}
