"""SCTPD learner: MADDPG (paper Section III, Algorithm 1; model.md sec. 10) with batched agents.

All actors are one :class:`StackedActor`, all critics one :class:`StackedCritic`
(and their target copies), so an update of every agent is a handful of batched
matmuls, two fused Adam steps and one in-place lerp; there is no Python loop
over agents and no host sync (``.item()``/``.cpu()``) in :meth:`MADDPG.update`.
The update builds no autograd graph: the loss gradients below are written out
by hand and back-propagated with the networks' taped passes (networks.py).

Per agent i (standard MADDPG, one shared minibatch for all agents, model.md sec. 10):

* critic: minimise  sum_b w_ib (Q_i(s, a) - y_i)^2 / sum_b w_ib  with
  y_i = r_i + gamma (1 - done_i) Q'_i(s', mu'_1(o'_1), ..., mu'_A(o'_A)),
  w_i = active_i (transitions where agent i was not flying do not count);
* actor (after the critic step, as in CleanRL's DDPG): minimise
  -sum_b w_ib Q_i(s, a_1, .., mu_i(o_i), .., a_A) / sum_b w_ib, the other
  agents' actions taken from the buffer. The critics are held fixed: only the
  gradient w.r.t. mu_i is propagated, so this loss cannot change (or even
  compute gradients for) the critics;
* targets: theta' <- (1 - tau) theta' + tau theta.

Threads: the caller sets ``torch.set_num_threads``; on the 2-core reference
machine see ``benchmarks/README.md`` for the measured best setting.
"""
from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ..atomic import atomic_path
from ..config import TrainConfig
from ..errors import ConfigError, InputFileError
from .buffer import Batch, ReplayBuffer
from .networks import StackedActor, StackedCritic

POLICY_FORMAT = "uavsec-policy/1"


def _adam(params: list[Tensor], lr: float) -> torch.optim.Adam:
    """One Adam for all agents' stacked tensors.

    Adam is element-wise (per-element moments, a shared step count that every
    agent advances together), so one optimizer over the stacked parameters is
    exactly A per-agent Adams. ``fused`` runs it as one kernel; ``foreach`` is
    the fallback where fused is not supported for the device.
    """
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, ValueError, TypeError):
        return torch.optim.Adam(params, lr=lr, foreach=True)


