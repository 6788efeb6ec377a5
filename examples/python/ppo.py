"""PPO on harness.VecEnv, one readable file in CleanRL's style
(ppo_continuous_action.py): hyper-parameters at the top, a Gaussian actor
and a critic over the observation dict, GAE, clipped surrogate, then the
policy's mean action exported to ONNX so a suite runs it as `kind: onnx`
(suites/ppo-onnx.yaml) beside BC and CIMRL.

    pip install -r examples/python/requirements.txt     # torch (CPU), onnx
    python examples/python/ppo.py                        # train + export: out/ppo/
    python examples/python/ppo.py --export-only          # export out/ppo/ppo.pt again
    harness run suites/ppo-onnx.yaml                     # the policy in a suite

Why it exists: it is the shortest path from "I have a PyTorch policy" to a
row in a suite report, and the reference user of harness.VecEnv's
Gymnasium surface (spaces, SAME_STEP auto-reset with final observations,
episode metrics in info["episode_metrics"]).

Training scenes are the procedural corpus at seed 7 (examples/python/
ppo-train.yaml), not the evaluation suite's (seed 2024). Writes into
--out (default out/ppo): curve.csv (one row per iteration: decisions, wall
seconds, episode return and the suite metrics of the episodes that ended
in it), ppo.pt (weights + args) and ppo.onnx (inputs named by the
observation keys with a dynamic batch dimension, output `action` (N, 2)
[accel m/s^2, curvature 1/m], the mean action).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import pathlib
import random
import time

import numpy as np
import torch
import torch.nn as nn
from gymnasium.vector import AutoresetMode
from torch.distributions.normal import Normal

import harness

HERE = pathlib.Path(__file__).resolve().parent


@dataclasses.dataclass
class Args:
    suite: str = str(HERE / "ppo-train.yaml")  # training scenes (a suite file or built-in name)
    out: str = "out/ppo"
    seed: int = 1
    env_threads: int = 0  # the simulator's worker threads (0 = all cores)
    torch_threads: int = 1  # more contend with the env's threads between steps (measured 8x slower at 2 on 2 cores)
    total_decisions: int = 1_000_000  # env steps (decisions at 2 Hz) to train for
    time_limit_s: float = 600.0  # stop after this much wall time whatever total_decisions says
    num_envs: int = 64
    num_steps: int = 32  # decisions per env per rollout (batch = num_envs * num_steps)
    learning_rate: float = 3e-4
    anneal_lr: bool = True
    gamma: float = 0.97  # episodes are at most 16 decisions (8 s)
    gae_lambda: float = 0.95
    num_minibatches: int = 8
    update_epochs: int = 4
    clip_coef: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float = 0.05
    violation_penalty: float = 2.0  # subtracted per decision with a collision or off-road (info["cost"])
    hidden: int = 128
    export_only: bool = False


OBS_KEYS = harness.OBS_KEYS


class Encoder(nn.Module):
    """Ego features beside masked max-pools over the agents and the map
    chunks (the PointNet/VectorNet pattern): (B, ...) dict -> (B, hidden)."""

    def __init__(self, shapes: dict, hidden: int):
        super().__init__()
        ego_dim = shapes["ego"][0] + shapes["cv"][0]
        self.ego = nn.Sequential(nn.Linear(ego_dim, hidden), nn.Tanh())
        self.agent = nn.Sequential(nn.Linear(shapes["agents"][1], 64), nn.ReLU())
        self.map = nn.Sequential(nn.Linear(shapes["map"][1], 64), nn.ReLU())
        self.trunk = nn.Sequential(nn.Linear(hidden + 128, hidden), nn.Tanh())

    def forward(self, ego, agents, agent_mask, map, map_mask, cv):  # noqa: A002 (the observation key)
        e = self.ego(torch.cat([ego, cv], dim=-1))
        # ReLU features are >= 0, so zeroing padding rows is a masked max.
        a = (self.agent(agents) * agent_mask.unsqueeze(-1)).amax(dim=1)
        m = (self.map(map) * map_mask.unsqueeze(-1)).amax(dim=1)
        return self.trunk(torch.cat([e, a, m], dim=-1))


def layer_init(layer, std=np.sqrt(2), bias=0.0):
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


class Agent(nn.Module):
    def __init__(self, shapes: dict, high: np.ndarray, hidden: int):
        super().__init__()
        self.critic_enc = Encoder(shapes, hidden)
        self.critic_head = layer_init(nn.Linear(hidden, 1), std=1.0)
        self.actor_enc = Encoder(shapes, hidden)
        self.actor_head = layer_init(nn.Linear(hidden, 2), std=0.01)
        self.actor_logstd = nn.Parameter(torch.tensor([[-1.5, -3.0]]))  # std 1.3 m/s^2, 0.015 1/m
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))

    def value(self, obs: dict):
        return self.critic_head(self.critic_enc(*[obs[k] for k in OBS_KEYS])).squeeze(-1)

    def mean(self, obs: dict):
        """The mean action in physical units, inside the action space."""
        return torch.tanh(self.actor_head(self.actor_enc(*[obs[k] for k in OBS_KEYS]))) * self.high

    def action_and_value(self, obs: dict, action=None):
        mean = self.mean(obs)
        std = torch.exp(self.actor_logstd.expand_as(mean)) * self.high
        dist = Normal(mean, std)
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), self.value(obs)


class Exported(nn.Module):
    """What the ONNX file computes: observation tensors -> mean action."""

    def __init__(self, agent: Agent):
        super().__init__()
        self.agent = agent

    def forward(self, ego, agents, agent_mask, map, map_mask, cv):  # noqa: A002
        obs = dict(ego=ego, agents=agents, agent_mask=agent_mask, map=map, map_mask=map_mask, cv=cv)
        return self.agent.mean(obs)


def export_onnx(agent: Agent, shapes: dict, path: pathlib.Path) -> None:
    dummy = tuple(torch.zeros((1, *shapes[k])) for k in OBS_KEYS)
    axes = {k: {0: "batch"} for k in OBS_KEYS} | {"action": {0: "batch"}}
    # The TorchScript exporter: no onnxscript needed, a plain static graph.
    torch.onnx.export(
        Exported(agent).eval(),
        dummy,
        str(path),
        input_names=list(OBS_KEYS),
        output_names=["action"],
        dynamic_axes=axes,
        opset_version=17,
        dynamo=False,
    )


def to_torch(obs: dict) -> dict:
    return {k: torch.from_numpy(obs[k]) for k in OBS_KEYS}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if f.type == "bool" or isinstance(f.default, bool):
            parser.add_argument(flag, action="store_true", default=f.default)
        else:
            parser.add_argument(flag, type=type(f.default), default=f.default)
    args = Args(**vars(parser.parse_args(argv)))
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.torch_threads)

    envs = harness.VecEnv(
        args.suite,
        args.num_envs,
        seed=args.seed,
        threads=args.env_threads or None,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    shapes = envs.single_observation_shapes
    low, high = envs.single_action_space.low, envs.single_action_space.high
    agent = Agent(shapes, high, args.hidden)

    if args.export_only:
        state = torch.load(out / "ppo.pt", weights_only=False)
        agent.load_state_dict(state["model"])
        export_onnx(agent, shapes, out / "ppo.onnx")
        print(f"exported {out / 'ppo.onnx'}")
        return

    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    n, t_max = args.num_envs, args.num_steps
    batch = n * t_max
    minibatch = batch // args.num_minibatches
    iterations = max(1, args.total_decisions // batch)

    buf_obs = {k: torch.zeros((t_max, n, *shapes[k])) for k in OBS_KEYS}
    buf_act = torch.zeros((t_max, n, 2))
    buf_logp = torch.zeros((t_max, n))
    buf_rew = torch.zeros((t_max, n))
    buf_done = torch.zeros((t_max, n))
    buf_val = torch.zeros((t_max, n))

    obs, _ = envs.reset(seed=args.seed)
    next_obs = to_torch(obs)
    next_done = torch.zeros(n)
    started = time.time()
    decisions = 0
    curve = open(out / "curve.csv", "w", newline="")
    metric_cols = ["collision", "offroad", "log_ade", "progress_ratio"]
    writer = csv.writer(curve)
    writer.writerow(["iteration", "decisions", "seconds", "episodes", "return", *metric_cols])

    for it in range(1, iterations + 1):
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = args.learning_rate * (1.0 - (it - 1) / iterations)
        ended = {k: [] for k in ["return", *metric_cols]}
        for t in range(t_max):
            for k in OBS_KEYS:
                buf_obs[k][t] = next_obs[k]
            buf_done[t] = next_done
            with torch.no_grad():
                action, logp, _, value = agent.action_and_value(next_obs)
            buf_act[t], buf_logp[t], buf_val[t] = action, logp, value
            clipped = np.clip(action.numpy().astype(np.float64), low, high)
            obs, reward, term, trunc, info = envs.step(clipped)
            decisions += n
            r = torch.as_tensor(reward - args.violation_penalty * info["cost"], dtype=torch.float32)
            if "final_obs" in info:
                # Truncated (the log ended): bootstrap from the finished
                # episode's last observation, as a time limit asks.
                rows = np.flatnonzero(info["_final_obs"] & trunc)
                if len(rows):
                    last = {k: torch.from_numpy(np.stack([info["final_obs"][i][k] for i in rows])) for k in OBS_KEYS}
                    with torch.no_grad():
                        r[rows] += args.gamma * agent.value(last)
            if "episode_metrics" in info:
                ep, m = info["episode_metrics"], info["_episode_metrics"]
                ended["return"] += list(ep["r"][m])
                for c in metric_cols:
                    ended[c] += list(ep[c][ep["_" + c]].astype(float))
            buf_rew[t] = r
            next_obs = to_torch(obs)
            next_done = torch.as_tensor(term | trunc, dtype=torch.float32)

        # GAE over the rollout (done[t] marks obs[t] as a new episode's first).
        with torch.no_grad():
            next_value = agent.value(next_obs)
            adv = torch.zeros_like(buf_rew)
            last = torch.zeros(n)
            for t in reversed(range(t_max)):
                nonterminal = 1.0 - (next_done if t == t_max - 1 else buf_done[t + 1])
                nv = next_value if t == t_max - 1 else buf_val[t + 1]
                delta = buf_rew[t] + args.gamma * nv * nonterminal - buf_val[t]
                last = delta + args.gamma * args.gae_lambda * nonterminal * last
                adv[t] = last
            returns = adv + buf_val

        b_obs = {k: v.reshape(batch, *shapes[k]) for k, v in buf_obs.items()}
        b_act, b_logp = buf_act.reshape(batch, 2), buf_logp.reshape(batch)
        b_adv, b_ret, b_val = adv.reshape(batch), returns.reshape(batch), buf_val.reshape(batch)
        order = np.arange(batch)
        for _ in range(args.update_epochs):
            np.random.shuffle(order)
            approx_kl = 0.0
            for s in range(0, batch, minibatch):
                mb = order[s : s + minibatch]
                _, logp, entropy, value = agent.action_and_value({k: v[mb] for k, v in b_obs.items()}, b_act[mb])
                ratio = (logp - b_logp[mb]).exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - (logp - b_logp[mb])).mean().item()
                a = b_adv[mb]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pg_loss = torch.max(-a * ratio, -a * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_clipped = b_val[mb] + (value - b_val[mb]).clamp(-args.clip_coef, args.clip_coef)
                v_loss = 0.5 * torch.max((value - b_ret[mb]) ** 2, (v_clipped - b_ret[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
            if approx_kl > args.target_kl:
                break

        secs = time.time() - started
        row = [np.mean(ended[c]) if ended[c] else float("nan") for c in ["return", *metric_cols]]
        writer.writerow([it, decisions, f"{secs:.1f}", len(ended["return"]), *(f"{v:.4f}" for v in row)])
        curve.flush()
        if it % 10 == 0 or it == 1:
            print(
                f"it {it:4d}  {decisions:8d} decisions  {secs:6.0f} s  {decisions / secs:6.0f}/s  "
                f"return {row[0]:.2f}  collision {row[1]:.3f}  offroad {row[2]:.3f}  "
                f"log_ade {row[3]:.2f}  progress {row[4]:.2f}",
                flush=True,
            )
        if secs > args.time_limit_s:
            print(f"time limit {args.time_limit_s:.0f} s reached after {it} iterations")
            break

    curve.close()
    envs.close()
    torch.save({"model": agent.state_dict(), "args": dataclasses.asdict(args)}, out / "ppo.pt")
    export_onnx(agent, shapes, out / "ppo.onnx")
    print(f"trained in {time.time() - started:.0f} s; wrote {out / 'ppo.pt'}, {out / 'ppo.onnx'}, {out / 'curve.csv'}")


if __name__ == "__main__":
    main()
