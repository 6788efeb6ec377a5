"""The Gymnasium surface (issue 29): harness.VecEnv is a
gymnasium.vector.VectorEnv with spaces that contain every observation,
harness.Env passes gymnasium's check_env, the registered ids make both,
episode statistics are the suite's metrics, action_repeat, frames, and
clear errors for bad input and use after close."""

import warnings

import gymnasium as gym
import numpy as np
import polars as pl
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import harness
from conftest import REPO

# Gymnasium's advisories for unbounded features and a physical-unit action
# box: warnings, not failures (envs.py's module doc says why).
ADVISORIES = ("symmetric and normalized", "minimum value is -infinity", "maximum value is infinity")


def test_check_env_passes_on_the_registered_env():
    env = gym.make("harness/Quick-v0")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    other = [str(w.message) for w in caught if not any(a in str(w.message) for a in ADVISORIES)]
    assert other == []
    env.close()
    # The render mode too (check_env makes it from the spec).
    env = gym.make("harness/Quick-v0", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
    env.close()


def test_registered_ids_and_suite_paths():
    env = gym.make("harness/Waymax-v0")
    assert isinstance(env.unwrapped, harness.Env) and env.unwrapped.num_scenes == 400
    env.close()
    vec = gym.make_vec("harness/Quick-v0", num_envs=3)
    assert isinstance(vec, harness.VecEnv) and isinstance(vec, gym.vector.VectorEnv)
    assert vec.num_envs == 3 and vec.num_scenes == 48
    vec.close()
    env = gym.make("harness/Quick-v0", suite=REPO / "suites" / "onnx.yaml")
    assert env.unwrapped.num_scenes == 48
    env.close()
    with pytest.raises(ValueError, match="neither a suite file nor a built-in suite name"):
        harness.Env("no-such-suite")


@pytest.mark.parametrize("name", ["quick", "waymax"])
def test_builtin_suites_are_the_repository_suites_scenes(name):
    def ids(suite):
        probe = harness.VecEnv(suite, 1)
        n = probe.num_scenes
        probe.close()
        env = harness.VecEnv(suite, n, threads=2)
        _, info = env.reset(options={"scene_index": np.arange(n)})
        env.close()
        return list(info["scene_id"])

    assert ids(name) == ids(REPO / "suites" / f"{name}.yaml")


def spaces_hold(space, obs):
    for k in harness.OBS_KEYS:
        assert obs[k].dtype == np.float32
        assert space[k].contains(obs[k]), k
    assert space.contains(obs)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_every_observation_is_in_the_space(quick_suite, mode):
    env = harness.VecEnv(quick_suite, 8, seed=5, threads=2, autoreset_mode=mode)
    assert env.metadata["autoreset_mode"] == mode
    assert env.single_action_space == gym.spaces.Box(
        np.array([-6, -0.3], np.float32), np.array([6, 0.3], np.float32), dtype=np.float32
    )
    assert env.action_space.shape == (8, 2) and env.observation_space["map"].shape == (8, 64, 42)
    obs, _ = env.reset()
    spaces_hold(env.observation_space, obs)
    env.action_space.seed(0)
    ends = 0
    for _ in range(40):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        spaces_hold(env.observation_space, obs)
        for o in info.get("final_obs", []):
            if o is not None:
                spaces_hold(env.single_observation_space, o)
                ends += 1
        ends += int(mode == AutoresetMode.NEXT_STEP and (term | trunc).sum())
    assert ends > 0


def test_episode_statistics_are_the_suites_metrics(quick_suite):
    """Zero actions are the constant_velocity agent's: every episode that
    ends without a violation (the RL env stops at one) carries the metrics
    harness.evaluate reports for constant velocity on its scene."""
    n = 48
    env = harness.VecEnv(quick_suite, n, threads=2)
    env.reset(options={"scene_index": np.arange(n)})
    got = {}
    for _ in range(20):
        _, _, term, trunc, info = env.step(np.zeros((n, 2)))
        if "episode_metrics" in info:
            ep = info["episode_metrics"]
            for i in np.flatnonzero(info["_episode_metrics"] & trunc):
                if i not in got:
                    got[i] = (ep["collision"][i], ep["offroad"][i], ep["log_ade"][i], ep["progress_ratio"][i])
    df = harness.evaluate(quick_suite, threads=2).filter(pl.col("agent") == "constant_velocity")
    want = {
        int(r["scenario_index"]): (r["collision"], r["offroad"], r["log_ade"], r["progress_ratio"])
        for r in df.iter_rows(named=True)
    }
    assert len(got) >= 15  # 21 of the 48 end without a violation
    for i, (col, off, ade, pr) in got.items():
        wc, wo, wa, wp = want[i]
        assert (col, off) == (wc, wo), i
        assert ade == pytest.approx(wa, abs=1e-12) and pr == pytest.approx(wp, abs=1e-12), i


def test_the_same_episodes_in_both_modes(quick_suite):
    def episodes(mode, steps):
        env = harness.VecEnv(quick_suite, 4, seed=2, threads=1, autoreset_mode=mode)
        env.reset()
        out = []
        for _ in range(steps):
            _, _, _, _, info = env.step(np.zeros((4, 2)))
            if "episode_metrics" in info:
                out += [(i, info["episode_metrics"]["r"][i], info["episode_metrics"]["l"][i]) for i in np.flatnonzero(info["_episode_metrics"])]
        return sorted(out)

    # next_step spends one step per reset: 2 episodes of <= 16 decisions
    # take at most 34 steps there.
    same = [e for e in episodes(AutoresetMode.SAME_STEP, 60)]
    nxt = episodes(AutoresetMode.NEXT_STEP, 64)
    first_two = lambda eps: sorted(sum(([e for e in eps if e[0] == i][:2] for i in range(4)), []))  # noqa: E731
    assert first_two(same) == first_two(nxt)


def test_gymnasium_vector_wrappers_work(quick_suite):
    env = gym.wrappers.vector.RecordEpisodeStatistics(gym.wrappers.vector.ClipAction(harness.VecEnv(quick_suite, 4)))
    env.reset(seed=0)
    seen = False
    for _ in range(20):
        _, _, _, _, info = env.step(np.full((4, 2), 9.0))  # clipped into the space
        if "episode" in info:
            seen = True
            assert "episode_metrics" in info and (info["episode"]["l"][info["_episode"]] >= 1).all()
    assert seen
    env.close()


def test_action_repeat_one_decides_at_10_hz(quick_suite):
    env = harness.VecEnv(quick_suite, 2, threads=1, action_repeat=1, autoreset_mode="SameStep")
    assert env.action_repeat == 1 and env.metadata["render_fps"] == 10.0
    env.reset()
    lengths = []
    for _ in range(81):
        _, _, _, _, info = env.step(np.zeros((2, 2)))
        if "episode_metrics" in info:
            lengths += list(info["episode_metrics"]["l"][info["_episode_metrics"]])
    assert max(lengths) == 80
    with pytest.raises(ValueError, match="action_repeat"):
        harness.VecEnv(quick_suite, 2, action_repeat=0)


def test_frames(quick_suite):
    env = harness.VecEnv(quick_suite, 2, threads=1, render_mode="rgb_array", render_size=(96, 64))
    env.reset()
    frames = env.render()
    assert len(frames) == 2
    for f in frames:
        assert f.shape == (64, 96, 3) and f.dtype == np.uint8
        assert len(np.unique(f.reshape(-1, 3), axis=0)) > 3  # road, boxes, background
    single = harness.Env(quick_suite, render_mode="rgb_array")
    single.reset(seed=0)
    assert single.render().shape == (400, 400, 3)
    with pytest.warns(UserWarning, match="render_mode"):
        assert harness.Env(quick_suite).render() is None
    with pytest.raises(ValueError, match="render_mode"):
        harness.VecEnv(quick_suite, 1, render_mode="human")


def test_single_env_episode_and_errors(quick_suite):
    env = harness.Env(quick_suite)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and 0 <= info["scene_index"] < 48
    again, _ = env.reset(seed=3)
    assert all(np.array_equal(obs[k], again[k]) for k in harness.OBS_KEYS)
    _, info = env.reset(options={"scene_index": 7})
    assert info["scene_index"] == 7
    with pytest.raises(ValueError, match="env 0: actions must have shape|env 0: action must have shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="env 0: .*NaN"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="env 0: acceleration .* outside the action space"):
        env.step(np.array([-9.0, 0.0]))
    steps, done = 0, False
    while not done:
        obs, reward, term, trunc, info = env.step(np.zeros(2, np.float32))
        assert isinstance(reward, float) and 0.0 <= reward <= 1.0
        done, steps = term or trunc, steps + 1
    assert set(info["episode_metrics"]) >= {"r", "l", "cost", "collision", "log_ade"} and info["episode_metrics"]["l"] == steps
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="scene_index"):
        env.reset(options={"scene_index": 48})
    env.close()
    for call in (lambda: env.reset(), lambda: env.step(np.zeros(2)), env.render):
        with pytest.raises(harness.ClosedEnvError, match="closed"):
            call()
    env.close()


def test_vector_argument_errors(quick_suite):
    with pytest.raises(ValueError, match="num_envs"):
        harness.VecEnv(quick_suite, 0)
    with pytest.raises(ValueError, match="num_envs"):
        harness.VecEnv(quick_suite, 2.5)
    with pytest.raises(ValueError, match="autoreset_mode"):
        harness.VecEnv(quick_suite, 2, autoreset_mode=AutoresetMode.DISABLED)
    env = harness.VecEnv(quick_suite, 2, threads=1)
    with pytest.raises(ValueError, match="seed must be an int"):
        env.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="one scene per env"):
        env.reset(options={"scene_index": [1]})
    with pytest.raises(ValueError, match="env 1: scene index 99 is out of range"):
        env.reset(options={"scene_index": [1, 99]})
    with pytest.raises(ValueError, match="env 1: acceleration"):
        env.step(np.array([[0.0, 0.0], [6.5, 0.0]]))
    env.close()
    assert env.closed
