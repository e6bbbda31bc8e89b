"""The same MADDPG update written per agent, as typical public code does: the oracle and the baseline.

One ``nn.Module`` actor and critic (+ targets) per agent, one ``torch.optim.Adam``
per network, a Python loop over agents, ``torch.nn.utils.clip_grad_norm_`` on
each network, per-parameter soft updates. It computes exactly the update of
:meth:`uavsec.learner.MADDPG.update` (same losses, same actor penalty, same
clipping), so ``tests/test_learner.py`` checks the batched learner against it
and ``benchmarks/bench_update.py`` times it as the baseline (a).

As in OpenAI's ``maddpg`` and most PyTorch ports, agent i's critic update
computes the target actions of all agents itself (A^2 target-actor passes per
update); ``hoist_targets=True`` computes them once instead (A passes).
"""
from __future__ import annotations

import copy

import torch
from torch import Tensor, nn

from ..config import TrainConfig
from .buffer import Batch


class RefExpand(nn.Module):
    """Dimension expansion with one ``nn.Linear(1, N)`` per scalar (the last ``len(expand_dims)`` columns)."""

    def __init__(self, obs_dim: int, expand_dims: list[int]) -> None:
        super().__init__()
        self.num_raw = obs_dim - len(expand_dims)
        self.lins = nn.ModuleList(nn.Linear(1, n) for n in expand_dims)

    def forward(self, o: Tensor) -> Tensor:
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

    def preactivation(self, o: Tensor) -> Tensor:
        return self.net(self.expand(o))

    def forward(self, o: Tensor) -> Tensor:
        return torch.tanh(self.preactivation(o))


class RefCritic(nn.Module):
    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, expand_dims: list[int], hidden: list[int]) -> None:
        super().__init__()
        self.expand = RefExpand(obs_dim, expand_dims)
        e = obs_dim - len(expand_dims) + sum(expand_dims)
        self.net = _mlp([num_agents * (e + act_dim), *hidden, 1])

    def forward(self, obs: list[Tensor], acts: list[Tensor]) -> Tensor:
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
    """Per-agent MADDPG; same math as ``uavsec.learner.MADDPG.update`` (targets soft-updated after all agents)."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, t: TrainConfig,
                 hoist_targets: bool = False) -> None:
        self.t, self.A, self.hoist = t, num_agents, hoist_targets
        self.agents = [RefAgent(num_agents, obs_dim, act_dim, t) for _ in range(num_agents)]

    def _clip_and_step(self, net: nn.Module, opt: torch.optim.Optimizer) -> None:
        if self.t.grad_clip > 0:
            nn.utils.clip_grad_norm_(net.parameters(), self.t.grad_clip)
        opt.step()

    def update(self, b: Batch) -> None:
        A, t = self.A, self.t
        obs = [b.obs[:, j] for j in range(A)]
        nobs = [b.next_obs[:, j] for j in range(A)]
        acts = [b.act[:, j] for j in range(A)]
        with torch.no_grad():
            hoisted = [ag.target_actor(nobs[j]) for j, ag in enumerate(self.agents)] if self.hoist else None
        for i, ag in enumerate(self.agents):
            w = b.active[:, i]
            norm = w.sum().clamp_min(1.0)
            with torch.no_grad():
                next_acts = hoisted or [o.target_actor(nobs[j]) for j, o in enumerate(self.agents)]
                y = b.rew[:, i] + t.gamma * (1 - b.done[:, i]) * ag.target_critic(nobs, next_acts)
            critic_loss = (w * (ag.critic(obs, acts) - y) ** 2).sum() / norm
            ag.critic_opt.zero_grad()
            critic_loss.backward()
            self._clip_and_step(ag.critic, ag.critic_opt)
            pre = ag.actor.preactivation(obs[i])
            acts_i = list(acts)
            acts_i[i] = torch.tanh(pre)
            actor_loss = -(w * ag.critic(obs, acts_i)).sum() / norm
            actor_loss = actor_loss + t.actor_preact_penalty * (w * pre.square().mean(1)).sum() / norm
            ag.actor_opt.zero_grad()
            actor_loss.backward()
            self._clip_and_step(ag.actor, ag.actor_opt)
        with torch.no_grad():
            for ag in self.agents:
                for net, tgt in ((ag.actor, ag.target_actor), (ag.critic, ag.target_critic)):
                    for p, tp in zip(net.parameters(), tgt.parameters()):
                        tp.copy_(t.tau * p + (1 - t.tau) * tp)

    @torch.no_grad()
    def load_from(self, m: object) -> None:
        """Copy the stacked weights of a ``uavsec.learner.MADDPG`` into the per-agent modules."""
        for name in ("actor", "critic", "target_actor", "target_critic"):
            stacked = getattr(m, name)
            for i, ag in enumerate(self.agents):
                ref = getattr(ag, name)
                cols = 0
                for lin in ref.expand.lins:
                    n = lin.out_features
                    lin.weight.copy_(stacked.expand.weight[i, cols: cols + n, None])
                    lin.bias.copy_(stacked.expand.bias[i, cols: cols + n])
                    cols += n
                lins = [x for x in ref.net if isinstance(x, nn.Linear)]
                for lin, w, bb in zip(lins, stacked.mlp.weights, stacked.mlp.biases):
                    lin.weight.copy_(w[i].t())
                    lin.bias.copy_(bb[i, 0])
