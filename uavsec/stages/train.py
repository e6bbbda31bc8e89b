"""Training stage: MADDPG (SCTPD, Ben1, Ben2) on the environment, resumable bit-for-bit (Algorithm 1).

A run directory holds ``config.toml`` (resolved configuration), ``clusters.json``,
``metrics.csv`` (one row per episode, :func:`uavsec.stages.metrics.metric_columns`),
``checkpoint.pt`` (:mod:`uavsec.stages.checkpoint`) and, at the end, ``policy.pt``
(actors only, what evaluation loads). The folder is made or reopened by
:mod:`uavsec.stages.training_folder`; Ctrl-C and SIGTERM stop at an episode boundary
(:class:`uavsec.stages.interrupt.GracefulInterrupt`).

Checkpoints are taken at episode boundaries, so a resumed run replays exactly
the episodes after the last checkpoint and ends with the same metrics and
weights as an uninterrupted one (same seed, same machine, same thread count, same
``train.precision``; the resolved precision is what ``config.toml`` records).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm import tqdm
from tqdm.auto import tqdm as progress_tqdm

from ..config import Config, TrainConfig
from ..env.core import ACT_DIM, NUM_SCALARS, SecureUavEnv
from ..errors import TrainingDiverged
from ..learner import MADDPG, ReplayBuffer
from ..learner.memory import keep_freed_memory
from ..learner.nstep import NStepTransitions, Transition
from ..runfiles.folder import RunFiles
from ..runfiles.metrics_table import write_metrics
from .checkpoint import restore_checkpoint, save_checkpoint
from .demonstrations import store_demonstrations
from .interrupt import GracefulInterrupt
from .metrics import episode_metrics, metric_columns
from .training_folder import open_run, record_config, refuse_before_writing, training_lock

SATURATED = 0.999  # |lambda| above this counts as a saturated actor output (metrics.csv saturation_*)
# called after every slot with (episode, slot, stop_requested): a test holds a real run at a chosen point
SlotHook = Callable[[int, int, Callable[[], bool]], None]


def make_learner(cfg: Config, env: SecureUavEnv) -> tuple[MADDPG, ReplayBuffer]:
    """The MADDPG agents and replay buffer for this environment (and a malloc that reuses freed memory:
    :func:`uavsec.learner.memory.keep_freed_memory`)."""
    keep_freed_memory()
    t = cfg.train
    agent = MADDPG(env.num_agents, env.obs_dim, act_dim=ACT_DIM, num_scalars=NUM_SCALARS, train=t, seed=cfg.seed,
                   device=t.device)
    buffer = ReplayBuffer(t.buffer_size, env.num_agents, env.obs_dim, ACT_DIM, seed=cfg.seed + 1, device=t.device)
    return agent, buffer


@dataclass
class _EpisodeFlight:
    """What one training episode left: the slot records, whether any update ran, saturated slots per agent."""

    records: list
    updated: bool
    saturated: np.ndarray


def _fly_training_episode(env: SecureUavEnv, agent: MADDPG, buffer: ReplayBuffer, reward_scale: float,
                          episode: int, on_slot: Callable[[int, int], None] | None) -> _EpisodeFlight:
    """One episode of Algorithm 1 (alg:algorithm1): act with exploration noise (uniform while warming
    up), step the environment, store the transition, update every agent when due."""
    obs = env.reset()
    flight = _EpisodeFlight(records=[], updated=False, saturated=np.zeros(env.num_agents))
    transitions = NStepTransitions(agent.cfg.n_step, agent.cfg.gamma)
    while not env.episode_over:
        lam, actor_out = agent.act_and_actor(obs, explore=True, uniform=agent.warming_up(buffer))
        next_obs, rec = env.step(*env.commands_from_actions(lam))
        for t in transitions.push(Transition(obs, lam, rec.reward * reward_scale, next_obs, rec.finished, rec.acting)):
            buffer.add(*t)
        flight.updated |= agent.step_update(buffer)
        flight.saturated += (np.abs(actor_out) > SATURATED).mean(1) * rec.acting
        flight.records.append(rec)
        obs = next_obs
        if on_slot is not None:
            on_slot(episode, env.slot)
    for t in transitions.flush():
        buffer.add(*t)
    return flight


def exploration_sigma(t: TrainConfig, episode: int) -> float:
    """The exploration std of an episode (1-based): ``noise_sigma``, or a linear decay from
    ``noise_sigma_start`` to it over the first ``noise_decay_episodes`` episodes."""
    if t.noise_sigma_start <= t.noise_sigma or t.noise_decay_episodes <= 0:
        return t.noise_sigma
    done = min(1.0, (episode - 1) / t.noise_decay_episodes)
    return t.noise_sigma_start + done * (t.noise_sigma - t.noise_sigma_start)


def _episode_row(env: SecureUavEnv, episode: int, flight: _EpisodeFlight, losses: dict) -> dict:
    """The metrics.csv row of one episode: episode metrics, actor saturation and the mean losses per agent."""
    row = {"episode": episode} | episode_metrics(env, flight.records)
    flown = np.maximum(np.stack([r.acting for r in flight.records]).sum(0), 1)
    for i, a in enumerate(env.agents):
        row[f"saturation_{a}"] = float(flight.saturated[i] / flown[i])
        row[f"actor_loss_{a}"] = float(losses["actor_loss"][i])
        row[f"critic_loss_{a}"] = float(losses["critic_loss"][i])
    return row


def _check_finite(row: dict, updated: bool, files: RunFiles, cfg: Config, last_saved: int) -> None:
    """Stop with :class:`TrainingDiverged` on a NaN or inf (losses are NaN by design before the first update)."""
    checked = [v for key, v in row.items() if updated or "_loss_" not in key]
    if all(np.isfinite(v) for v in checked):
        return
    kept = (f"the last good checkpoint (episode {last_saved}) is kept" if last_saved else
            f"no checkpoint was written yet (train.checkpoint_every = {cfg.train.checkpoint_every})")
    raise TrainingDiverged(f"{files.root}: NaN or inf in episode {row['episode']}'s losses or rewards; training "
                           f"stopped, {kept}")


def train(cfg: Config, run_dir: str | Path, *, resume: bool = False, force: bool = False,
          progress: bool = True, stop_after: int | None = None,
          notify: Callable[[str], None] = lambda message: None, on_slot: SlotHook | None = None) -> Path:
    """Train ``cfg.scheme`` into ``run_dir`` (Algorithm 1, alg:algorithm1); returns the run directory.

    ``stop_after`` ends after that many episodes of this call (tests use it to
    simulate an interruption); ``notify`` receives one-line notes for the user; ``on_slot`` is called after
    every slot with (episode, slot, stop_requested) (the crash tests hold a real run there).
    """
    files = RunFiles(Path(run_dir))
    refuse_before_writing(cfg, files, resume, force)
    with training_lock(files, resume):
        return _train(cfg, files, resume, force, progress, stop_after, notify, on_slot)


def _train(cfg: Config, files: RunFiles, resume: bool, force: bool, progress: bool, stop_after: int | None,
           notify: Callable[[str], None], on_slot: SlotHook | None) -> Path:
    """:func:`train` with the run directory locked."""
    cfg, scenario, state = open_run(cfg, files, resume, force, progress, notify)
    torch.manual_seed(cfg.seed)
    env = SecureUavEnv(cfg, scenario)
    agent, buffer = make_learner(cfg, env)
    columns = metric_columns(env.agents)
    rows, start = restore_checkpoint(state, files, agent, buffer, columns) if state is not None else ([], 0)
    record_config(cfg, files)   # what this run trains: a resumed run's may extend its target
    if start == 0 and cfg.train.demo_episodes:
        agent.demo_transitions = store_demonstrations(cfg, env, buffer, notify)
        if cfg.train.demo_keep:
            buffer.keep_stored()
    total = cfg.train.episodes
    bar = _progress_bar(total, start, f"{cfg.scheme} [{cfg.train.precision}]", progress)
    done_this_call, last_saved = 0, start
    eta = _LearningEta()
    with GracefulInterrupt() as interrupt:
        slot_hook = None if on_slot is None else (lambda e, s: on_slot(e, s, lambda: interrupt.requested))
        for episode in range(start + 1, total + 1):
            eta.start()
            agent.noise_sigma = exploration_sigma(cfg.train, episode)
            flight = _fly_training_episode(env, agent, buffer, cfg.rewards.reward_scale, episode, slot_hook)
            eta.stop(flight.updated)
            row = _episode_row(env, episode, flight, agent.pop_losses())
            _check_finite(row, flight.updated, files, cfg, last_saved)
            rows.append(row)
            write_metrics(files.metrics, columns, rows)
            done_this_call += 1
            bar.update(1)
            bar.set_postfix(ETA=eta.left(total - episode), FST=f"{row['fst_mbit']:.0f}",
                            fair=f"{row['avg_fairness']:.2f}", reward=f"{row['avg_cum_reward']:.0f}")
            last = episode == total
            stop = interrupt.requested or (stop_after is not None and done_this_call >= stop_after)
            if last or stop or episode % cfg.train.checkpoint_every == 0:
                save_checkpoint(files, cfg, agent, buffer, episode, rows)
                last_saved = episode
            if stop and not last:
                bar.close()
                return files.root
    bar.close()
    agent.export_policy(files.policy)
    _warn_if_never_updated(files, cfg, rows, len(buffer), notify)
    return files.root


def never_updated(rows: list[dict]) -> bool:
    """Whether no episode of a run's metrics rows had an update: metrics.csv records the mean losses of each
    episode's updates, NaN for an episode without one (the warm-up), so a run that ended inside its warm-up
    has every loss NaN (:func:`uavsec.stages.bench.untrained_policy_note` reads it back)."""
    losses = [v for row in rows for k, v in row.items() if "_loss_" in k]
    return bool(rows) and not any(np.isfinite(float(v)) for v in losses)


def _warn_if_never_updated(files: RunFiles, cfg: Config, rows: list[dict], stored: int,
                           notify: Callable[[str], None]) -> None:
    """One line when the run ended before its first update (its actors are the random initial ones)."""
    if not never_updated(rows):
        return
    t = cfg.train
    warm = max(t.batch_size, min(t.learning_starts, t.buffer_size))
    notify(f"warning: {files.root}: ended after {len(rows)} episode(s) and {stored} transitions, inside the warm-up "
           f"(no update before {warm} transitions: train.learning_starts = {t.learning_starts}, batch_size = "
           f"{t.batch_size}), so its actors are untrained; train longer (--episodes) or lower train.learning_starts")


class _LearningEta:
    """Time left, counted in learning episodes: warm-up episodes (uniform actions, no update) are several times
    faster, so the mean over all episodes would promise too little while the warm-up lasts."""

    def __init__(self) -> None:
        self.learning: list[float] = []
        self._t0 = 0.0

    def start(self) -> None:
        self._t0 = time.perf_counter()

    def stop(self, updated: bool) -> None:
        if updated:
            self.learning.append(time.perf_counter() - self._t0)

    def left(self, episodes_left: int) -> str:
        if not episodes_left:
            return "0:00"
        if not self.learning:
            return "after warm-up"
        recent = self.learning[-50:]
        return tqdm.format_interval(episodes_left * sum(recent) / len(recent))


def _progress_bar(total: int, start: int, label: str, enabled: bool) -> Any:
    return progress_tqdm(total=total, initial=start, desc=f"train {label}", unit="ep", disable=not enabled,
                dynamic_ncols=True, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]")
