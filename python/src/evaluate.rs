//! `harness.evaluate`: a suite run with Python policies beside the suite's
//! own agents. Each policy becomes a `harness_core::Agent` that encodes its
//! batch of decisions (learn's encoding, `convert`'s layout), takes the GIL
//! only to call the policy, and reads back actions or trajectories. The run
//! itself is the CLI's: `harness::run_suite` and `harness::write_outputs`,
//! so the episode table and report files are the ones `harness run` writes.
//! The runner's chunking and RNG streams make the result independent of the
//! thread count for any policy that is a function of its input.

use crate::convert;
use harness::suite::SuiteAgent;
use harness_core::{Action, Agent, AgentError, Decision};
use harness_learn::encoding::{Encoded, EncoderConfig, encode_observation};
use numpy::PyReadonlyArrayDyn;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// A Python callable `policy(obs: dict[str, np.ndarray]) -> array` as an agent.
pub struct PyPolicy {
    name: String,
    policy: Py<PyAny>,
    enc: EncoderConfig,
}

impl PyPolicy {
    pub fn new(name: String, policy: Py<PyAny>) -> Self {
        Self {
            name,
            policy,
            enc: EncoderConfig::default(),
        }
    }

    fn call(&self, encoded: &[Encoded]) -> Result<Vec<Action>, String> {
        let n = encoded.len();
        Python::attach(|py| {
            let run = || -> PyResult<Result<Vec<Action>, String>> {
                let obs = convert::obs_dict(py, &self.enc, n, convert::stack(&self.enc, encoded.iter()))?;
                let out = self.policy.bind(py).call1((obs,))?;
                let kwargs = PyDict::new(py);
                kwargs.set_item("dtype", "float64")?;
                let arr = py.import("numpy")?.call_method("asarray", (out,), Some(&kwargs))?;
                let arr: PyReadonlyArrayDyn<'_, f64> = arr.extract()?;
                Ok(convert::parse_actions(arr.as_array(), n, None).map_err(|e| e.to_string()))
            };
            match run() {
                Ok(r) => r,
                Err(e) => Err(format!("the policy raised {e}")),
            }
        })
    }
}

impl Agent for PyPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        let encoded: Vec<Encoded> = batch.iter().map(|d| encode_observation(&self.enc, &d.obs)).collect();
        self.call(&encoded).map_err(|message| AgentError::Failed {
            agent: self.name.clone(),
            message,
        })
    }
}

/// Runs `suite_path` with `agents` (name -> callable) added after the
/// suite's own, writes the CLI's outputs into `out` and returns
/// (terminal tables, [(gate name, passed, message)]).
#[pyfunction]
#[pyo3(signature = (suite_path, agents, out, threads = None, seed = None))]
#[allow(clippy::type_complexity)]
pub fn evaluate_into(
    py: Python<'_>,
    suite_path: PathBuf,
    agents: &Bound<'_, PyDict>,
    out: PathBuf,
    threads: Option<usize>,
    seed: Option<u64>,
) -> PyResult<(String, Vec<(String, bool, String)>)> {
    let mut policies = Vec::new();
    for (k, v) in agents.iter() {
        let name: String = k
            .extract()
            .map_err(|_| PyValueError::new_err("agents must map names (str) to callables"))?;
        harness::suite::check_segment(&name).map_err(|m| PyValueError::new_err(format!("agent name `{name}` {m}")))?;
        if !v.is_callable() {
            return Err(PyValueError::new_err(format!("agents[{name:?}] is not callable")));
        }
        policies.push((name, v.unbind()));
    }
    // The run goes on a thread of its own while this (the calling, main)
    // thread waits with the GIL released, waking every 50 ms to let Python
    // handle signals: Ctrl-C raises KeyboardInterrupt here at once, the run
    // is told to stop and is joined (a run on this thread held off Ctrl-C
    // until it ended).
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop = cancel.clone();
    let work = move || -> Result<_, String> {
        let overrides = harness::Overrides {
            seed,
            ..Default::default()
        };
        let mut suite = harness::load_suite(&suite_path, &overrides).map_err(|e| e.to_string())?;
        for (name, policy) in policies {
            if suite.agents.iter().any(|a| a.name == name) {
                return Err(format!("agent name `{name}` is already used by the suite"));
            }
            let row = suite.agents.iter().map(|a| a.row + 1).max().unwrap_or(0);
            suite.agents.push(SuiteAgent {
                name: name.clone(),
                kind: "python".into(),
                row,
                replicate: 0,
                replicates: 1,
                checkpoint: None,
                agent: Box::new(PyPolicy::new(name, policy)),
            });
        }
        let records = harness::run_suite(
            &suite,
            &harness::RunOptions {
                threads: threads.unwrap_or(0),
                cancel: Some(stop),
                ..Default::default()
            },
        )
        .map_err(|e| e.to_string())?;
        let outputs = harness::write_outputs(&suite, &records, &out).map_err(|e| format!("{e:#}"))?;
        let gates = outputs
            .gates
            .iter()
            .map(|g| (g.name.clone(), g.passed, g.message.clone()))
            .collect();
        Ok((outputs.terminal, gates))
    };
    let handle = std::thread::Builder::new()
        .name("harness-evaluate".into())
        .spawn(work)
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start the run: {e}")))?;
    while !handle.is_finished() {
        py.detach(|| std::thread::sleep(std::time::Duration::from_millis(50)));
        if let Err(interrupt) = py.check_signals() {
            cancel.store(true, std::sync::atomic::Ordering::Relaxed);
            let _ = py.detach(|| handle.join());
            return Err(interrupt);
        }
    }
    match py.detach(|| handle.join()) {
        Ok(result) => result.map_err(PyRuntimeError::new_err),
        Err(_) => Err(PyRuntimeError::new_err("the run panicked")),
    }
}
