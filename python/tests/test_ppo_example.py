"""examples/python/ppo.py end to end at a toy budget: it trains, writes
its curve and checkpoint, exports ONNX with a dynamic batch dimension, and
the exported file runs as a `kind: onnx` row in a suite with the actions
the PyTorch policy computes. Skipped with a notice without torch (CI: see
scripts/python-env.sh)."""

import importlib.util
import sys

import numpy as np
import polars as pl
import pytest

import harness
from conftest import REPO


def load_example():
    spec = importlib.util.spec_from_file_location("ppo", REPO / "examples" / "python" / "ppo.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["ppo"] = mod  # its dataclass looks its module up
    spec.loader.exec_module(mod)
    return mod


def test_ppo_trains_exports_and_runs_in_a_suite(tmp_path):
    torch = pytest.importorskip("torch", reason="torch is not installed (examples/python/requirements.txt)")
    pytest.importorskip("onnx", reason="onnx is not installed")
    ppo = load_example()
    out = tmp_path / "ppo"
    ppo.main(["--suite", "quick", "--out", str(out), "--total-decisions", "256", "--num-envs", "8", "--num-steps", "16"])
    assert (out / "ppo.onnx").exists() and (out / "ppo.pt").exists()
    rows = (out / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("iteration,decisions") and len(rows) == 3
    suite = tmp_path / "s.yaml"
    suite.write_text(
        "name: ppo-smoke\nseed: 42\nscenarios:\n  - name: p\n    kind: procedural\n    count: 8\n"
        f"agents:\n  - name: ppo\n    kind: onnx\n    params: {{model: {out / 'ppo.onnx'}}}\n"
    )
    # The same policy in PyTorch, as a Python agent beside the ONNX row.
    state = torch.load(out / "ppo.pt", weights_only=False)
    env = harness.VecEnv("quick", 1)
    agent = ppo.Agent(env.single_observation_shapes, env.single_action_space.high, state["args"]["hidden"])
    agent.load_state_dict(state["model"])

    def torch_policy(obs):
        with torch.no_grad():
            return agent.mean({k: torch.from_numpy(obs[k]) for k in harness.OBS_KEYS}).numpy().astype(np.float64)

    df = harness.evaluate(suite, agents={"torch": torch_policy}, threads=1)
    onnx_rows = df.filter(pl.col("agent") == "ppo").sort("scenario_index")
    torch_rows = df.filter(pl.col("agent") == "torch").sort("scenario_index")
    assert onnx_rows.height == torch_rows.height == 8 and not onnx_rows["flagged"].any()
    np.testing.assert_allclose(onnx_rows["log_ade"].to_numpy(), torch_rows["log_ade"].to_numpy(), atol=1e-3)
