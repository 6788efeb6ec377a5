"""The RL-library adapters step the harness envs: Stable-Baselines3's VecEnv
(and a few PPO updates on it) and PufferLib's Gymnasium emulation. Each
test skips with a notice when its library is not installed (CI installs
neither: both need torch, whose PyPI wheel for Linux pulls the CUDA
libraries; see scripts/python-env.sh)."""

import numpy as np
import pytest


def test_sb3_vec_env_steps_and_trains(quick_suite):
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (pip install stable-baselines3)")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from harness.adapters.sb3 import SB3VecEnv

    env = SB3VecEnv(quick_suite, num_envs=4, seed=1, threads=1)
    obs = env.reset()
    assert obs["ego"].shape == (4, 129) and env.observation_space["map"].shape == (64, 42)
    ended = 0
    for _ in range(20):
        env.step_async(np.zeros((4, 2), np.float32))
        obs, reward, dones, infos = env.step_wait()
        assert reward.dtype == np.float32 and dones.shape == (4,) and len(infos) == 4
        for i in np.flatnonzero(dones):
            assert set(infos[i]["terminal_observation"]) == set(obs)
            assert infos[i]["episode"]["l"] >= 1 and "collision" in infos[i]["metrics"]
            ended += 1
    assert ended > 0
    model = PPO("MultiInputPolicy", VecMonitor(env), n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (4, 2)
    env.close()


def test_pufferlib_emulation_steps(quick_suite):
    pytest.importorskip("pufferlib.emulation", reason="pufferlib is not installed (pip install pufferlib)")
    from harness.adapters.puffer import make

    env = make(quick_suite)
    obs, info = env.reset(seed=0)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert np.asarray(obs).size > 0
    env.close()
