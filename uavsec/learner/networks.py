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

Training needs no autograd graph: a ``*_taped`` forward keeps the input of
every layer (:class:`Tape`) and the gradients are written out by hand
(:func:`stacked_mlp_backward`, :meth:`StackedNet.folded_first_layer_backward`,
:meth:`StackedCritic.own_act_grad`), computing only what MADDPG needs; tests
compare the resulting update with a per-agent autograd implementation. The
plain forwards are ordinary differentiable torch ops.

Parameters are created from an explicit ``torch.Generator`` on the CPU and then
moved, so the same seed gives the same initial weights on every device.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import torch
from torch import Tensor, nn


def _uniform(gen: torch.Generator, shape: tuple[int, ...], bound: float) -> nn.Parameter:
    return nn.Parameter((torch.rand(shape, generator=gen) * 2.0 - 1.0) * bound)


def stacked_mlp_taped(x: Tensor, weights: Sequence[Tensor], biases: Sequence[Tensor]) -> tuple[Tensor, list[Tensor]]:
    """``x (A, B, in) -> (A, B, out)`` (ReLU hidden layers, linear output, agent a using ``weights[l][a]``)
    and the input of every layer (what :func:`stacked_mlp_backward` needs).

    One ``baddbmm`` per layer (biases ``(A, 1, out)``), ReLU in place. These are
    plain differentiable ops, so autograd works through it; the learner runs it
    under ``no_grad`` and back-propagates by hand.
    """
    inputs = [x]
    last = len(weights) - 1
    for i, (w, b) in enumerate(zip(weights, biases)):
        x = torch.baddbmm(b, x, w)
        if i < last:
            x = x.relu_()
            inputs.append(x)
    return x, inputs


def stacked_mlp_backward(g: Tensor, inputs: Sequence[Tensor], weights: Sequence[Tensor], param_grads: bool,
                         input_weight: Tensor | None = None) -> tuple[list[Tensor], list[Tensor], Tensor | None]:
    """Hand-written backward of :func:`stacked_mlp_taped` for ``g = dL/d out (A, B, out)``.

    Layer l, ``y = x W_l + b_l``: ``dW_l = x^T g``, ``db_l = sum_b g``,
    ``dx = g W_l^T``, then the ReLU that produced ``x`` zeroes ``dx`` where
    ``x = 0`` (in place, on the fresh ``dx``). Returns ``([dW_l], [db_l], dx)``: the lists are empty
    unless ``param_grads``; ``dx = g_1 input_weight^T`` is the gradient w.r.t.
    the inputs that meet the first-layer rows ``input_weight (A, k, H)``
    (None if not given). Only what is asked for is computed: the critic loss
    needs weight gradients only (its input is data), the actor loss through the
    frozen critic only the gradient w.r.t. agent i's own action (3 rows).
    """
    n = len(weights)
    gw: list[Tensor] = []
    gb: list[Tensor] = []
    for i in range(n - 1, -1, -1):
        if param_grads:
            gw.append(torch.bmm(inputs[i].transpose(1, 2), g))
            gb.append(g.sum(1, keepdim=True))
        if i > 0:  # through layer i and the ReLU that produced its input, in place
            g = torch.bmm(g, weights[i].transpose(1, 2))
            g = torch.ops.aten.threshold_backward.grad_input(g, inputs[i], 0.0, grad_input=g)
    gx = torch.bmm(g, input_weight.transpose(1, 2)) if input_weight is not None else None
    return gw[::-1], gb[::-1], gx


