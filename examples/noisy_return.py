"""Whether a trained policy comes home under the exploration noise it was trained with (issue 25).

Training's "home" share (claim 8, the done-when's bar on the last 100 training episodes) is measured on
noisy episodes: each action is the actor's output plus Gaussian noise sigma, clipped to [-1, 1]
(alg:algorithm1). The evaluation flies the same actors without noise. This script flies a run's
final policy (``policy.pt``) ``--episodes`` times with that noise (default sigma: the run's own at its
last episode, ``train.noise_sigma`` after any decay) and reports, per agent, how often it is home
(eqn:4.31: within the arrival radius of q^F when its energy is spent) and, for the misses, how far
from q^F it ended; with the separation violations of J and the mean FST. ``--sigma 0`` is the
evaluation (one episode is enough: it is deterministic).

    .venv/bin/python examples/noisy_return.py figures/run7/data/sctpd-s0 figures/run7/data/sctpd-s2
    .venv/bin/python examples/noisy_return.py figures/run7/data/sctpd-s2 --sigma 0.05 --episodes 100

A folder that is not a finished run is one ``error:`` line and exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np
import pandas as pd

from uavsec.env.core import SecureUavEnv
from uavsec.runfiles.folder import load_run_config, load_run_scenario
from uavsec.stages.bench import learned_policy
from uavsec.stages.metrics import episode_metrics, run_episode
from uavsec.stages.train import exploration_sigma

from _cli import print_tables  # examples/_cli.py: the scripts' shared output and error line

EPISODES = 40


def noisy_flights(run_dir: str, sigma: float | None = None, episodes: int = EPISODES, seed: int = 0) -> pd.DataFrame:
    """One row per agent: sigma, the share of the episodes it ended home, the misses' distances from its end
    point (median, and how many ended within 3 arrival radii); and, the same in every row, the means over
    the episodes of the FST and of J's separation-violation share."""
    cfg = load_run_config(run_dir)
    env = SecureUavEnv(cfg, load_run_scenario(run_dir, cfg))
    sig = exploration_sigma(cfg.train, cfg.train.episodes) if sigma is None else sigma
    policy = learned_policy(run_dir, env, noise_sigma=sig, rng=np.random.default_rng(seed))
    home, miss_m, fst, j_viol = [], [], [], []
    for _ in range(episodes):
        m = episode_metrics(env, run_episode(env, policy))
        home.append([bool(m[f"arrived_{a}"]) for a in env.agents])
        miss_m.append(np.where(home[-1], np.nan, env.dist_end))
        fst.append(m["fst_mbit"])
        j_viol.append(m.get("distance_violation_J", np.nan))
    home_a, miss = np.array(home), np.array(miss_m)
    radius = cfg.scenario.arrival_radius
    return pd.DataFrame({
        "agent": env.agents, "sigma": sig, "episodes": episodes, "home": home_a.mean(0),
        "misses": (~home_a).sum(0),
        "miss_median_m": [np.nanmedian(c) if np.isfinite(c).any() else np.nan for c in miss.T],
        "misses_within_3r": (miss <= 3 * radius).sum(0),
        "fst_mbit": np.mean(fst), "j_violations": np.mean(j_viol)})


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", metavar="RUN", help="a finished run folder (config.toml, policy.pt)")
    ap.add_argument("--sigma", type=float, default=None,
                    help="exploration std on the actions (default: the run's own at its last episode)")
    ap.add_argument("--episodes", type=int, default=EPISODES, help=f"noisy episodes per run (default {EPISODES})")
    ap.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    args = ap.parse_args(argv)
    return print_tables(args.folders, lambda run: noisy_flights(run, args.sigma, args.episodes, args.seed), 2)


if __name__ == "__main__":
    sys.exit(main())
