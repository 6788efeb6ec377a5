"""The harness simulator as Gymnasium environments: ``VecEnv`` (a
``gymnasium.vector.VectorEnv`` of N batched episodes, stepped in Rust in
parallel) and ``Env`` (one episode, a ``gymnasium.Env`` that passes
``gymnasium.utils.env_checker.check_env``), with their spaces, Gymnasium's
two auto-reset modes, infos in Gymnasium's vector form and bird's-eye
frames.

Why this module exists: RL libraries (Stable-Baselines3, CleanRL,
PufferLib, TorchRL) start from spaces and Gymnasium's conventions. The
stepping, reward, metrics and encoding stay in Rust
(``harness._harness.VecEnv``: learn's RL env, learn's encoding, harness-
viz's renderer); this module owns only the Gymnasium surface: spaces,
metadata, the info layout, seeding and argument checks.

Observation space (a ``gymnasium.spaces.Dict`` of float32 ``Box``es, one
env; the vector env's is the same batched): ``ego (129,)``, ``agents (16,
83)``, ``agent_mask (16,)``, ``map (64, 42)``, ``map_mask (64,)``, ``cv
(2,)``. The features are unbounded (``-inf, inf``: positions in metres in
the ego frame, velocities, one-hots and validity flags) and the masks lie
in ``[0, 1]``; ``help(harness)`` lists every feature.

Action space: ``Box(low=[-6, -0.3], high=[6, 0.3], dtype=float32)``:
[acceleration m/s^2, curvature 1/m], the simulator's own limits (it clips
to them), held for ``action_repeat`` steps of 0.1 s. An action outside the
space, of the wrong shape or not finite raises ``ValueError`` naming the
env index (the Rust env also accepts ``(N, K, 3)`` ego-frame waypoints
through ``VecEnv.step``; they lie outside the declared space and are
checked only for finiteness).
"""

from __future__ import annotations

import os
import pathlib
from typing import Any, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from . import _harness

__all__ = [
    "VecEnv",
    "Env",
    "ClosedEnvError",
    "BUILTIN_SUITES",
    "resolve_suite",
    "observation_space",
    "action_space",
    "OBS_KEYS",
]

OBS_KEYS = tuple(_harness.OBS_KEYS)

#: Built-in suite names -> the env definitions shipped in the package
#: (``harness/suites/*.yaml``: the scenes and sim settings of the repository
#: suite of the same name; python/tests/test_gym.py checks they give the
#: same scene ids).
BUILTIN_SUITES = {
    "waymax": "waymax.yaml",  # suites/waymax.yaml's 400 procedural scenes (seed 2024)
    "quick": "quick.yaml",  # suites/quick.yaml's 48 procedural scenes (seed 42)
}

#: Per-step info keys (the step's values; masked out for next-step resets).
STEP_KEYS = ("cost", "sac_reward", "progress_m", "divergence_m", "collided", "offroad")


class ClosedEnvError(gym.error.ClosedEnvironmentError, RuntimeError):
    """Raised by every call on an env after ``close()``."""


def resolve_suite(suite: Union[str, os.PathLike]) -> str:
    """A suite file path, or a built-in suite name (``BUILTIN_SUITES``), as
    the path of a suite file. Raises ``ValueError`` for neither."""
    s = os.fspath(suite)
    if s in BUILTIN_SUITES:
        return str(pathlib.Path(__file__).with_name("suites") / BUILTIN_SUITES[s])
    if os.path.exists(s):
        return s
    raise ValueError(
        f"suite {s!r} is neither a suite file nor a built-in suite name ({', '.join(sorted(BUILTIN_SUITES))})"
    )


def _box(shape, low=-np.inf, high=np.inf) -> spaces.Box:
    return spaces.Box(low=low, high=high, shape=tuple(shape), dtype=np.float32)


def observation_space(shapes: dict) -> spaces.Dict:
    """The single-env observation space for per-key shapes (module doc)."""
    return spaces.Dict(
        {k: _box(shapes[k], 0.0, 1.0) if k.endswith("_mask") else _box(shapes[k]) for k in OBS_KEYS}
    )


