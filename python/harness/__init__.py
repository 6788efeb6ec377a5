"""harness from Python: a Gymnasium-style vector env over a suite's scenes
and an evaluator that runs Python policies beside a suite's own agents.

The simulator, reward, observation encoding and report writing are the
Rust crates' (harness-learn's RL env and encoding, the harness runner);
this module only adapts arguments and reads the episode table back.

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

Actions are float arrays, either ``(N, 2)`` [acceleration m/s^2, curvature
1/m] held for the decision's 5 steps, or ``(N, K, 3)`` ego-frame waypoints
[x m, y m, yaw rad] at 0.1 s spacing (the first 0.1 s ahead). Non-finite
values raise ``ValueError``.
"""

from __future__ import annotations

import os
import tempfile
from typing import Any, Callable, Mapping, Optional

import numpy as np

from . import _harness
from ._harness import OBS_KEYS, Scene, load

__all__ = ["VecEnv", "evaluate", "load", "Scene", "OBS_KEYS"]


class VecEnv:
    """A suite's scenes as ``num_envs`` batched episodes at decision
    granularity (2 Hz, action repeat 5, log-playback traffic).

    ``reset(seed=None) -> (obs, info)``; ``step(actions) -> (obs, reward,
    terminated, truncated, info)`` with same-step auto-reset: an env whose
    episode ended returns the next episode's first observation, and the
    finished episode's last one is in ``info["final_obs"]`` (rows where
    ``info["_final_obs"]``). ``reward`` is the RL env's task reward in
    [0, 1]; ``info["cost"]`` its risk cost (1 on a collision or off-road
    decision); ``terminated`` marks a violation, ``truncated`` the log's
    end. ``info`` also has ``sac_reward``, ``progress_m``,
    ``divergence_m``, ``collided``, ``offroad``, ``scene_id``,
    ``scene_index`` and, for finished rows, ``episode_return``,
    ``episode_cost``, ``episode_length``. The same seed gives the same
    arrays at any ``threads``.
    """

    def __init__(self, suite_path: str | os.PathLike, num_envs: int, seed: int = 0, threads: Optional[int] = None):
        self._env = _harness.VecEnv(os.fspath(suite_path), int(num_envs), int(seed), threads)
        self.num_envs = self._env.num_envs
        self.single_observation_shapes = dict(self._env.single_obs_shapes)
        self.action_repeat = self._env.action_repeat
        self.num_scenes = self._env.num_scenes

    def _live(self):
        if self._env is None:
            raise RuntimeError("this VecEnv is closed; make a new one")
        return self._env

    def reset(self, seed: Optional[int] = None, options: Any = None):
        return self._live().reset(seed)

    def step(self, actions):
        env = self._live()
        a = np.ascontiguousarray(actions, dtype=np.float64)
        return env.step(a)

    def close(self) -> None:
        """Frees the envs and their thread pool; every later call raises."""
        self._env = None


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