class Tape(NamedTuple):
    """What a taped forward pass keeps for its hand-written backward."""

    params: list[Tensor]   # the parameters it was evaluated with, ``param_list()`` order
    weights: list[Tensor]  # the layer weights as evaluated: the first one folded
    inputs: list[Tensor]   # the input of every layer
    out: Tensor            # the network output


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

    def folded_first_layer_backward(self, ew: Tensor, eb: Tensor, w1: Tensor, g_w: Tensor,
                                    g_b: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Gradients ``(d ew, d eb, d w1, d b1)`` from those of :meth:`folded_first_layer`'s ``(W_eff, b_eff)``.

        With ``G_s = dL/d W_eff`` at scalar s of a block (shared by the columns c
        of s) and ``g_b = dL/d b_eff``: ``d w1_c = ew_c G_s + eb_c g_b`` (raw and
        action rows: the ``W_eff`` gradient as is), ``d ew_c = sum <w1_c, G_s>``
        and ``d eb_c = sum <w1_c, g_b>`` (summed over the blocks), ``d b1 = g_b``.
        """
        A, k, R, E, H = self.num_agents, self.blocks, self.num_raw, self.expanded_dim, w1.shape[-1]
        exp_rows = w1[:, : k * E].reshape(A, k, E, H)[:, :, R:]                       # (A, k, n_sum, H)
        g_obs = g_w[:, : k * self.obs_dim].reshape(A, k, self.obs_dim, H)
        g_cols = torch.matmul(self.group.t(), g_obs[:, :, R:])                     # G_s of every column c
        g_ew = (g_cols * exp_rows).sum((1, 3))
        g_eb = (exp_rows.sum(1) * g_b).sum(2)
        g_exp = torch.addcmul(eb[:, None, :, None] * g_b[:, None], g_cols, ew[:, None, :, None])
        g_w1 = torch.cat((g_obs[:, :, :R], g_exp), dim=2).reshape(A, k * E, H)
        return g_ew, g_eb, torch.cat((g_w1, g_w[:, k * self.obs_dim:]), dim=1), g_b

    def _forward_taped(self, x: Tensor, params: Sequence[Tensor] | None) -> Tape:
        """Raw input ``x (A or 1, B, in)``: the MLP output ``(A, B, out_dim)`` and the tape of the pass."""
        ew, eb, ws, bs = self._split(params)
        w1, b1 = self.folded_first_layer(ew, eb, ws[0], bs[0])
        weights = [w1, *ws[1:]]
        out, inputs = stacked_mlp_taped(x.expand(self.num_agents, *x.shape[1:]), weights, [b1, *bs[1:]])
        return Tape([ew, eb, *ws, *bs], weights, inputs, out)

    def _param_grads(self, tape: Tape, g: Tensor) -> list[Tensor]:
        """``g = dL/d(MLP output) (A, B, out_dim)`` -> ``dL/d p`` for ``tape.params``, in order."""
        ew, eb, ws, _ = self._split(tape.params)
        gw, gb, _ = stacked_mlp_backward(g, tape.inputs, tape.weights, param_grads=True)
        g_ew, g_eb, g_w1, g_b1 = self.folded_first_layer_backward(ew, eb, ws[0], gw[0], gb[0])
        return [g_ew, g_eb, g_w1, *gw[1:], g_b1, *gb[1:]]

    def run(self, x: Tensor, params: Sequence[Tensor] | None = None) -> Tensor:
        """Raw input ``x (A or 1, B, blocks*obs_dim + extra) -> (A, B, out_dim)``."""
        return self._forward_taped(x, params).out


class StackedActor(StackedNet):
    """Actors of all agents: ``obs (A, B, obs_dim) -> lambda (A, B, act_dim)`` in [-1, 1] (eqn:4.26)."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, num_scalars: int,
                 expand_dims: Sequence[int], hidden: Sequence[int], gen: torch.Generator) -> None:
        super().__init__(num_agents, obs_dim, num_scalars, expand_dims, 1, 0, hidden, act_dim, gen)
        self.act_dim = act_dim

    def forward(self, obs: Tensor, params: Sequence[Tensor] | None = None) -> Tensor:
        return torch.tanh(self.run(obs, params))

    def forward_taped(self, obs: Tensor, params: Sequence[Tensor] | None = None) -> Tape:
        """:meth:`forward` keeping what :meth:`param_grads` needs; ``tape.out`` is lambda ``(A, B, act_dim)``."""
        tape = self._forward_taped(obs, params)
        return tape._replace(out=tape.out.tanh_())

    def param_grads(self, tape: Tape, g: Tensor) -> list[Tensor]:
        """``g = dL/d lambda (A, B, act_dim)`` -> ``dL/d p`` for every parameter (``param_list()`` order).

        Through the tanh: ``dL/d pre = g (1 - lambda^2)``.
        """
        return self._param_grads(tape, torch.ops.aten.tanh_backward(g, tape.out))


