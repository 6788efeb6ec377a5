"""harness from Python: the closed-loop driving simulator as Gymnasium
environments (``VecEnv``, a ``gymnasium.vector.VectorEnv``; ``Env``, a
``gymnasium.Env``; registered as ``harness/Waymax-v0`` and
``harness/Quick-v0``) and an evaluator that runs Python policies beside a
suite's own agents (``evaluate``).

The simulator, reward, observation encoding and report writing are the
Rust crates' (harness-learn's RL env and encoding, the harness runner);
this package only adapts arguments, declares the spaces and reads the
episode table back.

Observations (float32, batch first) are a dict with the keys of
``OBS_KEYS``; for the default encoder:

==============  ==================  ==========================================
key             shape               contents (ego frame, x forward, y left)
==============  ==================  ==========================================
``ego``         (N, 129)            11 history steps x (x, y, cos, sin, vx,
                                    vy, valid), length, width, speed limit,
                                    has-limit, 16 route points x (x, y, valid)
``agents``      (N, 16, 83)         nearest objects: history as for the ego,
                                    length, width, one-hot type (4)
``agent_mask``  (N, 16)             1 for a real object, 0 for padding
``map``         (N, 64, 42)         map chunks: 8 points x (x, y, dir cos,
                                    dir sin), class (5), signal (4), limit
``map_mask``    (N, 64)             1 for a real chunk, 0 for padding
``cv``          (N, 2)              ego velocity in its frame, m/s
==============  ==================  ==========================================

Actions are float arrays, ``(N, 2)`` [acceleration m/s^2, curvature 1/m]
in ``[-6, 6] x [-0.3, 0.3]`` (the action space), held for the decision's
``action_repeat`` steps of 0.1 s; ``VecEnv.step`` and ``evaluate``'s
policies may also return ``(N, K, 3)`` ego-frame waypoints [x m, y m,
yaw rad] at 0.1 s spacing (the first 0.1 s ahead). A wrong shape, a
non-finite value or an action outside the space raises ``ValueError``
naming the env.

Adapters: ``harness.adapters.sb3`` (a Stable-Baselines3 ``VecEnv``) and
``harness.adapters.puffer`` (PufferLib's Gymnasium emulation); each needs
its library installed.
"""

from __future__ import annotations

import os
import tempfile
from typing import Any, Callable, Mapping, Optional

import numpy as np

from . import _harness
from ._harness import OBS_KEYS, Scene, load
from .envs import BUILTIN_SUITES, ClosedEnvError, Env, VecEnv, resolve_suite

__all__ = ["VecEnv", "Env", "ClosedEnvError", "evaluate", "load", "Scene", "OBS_KEYS", "BUILTIN_SUITES"]


def _register() -> None:
    import gymnasium as gym

    for env_id, suite in [("harness/Waymax-v0", "waymax"), ("harness/Quick-v0", "quick")]:
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="harness.envs:Env",
                vector_entry_point="harness.envs:VecEnv",
                kwargs={"suite": suite},
            )


_register()


Policy = Callable[[Mapping[str, np.ndarray]], Any]


def evaluate(
    suite_path: str | os.PathLike,
    agents: Optional[Mapping[str, Policy]] = None,
    out: Optional[str | os.PathLike] = None,
    threads: Optional[int] = None,
    seed: Optional[int] = None,
):
    """Runs the suite with ``agents`` (name -> policy; a policy maps an
    observation batch dict to actions (B, 2) or trajectories (B, K, 3))
    after the suite's own agents, writes the files ``harness run`` writes
    into ``out`` (a temporary folder, removed afterwards, when None) and
    returns the episode table: a polars DataFrame, or a pyarrow Table when
    polars is not installed.
    """
    agents = dict(agents or {})
    suite_path = resolve_suite(suite_path)
    if out is None:
        with tempfile.TemporaryDirectory(prefix="harness-eval-") as tmp:
            return _evaluate(suite_path, agents, tmp, threads, seed)
    return _evaluate(suite_path, agents, os.fspath(out), threads, seed)


def _evaluate(suite_path, agents, out, threads, seed):
    _harness.evaluate_into(os.fspath(suite_path), agents, out, threads, seed)
    path = os.path.join(out, "episodes.parquet")
    try:
        import polars as pl
    except ImportError:
        import pyarrow.parquet as pq

        return pq.read_table(path)
    return pl.read_parquet(path)
