"""harness.VecEnv: learn's encoding shapes, the RL env's reward and cost,
both auto-reset modes, input errors, and the same bytes at any thread
count (the Gymnasium surface itself: test_gym.py)."""

import gymnasium
import numpy as np
import pytest

import harness

N = 12


def random_actions(rng, n):
    # Accelerations in [-4, 3] m/s^2, curvatures in [-0.05, 0.05] 1/m.
    return np.stack([rng.uniform(-4.0, 3.0, n), rng.uniform(-0.05, 0.05, n)], axis=1)


def rollout(suite, threads, seed=7, steps=40, mode="NextStep"):
    env = harness.VecEnv(suite, N, seed=seed, threads=threads, autoreset_mode=mode)
    obs, info = env.reset()
    rng = np.random.default_rng(0)
    trace = [obs, info["scene_index"]]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(random_actions(rng, N))
        trace += [obs, reward, term, trunc, info["cost"], info["scene_index"]]
        if "episode_metrics" in info:
            trace += [info["episode_metrics"]["r"], info["episode_metrics"]["log_ade"], info["_episode_metrics"]]
        for o in info.get("final_obs", []):
            if o is not None:
                trace.append(o)
    return trace


def as_bytes(trace):
    out = []
    for t in trace:
        if isinstance(t, dict):
            out += [t[k].tobytes() for k in harness.OBS_KEYS]
        else:
            out.append(np.asarray(t).tobytes())
    return out


def test_shapes_masks_and_reward_ranges(quick_suite):
    env = harness.VecEnv(quick_suite, N, seed=1)
    assert env.num_envs == N and env.action_repeat == 5 and env.num_scenes == 48
    obs, info = env.reset()
    assert set(obs) == set(harness.OBS_KEYS)
    for k in harness.OBS_KEYS:
        assert obs[k].dtype == np.float32
        assert obs[k].shape == (N, *env.single_observation_shapes[k]), k
    assert env.single_observation_shapes["ego"] == (129,)
    assert env.single_observation_shapes["agents"] == (16, 83)
    assert env.single_observation_shapes["map"] == (64, 42)
    for m in ("agent_mask", "map_mask"):
        assert set(np.unique(obs[m])) <= {0.0, 1.0}
    # Every procedural scene has a road: some map chunk is real.
    assert (obs["map_mask"].sum(axis=1) > 0).all()
    # Padding rows are zero.
    pad = obs["agent_mask"] == 0
    assert np.all(obs["agents"][pad] == 0)
    assert len(info["scene_id"]) == N
    obs, reward, term, trunc, info = env.step(np.zeros((N, 2)))
    assert reward.shape == (N,) and reward.dtype == np.float64
    assert np.all((reward >= 0) & (reward <= 1))
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert set(np.unique(info["cost"])) <= {0.0, 1.0}
    # SAC's scalar reward is progress - 5 x cost.
    np.testing.assert_allclose(info["sac_reward"], reward - 5.0 * info["cost"])


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_same_bytes_at_any_thread_count(quick_suite, mode):
    one = as_bytes(rollout(quick_suite, threads=1, mode=mode))
    two = as_bytes(rollout(quick_suite, threads=2, mode=mode))
    four = as_bytes(rollout(quick_suite, threads=4, mode=mode))
    assert one == two == four
    # The seed matters: another seed plays other scenes first.
    other = rollout(quick_suite, threads=2, seed=8, mode=mode)
    assert not np.array_equal(other[1], rollout(quick_suite, threads=1, mode=mode)[1])


def test_same_step_auto_reset_and_episode_info(quick_suite):
    env = harness.VecEnv(quick_suite, 4, seed=3, threads=2, autoreset_mode="SameStep")
    obs, info = env.reset()
    first_scenes = info["scene_index"].copy()
    lengths = []
    for _ in range(40):
        obs, reward, term, trunc, info = env.step(np.zeros((4, 2)))
        done = term | trunc
        if not done.any():
            assert "final_obs" not in info and "episode_metrics" not in info
            continue
        np.testing.assert_array_equal(info["_final_obs"], done)
        np.testing.assert_array_equal(info["_episode_metrics"], done)
        for i in range(4):
            if done[i]:
                lengths.append(int(info["episode_metrics"]["l"][i]))
                # The finished episode's last observation, not the new first one.
                assert not np.array_equal(info["final_obs"][i]["ego"], obs["ego"][i])
            else:
                assert info["final_obs"][i] is None and info["episode_metrics"]["l"][i] == 0
    # Procedural scenes: 80 simulated steps after the current one = 16
    # decisions unless a violation ended the episode earlier.
    assert lengths and max(lengths) == 16 and min(lengths) >= 1
    obs, info = env.reset()
    np.testing.assert_array_equal(info["scene_index"], first_scenes)