class StackedCritic(StackedNet):
    """Centralised critics ``Q_i(o_1..o_A, a_1..a_A)`` of every agent i at once."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int, num_scalars: int,
                 expand_dims: Sequence[int], hidden: Sequence[int], gen: torch.Generator) -> None:
        super().__init__(num_agents, obs_dim, num_scalars, expand_dims, num_agents, num_agents * act_dim,
                         hidden, 1, gen)
        self.act_dim = act_dim
        A = num_agents
        # columns of the joint input (and rows of critic i's first layer) holding agent i's own action
        own = A * obs_dim + torch.arange(A)[:, None] * act_dim + torch.arange(act_dim)[None, :]
        self.register_buffer("own_rows", own, persistent=False)                     # (A, act)
        self.register_buffer("agent_idx", torch.arange(A)[:, None], persistent=False)  # (A, 1): gathers W_own_i

    def joint_input(self, obs: Tensor, act: Tensor) -> Tensor:
        """``obs (B, A, obs_dim)``, ``act (B, A, act_dim)`` -> ``(B, A*obs_dim + A*act_dim)``."""
        B = obs.shape[0]
        return torch.cat((obs.reshape(B, -1), act.reshape(B, -1)), dim=1)

    def forward(self, obs: Tensor, act: Tensor, params: Sequence[Tensor] | None = None) -> Tensor:
        """``Q (A, B)`` of the joint observation ``(B, A, obs_dim)`` and joint action ``(B, A, act_dim)``."""
        return self.run(self.joint_input(obs, act)[None], params).squeeze(-1)

    def forward_taped(self, obs: Tensor, act: Tensor, params: Sequence[Tensor] | None = None) -> Tape:
        """:meth:`forward` keeping what :meth:`param_grads` needs; ``tape.out`` is ``Q (A, B)``."""
        tape = self._forward_taped(self.joint_input(obs, act)[None], params)
        return tape._replace(out=tape.out.squeeze(-1))

    def param_grads(self, tape: Tape, g: Tensor) -> list[Tensor]:
        """``g = dL/dQ (A, B)`` -> ``dL/d p`` for every parameter (``param_list()`` order)."""
        return self._param_grads(tape, g.unsqueeze(-1))

    def own_joint_input(self, obs: Tensor, act: Tensor, own_act: Tensor) -> Tensor:
        """Critic i's input with agent i's action slot replaced by ``own_act[i]``: ``(A, B, in)``."""
        x = self.joint_input(obs, act)[None].repeat(self.num_agents, 1, 1)
        return x.scatter_(2, self.own_rows[:, None, :].expand_as(own_act), own_act)

    def forward_own(self, obs: Tensor, act: Tensor, own_act: Tensor,
                    params: Sequence[Tensor] | None = None) -> Tensor:
        """``Q_i(s, a_1, .., own_act_i, .., a_A)`` for every i: ``own_act (A, B, act_dim)`` -> ``(A, B)``."""
        return self.run(self.own_joint_input(obs, act, own_act), params).squeeze(-1)

    def forward_own_taped(self, obs: Tensor, act: Tensor, own_act: Tensor,
                          params: Sequence[Tensor] | None = None) -> Tape:
        """:meth:`forward_own` keeping what :meth:`own_act_grad` needs; ``tape.out`` is ``(A, B)``."""
        tape = self._forward_taped(self.own_joint_input(obs, act, own_act), params)
        return tape._replace(out=tape.out.squeeze(-1))

    def own_act_grad(self, tape: Tape, g: Tensor) -> Tensor:
        """``g = dL/dQ_i (A, B)`` -> ``dL/d own_act (A, B, act_dim)``, the critic held fixed.

        Only the first-layer rows that read agent i's own action are needed:
        ``dL/d own_act_i = g_1 W_own_i^T`` (the MADDPG actor loss); no parameter
        gradient is computed.
        """
        w1 = tape.weights[0]
        w_own = w1[self.agent_idx, self.own_rows]                                  # (A, act, H)
        return stacked_mlp_backward(g.unsqueeze(-1), tape.inputs, tape.weights, param_grads=False,
                                    input_weight=w_own)[2]
