"""Type stubs of the compiled half of the harness package
(``harness._harness``, python/src/*.rs). The Gymnasium classes
(``harness.VecEnv``, ``harness.Env``) wrap ``VecEnv`` below; most users
never touch this module."""

from os import PathLike
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_F32 = npt.NDArray[np.float32]
_F64 = npt.NDArray[np.float64]
_Bool = npt.NDArray[np.bool_]

OBS_KEYS: list[str]
"""The observation keys, in layout order: ego, agents, agent_mask, map, map_mask, cv."""

class VecEnv:
    """N batched episodes of the RL env over a suite's scenes (Rust)."""

    def __init__(
        self,
        suite_path: _Path,
        num_envs: int,
        seed: int = 0,
        threads: Optional[int] = None,
        autoreset: str = "next_step",
        action_repeat: Optional[int] = None,
    ) -> None: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def num_scenes(self) -> int: ...
    @property
    def action_repeat(self) -> int: ...
    @property
    def threads(self) -> int: ...
    @property
    def autoreset(self) -> str: ...
    @property
    def action_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]: ...
    @property
    def single_obs_shapes(self) -> dict[str, tuple[int, ...]]: ...
    def reset(
        self, seed: Optional[int] = None, scenes: Optional[Sequence[int]] = None
    ) -> tuple[dict[str, _F32], dict[str, Any]]: ...
    def step(
        self, actions: npt.NDArray[np.float64]
    ) -> tuple[dict[str, _F32], _F64, _Bool, _Bool, dict[str, Any]]:
        """info keys: scene_id, scene_index, cost, sac_reward, progress_m,
        divergence_m, collided, offroad, reset, ended, episode_return,
        episode_cost, episode_length, metrics (name -> (values, defined))
        and, in same_step mode, final_obs."""
    def render(self, env: int, width: int = 400, height: int = 400, focus: float = 40.0) -> npt.NDArray[np.uint8]: ...
    def _rust_loop(self, steps: int, seed: int = 0) -> float: ...

class Scene:
    """One scene, read-only (numpy copies of its arrays)."""

    @property
    def id(self) -> str: ...
    @property
    def source(self) -> str: ...
    @property
    def sdc(self) -> int: ...
    @property
    def current_index(self) -> int: ...
    @property
    def num_steps(self) -> int: ...
    @property
    def num_objects(self) -> int: ...
    @property
    def tags(self) -> list[str]: ...
    @property
    def objects(self) -> dict[str, np.ndarray]: ...
    @property
    def log(self) -> dict[str, np.ndarray]:
        """x, y, yaw, vx, vy, valid: arrays of shape (objects, steps)."""
    @property
    def map(self) -> list[dict[str, Any]]: ...
    @property
    def route(self) -> _F64:
        """The ego route, (points, 2)."""

def load(path: _Path, format: Optional[str] = None, ego: Optional[str] = None) -> list[Scene]:
    """Every scene of a log file (WOMD JSON, CommonRoad XML, WOMD TFRecord, corpus MCAP)."""

def evaluate_into(
    suite_path: _Path,
    agents: Mapping[str, Callable[[Mapping[str, _F32]], Any]],
    out: _Path,
    threads: Optional[int] = None,
    seed: Optional[int] = None,
) -> tuple[str, list[tuple[str, bool, str]]]: ...
