"""Stacked per-agent networks: A independent MLPs evaluated as one batched matmul per layer.

Every parameter carries a leading agent dimension (weights ``(A, in, out)``,
biases ``(A, 1, out)``), so a layer of all agents is one ``torch.baddbmm``
instead of a Python loop over agents (TorchRL ``MultiAgentMLP`` style).
Agent ``a``'s network is exactly ``x[a] @ W[a] + b[a]`` per layer, i.e. what a
separate ``nn.Linear`` per agent computes; ``tests/test_learner.py`` checks it
against the per-agent modules of :mod:`uavsec.learner.reference`.

Paper Section III "Network framework" / model.md sec. 8 and 10:

* :class:`DimensionExpansion`: the last ``num_scalars`` observation columns
  (distance to end, speed, energy) each pass through their own learned linear
  layer 1 -> N_d, N_v, N_e before concatenation with the other inputs;
* actor of agent i: expanded o_i -> hidden ReLU layers -> ``act_dim``, tanh
  (the lambda of eqn:4.26);
* critic of agent i: every agent's observation expanded with agent i's own
  expansion layer, then the joint action -> hidden ReLU layers -> 1, linear.

Everything is ordinary differentiable torch: the learner trains it with
autograd. Parameters are created from an explicit ``torch.Generator`` on the
CPU and then moved, so the same seed gives the same initial weights on every
device.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor, nn


def _uniform(gen: torch.Generator, shape: tuple[int, ...], bound: float) -> nn.Parameter:
    return nn.Parameter((torch.rand(shape, generator=gen) * 2.0 - 1.0) * bound)


class DimensionExpansion(nn.Module):
    """Per agent, ``Linear(1, N_s)`` on each of the last ``len(expand_dims)`` observation columns.

    ``obs (A or 1, ..., obs_dim) -> (A, ..., num_raw + sum N)``: the raw columns
    unchanged, then column ``s`` of the scalars as ``x_s w_c + b_c`` for its N_s
    output columns ``c`` (weights ``(A, sum N)``, ``nn.Linear(1, N)``'s default init).
    """

    def __init__(self, num_agents: int, obs_dim: int, expand_dims: Sequence[int], gen: torch.Generator) -> None:
        super().__init__()
        self.num_agents, self.num_raw = num_agents, obs_dim - len(expand_dims)
        n_sum = int(sum(expand_dims))
        self.out_dim = self.num_raw + n_sum
        self.weight = _uniform(gen, (num_agents, n_sum), 1.0)   # fan_in = 1
        self.bias = _uniform(gen, (num_agents, n_sum), 1.0)
        source = self.num_raw + torch.repeat_interleave(torch.arange(len(expand_dims)), torch.tensor(list(expand_dims)))
        self.register_buffer("source_column", source, persistent=False)   # the obs column of each output column

    def forward(self, obs: Tensor) -> Tensor:
        middle = (1,) * (obs.dim() - 2)
        w = self.weight.view(self.num_agents, *middle, -1)
        b = self.bias.view(self.num_agents, *middle, -1)
        expanded = torch.addcmul(b, obs[..., self.source_column], w)
        raw = obs[..., : self.num_raw].expand(*expanded.shape[:-1], self.num_raw)
        return torch.cat((raw, expanded), dim=-1)


class StackedMLP(nn.Module):
    """``x (A, B, in) -> (A, B, out)``: ReLU hidden layers, linear output, one ``baddbmm`` per layer."""

    def __init__(self, num_agents: int, sizes: Sequence[int], gen: torch.Generator) -> None:
        super().__init__()
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear default (kaiming_uniform a=sqrt(5))
            self.weights.append(_uniform(gen, (num_agents, fan_in, fan_out), bound))
            self.biases.append(_uniform(gen, (num_agents, 1, fan_out), bound))

    def forward(self, x: Tensor) -> Tensor:
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu(x)
        return x


class StackedNet(nn.Module):
    """``A`` networks "dimension expansion -> ReLU MLP" with stacked parameters.

    The input of agent ``a``'s MLP is ``blocks`` observations expanded by agent
    ``a``'s expansion layer, followed by ``extra`` plain inputs (the joint action).
    """

    def __init__(self, num_agents: int, obs_dim: int, num_scalars: int, expand_dims: Sequence[int],
                 blocks: int, extra: int, hidden: Sequence[int], out_dim: int, gen: torch.Generator) -> None:
        super().__init__()
        if len(expand_dims) != num_scalars:
            raise ValueError(f"expand_dims {list(expand_dims)} must have {num_scalars} entries")
        self.num_agents, self.obs_dim, self.num_scalars = num_agents, obs_dim, num_scalars
        self.expand = DimensionExpansion(num_agents, obs_dim, expand_dims, gen)
        self.mlp = StackedMLP(num_agents, [blocks * self.expand.out_dim + extra, *hidden, out_dim], gen)


class StackedActor(StackedNet):
    """Actors of all agents: ``obs (A, B, obs_dim) -> lambda (A, B, act_dim)`` in [-1, 1] (eqn:4.26)."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, num_scalars: int,
                 expand_dims: Sequence[int], hidden: Sequence[int], gen: torch.Generator) -> None:
        super().__init__(num_agents, obs_dim, num_scalars, expand_dims, 1, 0, hidden, act_dim, gen)
        self.act_dim = act_dim

    def preactivation(self, obs: Tensor) -> Tensor:
        """The MLP output before the tanh, ``(A, B, act_dim)`` (the actor penalty and saturation read it)."""
        return self.mlp(self.expand(obs))

    def forward(self, obs: Tensor) -> Tensor:
        return torch.tanh(self.preactivation(obs))


class StackedCritic(StackedNet):
    """Centralised critics ``Q_i(o_1..o_A, a_1..a_A)`` of every agent i at once."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, num_scalars: int,
                 expand_dims: Sequence[int], hidden: Sequence[int], gen: torch.Generator) -> None:
        super().__init__(num_agents, obs_dim, num_scalars, expand_dims, num_agents, num_agents * act_dim,
                         hidden, 1, gen)
        self.act_dim = act_dim
        self.register_buffer("own_slot", torch.eye(num_agents, dtype=torch.bool)[:, None, :, None],
                             persistent=False)   # (A, 1, A, 1): critic i, agent i's action slot

    def _q(self, obs: Tensor, acts: Tensor) -> Tensor:
        """``obs (B, A, obs_dim)``, per-critic joint actions ``acts (A or 1, B, A, act_dim)`` -> ``Q (A, B)``."""
        B = obs.shape[0]
        expanded = self.expand(obs[None]).reshape(self.num_agents, B, -1)       # critic i's expansion of every o_j
        acts = acts.expand(self.num_agents, B, -1, -1).reshape(self.num_agents, B, -1)
        return self.mlp(torch.cat((expanded, acts), dim=-1)).squeeze(-1)

    def forward(self, obs: Tensor, act: Tensor) -> Tensor:
        """``Q (A, B)`` of the joint observation ``(B, A, obs_dim)`` and joint action ``(B, A, act_dim)``."""
        return self._q(obs, act[None])

    def forward_own(self, obs: Tensor, act: Tensor, own_act: Tensor) -> Tensor:
        """``Q_i(s, a_1, .., own_act_i, .., a_A)`` for every i: ``own_act (A, B, act_dim)`` -> ``(A, B)``."""
        acts = torch.where(self.own_slot, own_act[:, :, None, :], act[None])    # (A, B, A, act)
        return self._q(obs, acts)
