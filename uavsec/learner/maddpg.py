"""SCTPD learner: MADDPG (paper Section III, Algorithm 1; docs/model.md sec. 10) with batched agents.

All actors are one :class:`StackedActor`, all critics one :class:`StackedCritic`
(and their target copies), so an update of every agent is a handful of batched
matmuls, two fused Adam steps and one in-place lerp; there is no Python loop
over agents and no host sync (``.item()``/``.cpu()``) in :meth:`MADDPG.update`.
Gradients come from plain autograd; :mod:`uavsec.learner.reference` is the
same update written per agent, the tests' oracle and the benchmark's baseline.

Per agent i (standard MADDPG, one shared minibatch for all agents, docs/model.md sec. 10):

* critic: minimise  sum_b w_ib (Q_i(s, a) - y_i)^2 / sum_b w_ib  with
  y_i = r_i + gamma (1 - done_i) Q'_i(s', mu'_1(o'_1), ..., mu'_A(o'_A)),
  w_i = active_i (transitions where agent i was not flying do not count);
* actor (after the critic step, as in CleanRL's DDPG): minimise
  -sum_b w_ib Q_i(s, a_1, .., mu_i(o_i), .., a_A) / sum_b w_ib, the other
  agents' actions taken from the buffer, plus ``actor_preact_penalty`` times
  the weighted mean square of mu_i's pre-tanh output (openai/maddpg's 1e-3
  term: it keeps the tanh out of saturation, where its gradient is exactly 0).
  Only the actors' gradients are computed (``torch.autograd.grad``);
* every agent's gradient is clipped to norm ``grad_clip`` on its own (critics
  and actors), then one Adam step per role;
* targets: theta' <- (1 - tau) theta' + tau theta.

Precision (``train.precision``): ``bf16`` runs the networks' matrix products
under bfloat16 autocast; master weights, losses, TD targets, Adam state and the
replay buffer stay float32. ``auto`` resolves to bf16 on CUDA or a CPU with
AMX tiles, fp32 elsewhere (:func:`resolve_precision`).

Threads: the caller sets ``torch.set_num_threads``; on the 2-core reference
machine see ``benchmarks/README.md`` for the measured best setting.
"""
from __future__ import annotations

import copy
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ..atomic import atomic_path
from ..config import TrainConfig
from ..env.core import ACT_DIM, NUM_SCALARS
from ..errors import ConfigError, InputFileError
from .buffer import Batch, ReplayBuffer
from .flat import FlatParameters
from .networks import StackedActor, StackedCritic

POLICY_FORMAT = "uavsec-policy/2"  # 2: autograd networks (expansion as a module)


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


def check_device(device: str | torch.device) -> None:
    """Refuse (ConfigError) a CUDA device this torch build cannot see."""
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"train.device: {device} requested, but this torch build sees no CUDA device")


