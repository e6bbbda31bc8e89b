"""Stacked per-agent networks: A independent MLPs evaluated as one batched matmul per layer.

Every parameter carries a leading agent dimension (weights ``(A, in, out)``,
biases ``(A, 1, out)``), so a layer of all agents is one ``torch.baddbmm``
instead of a Python loop over agents (TorchRL ``MultiAgentMLP`` style).
Agent ``a``'s network is exactly ``x[a] @ W[a] + b[a]`` per layer, i.e. what a
separate ``nn.Linear`` per agent computes; ``tests/test_learner.py`` checks it
against the per-agent modules of :mod:`uavsec.learner.reference`.

Paper Section III "Network framework" / docs/model.md secs. 8 and 10:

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
import torch.nn.functional as F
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
        expanded = torch.addcmul(b, obs.index_select(-1, self.source_column), w)   # index_select: 3x obs[..., idx]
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
        return self.forward_from(torch.baddbmm(self.biases[0], x, self.weights[0]))

    def forward_from(self, h: Tensor) -> Tensor:
        """The layers after the first, given the first layer's pre-activation ``h (A, B, hidden[0])``.

        ReLU in place: the matmul's backward keeps its inputs, not its output, and
        ReLU's backward reads its own result, so no autograd graph needs ``h``.
        """
        for w, b in zip(self.weights[1:], self.biases[1:]):
            h = torch.baddbmm(b, torch.relu_(h), w)
        return h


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
    """Centralised critics ``Q_i(o_1..o_A, a_1..a_A)`` of every agent i at once.

    Critic i's first layer reads every o_j expanded by critic i's own expansion,
    then the joint action. The expansion is linear, so it is folded into that
    layer's weights (:meth:`folded_first_layer`): the layer then reads the raw
    joint observation, one input shared by every critic, with no expanded copy
    per critic and no input gradient (the observations are data). The function,
    its parameters and their gradients are those of "expand, then Linear".
    """

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, num_scalars: int,
                 expand_dims: Sequence[int], hidden: Sequence[int], gen: torch.Generator) -> None:
        super().__init__(num_agents, obs_dim, num_scalars, expand_dims, num_agents, num_agents * act_dim,
                         hidden, 1, gen)
        self.act_dim = act_dim
        groups = torch.repeat_interleave(torch.arange(num_scalars), torch.tensor(list(expand_dims)))
        self.register_buffer("scalar_of_column", F.one_hot(groups, num_scalars).to(torch.float32),
                             persistent=False)    # (sum N, S): which scalar feeds each expanded column
        own_rows = (num_agents * obs_dim + torch.arange(num_agents)[:, None] * act_dim
                    + torch.arange(act_dim))                                                  # (A, act)
        self.register_buffer("own_action_rows", own_rows, persistent=False)   # a_i's rows in critic i's layer
        others = torch.ones(num_agents, num_agents * (obs_dim + act_dim), 1)
        self.register_buffer("others_rows", others.scatter_(1, own_rows[:, :, None], 0.0),
                             persistent=False)                                 # (A, K, 1): 0 at a_i's rows

    def folded_first_layer(self) -> tuple[Tensor, Tensor]:
        """``(W (A, A*obs_dim + A*act_dim, H), b (A, 1, H))``: the first layer on the raw joint input.

        Block j of critic i's input is ``[raw_j, x_j,s(c) w_ic + b_ic for every expanded column c]``
        (:class:`DimensionExpansion`), so ``block_j @ W_ij = raw_j @ W_ij,raw + sum_s x_j,s M_ij,s + sum_c
        b_ic W_ij,c`` with ``M_ij,s = sum_(c of s) w_ic W_ij,c``: the raw rows stay, the expanded rows
        become one row per scalar, and their bias part joins the layer's bias.
        """
        A, H, n_raw, e = self.num_agents, self.mlp.weights[0].shape[-1], self.expand.num_raw, self.expand.out_dim
        w, b = self.mlp.weights[0], self.mlp.biases[0]
        # split, not two slices: a split's backward is one cat, a slice's a zero-filled copy of all of w
        obs_rows, act_rows = w.split((A * e, w.shape[1] - A * e), dim=1)
        raw, expanded = obs_rows.view(A, A, e, H).split((n_raw, e - n_raw), dim=2)              # (A, j, ., H)
        per_scalar = self.scalar_of_column.t() * self.expand.weight[:, None, :]                 # (A, S, sum N)
        folded = torch.cat((raw, per_scalar[:, None] @ expanded), dim=2)                        # (A, j, obs_dim, H)
        bias = b + (self.expand.bias[:, None, None, :] @ expanded).sum(1)                        # (A, 1, H)
        return torch.cat((folded.view(A, A * self.obs_dim, H), act_rows), dim=1), bias

    def joint_input(self, obs: Tensor, act: Tensor) -> Tensor:
        """``[o_1, .., o_A, a_1, .., a_A]`` per row, one view for every critic: ``(B, A, obs_dim), (B, A, act_dim)
        -> (A, B, K)``."""
        x = torch.cat((obs.flatten(1), act.flatten(1)), dim=-1)
        return x.expand(self.num_agents, -1, -1)

    def forward(self, obs: Tensor, act: Tensor) -> Tensor:
        """``Q (A, B)`` of the joint observation ``(B, A, obs_dim)`` and joint action ``(B, A, act_dim)``."""
        w, b = self.folded_first_layer()
        return self.mlp.forward_from(torch.baddbmm(b, self.joint_input(obs, act), w)).squeeze(-1)

    def forward_own(self, obs: Tensor, act: Tensor, own_act: Tensor) -> Tensor:
        """``Q_i(s, a_1, .., own_act_i, .., a_A)`` for every i: ``own_act (A, B, act_dim)`` -> ``(A, B)``.

        The gradient reaches ``own_act`` only (the actor step): the first layer's part from the
        observations and the other agents' actions is computed without a graph, and agent i's own
        action enters through its act_dim rows of critic i's first layer.
        """
        w, b = self.folded_first_layer()
        with torch.no_grad():   # the buffer's joint input, shared by every critic; a_i's rows of W_i set to 0
            base = torch.baddbmm(b, self.joint_input(obs, act), w * self.others_rows)
        w_own = torch.take_along_dim(w, self.own_action_rows[:, :, None], dim=1)                # (A, act, H)
        return self.mlp.forward_from(torch.baddbmm(base, own_act, w_own)).squeeze(-1)
