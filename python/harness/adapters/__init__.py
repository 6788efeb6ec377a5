"""Adapters from harness's Gymnasium environments to RL libraries that
want their own env interface: ``sb3`` (Stable-Baselines3's ``VecEnv``) and
``puffer`` (PufferLib's Gymnasium emulation). Each module imports its
library only when used, so ``import harness`` never needs them."""
