"""Speed of one MADDPG update: per-agent reference (a) vs uavsec's batched learner (b) vs plain matmuls (c).

Run:  .venv/bin/python benchmarks/bench_update.py [--threads 1 2] [--repeats 40]

(a) ``RefMADDPG``: what typical public MADDPG code does -- one ``nn.Module``
    actor and critic (+ targets) per agent, one default ``torch.optim.Adam``
    per network, a Python loop over agents in which each agent's critic update
    computes all agents' target actions, per-parameter soft updates. It
    computes the same update as (b) (checked below before timing). (a') is the
    same with the target actions computed once per update.
(b) ``uavsec.learner.MADDPG.update``.
(c) a chain of ``torch.mm`` with exactly the matrix shapes the update needs
    (forward, input-gradient and weight-gradient products of every layer, every
    agent, every pass), i.e. the update's FLOPs with no other work.

All are timed interleaved (a, a', b, c, a, a', b, c, ...) on the same
pre-sampled minibatches; the median over repeats after warm-up is reported.
Paper sizes: A = 3 agents, obs_dim = 16, act 3, batch 512, hidden 256-128-64.
"""
from __future__ import annotations

import argparse
import copy
import os
import statistics
import time

import numpy as np
import torch
from torch import nn

from uavsec.config import TrainConfig
from uavsec.learner import MADDPG, Batch, ReplayBuffer


# ---------------------------------------------------------------- (a) reference

class RefExpand(nn.Module):
    """Dimension expansion with one ``nn.Linear(1, N)`` per scalar."""

    def __init__(self, obs_dim: int, expand_dims: list[int]) -> None:
        super().__init__()
        self.num_raw = obs_dim - len(expand_dims)
        self.lins = nn.ModuleList(nn.Linear(1, n) for n in expand_dims)

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        scal = [lin(o[:, self.num_raw + j: self.num_raw + j + 1]) for j, lin in enumerate(self.lins)]
        return torch.cat([o[:, : self.num_raw], *scal], dim=1)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class RefActor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, expand_dims: list[int], hidden: list[int]) -> None:
        super().__init__()
        self.expand = RefExpand(obs_dim, expand_dims)
        self.net = _mlp([obs_dim - len(expand_dims) + sum(expand_dims), *hidden, act_dim])

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(self.expand(o)))


class RefCritic(nn.Module):
    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, expand_dims: list[int], hidden: list[int]) -> None:
        super().__init__()
        self.expand = RefExpand(obs_dim, expand_dims)
        e = obs_dim - len(expand_dims) + sum(expand_dims)
        self.net = _mlp([num_agents * (e + act_dim), *hidden, 1])

    def forward(self, obs: list[torch.Tensor], acts: list[torch.Tensor]) -> torch.Tensor:
        return self.net(torch.cat([self.expand(o) for o in obs] + acts, dim=1)).squeeze(1)


class RefAgent:
    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, t: TrainConfig) -> None:
        self.actor = RefActor(obs_dim, act_dim, t.expand_dims, t.hidden)
        self.critic = RefCritic(num_agents, obs_dim, act_dim, t.expand_dims, t.hidden)
        self.target_actor = copy.deepcopy(self.actor)
        self.target_critic = copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=t.lr_actor)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=t.lr_critic)


