"""Every parameter of a stacked network as a view of one ``(A, P)`` tensor, its gradient of another.

The stacked networks (:mod:`uavsec.learner.networks`) give every parameter a
leading agent dimension. Laid side by side, agent ``a``'s whole network is row
``a`` of one ``(A, P)`` tensor, so what the update does to all parameters at once
is one operation on that tensor instead of one per parameter:

* per-agent gradient clipping: one row norm and one scale (:meth:`FlatParameters.clip_per_agent_`);
* Adam: one fused kernel over one tensor (Adam is element-wise, so this is
  exactly one Adam per parameter, and one per agent);
* the targets' soft update: one ``lerp_`` per network (:meth:`FlatParameters.lerp_`).

The parameters stay ordinary leaf ``nn.Parameter`` s of their modules (same names,
shapes and ``state_dict``); only their storage is shared. Their ``.grad`` s are
views of :attr:`FlatParameters.grad`; the learner computes the gradients with
``torch.autograd.grad`` and writes them in with one ``cat``
(:meth:`FlatParameters.set_grad_`), which replaces zeroing the gradient and one
in-place accumulation per parameter.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor, nn


class FlatParameters:
    """The parameters of ``module`` (each ``(A, ...)``) re-seated as views of one ``(A, P)`` tensor."""

    def __init__(self, module: nn.Module, num_agents: int, with_grad: bool = True) -> None:
        self.params = list(module.parameters())
        self.num_agents = num_agents
        sizes = [p[0].numel() for p in self.params]
        if any(p.shape[0] != num_agents for p in self.params):
            raise ValueError(f"every parameter needs a leading agent dimension of {num_agents}")
        self.data = torch.cat([p.detach().reshape(num_agents, -1) for p in self.params], dim=1)
        self.grad = torch.zeros_like(self.data) if with_grad else None
        if self.grad is not None:
            self.data.grad = self.grad          # what the optimizer steps on
        offset = 0
        for p, n in zip(self.params, sizes):
            p.data = self.data[:, offset: offset + n].view(p.shape)
            if self.grad is not None:
                p.grad = self.grad[:, offset: offset + n].view(p.shape)
            offset += n

    def set_grad_(self, grads: Sequence[Tensor]) -> None:
        """Write every parameter's gradient (``grads``, in the order of :attr:`params`) into :attr:`grad`."""
        torch.cat([g.reshape(self.num_agents, -1) for g in grads], dim=1, out=self.grad)

    def clip_per_agent_(self, max_norm: float) -> None:
        """Scale agent a's gradient (row a) to norm <= ``max_norm``, as ``clip_grad_norm_`` on its own network
        would (the same ``1e-6`` guard)."""
        norm = torch.linalg.vector_norm(self.grad, dim=1, keepdim=True)                  # (A, 1)
        self.grad.mul_((max_norm / (norm + 1e-6)).clamp_(max=1.0))

    @torch.no_grad()
    def lerp_(self, source: FlatParameters, weight: float) -> None:
        """``theta <- theta + weight (theta_source - theta)`` for every parameter at once."""
        self.data.lerp_(source.data, weight)

