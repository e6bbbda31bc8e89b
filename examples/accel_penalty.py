"""Why the actors keep breaking C7 (claim 5, issue 25): can the critic see the acceleration penalty?

C7 is not a wall the command runs into: a speed command outside the slot's reachable band
[v + a_min delta_t, v + a_max delta_t] is clipped by the physics (eqn:2), so the UAV moves exactly as it
would under the nearest allowed command. The only difference is the penalty kappa_A of that slot
(conAcce). A violating command is therefore worth exactly |kappa_A| * reward_scale less than the same command
moved just inside the band, and a critic that has learned the penalty must rank the allowed one higher.

This script takes the learner of ``RUN/checkpoint.pt`` (its critics: ``policy.pt`` has none) and the last
``--transitions`` states of its replay buffer. It commands each actor there without noise. For each
agent's violating commands it reports:

- ``violating``: the share of the agent's flying states where the actor breaks C7;
- ``too_fast``: how many of those ask for more than a_max (the rest for less than a_min);
- ``ranks_allowed_higher``: how often the critic values the allowed command above the violating one
  (a critic that has learned the penalty: 1.0);
- ``dq_median`` against ``dq_true``: the critic's median Q(allowed) - Q(violating), and the true value;
- ``edge_slope``: the median |dQ/dlambda_v| at the band's edge, the slope the actor climbs;
  ``slope_outward`` is how often that slope points out of the band;
- ``excess``: the median distance of the command beyond the edge, in units of lambda_v;
- ``q_scale``: the mean |Q|, the scale against which the fixed penalty is read.

    .venv/bin/python examples/accel_penalty.py runs/sctpd            # a run trained here
    .venv/bin/python examples/accel_penalty.py RUN7/sctpd-s0 RUN6/sctpd-s0 --transitions 5000

A folder without a checkpoint is one ``error:`` line and exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np
import pandas as pd
import torch

from uavsec.env.core import SecureUavEnv
from uavsec.learner import MADDPG, Batch
from uavsec.model.kinematics import kinematic_step
from uavsec.stages.critic_fit import load_trained
from uavsec.stages.demonstrations import actions_from_commands

from _cli import print_tables  # examples/_cli.py: the scripts' shared output and error line

TRANSITIONS = 1_500   # about the last 10 episodes: states the final actor itself nearly visits
INSIDE = 1e-3   # m/s: the allowed command sits this far inside the band, clear of rounding at its edge


def speed_band(env: SecureUavEnv, speed: np.ndarray, v_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(violation, too_fast, the nearest allowed command) of speed commands ``v_cmd`` at speeds ``speed``,
    any equal shapes, as the physics judges them (:func:`kinematic_step`, C7): a violating command's nearest
    allowed one is the speed the UAV reaches, moved ``INSIDE`` towards the command's own side of the band."""
    s, flat = env.s, speed.reshape(-1)
    _, reached, violation = kinematic_step(np.zeros((flat.size, 2)), flat, v_cmd.reshape(-1), np.zeros(flat.size),
                                           s.slot_s, s.a_min, s.a_max, s.v_max)
    reached, violation = reached.reshape(speed.shape), violation.reshape(speed.shape)
    too_fast = violation & (v_cmd > reached)
    return violation, too_fast, np.where(violation, reached + np.where(too_fast, -INSIDE, INSIDE), v_cmd)


def probe_speed_edge(env: SecureUavEnv, agent: MADDPG, batch: Batch) -> dict[str, np.ndarray]:
    """Per agent and state, shapes (A, B): the actors' noiseless speed commands, whether they break C7
    (:func:`speed_band`), the critics' Q there, and Q and its slope along the speed action with the agent's
    own command moved into the band (the others' held)."""
    with torch.no_grad():
        act = agent.actor(batch.obs.transpose(0, 1)).transpose(0, 1)             # (B, A, 3)
        q = agent.critic(batch.obs, act).numpy()
    speed = batch.obs[..., -2].numpy() * env.s.v_max                              # observe(): speed / v_max
    commands = np.stack(env.commands_from_actions(act.numpy()), axis=-1)          # (B, A, 3), eqn:4.26
    v_cmd = commands[..., 0].copy()
    violation, too_fast, commands[..., 0] = speed_band(env, speed, v_cmd)
    own = act.clone()
    own[..., 0] = torch.from_numpy(actions_from_commands(env, commands)[..., 0]).to(own.dtype)
    own = own.transpose(0, 1).requires_grad_(True)                               # (A, B, 3)
    q_allowed = agent.critic.forward_own(batch.obs, act, own)                      # Q_i with a_i allowed
    slope = torch.autograd.grad(q_allowed.sum(), own)[0][..., 0].numpy()
    return {"v_cmd": v_cmd.T, "violation": violation.T, "too_fast": too_fast.T, "allowed": commands[..., 0].T,
            "q": q, "dq": q_allowed.detach().numpy() - q, "slope": slope}


def critic_at_the_speed_edge(run_dir: str, transitions: int = TRANSITIONS) -> pd.DataFrame:
    """One row per agent, the columns of the module docstring."""
    env, agent, buffer, episode = load_trained(run_dir)
    batch = buffer.latest(min(transitions, len(buffer)))
    p = probe_speed_edge(env, agent, batch)
    flying = batch.active.numpy().T > 0                                            # (A, B)
    v = p["violation"] & flying
    up, slope, dq = p["too_fast"][v], p["slope"][v], p["dq"][v]
    broken = pd.DataFrame({
        "agent": np.nonzero(v)[0], "too_fast": up, "ranks_allowed_higher": dq > 0, "dq_median": dq,
        "edge_slope": np.abs(slope), "slope_outward": np.where(up, slope > 0, slope < 0),
        "excess": np.abs(p["v_cmd"] - p["allowed"])[v] * 2.0 / env.s.v_max})
    per_agent = broken.groupby("agent").agg(
        too_fast=("too_fast", "mean"), ranks_allowed_higher=("ranks_allowed_higher", "mean"),
        dq_median=("dq_median", "median"), edge_slope=("edge_slope", "median"),
        slope_outward=("slope_outward", "mean"), excess=("excess", "median"))
    states = flying.sum(1)
    out = pd.DataFrame({"agent": env.agents, "episode": episode, "states": states,
                        "violating": v.sum(1) / np.maximum(states, 1)})
    out = out.join(per_agent.reindex(range(env.num_agents)))
    out.insert(out.columns.get_loc("dq_median") + 1, "dq_true", -env.rewards.kappa_a * env.rewards.reward_scale)
    out["q_scale"] = [float(np.abs(p["q"][i, flying[i]]).mean()) for i in range(env.num_agents)]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="finished or checkpointed run folders (with checkpoint.pt)")
    parser.add_argument("--transitions", type=int, default=TRANSITIONS,
                        help=f"the latest replay-buffer transitions to read (default {TRANSITIONS})")
    args = parser.parse_args(argv)
    return print_tables(args.runs, lambda run: critic_at_the_speed_edge(run, args.transitions), 3)


if __name__ == "__main__":
    sys.exit(main())