class RefMADDPG:
    """Per-agent MADDPG as typically written; same math as ``uavsec.learner.MADDPG.update``.

    As in OpenAI's ``maddpg`` and most PyTorch ports, agent i's critic update
    computes the target actions of all agents itself (A^2 target-actor passes
    per update); ``hoist_targets=True`` computes them once instead (A passes),
    a per-agent implementation with the least work. Targets are soft-updated
    after all agents, so both variants are the same update as uavsec's.
    """

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, t: TrainConfig,
                 hoist_targets: bool = False) -> None:
        self.t, self.A, self.hoist = t, num_agents, hoist_targets
        self.agents = [RefAgent(num_agents, obs_dim, act_dim, t) for _ in range(num_agents)]

    def update(self, b: Batch) -> None:
        A, t = self.A, self.t
        obs = [b.obs[:, j] for j in range(A)]
        nobs = [b.next_obs[:, j] for j in range(A)]
        acts = [b.act[:, j] for j in range(A)]
        if self.hoist:
            with torch.no_grad():
                hoisted = [ag.target_actor(nobs[j]) for j, ag in enumerate(self.agents)]
        for i, ag in enumerate(self.agents):
            w = b.active[:, i]
            norm = w.sum().clamp_min(1.0)
            with torch.no_grad():
                next_acts = hoisted if self.hoist else [o.target_actor(nobs[j]) for j, o in enumerate(self.agents)]
                y = b.rew[:, i] + t.gamma * (1 - b.done[:, i]) * ag.target_critic(nobs, next_acts)
            critic_loss = (w * (ag.critic(obs, acts) - y) ** 2).sum() / norm
            ag.critic_opt.zero_grad()
            critic_loss.backward()
            ag.critic_opt.step()
            acts_i = list(acts)
            acts_i[i] = ag.actor(obs[i])
            actor_loss = -(w * ag.critic(obs, acts_i)).sum() / norm
            ag.actor_opt.zero_grad()
            actor_loss.backward()
            ag.actor_opt.step()
        for ag in self.agents:
            for net, tgt in ((ag.actor, ag.target_actor), (ag.critic, ag.target_critic)):
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.data.copy_(t.tau * p.data + (1 - t.tau) * tp.data)

    def load_from(self, m: MADDPG) -> None:
        """Copy the stacked weights of ``m`` into the per-agent modules."""
        pairs = [(m.actor, "actor"), (m.critic, "critic"), (m.target_actor, "target_actor"),
                 (m.target_critic, "target_critic")]
        with torch.no_grad():
            for stacked, name in pairs:
                for i, ag in enumerate(self.agents):
                    ref = getattr(ag, name)
                    cols = 0
                    for lin in ref.expand.lins:
                        n = lin.out_features
                        lin.weight.copy_(stacked.exp_weight[i, cols: cols + n, None])
                        lin.bias.copy_(stacked.exp_bias[i, cols: cols + n])
                        cols += n
                    lins = [x for x in ref.net if isinstance(x, nn.Linear)]
                    for lin, w, bb in zip(lins, stacked.weights, stacked.biases):
                        lin.weight.copy_(w[i].t())
                        lin.bias.copy_(bb[i, 0])


# ---------------------------------------------------------------- (c) matmul workload

def update_matmuls(A: int, obs_dim: int, act_dim: int, t: TrainConfig, B: int) -> list[tuple[int, int, int]]:
    """(m, k, n) of every matrix product one update needs; FLOPs = sum 2 m k n.

    Forward of a layer (in -> out) on B rows: (B, in, out). Its backward: the
    input gradient (B, out, in) -- skipped for the first layer, whose input is
    data (the expansion gradient is elementwise) -- and the weight gradient
    (in, B, out) where weights are trained. Passes per agent: target actor and
    target critic forward; critic forward + backward; actor forward + backward;
    critic forward + input-gradient backward for the actor loss.
    """
    e = obs_dim - 3 + sum(t.expand_dims)
    actor = list(zip([e, *t.hidden], [*t.hidden, act_dim]))
    critic = list(zip([A * (e + act_dim), *t.hidden], [*t.hidden, 1]))
    out: list[tuple[int, int, int]] = []
    for _ in range(A):
        for layers, fwd, igrad, wgrad in ((actor, 1, 0, 0), (critic, 1, 0, 0), (critic, 1, 1, 1),
                                          (actor, 1, 1, 1), (critic, 1, 1, 0)):
            for li, (i, o) in enumerate(layers):
                if fwd:
                    out.append((B, i, o))
                if igrad and li > 0:
                    out.append((B, o, i))
                if wgrad:
                    out.append((i, B, o))
    return out


class MatmulChain:
    def __init__(self, shapes: list[tuple[int, int, int]]) -> None:
        g = torch.Generator().manual_seed(0)
        self.ops = [(torch.randn(m, k, generator=g), torch.randn(k, n, generator=g), torch.empty(m, n))
                    for m, k, n in shapes]
        self.flops = sum(2 * m * k * n for m, k, n in shapes)

    def run(self) -> None:
        for a, b, c in self.ops:
            torch.mm(a, b, out=c)


# ---------------------------------------------------------------- driver

