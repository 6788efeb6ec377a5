"""harness.evaluate: Python policies run beside the suite's agents through
the CLI's runner and writers."""


import numpy as np
import polars as pl
import pytest

import harness

METRICS = ["log_ade", "log_fde", "collision", "offroad", "progress_ratio", "stuck", "num_steps"]


def zeros(obs):
    # Hold speed and heading: the constant_velocity agent's action.
    return np.zeros((obs["ego"].shape[0], 2))


def test_a_python_policy_matches_the_rust_agent_it_copies(quick_suite, tmp_path):
    df = harness.evaluate(quick_suite, agents={"py_cv": zeros}, out=tmp_path, threads=2)
    assert isinstance(df, pl.DataFrame)
    assert df["agent"].unique().sort().to_list() == ["constant_velocity", "expert", "idm", "py_cv"]
    assert df.filter(pl.col("agent") == "py_cv").height == 48
    cv = df.filter(pl.col("agent") == "constant_velocity").sort("scenario_index").select(METRICS)
    py = df.filter(pl.col("agent") == "py_cv").sort("scenario_index").select(METRICS)
    assert cv.equals(py)
    # The CLI's files, with the Python agent in the summary.
    for f in ["episodes.parquet", "episodes.csv", "summary.json", "report.md", "run.json"]:
        assert (tmp_path / f).exists(), f
    assert "py_cv" in (tmp_path / "summary.json").read_text()
    assert pl.read_parquet(tmp_path / "episodes.parquet").equals(df)


def test_the_table_does_not_depend_on_threads(quick_suite):
    a = harness.evaluate(quick_suite, agents={"py": zeros}, threads=1)
    b = harness.evaluate(quick_suite, agents={"py": zeros}, threads=2)
    assert a.equals(b)


def test_trajectory_policies(quick_suite):
    def straight(obs):
        # 2 s of waypoints at the current speed (constant velocity as a
        # trajectory): no collisions that constant velocity avoids.
        vx = obs["cv"][:, :1].astype(np.float64)
        t = 0.1 * np.arange(1, 21)[None, :]
        out = np.zeros((vx.shape[0], 20, 3))
        out[:, :, 0] = vx * t
        return out

    df = harness.evaluate(quick_suite, agents={"straight": straight}, threads=2)
    s = df.filter(pl.col("agent") == "straight")
    assert s.height == 48 and s["progress_ratio"].drop_nulls().mean() > 0.3


def test_policy_errors_are_reported(quick_suite):
    def boom(obs):
        raise KeyError("no such head")

    with pytest.raises(RuntimeError, match="no such head"):
        harness.evaluate(quick_suite, agents={"boom": boom}, threads=1)

    def nan(obs):
        return np.full((obs["ego"].shape[0], 2), np.nan)

    with pytest.raises(RuntimeError, match="must be finite"):
        harness.evaluate(quick_suite, agents={"nan": nan}, threads=1)

    with pytest.raises(RuntimeError, match="shape"):
        harness.evaluate(quick_suite, agents={"bad": lambda obs: np.zeros((1, 7))}, threads=1)

    with pytest.raises(RuntimeError, match="already used"):
        harness.evaluate(quick_suite, agents={"idm": zeros}, threads=1)

    with pytest.raises(ValueError, match="not callable"):
        harness.evaluate(quick_suite, agents={"x": 3}, threads=1)


def test_ctrl_c_stops_a_running_evaluation(tmp_path):
    """Reliability item 14: Ctrl-C during harness.evaluate() raises
    KeyboardInterrupt at once instead of waiting for the run to end."""
    import os
    import signal
    import threading
    import time

    suite = tmp_path / "long.yaml"
    suite.write_text(
        "name: long\nseed: 3\nscenarios:\n  - name: p\n    kind: procedural\n    count: 4000\n"
        "agents:\n  - kind: idm\n  - kind: constant_velocity\n"
    )
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            harness.evaluate(suite, agents={}, threads=2)
    finally:
        timer.cancel()
    assert time.monotonic() - started < 5.0, "interrupted promptly"
