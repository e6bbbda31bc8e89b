"""Stacked per-agent networks: A independent MLPs evaluated as one batched matmul per layer.

Every parameter carries a leading agent dimension (weights ``(A, in, out)``,
biases ``(A, 1, out)``), so a layer of all agents is one ``torch.baddbmm``
instead of a Python loop over agents (TorchRL ``MultiAgentMLP`` style).
Agent ``a``'s network is exactly ``x[a] @ W[a] + b[a]`` per layer, i.e. what a
separate ``nn.Linear`` per agent computes (tests check this independently).

Paper Section III "Network framework" / model.md sec. 8 and 10:

* dimension expansion: the last ``num_scalars`` observation columns (distance
  to end, speed, energy) each pass through their own learned linear layer
  1 -> N_d, N_v, N_e before concatenation with the other inputs;
* actor of agent i: expanded o_i -> hidden ReLU layers -> ``act_dim``, tanh
  (the lambda of eqn:4.26);
* critic of agent i: every agent's observation expanded with agent i's own
  expansion layers, then the joint action -> hidden ReLU layers -> 1, linear.

Speed: the expansion layers and the first hidden layer are both affine, so
their composition is evaluated as one folded affine map of the *raw*
observation, ``x @ W_eff + b_eff``, with ``W_eff, b_eff`` computed from the
expansion and first-layer parameters at every call (a few tiny ops on the
parameters). The parameters, the function and its gradients are exactly those
of "expand, concatenate, first layer"; only the evaluation order differs. The
input is then plain data, so backward needs no input gradient of the first
layer, and no expanded copy of the observations is ever built.

Parameters are created from an explicit ``torch.Generator`` on the CPU and then
moved, so the same seed gives the same initial weights on every device.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor, nn


def _uniform(gen: torch.Generator, shape: tuple[int, ...], bound: float) -> nn.Parameter:
    return nn.Parameter((torch.rand(shape, generator=gen) * 2.0 - 1.0) * bound)


class _StackedMLP(torch.autograd.Function):
    """``x -> [baddbmm -> ReLU]* -> baddbmm`` for all agents as one autograd node, hand-written backward.

    One node instead of three per layer, ReLU applied and back-propagated in
    place (fewer full-size temporaries, which dominate on a CPU after the
    matmuls), and only the gradients autograd asks for (``needs_input_grad``):
    the critic loss needs weight gradients only (its input is data), the actor
    loss input gradients only (the critic's weights are frozen). A bias may be
    ``(A, 1, out)`` or a full ``(A, B, out)`` pre-activation offset.
    """

    @staticmethod
    def forward(ctx, x: Tensor, n: int, *params: Tensor) -> Tensor:  # type: ignore[override]
        ws, bs = params[:n], params[n:]
        inputs = [x]                         # the input of every layer
        for i, (w, b) in enumerate(zip(ws, bs)):
            x = torch.baddbmm(b, x, w)
            if i < n - 1:
                x = x.relu_()
                inputs.append(x)
        ctx.n = n
        ctx.full_bias = [b.shape[1] != 1 for b in bs]
        ctx.save_for_backward(*inputs, *ws)
        return x

    @staticmethod
    def backward(ctx, g: Tensor):  # type: ignore[override]
        n, need = ctx.n, ctx.needs_input_grad
        saved = ctx.saved_tensors
        inputs, ws = saved[:n], saved[n:]
        gw: list[Tensor | None] = [None] * n
        gb: list[Tensor | None] = [None] * n
        for i in range(n - 1, -1, -1):
            if need[2 + i]:
                gw[i] = torch.bmm(inputs[i].transpose(1, 2), g)
            if need[2 + n + i]:
                gb[i] = g if ctx.full_bias[i] else g.sum(1, keepdim=True)
            if i > 0:  # through layer i and the ReLU that produced its input, in place
                g = torch.bmm(g, ws[i].transpose(1, 2))
                g = torch.ops.aten.threshold_backward.grad_input(g, inputs[i], 0.0, grad_input=g)
            elif need[0]:
                g = torch.bmm(g, ws[0].transpose(1, 2))
        return (g if need[0] else None), None, *gw, *gb


def stacked_mlp(x: Tensor, weights: Sequence[Tensor], biases: Sequence[Tensor]) -> Tensor:
    """``x (A, B, in) -> (A, B, out)``: ReLU hidden layers, linear output, agent a using ``weights[l][a]``."""
    return _StackedMLP.apply(x, len(weights), *weights, *biases)


class StackedNet(nn.Module):
    """``A`` networks "expansion -> ReLU MLP -> linear output" with stacked parameters.

    The input of agent ``a``'s network is ``blocks`` raw observations (each
    ``obs_dim`` wide, its last ``num_scalars`` columns expanded by agent ``a``'s
    expansion layers) followed by ``extra`` plain inputs (the joint action).
    ``param_list()`` is the parameter order every ``params=`` argument uses:
    expansion weight ``(A, sum N)``, expansion bias ``(A, sum N)``, then the
    layer weights, then the layer biases.
    """

    def __init__(self, num_agents: int, obs_dim: int, num_scalars: int, expand_dims: Sequence[int],
                 blocks: int, extra: int, hidden: Sequence[int], out_dim: int, gen: torch.Generator) -> None:
        super().__init__()
        if len(expand_dims) != num_scalars:
            raise ValueError(f"expand_dims {list(expand_dims)} must have {num_scalars} entries")
        self.num_agents, self.obs_dim, self.num_scalars = num_agents, obs_dim, num_scalars
        self.blocks, self.extra = blocks, extra
        self.num_raw = obs_dim - num_scalars
        n_sum = int(sum(expand_dims))
        self.expanded_dim = self.num_raw + n_sum            # width of one expanded observation
        # nn.Linear(1, N) default init: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) with fan_in = 1
        self.exp_weight = _uniform(gen, (num_agents, n_sum), 1.0)
        self.exp_bias = _uniform(gen, (num_agents, n_sum), 1.0)
        group = torch.zeros(num_scalars, n_sum)               # group[s, c] = 1: column c expands scalar s
        group[torch.repeat_interleave(torch.arange(num_scalars), torch.tensor(list(expand_dims))),
              torch.arange(n_sum)] = 1.0
        self.register_buffer("group", group, persistent=False)
        sizes = [blocks * self.expanded_dim + extra, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear default (kaiming_uniform a=sqrt(5))
            self.weights.append(_uniform(gen, (num_agents, fan_in, fan_out), bound))
            self.biases.append(_uniform(gen, (num_agents, 1, fan_out), bound))

    def param_list(self) -> list[Tensor]:
        return [self.exp_weight, self.exp_bias, *self.weights, *self.biases]

    def _split(self, params: Sequence[Tensor] | None) -> tuple[Tensor, Tensor, list[Tensor], list[Tensor]]:
        p = self.param_list() if params is None else list(params)
        n = len(self.weights)
        return p[0], p[1], p[2: 2 + n], p[2 + n:]

    def folded_first_layer(self, ew: Tensor, eb: Tensor, w1: Tensor, b1: Tensor) -> tuple[Tensor, Tensor]:
        """``(W_eff (A, blocks*obs_dim + extra, H), b_eff (A, 1, H))`` of "expand, then layer 1".

        Expanded column c of scalar s is ``x_s ew_c + eb_c``; its first-layer row
        ``w1_c`` therefore contributes ``x_s (sum_c ew_c w1_c)`` and the constant
        ``sum_c eb_c w1_c`` (summed over every observation block).
        """
        A, k, R, H = self.num_agents, self.blocks, self.num_raw, w1.shape[-1]
        obs_rows = w1[:, : k * self.expanded_dim].reshape(A, k, self.expanded_dim, H)
        raw_rows, exp_rows = obs_rows[:, :, :R], obs_rows[:, :, R:]                 # (A, k, R | n_sum, H)
        scal_rows = torch.matmul(self.group, exp_rows * ew[:, None, :, None])       # (A, k, S, H)
        b_eff = b1 + (exp_rows * eb[:, None, :, None]).sum((1, 2))[:, None, :]
        w_eff = torch.cat((raw_rows, scal_rows), dim=2).reshape(A, k * self.obs_dim, H)
        return torch.cat((w_eff, w1[:, k * self.expanded_dim:]), dim=1), b_eff

    def run(self, x: Tensor, params: Sequence[Tensor] | None = None) -> Tensor:
        """Raw input ``x (A or 1, B, blocks*obs_dim + extra) -> (A, B, out_dim)``."""
        ew, eb, ws, bs = self._split(params)
        w1, b1 = self.folded_first_layer(ew, eb, ws[0], bs[0])
        return stacked_mlp(x.expand(self.num_agents, *x.shape[1:]), [w1, *ws[1:]], [b1, *bs[1:]])


class StackedActor(StackedNet):
    """Actors of all agents: ``obs (A, B, obs_dim) -> lambda (A, B, act_dim)`` in [-1, 1] (eqn:4.26)."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, num_scalars: int,
                 expand_dims: Sequence[int], hidden: Sequence[int], gen: torch.Generator) -> None:
        super().__init__(num_agents, obs_dim, num_scalars, expand_dims, 1, 0, hidden, act_dim, gen)
        self.act_dim = act_dim

    def forward(self, obs: Tensor, params: Sequence[Tensor] | None = None) -> Tensor:
        return torch.tanh(self.run(obs, params))