def make_buffer(A: int, D: int, act_dim: int, n: int, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(n, A, D, act_dim, seed=seed)
    for _ in range(n):
        buf.add(rng.random((A, D)), rng.uniform(-1, 1, (A, act_dim)), rng.normal(size=A), rng.random((A, D)),
                rng.random(A) < 0.05, rng.random(A) < 0.95)
    return buf


def check_equal(t: TrainConfig, A: int, D: int, act: int, batch: Batch) -> tuple[float, float]:
    """(max |grad diff| of the actors, max |weight diff| of all networks) between (a) and (b) after one update."""
    m = MADDPG(A, D, act, train=t, seed=1)
    ref = RefMADDPG(A, D, act, t)
    ref.load_from(m)
    m.update(batch)
    ref.update(batch)
    grad = weight = 0.0
    for name in ("actor", "critic", "target_actor", "target_critic"):
        stacked = getattr(m, name)
        for i, ag in enumerate(ref.agents):
            lins = [x for x in getattr(ag, name).net if isinstance(x, nn.Linear)]
            for lin, w in zip(lins, stacked.weights):
                weight = max(weight, (lin.weight - w[i].t()).abs().max().item())
                if name == "actor":  # (a)'s critic .grad also holds its actor-loss backward
                    grad = max(grad, (lin.weight.grad - w.grad[i].t()).abs().max().item())
    return grad, weight


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=8)
    args = ap.parse_args()

    t = TrainConfig()
    A, D, act, B = 3, 16, 3, t.batch_size
    buf = make_buffer(A, D, act, 4 * B)
    batches = [buf.sample(B) for _ in range(args.warmup + args.repeats)]
    print(f"A={A} obs_dim={D} act={act} batch={B} hidden={t.hidden} expand={t.expand_dims} "
          f"torch {torch.__version__}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    g, w = check_equal(t, A, D, act, batches[0])
    print(f"check (a) == (b) after one update: max |actor grad diff| {g:.1e}, max |weight diff| {w:.1e}")
    chain = MatmulChain(update_matmuls(A, D, act, t, B))
    print(f"FLOPs of one update (c): {chain.flops / 1e9:.3f} GFLOP in {len(chain.ops)} matmuls")
    print("ms per update, median (min) over repeats; a = typical per-agent code, "
          "a' = per-agent with target actions hoisted")
    for n in args.threads:
        torch.set_num_threads(n)
        ref = RefMADDPG(A, D, act, t)
        ref_h = RefMADDPG(A, D, act, t, hoist_targets=True)
        mine = MADDPG(A, D, act, train=t, seed=0)
        work = {"a": ref.update, "a'": ref_h.update, "b": mine.update, "c": lambda _b: chain.run()}
        times: dict[str, list[float]] = {k: [] for k in work}
        cpu: dict[str, list[float]] = {k: [] for k in work}
        for r, batch in enumerate(batches):  # interleaved, so machine load hits all alike
            for key, fn in work.items():
                t0, c0 = time.perf_counter(), time.process_time()
                fn(batch)
                dt, dc = time.perf_counter() - t0, time.process_time() - c0
                if r >= args.warmup:
                    times[key].append(dt * 1e3)
                    cpu[key].append(dc * 1e3)
        mine.pop_losses()  # the one sync per episode, outside the timed region
        med = {k: statistics.median(v) for k, v in times.items()}
        low = {k: min(v) for k, v in times.items()}
        cols = "  ".join(f"({k}) {med[k]:.2f} ({low[k]:.2f})" for k in work)
        print(f"threads={n}: {cols}  [c: {chain.flops / med['c'] / 1e6:.0f} GFLOP/s]")
        if n == 1:  # one thread: process CPU time is not inflated by other jobs taking the core
            cmed = {k: statistics.median(v) for k, v in cpu.items()}
            cols = "  ".join(f"({k}) {cmed[k]:.2f}" for k in work)
            print(f"  CPU time: {cols}   a/b = {cmed['a'] / cmed['b']:.2f}  b/c = {cmed['b'] / cmed['c']:.2f}")
        a, ah, b, c = med["a"], med["a'"], med["b"], med["c"]
        print(f"           a/b = {a / b:.2f}  a'/b = {ah / b:.2f}  (target >= 3)   b/c = {b / c:.2f} (target <= 2.5)")


if __name__ == "__main__":
    main()
