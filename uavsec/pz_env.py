"""PettingZoo ``ParallelEnv`` API over :class:`uavsec.env.SecureUavEnv`.

Agents are ``D1..DM`` and ``J`` (no ``J`` in Ben2). Every agent acts with the
tanh-space action lambda = (lambda_v, lambda_phi, lambda_p) in [-1, 1]^3, mapped
to (speed, heading, power) by ``SecureUavEnv.commands_from_actions``
(model.md sec. 8: v = (lambda_v + 1) v_max / 2, phi = lambda_phi pi,
p = (lambda_p + 1) P_max / 2).

Observations are the core's rows as float32, normalised as model.md sec. 8 asks
(the paper is silent): positions of D1..DM, J, E divided by the area size; the
own cluster's cumulative secrecy throughputs divided by R_max, zero-padded to
the largest cluster (all zeros for J); distance to the own end point / area size;
speed / v_max; residual energy / E_max. The space is an unbounded Box: a UAV
may leave the area and its energy ends slightly below 0 on its last slot.

Episodes are energy-limited (model.md sec. 2): an agent whose energy reaches
<= 0 is *terminated* and leaves ``agents``; at the safety cap ``max_slots`` every
remaining agent is *truncated*. ``reset(seed=...)`` seeds ``np_random`` only:
the physics is deterministic and the user layout comes from the configuration.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .config import Config
from .env import SecureUavEnv, SlotRecord
from .errors import UavsecError
from .scenario import Scenario, build_scenario

ACTION_DIM = 3  # lambda of speed, heading, power


class UavSecParallelEnv(ParallelEnv):
    """``UavSecParallelEnv(cfg, scenario=None)``: the secure multi-UAV system as a PettingZoo ParallelEnv.

    Rewards are the core's r_i[n] (eqn:4.35) times ``cfg.rewards.reward_scale``
    (``scale_rewards=False`` gives them unscaled); ``infos[agent]`` carries the
    unscaled reward, its six terms and the agent's slice of the
    :class:`SlotRecord` (``infos[agent]["record"]`` is the whole record, shared
    by all agents of the slot).
    """

    metadata = {"name": "uavsec_parallel_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, cfg: Config, scenario: Scenario | None = None, render_mode: str | None = None,
                 scale_rewards: bool = True):
        if render_mode is not None:
            raise UavsecError(f"render_mode: only None is supported, got {render_mode!r}")
        self.render_mode = None
        self.cfg = cfg
        self.core = SecureUavEnv(cfg, scenario if scenario is not None else build_scenario(cfg))
        self.possible_agents = list(self.core.agents)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._scale = float(cfg.rewards.reward_scale) if scale_rewards else 1.0
        obs_dim = self.core.obs_dim
        # one space object per agent, created once (PettingZoo requires the same object on every call)
        self.observation_spaces = {a: spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32) for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32) for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (len(self.possible_agents) * obs_dim,), np.float32)
        self._lam = np.zeros((len(self.possible_agents), ACTION_DIM))
        self._user_names = [f"U{k + 1}" for k in range(self.core.num_users)] + [""]
        self.np_random, self._seed = seeding.np_random(None)
        self.last_record: SlotRecord | None = None

    # ------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    # ------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start state o[0] of every agent; ``seed`` seeds ``np_random`` (the physics has no randomness)."""
        if seed is not None:
            self.np_random, self._seed = seeding.np_random(seed)
        obs = self.core.reset().astype(np.float32)
        self.agents = self.possible_agents[:]
        self.last_record = None
        core = self.core
        infos = {a: {"slot": 0, "x": float(core.pos[i, 0]), "y": float(core.pos[i, 1]),
                     "energy": float(core.energy[i])} for i, a in enumerate(self.agents)}
        return {a: obs[i] for i, a in enumerate(self.agents)}, infos

    def _actions(self, actions: dict[str, Any]) -> np.ndarray:
        """The (A, 3) lambda table; rows of finished agents are ignored by the core (they stay zero)."""
        live = self.agents
        try:
            rows = [actions[a] for a in live]
        except KeyError as exc:
            raise UavsecError(f"actions: no action for live agent {exc.args[0]} (live: {', '.join(live)})") from None
        try:
            table = np.array(rows, dtype=float)
        except (TypeError, ValueError):
            table = None
        if table is None or table.shape != (len(live), ACTION_DIM):
            bad = next((a for a in live if np.shape(actions[a]) != (ACTION_DIM,)), live[0])
            raise UavsecError(f"actions[{bad!r}]: expected {ACTION_DIM} numbers (lambda of speed, heading, power "
                              f"in [-1, 1]), got {actions[bad]!r}")
        if len(actions) > len(live) and set(actions) - set(self.possible_agents):
            unknown = sorted(set(actions) - set(self.possible_agents))
            raise UavsecError(f"actions: unknown agent(s) {', '.join(map(str, unknown))} "
                              f"(agents are {', '.join(self.possible_agents)})")
        if np.isnan(np.add.reduce(table, axis=None)):  # NaN anywhere (or +inf and -inf): check exactly
            if np.isnan(table).any():
                raise UavsecError("actions: every lambda must be a number in [-1, 1] (got NaN)")
        if len(live) == len(self.possible_agents):
            return table
        lam = np.zeros((len(self.possible_agents), ACTION_DIM))
        lam[[self._index[a] for a in live]] = table
        return lam

    def step(self, actions: dict[str, Any]):
        """One slot for every live agent: (obs, rewards, terminations, truncations, infos), keyed by agent."""
        if not self.agents:
            raise UavsecError("step: the episode is over; call reset() first")
        core = self.core
        obs, rec = core.step(*core.commands_from_actions(self._actions(actions)))
        self.last_record = rec
        obs32 = obs.astype(np.float32)
        reward = (rec.reward * self._scale).tolist()
        out_of_energy = (rec.finished & (rec.energy <= 0.0)).tolist()
        capped = rec.slot >= self.cfg.scenario.max_slots
        infos = self._infos(rec)
        live = self.agents
        observations = {a: obs32[self._index[a]] for a in live}
        rewards = {a: reward[self._index[a]] for a in live}
        terminations = {a: out_of_energy[self._index[a]] for a in live}
        truncations = {a: capped for a in live}
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, {a: infos[a] for a in live}

    _FIELDS = ("x", "y", "speed", "heading", "power", "energy", "accel_violation", "distance_violation", "finished",
               "arrived", "reward_unscaled")
    _D_FIELDS = ("scheduled_index", "secrecy_rate", "fairness_index", "fairness_met")
    _TERMS = ("energy", "return_dist", "arrival", "secrecy", "accel", "distance")

    def _infos(self, rec: SlotRecord) -> dict[str, dict[str, Any]]:
        """Per-agent info: the agent's slice of the slot record plus the slot-wide numbers."""
        t = rec.terms
        cols = (rec.pos[:, 0], rec.pos[:, 1], rec.speed, rec.heading, rec.power, rec.energy, rec.accel_violation,
                rec.distance_violation, rec.finished, rec.arrived, rec.reward)
        rows = zip(*(c.tolist() for c in cols))  # tolist per field, then one tuple per agent
        terms = zip(*(x.tolist() for x in (t.energy, t.return_dist, t.arrival, t.secrecy, t.accel, t.distance)))
        d_rows = zip(*(x.tolist() for x in (rec.scheduled, rec.scheduled_rate, rec.jain, rec.latch)))
        common = {"slot": rec.slot, "fst": rec.fst, "secrecy_throughput": rec.secrecy_throughput,
                  "eve_pos": tuple(rec.eve_pos.tolist()), "record": rec}
        infos = {}
        for a, row, term in zip(self.possible_agents, rows, terms):
            info = dict(zip(self._FIELDS, row))
            info["reward_terms"] = dict(zip(self._TERMS, term))
            info.update(common)
            infos[a] = info
        for a, d_row in zip(self.possible_agents, d_rows):  # D1..DM: scheduling and fairness
            info = infos[a]
            info.update(zip(self._D_FIELDS, d_row))
            info["scheduled_user"] = self._user_names[d_row[0]]
        return infos

    def state(self) -> np.ndarray:
        """Global state for centralised critics: every agent's observation, concatenated (float32)."""
        return self.core.observe().astype(np.float32).ravel()

    def render(self) -> None:
        """No rendering (``render_mode=None``); the MCAP log is the visual record."""
        return None

    def close(self) -> None:
        """Nothing to release."""
