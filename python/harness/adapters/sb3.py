"""Stable-Baselines3 over ``harness.VecEnv``: ``SB3VecEnv`` is an SB3
``VecEnv`` (``stable_baselines3.common.vec_env.VecEnv``) whose N envs are
one harness.VecEnv in same-step auto-reset mode, so SB3's algorithms
(PPO, SAC, A2C with ``MultiInputPolicy`` for the dict observation) train on
the batched Rust env without SB3's per-env Python loop.

Why it exists: SB3 predates Gymnasium's vector API and has its own (list
of per-env infos, ``terminal_observation``, ``TimeLimit.truncated``, an
``episode`` dict for its logger); this module maps one onto the other and
nothing else (no reward shaping, no observation changes).

    from stable_baselines3 import PPO
    from harness.adapters.sb3 import SB3VecEnv
    env = SB3VecEnv("waymax", num_envs=16)
    PPO("MultiInputPolicy", env).learn(10_000)

Every finished episode's info carries ``episode`` (``r`` return, ``l``
length, ``t`` wall seconds since the adapter was made, which SB3's logger
reads as ``rollout/ep_rew_mean``) and ``metrics`` (the suite metrics of
the episode: collision, offroad, log_ade, ...).
"""

from __future__ import annotations

import time
from typing import Any, List, Optional, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _SB3VecEnv

import harness

__all__ = ["SB3VecEnv"]


class SB3VecEnv(_SB3VecEnv):
    """``num_envs`` harness episodes as a Stable-Baselines3 ``VecEnv``.

    Args:
        suite: a suite file or a built-in name (see ``harness.VecEnv``).
        num_envs: number of envs.
        seed: the scene order; ``seed()`` before ``reset()`` replaces it.
        **kwargs: passed to ``harness.VecEnv`` (threads, action_repeat,
            render_mode, ...); ``autoreset_mode`` is always SAME_STEP.
    """

    def __init__(self, suite="waymax", num_envs: int = 8, seed: int = 0, **kwargs: Any):
        kwargs.pop("autoreset_mode", None)
        self.venv = harness.VecEnv(suite, num_envs, seed=seed, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.render_mode = self.venv.render_mode
        self._actions: Optional[np.ndarray] = None
        self._next_seed: Optional[int] = None
        self._started = time.time()

    def reset(self):
        obs, _ = self.venv.reset(seed=self._next_seed)
        self._next_seed = None
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        infos: List[dict] = [
            {"scene_id": info["scene_id"][i], "cost": float(info["cost"][i])} for i in range(self.num_envs)
        ]
        if "final_obs" in info:
            ep = info["episode_metrics"]
            metrics = [k for k in ep if not k.startswith("_") and k not in ("r", "l", "cost")]
            for i in np.flatnonzero(info["_final_obs"]):
                d = infos[i]
                d["terminal_observation"] = info["final_obs"][i]
                d["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                d["episode"] = {"r": float(ep["r"][i]), "l": int(ep["l"][i]), "t": round(time.time() - self._started, 6)}
                d["metrics"] = {k: ep[k][i].item() for k in metrics if ep["_" + k][i]}
        return obs, reward.astype(np.float32), dones, infos

    def seed(self, seed: Optional[int] = None) -> Sequence[None]:
        self._next_seed = seed
        return [None] * self.num_envs

    def close(self) -> None:
        self.venv.close()

    def render(self, mode: Optional[str] = None):
        frames = self.venv.render()
        return None if frames is None else np.stack(frames)

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)

    # SB3's attribute plumbing: one shared harness env, so every index
    # reads the same attribute.
    def get_attr(self, attr_name: str, indices=None) -> List[Any]:
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> List[Any]:
        raise NotImplementedError("harness envs have no per-env methods; use SB3VecEnv.venv")

    def env_is_wrapped(self, wrapper_class, indices=None) -> List[bool]:
        return [False] * len(self._get_indices(indices))
