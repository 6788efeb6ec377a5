//! harness-py: the `harness` Python package's compiled half
//! (`harness._harness`, built by maturin from `python/pyproject.toml`).
//! Python users drive our simulator from their own loops and evaluate
//! their own policies without writing Rust: `VecEnv` (the RL env batched,
//! Gymnasium conventions), `evaluate_into` (a suite run with Python
//! policies), `Scene`/`load` (read-only scene views). Nothing is
//! re-implemented here: the env is `harness_learn::rl::env`, observations
//! are `harness_learn::encoding`, runs are `harness::run_suite`. The pure
//! Python wrapper (`python/harness/__init__.py`) adds the table reading and
//! the documented signatures.

pub mod convert;
pub mod evaluate;
pub mod scene;
pub mod vecenv;

use pyo3::prelude::*;

#[pymodule]
fn _harness(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<vecenv::VecEnv>()?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate_into, m)?)?;
    m.add_class::<scene::PyScene>()?;
    m.add_function(wrap_pyfunction!(scene::load, m)?)?;
    m.add("OBS_KEYS", convert::OBS_KEYS.to_vec())?;
    Ok(())
}
