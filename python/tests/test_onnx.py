"""`kind: onnx` agents from Python: the committed example models are what
onnx/make_models.py generates, suites/onnx.yaml runs, and the ONNX agent
(tract, in Rust) sees the observation layout Python policies see: the
same model run by onnx's reference evaluator as a Python policy drives
the same episodes."""

import importlib.util

import numpy as np
import polars as pl
import pytest

import harness
from conftest import REPO

onnx = pytest.importorskip("onnx", reason="onnx (python/requirements-dev.txt) is not installed")


def load_script():
    spec = importlib.util.spec_from_file_location("make_models", REPO / "onnx" / "make_models.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_committed_models_are_the_scripts_output(tmp_path):
    load_script().main(str(tmp_path))
    for name in ["mlp.onnx", "waypoints.onnx", "bad_input.onnx", "bad_output.onnx"]:
        assert (tmp_path / name).read_bytes() == (REPO / "onnx" / "models" / name).read_bytes(), name


def test_the_onnx_suite_and_the_same_model_from_python():
    from onnx.reference import ReferenceEvaluator

    path = str(REPO / "onnx" / "models" / "mlp.onnx")
    ref = ReferenceEvaluator(path)
    names = [i.name for i in onnx.load(path).graph.input]

    def mlp(obs):
        rows = [ref.run(None, {k: obs[k][i : i + 1] for k in names})[0][0] for i in range(len(obs["ego"]))]
        return np.array(rows, dtype=np.float64)

    df = harness.evaluate(REPO / "suites" / "onnx.yaml", agents={"py_mlp": mlp}, threads=2)
    rust = df.filter(pl.col("agent") == "onnx_mlp").sort("scenario_index")
    py = df.filter(pl.col("agent") == "py_mlp").sort("scenario_index")
    assert rust.height == py.height == 48
    assert not rust["flagged"].any()
    assert df.filter(pl.col("agent") == "onnx_waypoints").height == 48
    # float32 kernels differ in the last bits between tract and numpy:
    # the episodes agree to well under a centimetre.
    np.testing.assert_allclose(rust["log_ade"].to_numpy(), py["log_ade"].to_numpy(), atol=1e-3)
    assert (rust["collision"] == py["collision"]).mean() >= 0.95