class StackedCritic(StackedNet):
    """Centralised critics ``Q_i(o_1..o_A, a_1..a_A)`` of every agent i at once."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, num_scalars: int,
                 expand_dims: Sequence[int], hidden: Sequence[int], gen: torch.Generator) -> None:
        super().__init__(num_agents, obs_dim, num_scalars, expand_dims, num_agents, num_agents * act_dim,
                         hidden, 1, gen)
        self.act_dim = act_dim
        A = num_agents
        # rows of critic i's first layer that read agent i's own action, and a mask hiding it
        own = A * obs_dim + torch.arange(A)[:, None] * act_dim + torch.arange(act_dim)[None, :]
        self.register_buffer("own_rows", own, persistent=False)                     # (A, act)
        keep = torch.ones(A, 1, A * obs_dim + A * act_dim)
        keep[torch.arange(A)[:, None], 0, own] = 0.0
        self.register_buffer("keep", keep, persistent=False)                        # (A, 1, in)

    def joint_input(self, obs: Tensor, act: Tensor) -> Tensor:
        """``obs (B, A, obs_dim)``, ``act (B, A, act_dim)`` -> ``(B, A*obs_dim + A*act_dim)``."""
        B = obs.shape[0]
        return torch.cat((obs.reshape(B, -1), act.reshape(B, -1)), dim=1)

    def forward(self, obs: Tensor, act: Tensor, params: Sequence[Tensor] | None = None) -> Tensor:
        """``Q (A, B)`` of the joint observation ``(B, A, obs_dim)`` and joint action ``(B, A, act_dim)``."""
        return self.run(self.joint_input(obs, act)[None], params).squeeze(-1)

    def forward_own(self, obs: Tensor, act: Tensor, own_act: Tensor,
                    params: Sequence[Tensor] | None = None) -> Tensor:
        """``Q_i(s, a_1, .., own_act_i, .., a_A)`` for every i: ``own_act (A, B, act_dim)`` -> ``(A, B)``.

        Only agent i's action slot of critic i changes, so the first layer is
        the pre-activation of the buffer's joint action with that slot masked out
        plus ``own_act_i @ W_own_i``: the gradient w.r.t. ``own_act`` is the only
        input gradient needed (the MADDPG actor loss).
        """
        ew, eb, ws, bs = self._split(params)
        w1, b1 = self.folded_first_layer(ew, eb, ws[0], bs[0])
        x = self.joint_input(obs, act)[None] * self.keep                          # (A, B, in)
        w_own = w1[torch.arange(self.num_agents, device=w1.device)[:, None], self.own_rows]  # (A, act, H)
        offset = torch.baddbmm(b1, x, w1)           # (A, B, H): first layer without the own action
        return stacked_mlp(own_act, [w_own, *ws[1:]], [offset, *bs[1:]]).squeeze(-1)