class MADDPG:
    """Batched MADDPG over ``num_agents`` agents (D1..DM, J)."""

    def __init__(self, num_agents: int, obs_dim: int, act_dim: int = ACT_DIM, num_scalars: int = NUM_SCALARS,
                 train: TrainConfig | None = None, seed: int = 0, device: str | torch.device | None = None) -> None:
        t = train if train is not None else TrainConfig()
        self.cfg = t
        self.num_agents, self.obs_dim, self.act_dim, self.num_scalars = num_agents, obs_dim, act_dim, num_scalars
        self.device = torch.device(device if device is not None else t.device)
        self.precision = resolve_precision(t.precision, self.device)[0]   # train() has resolved it already
        check_device(self.device)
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
        self._bind_parameters()
        self.bootstrap_discount = t.gamma ** t.n_step     # the buffer's transitions span n_step slots
        # train.compile: the two loss computations (forward and backward) through torch.compile (inductor);
        # the optimizer steps stay eager. Compiled on the first update (about 25 s on the 2-core reference CPU)
        self._losses = (self.critic_loss, self.actor_loss)
        if t.compile:
            self._losses = (torch.compile(self.critic_loss, dynamic=False), torch.compile(self.actor_loss, dynamic=False))
        self.noise_sigma = t.noise_sigma                   # the train stage may schedule it per episode
        self.demo_transitions = 0                          # demonstrations stored before the warm-up
        self.noise_gen = torch.Generator(device=self.device)
        self.noise_gen.manual_seed(seed + 1)
        # on-device loss sums per agent: row 0 actor, row 1 critic; popped once per episode
        self._loss_sum = torch.zeros(2, num_agents, device=self.device)
        self._loss_count = 0

    def _bind_parameters(self) -> None:
        """Each network's parameters as one (A, P) tensor (one Adam kernel, one clip, one lerp per network),
        and the two optimizers over them."""
        A, t = self.num_agents, self.cfg
        self.actor_flat = FlatParameters(self.actor, A)
        self.critic_flat = FlatParameters(self.critic, A)
        self.target_flats = (FlatParameters(self.target_actor, A, with_grad=False),
                             FlatParameters(self.target_critic, A, with_grad=False))
        self.actor_params, self.critic_params = self.actor_flat.params, self.critic_flat.params
        self._online = self.actor_params + self.critic_params
        self._target = [p for f in self.target_flats for p in f.params]
        self.actor_opt = _adam([self.actor_flat.data], t.lr_actor)
        self.critic_opt = _adam([self.critic_flat.data], t.lr_critic)

    def __deepcopy__(self, memo: dict) -> MADDPG:
        """An independent learner in the same state. (A field-by-field copy would not do: ``nn.Parameter``'s
        deepcopy clones each parameter on its own, so the copy's networks would no longer be views of the
        flat tensors its optimizers step on. The state is copied because ``Optimizer.load_state_dict`` keeps
        the tensors it is given: the two learners would share their Adam moments.)"""
        clone = MADDPG(self.num_agents, self.obs_dim, self.act_dim, self.num_scalars, self.cfg, device=self.device)
        clone.to(self.actor_flat.data.dtype)
        clone.load_state_dict(copy.deepcopy(self.state_dict(), memo))
        clone.noise_sigma = self.noise_sigma
        return clone

    def to(self, dtype: torch.dtype) -> MADDPG:
        """Every network in ``dtype`` (e.g. float64 for the tests' exact comparisons), before any update."""
        if self.actor_opt.state or self.critic_opt.state:
            raise RuntimeError("MADDPG.to: only before the first update (the optimizers hold state)")
        for net in (self.actor, self.critic, self.target_actor, self.target_critic):
            net.to(dtype)
        self._bind_parameters()
        return self

    # ------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool = True, uniform: bool = False) -> np.ndarray:
        """``obs (A, obs_dim) -> lambda (A, act_dim)`` in [-1, 1].

        Exploring adds Gaussian noise sigma; ``uniform`` (the warm-up before
        learning starts) replaces the actor by uniform random actions.
        """
        return self.act_and_actor(obs, explore, uniform)[0]

    @torch.no_grad()
    def act_and_actor(self, obs: np.ndarray, explore: bool = True,
                      uniform: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`act` and the actor's own noiseless output (what the saturation diagnostic counts)."""
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        clean = self.actor(x[:, None, :])[:, 0]
        lam = clean
        if uniform:
            lam = torch.rand(clean.shape, generator=self.noise_gen, device=self.device) * 2.0 - 1.0
        elif explore and self.noise_sigma > 0:
            noise = torch.randn(clean.shape, generator=self.noise_gen, device=self.device)
            lam = (clean + self.noise_sigma * noise).clamp_(-1.0, 1.0)
        return lam.cpu().numpy().astype(np.float64), clean.cpu().numpy().astype(np.float64)

    # ------------------------------------------------------------ learning

    def update(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """One MADDPG update of every agent on one shared minibatch (alg:algorithm1).

        Algorithm 1's order: critics on their TD targets, actors through the
        updated critics, soft update of the targets. Returns the per-agent
        (actor, critic) losses ``(A,)``; the actor loss is the -Q term alone.
        """
        critic_loss = self.critic_step(batch)
        actor_loss = self.actor_step(batch)
        self.soft_update()
        self._loss_sum[0] += actor_loss
        self._loss_sum[1] += critic_loss
        self._loss_count += 1
        return actor_loss, critic_loss

    @torch.no_grad()
    def td_target(self, batch: Batch) -> Tensor:
        """``y_i = r_i + gamma (1 - done_i) Q'_i(s', mu'_1(o'_1), .., mu'_A(o'_A))`` (A, B);
        with ``train.n_step = n`` the buffer holds n-step transitions and gamma is gamma^n
        (:mod:`uavsec.learner.nstep`).

        Network outputs are cast back to the batch's dtype (float32 under bf16
        autocast), so targets and losses are never computed in bfloat16.
        """
        with self._autocast():
            next_act = self.target_actor(batch.next_obs.transpose(0, 1))      # (A, B, act)
            q_next = self.target_critic(batch.next_obs, next_act.transpose(0, 1)).to(batch.rew.dtype)
        return batch.rew.t() + self.bootstrap_discount * (1.0 - batch.done.t()) * q_next

    def td_errors(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """``((Q_i(s, a) - y_i)^2, y_i)``, both (A, B): what :meth:`critic_step` minimises, and its targets
        (also the critic-fit diagnostic's input, :mod:`uavsec.learner.diagnostics`)."""
        y = self.td_target(batch)
        with self._autocast():
            q = self.critic(batch.obs, batch.act).to(y.dtype)
        return (q - y).square(), y

    def critic_loss(self, batch: Batch) -> Tensor:
        """Every critic's weighted squared TD error (alg:algorithm1), ``(A,)``."""
        err2, _ = self.td_errors(batch)
        return (err2 * self._weights(batch)).sum(1)

    def actor_loss(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """Every actor's ``-Q`` loss through its critic ``(A,)``, and what is minimised: its sum plus the
        pre-tanh penalty (alg:algorithm1). Agent i's own action slot holds mu_i(o_i), the others come
        from the buffer."""
        w = self._weights(batch)
        with self._autocast():
            pre = self.actor.preactivation(batch.obs.transpose(0, 1)).to(w.dtype)  # (A, B, act)
            q = self.critic.forward_own(batch.obs, batch.act, torch.tanh(pre)).to(w.dtype)
        loss = -(q * w).sum(1)
        penalty = (pre.square().mean(-1) * w).sum(1)
        return loss, (loss + self.cfg.actor_preact_penalty * penalty).sum()

    def critic_step(self, batch: Batch) -> Tensor:
        """Adam step of every critic on its weighted TD error (alg:algorithm1); returns the loss (A,)."""
        loss = self._losses[0](batch)
        self._step(self.critic_opt, self.critic_flat, loss.sum())
        return loss.detach()

    def actor_step(self, batch: Batch) -> Tensor:
        """Adam step of every actor through its critic (alg:algorithm1); returns the -Q loss (A,).
        Only the actors receive gradients: the critics are not touched."""
        loss, minimised = self._losses[1](batch)
        self._step(self.actor_opt, self.actor_flat, minimised)
        return loss.detach()

    def _autocast(self) -> Any:
        """bfloat16 autocast of the matrix products when ``precision == "bf16"``, else nothing."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16")

    def _weights(self, batch: Batch) -> Tensor:
        """Loss weights ``w_ib / sum_b w_ib`` (A, B): active transitions only, no host sync."""
        w = batch.active.t()                                                  # (A, B)
        return w / w.sum(1, keepdim=True).clamp_min(1.0)

    def _step(self, opt: torch.optim.Adam, flat: FlatParameters, loss: Tensor) -> None:
        """Gradients of ``loss`` w.r.t. one network's parameters only, clipped per agent, then one Adam step.

        Agent i's parameters appear only in agent i's loss term, so the sum of
        the per-agent losses gives every agent its own gradient.
        """
        flat.set_grad_(torch.autograd.grad(loss, flat.params))
        if self.cfg.grad_clip > 0:
            flat.clip_per_agent_(self.cfg.grad_clip)
        opt.step()

    @torch.no_grad()
    def soft_update(self) -> None:
        """theta' <- theta' + tau (theta - theta') (alg:algorithm1): one lerp per network."""
        for target, online in zip(self.target_flats, (self.actor_flat, self.critic_flat)):
            target.lerp_(online, self.cfg.tau)

    def step_update(self, buffer: ReplayBuffer) -> bool:
        """Algorithm 1's inner loop (alg:algorithm1): once learning has started, ``updates_per_step`` updates."""
        if self.warming_up(buffer):
            return False
        for _ in range(self.cfg.updates_per_step):
            self.update(buffer.sample(self.cfg.batch_size))
        return True

    def warming_up(self, buffer: ReplayBuffer) -> bool:
        """Before learning starts: fewer than ``max(batch_size, learning_starts)`` transitions of its own stored
        (``learning_starts`` capped at the buffer's capacity, so a small buffer still starts learning)."""
        own = self.cfg.learning_starts + self.demo_transitions    # demonstrations do not shorten the warm-up
        return len(buffer) < max(self.cfg.batch_size, min(own, buffer.capacity))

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
            "demo_transitions": self.demo_transitions,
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
            self.demo_transitions = int(state.get("demo_transitions", 0))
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
        state["actor"] = {k: v.detach().cpu().clone() for k, v in state["actor"].items()}   # own storage each
        with atomic_path(path) as tmp:
            torch.save(state, tmp)


def resolve_precision(requested: str, device: str | torch.device = "cpu") -> tuple[str, str | None]:
    """``train.precision`` as run: ``(fp32 | bf16, a one-line note or None)``.

    ``auto`` is bf16 on CUDA and on CPUs with AMX tiles (where bfloat16 matrix
    products are several times faster), fp32 elsewhere; the note says why.
    """
    if requested in ("fp32", "bf16"):
        return requested, None
    if requested != "auto":
        raise ConfigError(f"train.precision: 'auto', 'fp32' or 'bf16', got {requested!r}")
    if torch.device(device).type == "cuda" or torch.cpu._is_amx_tile_supported():
        return "bf16", None
    return "fp32", "precision: auto -> fp32 (this CPU has no AMX tiles, so bfloat16 would not be faster here)"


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
