//! `harness.Scene` and `harness.load`: read-only views of scenes for
//! plotting and inspection, and one loader for every log format the
//! suites read. `load` builds the same `log_replay` (WOMD JSON, CommonRoad
//! XML, WOMD Scenario TFRecord, WOMD tf.Example TFRecord) or `mcap` source
//! a suite would, on one file, so a scene seen from Python is the scene a
//! suite runs.

use crate::convert;
use harness_scenarios::source::{SourceContext, build_source};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One scene, read-only. Arrays are copies (numpy owns them).
#[pyclass(module = "harness._harness", name = "Scene", frozen)]
pub struct PyScene {
    inner: Arc<harness_core::Scene>,
}

impl PyScene {
    pub fn new(scene: harness_core::Scene) -> Self {
        Self { inner: Arc::new(scene) }
    }
}

/// The serde name of an enum value (the suite YAML's spelling).
fn name_of<T: serde::Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => String::new(),
    }
}

fn points<'py>(py: Python<'py>, pts: &[[f64; 2]]) -> PyResult<Bound<'py, numpy::PyArrayDyn<f64>>> {
    convert::array(py, &[pts.len(), 2], pts.iter().flatten().copied().collect())
}

#[pymethods]
impl PyScene {
    #[getter]
    fn id(&self) -> &str {
        &self.inner.id
    }

    #[getter]
    fn source(&self) -> &str {
        &self.inner.source
    }

    /// Index of the self-driving car among the objects.
    #[getter]
    fn sdc(&self) -> usize {
        self.inner.sdc
    }

    /// Step at which the closed loop starts.
    #[getter]
    fn current_index(&self) -> usize {
        self.inner.current_index
    }

    #[getter]
    fn num_steps(&self) -> usize {
        self.inner.num_steps()
    }

    #[getter]
    fn num_objects(&self) -> usize {
        self.inner.num_objects()
    }

    #[getter]
    fn tags(&self) -> Vec<String> {
        self.inner.tags.clone()
    }

    /// Objects: `id` (int64), `type` (list of str), `length`, `width`,
    /// `height` (m), one row per object.
    #[getter]
    fn objects<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let o = &self.inner.objects;
        let n = o.len();
        let d = PyDict::new(py);
        d.set_item("id", convert::array(py, &[n], o.iter().map(|x| x.id).collect())?)?;
        d.set_item("type", o.iter().map(|x| name_of(&x.kind)).collect::<Vec<_>>())?;
        d.set_item(
            "length",
            convert::array(py, &[n], o.iter().map(|x| x.length).collect())?,
        )?;
        d.set_item("width", convert::array(py, &[n], o.iter().map(|x| x.width).collect())?)?;
        d.set_item(
            "height",
            convert::array(py, &[n], o.iter().map(|x| x.height).collect())?,
        )?;
        Ok(d)
    }

    /// Logged states, each (num_objects, num_steps) at 10 Hz: `x`, `y`
    /// (m, global frame), `yaw` (rad), `vx`, `vy` (m/s), `valid` (bool).
    #[getter]
    fn log<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = &self.inner.log;
        let shape = [t.num_objects, t.num_steps];
        let d = PyDict::new(py);
        for (k, v) in [("x", &t.x), ("y", &t.y), ("yaw", &t.yaw), ("vx", &t.vx), ("vy", &t.vy)] {
            d.set_item(k, convert::array(py, &shape, v.clone())?)?;
        }
        d.set_item("valid", convert::array(py, &shape, t.valid.clone())?)?;
        Ok(d)
    }

    /// Map polylines: a list of dicts `id`, `kind` (WOMD feature kind),
    /// `points` (P, 2), `speed_limit` (m/s or None).
    #[getter]
    fn map<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let l = PyList::empty(py);
        for p in &self.inner.map {
            let d = PyDict::new(py);
            d.set_item("id", p.id)?;
            d.set_item("kind", name_of(&p.kind))?;
            d.set_item("points", points(py, &p.points)?)?;
            d.set_item("speed_limit", p.speed_limit)?;
            l.append(d)?;
        }
        Ok(l)
    }

    /// The ego route, (R, 2) global xy.
    #[getter]
    fn route<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArrayDyn<f64>>> {
        points(py, &self.inner.route)
    }

    fn __repr__(&self) -> String {
        format!(
            "Scene(id={:?}, objects={}, steps={}, map polylines={})",
            self.inner.id,
            self.inner.num_objects(),
            self.inner.num_steps(),
            self.inner.map.len()
        )
    }
}

/// The source kind and `params` that read `path` (format by extension;
/// a TFRecord file is tried as WOMD Scenario protos, then as tf.Example).
fn candidates(
    path: &Path,
    format: Option<&str>,
    ego: Option<&str>,
) -> Result<Vec<(&'static str, serde_json::Value)>, String> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .ok_or_else(|| format!("{} is not a file", path.display()))?;
    let dir = path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let lower = name.to_ascii_lowercase();
    let replay = |fmt: &str| {
        let mut p = serde_json::json!({"format": fmt, "data_root": dir, "files": name});
        if let Some(e) = ego {
            p["ego"] = serde_json::Value::String(e.to_string());
        }
        ("log_replay", p)
    };
    let formats: Vec<&str> = match format {
        Some(f) => vec![f],
        None if lower.ends_with(".json") => vec!["womd_json"],
        None if lower.ends_with(".xml") => vec!["commonroad"],
        None if lower.ends_with(".mcap") => vec!["mcap"],
        None if lower.contains(".tfrecord") => vec!["womd_tfrecord", "womd_tf_example"],
        None => {
            return Err(format!(
                "{}: unknown log format (by extension: .json womd_json, .xml commonroad, .tfrecord womd_tfrecord or womd_tf_example, .mcap); pass format=",
                path.display()
            ));
        }
    };
    Ok(formats
        .into_iter()
        .map(|f| {
            if f == "mcap" {
                ("mcap", serde_json::json!({ "path": path }))
            } else {
                replay(f)
            }
        })
        .collect())
}

/// Every scene of one log file, as a suite's source would read it.
pub fn load_scenes(path: &Path, format: Option<&str>, ego: Option<&str>) -> Result<Vec<harness_core::Scene>, String> {
    let ctx = SourceContext {
        seed: 0,
        suite_dir: PathBuf::from("."),
        data_root: None,
    };
    let mut errors = Vec::new();
    for (kind, params) in candidates(path, format, ego)? {
        match build_source(kind, None, &params, &ctx) {
            Ok(src) => {
                return (0..src.len())
                    .map(|i| src.scene(i).map_err(|e| format!("{}: scene {i}: {e}", path.display())))
                    .collect();
            }
            Err(e) => errors.push(format!(
                "as {}: {e}",
                params.get("format").and_then(|f| f.as_str()).unwrap_or(kind)
            )),
        }
    }
    Err(format!("cannot read {}: {}", path.display(), errors.join("; ")))
}

/// `harness.load(path, format=None, ego=None) -> list[Scene]`.
#[pyfunction]
#[pyo3(signature = (path, format = None, ego = None))]
pub fn load(py: Python<'_>, path: PathBuf, format: Option<String>, ego: Option<String>) -> PyResult<Vec<PyScene>> {
    let scenes = py
        .detach(|| load_scenes(&path, format.as_deref(), ego.as_deref()))
        .map_err(PyValueError::new_err)?;
    Ok(scenes.into_iter().map(PyScene::new).collect())
}
