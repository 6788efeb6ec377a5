"""PufferLib over harness: ``make(suite)`` is PufferLib's Gymnasium
emulation (``pufferlib.emulation.GymnasiumPufferEnv``) of one
``harness.Env``, which flattens the dict observation into PufferLib's
structured array; vectorise it with PufferLib's own ``pufferlib.vector.make``
(``env_creator`` below is the creator it takes).

Why it exists: PufferLib trains on emulated single envs it vectorises
itself; harness.Env is already a checked ``gymnasium.Env``, so the
adapter is PufferLib's documented emulation entry and nothing more.

    import pufferlib.vector
    from harness.adapters.puffer import env_creator
    vecenv = pufferlib.vector.make(env_creator("waymax"), num_envs=4)

Not verified on this project's CI machine: PufferLib 3.0 downloads files
while it builds from source (this workplace reaches package registries
only) and the 2.0 wheels pin Gymnasium <= 0.29; python/tests/test_adapters.py
steps it wherever PufferLib imports.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import harness

__all__ = ["make", "env_creator"]


def make(suite="waymax", buf=None, seed: int = 0, **kwargs: Any):
    """One harness.Env(suite, **kwargs) in PufferLib's Gymnasium emulation."""
    import pufferlib.emulation

    extra = {} if buf is None else {"buf": buf}  # PufferLib 3 shares buffers; 2.x has no such argument
    return pufferlib.emulation.GymnasiumPufferEnv(env_creator=harness.Env, env_kwargs=dict(suite=suite, **kwargs), **extra)


def env_creator(suite="waymax", **kwargs: Any):
    """A creator for ``pufferlib.vector.make``: ``creator(buf=None, seed=0)``."""
    return partial(make, suite, **kwargs)