def safe_torch_load(path: str | Path, what: str = "file") -> Any:
    """``torch.load(weights_only=True)``: tensors and plain data only, never code.

    Any failure (missing, corrupt, or a pickle that would import or call
    something) becomes one-line :class:`InputFileError` naming the file.
    """
    path = Path(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputFileError(f"{path}: {what} not found") from None
    except (IsADirectoryError, PermissionError) as exc:
        raise InputFileError(f"{path}: cannot read {what} ({exc.__class__.__name__})") from None
    except pickle.UnpicklingError:
        raise InputFileError(f"{path}: refused to load {what}: it contains objects other than tensors "
                             "and plain data (unsafe or not written by uavsec)") from None
    except Exception as exc:  # corrupt zip, truncated file, ...
        raise InputFileError(f"{path}: unreadable {what} ({exc.__class__.__name__})") from None


class Policy:
    """Deterministic actors of all agents (what evaluation needs)."""

    def __init__(self, actor: StackedActor, device: torch.device) -> None:
        self.actor, self.device = actor, device

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """``obs (A, obs_dim) -> lambda (A, act_dim)`` in [-1, 1], no exploration noise."""
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        return self.actor(x[:, None, :])[:, 0].cpu().numpy().astype(np.float64)


class MADDPG:
    """Batched MADDPG over ``num_agents`` agents (D1..DM, J)."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int = 3, num_scalars: int = 3,
                 train: TrainConfig | None = None, seed: int = 0, device: str | torch.device | None = None) -> None:
        t = train if train is not None else TrainConfig()
        self.cfg = t
        self.num_agents, self.obs_dim, self.act_dim, self.num_scalars = num_agents, obs_dim, act_dim, num_scalars
        self.device = torch.device(device if device is not None else t.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ConfigError(f"train.device: {self.device} requested, but this torch build sees no CUDA device")
        self.hidden, self.expand_dims = list(t.hidden), list(t.expand_dims)
        gen = torch.Generator().manual_seed(seed)  # CPU init: same weights on every device
        arch = (num_agents, obs_dim, act_dim, num_scalars, self.expand_dims, self.hidden, gen)
        self.actor = StackedActor(*arch)
        self.critic = StackedCritic(*arch)
        self.target_actor = StackedActor(*arch)
        self.target_critic = StackedCritic(*arch)
        self.target_actor.load_state_dict(self.actor.state_dict())
        self.target_critic.load_state_dict(self.critic.state_dict())
        for m in (self.actor, self.critic, self.target_actor, self.target_critic):
            m.to(self.device)
        for m in (self.target_actor, self.target_critic):
            m.requires_grad_(False)
        self.actor_params = self.actor.param_list()
        self.critic_params = self.critic.param_list()
        self._online = self.actor_params + self.critic_params
        self._target_actor_params = self.target_actor.param_list()
        self._target_critic_params = self.target_critic.param_list()
        self._target = self._target_actor_params + self._target_critic_params
        self.actor_opt = _adam(self.actor_params, t.lr_actor)
        self.critic_opt = _adam(self.critic_params, t.lr_critic)
        self.noise_gen = torch.Generator(device=self.device)
        self.noise_gen.manual_seed(seed + 1)
        # on-device loss sums per agent: row 0 actor, row 1 critic; popped once per episode
        self._loss_sum = torch.zeros(2, num_agents, device=self.device)
        self._loss_count = 0

    # ------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """``obs (A, obs_dim) -> lambda (A, act_dim)`` in [-1, 1]; Gaussian noise sigma when exploring."""
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        lam = self.actor(x[:, None, :], self.actor_params)[:, 0]
        if explore and self.cfg.noise_sigma > 0:
            noise = torch.randn(lam.shape, generator=self.noise_gen, device=self.device)
            lam = (lam + self.cfg.noise_sigma * noise).clamp_(-1.0, 1.0)
        return lam.cpu().numpy().astype(np.float64)

    # ------------------------------------------------------------ learning

    @torch.no_grad()
    def update(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """One MADDPG update of every agent on one shared minibatch; returns (actor, critic) losses (A,)."""
        critic_loss = self.critic_step(batch)
        actor_loss = self.actor_step(batch)
        self.soft_update()
        self._loss_sum[0] += actor_loss
        self._loss_sum[1] += critic_loss
        self._loss_count += 1
        return actor_loss, critic_loss

    def _weights(self, batch: Batch) -> Tensor:
        """Loss weights ``w_ib / sum_b w_ib`` (A, B): active transitions only, no host sync."""
        w = batch.active.t()                                                  # (A, B)
        return w / w.sum(1, keepdim=True).clamp_min(1.0)

    @staticmethod
    def _step(opt: torch.optim.Adam, params: list[Tensor], grads: list[Tensor]) -> None:
        """Adam step with hand-computed gradients (they replace ``.grad``; nothing accumulates)."""
        for p, g in zip(params, grads):
            p.grad = g
        opt.step()

    @torch.no_grad()
    def critic_step(self, batch: Batch) -> Tensor:
        """Adam step of every critic on its TD error (alg:algorithm1); returns the per-agent critic loss (A,).

        Gradient by hand: ``dL_i/dQ_i = 2 w_i (Q_i - y_i) / sum_b w_ib``, then
        back through the critic MLP (:meth:`StackedCritic.param_grads`).
        """
        wn = self._weights(batch)
        next_act = self.target_actor(batch.next_obs.transpose(0, 1), self._target_actor_params)   # (A, B, act)
        q_next = self.target_critic(batch.next_obs, next_act.transpose(0, 1), self._target_critic_params)
        y = batch.rew.t() + self.cfg.gamma * (1.0 - batch.done.t()) * q_next
        tape = self.critic.forward_taped(batch.obs, batch.act, self.critic_params)
        diff = tape.out - y                                                   # (A, B)
        loss = (diff.square() * wn).sum(1)
        self._step(self.critic_opt, self.critic_params, self.critic.param_grads(tape, (2.0 * wn) * diff))
        return loss

    @torch.no_grad()
    def actor_step(self, batch: Batch) -> Tensor:
        """Adam step of every actor through its (fixed) critic (alg:algorithm1); returns the per-agent actor loss (A,).

        Gradient by hand: ``dL_i/dQ_i = -w_i / sum_b w_ib``, back through critic
        i to agent i's own action only (:meth:`StackedCritic.own_act_grad`; no
        critic gradient is computed or touched), then through actor i.
        """
        wn = self._weights(batch)
        actor = self.actor.forward_taped(batch.obs.transpose(0, 1), self.actor_params)    # lambda (A, B, act)
        critic = self.critic.forward_own_taped(batch.obs, batch.act, actor.out, self.critic_params)
        loss = -(critic.out * wn).sum(1)
        g_mu = self.critic.own_act_grad(critic, -wn)                          # slot i of critic i = mu_i
        self._step(self.actor_opt, self.actor_params, self.actor.param_grads(actor, g_mu))
        return loss

    @torch.no_grad()
    def soft_update(self) -> None:
        """theta' <- theta' + tau (theta - theta') (alg:algorithm1), all target tensors in one foreach call."""
        torch._foreach_lerp_(self._target, self._online, self.cfg.tau)

    def step_update(self, buffer: ReplayBuffer) -> bool:
        """Algorithm 1's inner loop (alg:algorithm1): once the buffer holds a batch, ``updates_per_step`` updates."""
        if len(buffer) < self.cfg.batch_size:
            return False
        for _ in range(self.cfg.updates_per_step):
            self.update(buffer.sample(self.cfg.batch_size))
        return True

    def pop_losses(self) -> dict[str, np.ndarray]:
        """Mean per-agent actor and critic loss since the last pop (NaN if no update); one sync."""
        sums = self._loss_sum.cpu().numpy().astype(np.float64)
        mean = sums / self._loss_count if self._loss_count else np.full_like(sums, np.nan)
        self._loss_sum.zero_()
        self._loss_count = 0
        return {"actor_loss": mean[0], "critic_loss": mean[1]}

    # ------------------------------------------------------------ state

    def _meta(self) -> dict:
        return {"num_agents": self.num_agents, "obs_dim": self.obs_dim, "act_dim": self.act_dim,
                "num_scalars": self.num_scalars, "hidden": list(self.hidden),
                "expand_dims": list(self.expand_dims)}

    def state_dict(self) -> dict:
        """Networks, targets, optimizers, noise generator and loss accumulators (weights_only-safe)."""
        return {
            "meta": self._meta(),
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "target_actor": self.target_actor.state_dict(), "target_critic": self.target_critic.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "noise_gen": self.noise_gen.get_state(),
            "loss_sum": self._loss_sum.clone(), "loss_count": self._loss_count,
        }

    def _check_meta(self, meta: Any, where: str) -> None:
        if meta != self._meta():
            raise InputFileError(f"{where}: network shape {meta} does not match this run's {self._meta()}")

    def load_state_dict(self, state: dict, where: str = "learner state") -> None:
        try:
            self._check_meta(state.get("meta"), where)
            self.actor.load_state_dict(state["actor"])
            self.critic.load_state_dict(state["critic"])
            self.target_actor.load_state_dict(state["target_actor"])
            self.target_critic.load_state_dict(state["target_critic"])
            self.actor_opt.load_state_dict(state["actor_opt"])
            self.critic_opt.load_state_dict(state["critic_opt"])
            self.noise_gen.set_state(state["noise_gen"].to(torch.uint8).cpu())
            self._loss_sum.copy_(state["loss_sum"])
            self._loss_count = int(state["loss_count"])
        except InputFileError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
            raise InputFileError(f"{where}: invalid learner state ({msg})") from None

    def policy_state(self) -> dict:
        """The actors only, with their shape metadata."""
        return {"format": POLICY_FORMAT, "meta": self._meta(), "actor": self.actor.state_dict()}

    def load_policy_state(self, state: dict, where: str = "policy") -> None:
        _load_actor(self.actor, state, self._meta(), where)

    def policy(self) -> Policy:
        return Policy(self.actor, self.device)

    def export_policy(self, path: str | Path) -> None:
        """Write :meth:`policy_state` atomically to ``path``."""
        state = {k: v for k, v in self.policy_state().items()}
        state["actor"] = {k: v.cpu() for k, v in state["actor"].items()}
        with atomic_path(path) as tmp:
            torch.save(state, tmp)


def _load_actor(actor: StackedActor, state: Any, meta: dict | None, where: str) -> None:
    if not isinstance(state, dict) or state.get("format") != POLICY_FORMAT:
        raise InputFileError(f"{where}: not a uavsec policy (expected format {POLICY_FORMAT!r})")
    if meta is not None and state.get("meta") != meta:
        raise InputFileError(f"{where}: network shape {state.get('meta')} does not match {meta}")
    try:
        actor.load_state_dict(state["actor"])
    except (KeyError, TypeError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
        raise InputFileError(f"{where}: invalid actor weights ({msg})") from None


def load_policy(path: str | Path, device: str | torch.device = "cpu") -> Policy:
    """Load a policy written by :meth:`MADDPG.export_policy` (``weights_only``: never runs code)."""
    state = safe_torch_load(path, "policy file")
    meta = state.get("meta") if isinstance(state, dict) else None
    if not isinstance(meta, dict):
        raise InputFileError(f"{path}: not a uavsec policy (no network metadata)")
    try:
        actor = StackedActor(int(meta["num_agents"]), int(meta["obs_dim"]), int(meta["act_dim"]),
                             int(meta["num_scalars"]), [int(x) for x in meta["expand_dims"]],
                             [int(x) for x in meta["hidden"]], torch.Generator().manual_seed(0))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFileError(f"{path}: invalid policy metadata ({exc.__class__.__name__})") from None
    _load_actor(actor, state, None, str(path))
    dev = torch.device(device)
    return Policy(actor.to(dev).eval(), dev)