def action_space(bounds) -> spaces.Box:
    """The single-env action space for ((lo_accel, lo_curv), (hi_accel, hi_curv))."""
    lo, hi = bounds
    return spaces.Box(low=np.array(lo, np.float32), high=np.array(hi, np.float32), dtype=np.float32)


def _autoreset(mode) -> AutoresetMode:
    if isinstance(mode, str):
        try:
            mode = AutoresetMode(mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be 'NextStep' or 'SameStep', got {mode!r}") from None
    if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        raise ValueError(f"autoreset_mode must be AutoresetMode.NEXT_STEP or SAME_STEP, got {mode!r}")
    return mode


def _put(d: dict, key: str, value, mask) -> None:
    d[key] = value
    d["_" + key] = mask


class VecEnv(gym.vector.VectorEnv):
    """A suite's scenes as ``num_envs`` batched episodes at decision
    granularity: a ``gymnasium.vector.VectorEnv`` (Gymnasium 1.x).

    Args:
        suite: a suite file, or a built-in name (``"waymax"``, ``"quick"``).
            Its scenes (every source) and sim settings are used; its agents
            are not trained.
        num_envs: episodes stepped together, 1 to 65,536.
        seed: the scene order (env ``i``'s ``k``-th episode plays scene
            ``order[(k * num_envs + i) % num_scenes]``); ``reset(seed=)``
            replaces it.
        threads: worker threads (None = all cores); the returned arrays are
            the same bytes at any count.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default:
            the step after an episode's end resets that env, ignoring its
            action, with reward 0) or ``AutoresetMode.SAME_STEP`` (the
            ending step returns the next episode's first observation and
            the last one in ``info["final_obs"]``).
        action_repeat: simulator steps of 0.1 s per decision (1 = 10 Hz;
            default the suite's, 5 = 2 Hz).
        render_mode: None or ``"rgb_array"`` (``render()`` returns one
            ``(H, W, 3)`` uint8 bird's-eye frame per env).
        render_size: (width, height) of a frame in pixels.
        render_focus: half the side of a frame's view, metres around the ego.

    ``step(actions)`` takes ``(num_envs, 2)`` actions and returns ``(obs,
    reward, terminated, truncated, info)``: ``reward`` is the RL env's
    log-anchored task reward in [0, 1], ``terminated`` a violation
    (collision or off-road), ``truncated`` the log's end. ``info`` (vector
    form, each key with a ``_key`` mask): ``scene_id``, ``scene_index``,
    ``cost`` (1 on a collision or off-road decision), ``sac_reward``,
    ``progress_m``, ``divergence_m``, ``collided``, ``offroad``; on the
    step an episode ends, ``episode_metrics`` (not ``episode``, which
    Gymnasium's ``RecordEpisodeStatistics`` wrapper owns): ``r`` (return), ``l`` (length in
    decisions), ``cost`` and the suite metrics of the finished episode
    (``collision``, ``offroad``, ``at_fault_collision``,
    ``kinematic_infeasible``, ``stuck``, ``sdc_wrongway``,
    ``sdc_off_route``, ``log_ade``, ``log_fde``, ``progress``,
    ``progress_ratio``, ``max_offroad_distance``, ``sdc_progression``;
    masked where undefined); in same-step mode also ``final_obs`` (an
    object array of per-env observation dicts) and ``final_info``.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        suite: Union[str, os.PathLike] = "waymax",
        num_envs: int = 1,
        seed: int = 0,
        threads: Optional[int] = None,
        autoreset_mode: Union[AutoresetMode, str] = AutoresetMode.NEXT_STEP,
        action_repeat: Optional[int] = None,
        render_mode: Optional[str] = None,
        render_size: Sequence[int] = (400, 400),
        render_focus: float = 40.0,
    ):
        mode = _autoreset(autoreset_mode)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._env = _harness.VecEnv(
            resolve_suite(suite),
            _count(num_envs, "num_envs"),
            _count(seed, "seed", 0),
            threads,
            "next_step" if mode == AutoresetMode.NEXT_STEP else "same_step",
            None if action_repeat is None else _count(action_repeat, "action_repeat"),
        )
        self.num_envs = self._env.num_envs
        self.num_scenes = self._env.num_scenes
        self.action_repeat = self._env.action_repeat
        self.render_mode = render_mode
        self.render_size = tuple(int(v) for v in render_size)
        self.render_focus = float(render_focus)
        self.metadata = {
            "autoreset_mode": mode,
            "render_modes": ["rgb_array"],
            "render_fps": 10.0 / self.action_repeat,
        }
        self.single_observation_shapes = dict(self._env.single_obs_shapes)
        self.single_observation_space = observation_space(self.single_observation_shapes)
        self.single_action_space = action_space(self._env.action_bounds)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)

    @property
    def autoreset_mode(self) -> AutoresetMode:
        return self.metadata["autoreset_mode"]

    def _live(self):
        if self._env is None:
            raise ClosedEnvError(f"this {type(self).__name__} is closed; make a new one")
        return self._env

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts every env on a new first episode -> (obs, info).

        ``seed`` (int) replaces the scene order's seed; ``options``
        may hold ``scene_index``: one scene index per env for the first
        episodes (later episodes follow the seed's order).
        """
        env = self._live()
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an int (one seed orders every env's scenes), got {seed!r}")
        super().reset(seed=None if seed is None else int(seed))
        scenes = None
        if options and "scene_index" in options:
            scenes = [int(k) for k in np.asarray(options["scene_index"]).reshape(-1)]
            if any(k < 0 for k in scenes):
                raise ValueError(f"options['scene_index'] must be >= 0, got {scenes}")
        obs, raw = env.reset(None if seed is None else _count(seed, "seed", 0), scenes)
        return obs, self._scene_info(raw)

    def _scene_info(self, raw) -> dict:
        all_ = np.ones(self.num_envs, dtype=np.bool_)
        info: dict = {}
        _put(info, "scene_id", np.array(raw["scene_id"], dtype=object), all_)
        _put(info, "scene_index", raw["scene_index"], all_.copy())
        return info

    def step(self, actions):
        """One decision in every env -> (obs, reward, terminated, truncated, info)."""
        env = self._live()
        a = np.ascontiguousarray(actions, dtype=np.float64)
        obs, reward, terminated, truncated, raw = env.step(a)
        info = self._scene_info(raw)
        live = ~raw["reset"]
        for k in STEP_KEYS:
            _put(info, k, raw[k], live.copy())
        ended = raw["ended"]
        if ended.any():
            ep: dict = {}
            _put(ep, "r", raw["episode_return"], ended.copy())
            _put(ep, "l", raw["episode_length"], ended.copy())
            _put(ep, "cost", raw["episode_cost"], ended.copy())
            for name, (values, defined) in raw["metrics"].items():
                _put(ep, name, values, defined)
            _put(info, "episode_metrics", ep, ended.copy())
            if "final_obs" in raw:
                final = np.full(self.num_envs, None, dtype=object)
                rows = raw["final_obs"]
                for i in np.flatnonzero(ended):
                    final[i] = {k: rows[k][i] for k in OBS_KEYS}
                _put(info, "final_obs", final, ended.copy())
                fi: dict = {}
                for k in STEP_KEYS:
                    _put(fi, k, raw[k], ended.copy())
                _put(info, "final_info", fi, ended.copy())
        return obs, reward, terminated, truncated, info

    def render(self):
        """One (H, W, 3) uint8 frame per env (render_mode "rgb_array"), else None."""
        env = self._live()
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode='rgb_array'; nothing is drawn")
            return None
        w, h = self.render_size
        return tuple(env.render(i, w, h, self.render_focus) for i in range(self.num_envs))

    def close_extras(self, **kwargs) -> None:
        """Frees the envs and their thread pool; every later call raises ClosedEnvError."""
        self._env = None


class Env(gym.Env):
    """One episode at a time over a suite's scenes: a ``gymnasium.Env``
    (passes ``gymnasium.utils.env_checker.check_env``). Registered as
    ``harness/Waymax-v0`` (the Waymax suite's 400 procedural scenes) and
    ``harness/Quick-v0`` (48 scenes); ``gymnasium.make(id, suite=PATH)``
    takes any suite.

    Args:
        suite: a suite file or a built-in name (see ``VecEnv``).
        action_repeat, render_mode, render_size, render_focus: as for
            ``VecEnv``.
        threads: worker threads of the encoder (default 1).

    ``reset(seed=None, options=None)`` draws the episode's scene from the
    env's ``np_random`` (``options={"scene_index": k}`` names it) ->
    ``(obs, info)``. ``step(action)`` takes a ``(2,)`` action and returns
    ``(obs, reward, terminated, truncated, info)`` with scalar reward and
    flags and the per-step info of ``VecEnv`` as scalars; the ending
    step's ``info["episode_metrics"]`` holds the finished episode's return,
    length, cost and suite metrics. Stepping an ended episode raises
    ``RuntimeError`` (call ``reset()``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        suite: Union[str, os.PathLike] = "waymax",
        action_repeat: Optional[int] = None,
        render_mode: Optional[str] = None,
        render_size: Sequence[int] = (400, 400),
        render_focus: float = 40.0,
        threads: Optional[int] = 1,
    ):
        self._vec = VecEnv(
            suite,
            1,
            threads=threads,
            action_repeat=action_repeat,
            render_mode=render_mode,
            render_size=render_size,
            render_focus=render_focus,
        )
        self.render_mode = render_mode
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": self._vec.metadata["render_fps"]}
        self.num_scenes = self._vec.num_scenes
        self.action_repeat = self._vec.action_repeat
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space
        self._over = True

    def _live(self) -> VecEnv:
        if self._vec is None:
            raise ClosedEnvError("this Env is closed; make a new one")
        return self._vec

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        vec = self._live()
        super().reset(seed=seed)
        if options and "scene_index" in options:
            scene = int(options["scene_index"])
            if not 0 <= scene < self.num_scenes:
                raise ValueError(f"options['scene_index'] must be in 0..{self.num_scenes}, got {scene}")
        else:
            scene = int(self.np_random.integers(self.num_scenes))
        obs, info = vec.reset(options={"scene_index": [scene]})
        self._over = False
        return _row(obs), {"scene_id": str(info["scene_id"][0]), "scene_index": int(info["scene_index"][0])}

    def step(self, action):
        vec = self._live()
        if self._over:
            raise RuntimeError("the episode is over (or never started): call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"env 0: action must have shape (2,) [accel, curvature], got {a.shape}")
        obs, reward, terminated, truncated, vinfo = vec.step(a[None, :])
        info: dict = {"scene_id": str(vinfo["scene_id"][0]), "scene_index": int(vinfo["scene_index"][0])}
        for k in STEP_KEYS:
            v = vinfo[k][0]
            info[k] = bool(v) if isinstance(v, np.bool_) else float(v)
        if "episode_metrics" in vinfo:
            ep = vinfo["episode_metrics"]
            info["episode_metrics"] = {
                k: (v[0].item() if ep["_" + k][0] else None) for k, v in ep.items() if not k.startswith("_")
            }
        term, trunc = bool(terminated[0]), bool(truncated[0])
        self._over = term or trunc
        return _row(obs), float(reward[0]), term, trunc, info

    def render(self):
        """An (H, W, 3) uint8 bird's-eye frame (render_mode "rgb_array"), else None."""
        vec = self._live()
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode='rgb_array'; nothing is drawn")
            return None
        return vec.render()[0]

    def close(self) -> None:
        """Frees the env; every later call raises ClosedEnvError (closing again is fine)."""
        if self._vec is not None:
            self._vec.close()
        self._vec = None


def _row(obs: dict) -> dict:
    return {k: obs[k][0] for k in OBS_KEYS}


def _count(v: Any, name: str, lo: int = 1) -> int:
    """An integer argument, refused (ValueError) when not an int >= lo."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"{name} must be an int, got {v!r}")
    if v < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v}")
    return int(v)