def test_next_step_auto_reset(quick_suite):
    env = harness.VecEnv(quick_suite, 4, seed=3, threads=2)
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, info = env.reset()
    pending = np.zeros(4, dtype=bool)
    resets = 0
    for _ in range(40):
        prev_scene = info["scene_index"].copy()
        obs, reward, term, trunc, info = env.step(np.zeros((4, 2)))
        # The step after an end resets: no reward, no flags, a new scene.
        assert np.all(reward[pending] == 0) and not (term | trunc)[pending].any()
        assert not info["_cost"][pending].any() and info["_cost"][~pending].all()
        resets += pending.sum()
        if pending.any():
            assert np.any(info["scene_index"][pending] != prev_scene[pending])
        pending = term | trunc
        assert "final_obs" not in info
    assert resets > 0


def test_trajectory_actions(quick_suite):
    env = harness.VecEnv(quick_suite, 3, seed=0, threads=1)
    obs, _ = env.reset()
    # Waypoints at the current speed straight ahead, 10 Hz for 2 s.
    vx = obs["cv"][:, 0].astype(np.float64)
    t = 0.1 * np.arange(1, 21)
    traj = np.zeros((3, 20, 3))
    traj[:, :, 0] = vx[:, None] * t[None, :]
    _, reward, _, _, info = env.step(traj)
    assert np.all(info["progress_m"] > 0) or np.all(vx == 0)
    assert np.all((reward >= 0) & (reward <= 1))


def test_bad_actions_raise_value_errors(quick_suite):
    env = harness.VecEnv(quick_suite, 2, seed=0, threads=1)
    env.reset()
    bad = np.zeros((2, 2))
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"env 1: actions\[1, 0\] is NaN"):
        env.step(bad)
    bad[1, 0] = 0.0
    bad[0, 1] = 0.5
    with pytest.raises(ValueError, match=r"env 0: curvature \(1/m\) 0.5 is outside the action space \[-0.3, 0.3\]"):
        env.step(bad)
    # The space's own float32 bounds are inside it.
    env.step(np.array([env.single_action_space.high, env.single_action_space.low]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 4)))
    with pytest.raises(ValueError):
        harness.VecEnv(quick_suite, 0)
    # Reliability item 11: 10**9 envs aborted the Python process.
    with pytest.raises(ValueError, match=r"num_envs must be in 1\.\.=65536"):
        harness.VecEnv(quick_suite, 10**9)
    with pytest.raises(ValueError, match="no-such"):
        harness.VecEnv("no-such.yaml", 2)


def test_the_benchmark_runs(quick_suite):
    import importlib.util

    spec = importlib.util.spec_from_file_location("steps", quick_suite.parents[1] / "python" / "bench" / "steps.py")
    steps = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(steps)
    py, rust = steps.measure(quick_suite, 4, 3, 1)
    assert py > 0 and rust > 0


def test_a_closed_env_raises_instead_of_stepping(quick_suite):
    # Reliability item 21: a VecEnv kept stepping after close().
    env = harness.VecEnv(quick_suite, 2, seed=0, threads=1)
    env.reset()
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros((2, 2)))
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()
    with pytest.raises(harness.ClosedEnvError):
        env.render()
    env.close()  # closing twice is fine


def test_ctrl_c_stops_loading_a_big_suite(tmp_path):
    """Ctrl-C while a VecEnv builds a big corpus raises KeyboardInterrupt
    at once (the load stops at its next scene), as harness.evaluate does."""
    import os
    import signal
    import threading
    import time

    suite = tmp_path / "big.yaml"
    suite.write_text(
        "name: big\nseed: 3\nscenarios:\n  - name: p\n    kind: procedural\n    count: 200000\n"
        "agents:\n  - kind: constant_velocity\n"
    )
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            harness.VecEnv(suite, 2, threads=2)
    finally:
        timer.cancel()
    assert time.monotonic() - started < 5.0, "interrupted promptly"
