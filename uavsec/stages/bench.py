"""Evaluation of trained runs and the benchmark comparison of SCTPD, Ben1 and Ben2.

A trained run is evaluated deterministically (no exploration noise) into
``RUN/eval/episode.mcap`` + ``summary.json``, the same files as a scripted-plan
evaluation, so ``uavsec export`` and the figures read both.

Beside the learned schemes the comparison carries reference rows that are not learned
(column ``learned`` = 0): the nearest-user tour with J (``RUNS/tour``) and without J
(``RUNS/tour_ben2``), flown here when missing, and the optimised plan of ``uavsec optimise
--out RUNS/optimised`` when it has been made (minutes, so never run implicitly).
"""
from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import read_json, write_text_atomic
from ..config import SCHEMES
from ..env.core import SecureUavEnv
from ..errors import InputFileError, UavsecError
from ..learner import load_policy
from ..markdown import table_head, table_row
from ..runfiles.discovery import REFERENCES, find_runs
from ..runfiles.folder import EvalFiles, RunFiles, default_run_dir, eval_is_current, load_run_config, load_run_scenario
from ..runfiles.sweep_file import SWEEP_FILE
from .checkpoint import load_checkpoint
from .evaluate import evaluate_plan, evaluate_policy
from .metrics import Controller
from .plan_csv import write_plan_csv
from .tours import nearest_user_tour
from .train import make_learner, never_updated

BENCH_COLUMNS = ("scheme", "fst_mbit", "total_secrecy_mbit", "avg_fairness", "slots", "avg_speed")


def learned_policy(run_dir: str | Path, env: SecureUavEnv, noise_sigma: float = 0.0,
                   rng: np.random.Generator | None = None) -> Controller:
    """The run's actors as a policy obs -> (speed, heading, power): deterministic, or with ``noise_sigma`` > 0
    Gaussian noise on the actions clipped to [-1, 1], the form of training's exploration (alg:algorithm1),
    drawn from ``rng`` (how a policy fares under the noise it was trained with)."""
    files = RunFiles(Path(run_dir))
    if not files.policy.exists():
        raise InputFileError(f"{files.policy}: missing; the run has not finished "
                             f"(continue it with `uavsec train --resume --out {files.root} --scheme {env.cfg.scheme}`)")
    actors = load_policy(files.policy)  # actors only: no critics, optimisers or replay buffer
    shape = (actors.actor.num_agents, actors.actor.obs_dim)
    if shape != (env.num_agents, env.obs_dim):
        raise InputFileError(f"{files.policy}: network shape {shape[0]} agents x {shape[1]} inputs does not fit this run's "
                             f"scenario ({env.num_agents} x {env.obs_dim})")

    noise = rng or np.random.default_rng(0)

    def policy(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lam = actors.act(obs)
        if noise_sigma > 0:   # as MADDPG.act_and_actor explores, in numpy (the actors here are a Policy)
            lam = np.clip(lam + noise_sigma * noise.standard_normal(lam.shape), -1.0, 1.0)
        return env.commands_from_actions(lam)

    return policy


def checkpoint_policy(run_dir: str | Path, env: SecureUavEnv, with_metrics: bool = False) -> tuple:
    """The actors of RUN/checkpoint.pt (a running or interrupted training, as of its last checkpoint) as a
    deterministic policy, and the episode they were saved after (and, ``with_metrics``, the checkpoint's
    metrics rows); the run itself is only read."""
    path = RunFiles(Path(run_dir)).checkpoint
    state = load_checkpoint(path, "missing; --checkpoint flies a training's last checkpoint (for the final "
                                  "policy.pt, leave --checkpoint out)")
    agent, _ = make_learner(env.cfg, env)
    agent.load_state_dict(state["agent"], where=str(path))
    actors = agent.policy()

    def policy(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return env.commands_from_actions(actors.act(obs))

    return (policy, int(state["episode"])) + ((list(state.get("metrics", [])),) if with_metrics else ())


def checkpoint_eval_dir(run_dir: str | Path, episode: int) -> Path:
    """Where ``uavsec eval --checkpoint`` writes the evaluation of the checkpoint saved after ``episode``."""
    return Path(run_dir) / f"eval-episode-{episode}"


def untrained_policy_note(run_dir: str | Path, rows: list[dict] | None = None) -> str | None:
    """A one-line warning when the run's actors were never updated, else None.

    What records it: metrics.csv (or ``rows``, a checkpoint's metrics) holds each episode's mean losses,
    NaN for an episode without an update, so a run that ended inside its warm-up has no finite loss.
    """
    files = RunFiles(Path(run_dir))
    if rows is None:
        if not files.metrics.is_file():
            return None
        with open(files.metrics, newline="") as fh:
            rows = list(csv.DictReader(fh))
    try:
        untrained = never_updated(rows)
    except (TypeError, ValueError):   # a hand-edited metrics.csv: the figures' readers name it
        return None
    if not untrained:
        return None
    return (f"{files.root}: its actors were never updated (every loss in {files.metrics.name} is NaN: training "
            f"ended inside the warm-up, train.learning_starts), so this evaluates untrained, random actors")


def evaluate_run(run_dir: str | Path, out_dir: str | Path | None = None, *, scheme: str | None = None,
                 force: bool = False, checkpoint: bool = False, notes: list[str] | None = None) -> dict:
    """Evaluate a trained run into ``out_dir`` (default RUN/eval); returns the summary.

    ``checkpoint``: the actors of RUN/checkpoint.pt instead of policy.pt (default out
    RUN/eval-episode-N, N the checkpoint's episode, also in the summary as ``checkpoint_episode``).
    ``notes`` receives a warning when the actors were never updated (:func:`untrained_policy_note`).
    """
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    if scheme is not None and cfg.scheme != scheme:
        raise InputFileError(f"{run_dir}: is a {cfg.scheme} run, not {scheme}")
    scenario = load_run_scenario(run_dir, cfg)
    env = SecureUavEnv(cfg, scenario)
    extra: dict = {"precision": cfg.train.precision}  # the precision the run was trained in
    rows = None
    if checkpoint:
        policy, episode, rows = checkpoint_policy(run_dir, env, with_metrics=True)
        extra["checkpoint_episode"] = episode
        out = Path(out_dir) if out_dir else checkpoint_eval_dir(run_dir, episode)
    else:
        policy, out = learned_policy(run_dir, env), Path(out_dir) if out_dir else run_dir / "eval"
    summary = evaluate_policy(cfg, scenario, policy, out, force=force, extra=extra)
    note = untrained_policy_note(run_dir, rows)
    if note and notes is not None:
        notes.append(f"warning: {note}")
    return summary


def bench_row(scheme: str, summary: dict, learned: bool = True) -> dict:
    """One comparison row: FST, secrecy throughput, fairness, each D's FST (eqn:4.21) and the slot its
    fairness latch set (eqn:4.17; 'never'), and per UAV energy left, arrival, violations."""
    row = {"scheme": scheme, "learned": int(learned)} | {k: summary[k] for k in BENCH_COLUMNS[1:]}
    for name, fst in summary.get("fst_by_d_mbit", {}).items():   # absent from summaries older than both
        row[f"fst_{name}"] = fst
        slot = summary.get("latched_from_slot", {}).get(name)
        row[f"latched_from_slot_{name}"] = "never" if slot is None else slot
    for name, u in summary["uavs"].items():
        row[f"energy_left_{name}"] = u["energy_left_j"]
        row[f"arrived_{name}"] = int(u["arrived"])
        row[f"accel_violation_{name}"] = u["accel_violation"]
        row[f"distance_violation_{name}"] = u["distance_violation"]
    return row


def bench_tables(rows: list[dict]) -> tuple[str, str]:
    """The comparison as CSV text and as a Markdown table (union of columns; '-' where a scheme lacks one)."""
    columns: list[str] = []
    for r in rows:
        columns += [c for c in r if c not in columns]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, restval="", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)

    def fmt(v: object) -> str:
        return f"{v:.3f}" if isinstance(v, float) else ("-" if v == "" else str(v))

    md = table_head(columns) + [table_row(fmt(r.get(c, "")) for c in columns) for r in rows]
    return buf.getvalue(), "\n".join(md) + "\n"


def reference_run(scheme: str, runs_dir: str | Path) -> Path | None:
    """The run whose configuration and clustering a reference tour is flown with: RUNS/<scheme>, or in a
    sweep folder the lowest-seed done trial of ``scheme``; None when there is none."""
    run_dir = default_run_dir(scheme, runs_dir)
    if RunFiles(run_dir).config.exists():
        return run_dir
    return next(iter(find_runs(runs_dir, [scheme]).paths.get(scheme, [])), None)


def fly_tour(runs_dir: str | Path, name: str) -> dict:
    """Fly the nearest-user tour of the ``REFERENCES[name]`` run's configuration (:func:`reference_run`)
    into RUNS/name."""
    run_dir = reference_run(REFERENCES[name], runs_dir)
    if run_dir is None:
        raise InputFileError(f"no {REFERENCES[name]} run under {runs_dir}/ to fly the {name} reference in")
    cfg = load_run_config(run_dir)
    scenario = load_run_scenario(run_dir, cfg)
    out = Path(runs_dir) / name
    plan = write_plan_csv(nearest_user_tour(cfg, scenario), EvalFiles(out).tour_plan)
    return evaluate_plan(cfg, plan, out, clustering=scenario.clustering, force=True)


def reference_rows(runs_dir: str | Path, notes: list[str] | None = None, bar: Any = None) -> list[dict]:
    """The not-learned rows: tours (flown when missing and their run exists) and the optimised plan."""
    runs_dir = Path(runs_dir)
    for name, scheme in REFERENCES.items():
        if scheme and not EvalFiles(runs_dir / name).summary.exists() and reference_run(scheme, runs_dir):
            _describe(bar, f"tour {name}")
            fly_tour(runs_dir, name)
        if scheme and bar is not None:
            bar.update(1)
    found = {name: read_json(EvalFiles(runs_dir / name).summary) for name in REFERENCES
             if EvalFiles(runs_dir / name).summary.is_file()}
    if "optimised" not in found and notes is not None:
        notes.append(f"no optimised reference in {runs_dir / 'optimised'}: make it with "
                     f"`uavsec optimise --out {runs_dir / 'optimised'}` (a few minutes)")
    return [bench_row(name, summary, learned=False) for name, summary in found.items()]


def _describe(bar: Any, text: str) -> None:
    if bar is not None:
        bar.set_postfix_str(text)


def _learned_runs(runs_dir: Path) -> list[tuple[str, str, Path]]:
    """(row name, scheme, run_dir) of every learned run: in a runs folder RUNS/<scheme> (what `uavsec train` and
    `reproduce` write), else the newest RUNS/<scheme>* as `plot` and `claims` take it; in a sweep folder every
    done trial (named by trial, e.g. sctpd-s0)."""
    runset = find_runs(runs_dir)
    if (runs_dir / SWEEP_FILE).exists():
        found = [(p.name, s, p) for s in runset.schemes() for p in runset.paths[s]]
        if not found:
            raise InputFileError(runset.missing_message(SCHEMES[0]))
        return found
    found = []
    for scheme in SCHEMES:
        exact = default_run_dir(scheme, runs_dir)
        if not RunFiles(exact).config.exists() and not runset.has(scheme):
            raise InputFileError(runset.missing_message(scheme))
        found.append((scheme, scheme, exact if RunFiles(exact).config.exists() else runset.paths[scheme][0]))
    return found


def evaluate_all(runs_dir: str | Path = "runs", out_dir: str | Path | None = None, force: bool = False,
                 notes: list[str] | None = None, progress: bool | None = False,
                 replace_tables: bool = False) -> Path:
    """Evaluate the three schemes' runs (a sweep folder: every done trial) and write ``bench.csv`` and
    ``bench.md`` into ``out_dir``, with the reference rows of :func:`reference_rows` below them
    (``notes`` collects what is missing, and what was kept).

    Nothing that exists is replaced unless ``force``: a run's evaluation (RUN/eval) is read, not flown again
    (``notes`` says when it is older than the run's policy.pt), and an existing bench.csv / bench.md that
    would change is refused before anything is written (``replace_tables``: rewritten, as `uavsec reproduce`
    does in its own runs folder); an unchanged one is not touched. ``progress``: a bar on stderr (None: only
    on a terminal).
    """
    from tqdm.auto import tqdm  # noqa: PLC0415

    runs_dir = Path(runs_dir)
    learned = _learned_runs(runs_dir)
    flown = sum(1 for scheme in REFERENCES.values() if scheme)
    rows, kept = [], []
    with tqdm(total=len(learned) + flown, desc="eval", unit="run", disable=not progress if progress is not None
              else None, dynamic_ncols=True, leave=False) as bar:
        for name, scheme, run_dir in learned:
            files = RunFiles(run_dir)
            if files.summary.exists() and (not force or not files.policy.exists()):   # no policy: nothing to fly
                if files.policy.exists() and not eval_is_current(run_dir):
                    kept.append(files.eval_dir)
                summary = read_json(files.summary)
            else:
                _describe(bar, name)
                summary = evaluate_run(run_dir, scheme=scheme, force=force, notes=notes)
            bar.update(1)
            rows.append(bench_row(name, summary))
        rows += reference_rows(runs_dir, notes, bar)
    if kept and notes is not None:
        notes.append(f"{kept[0]}" + (f" and {len(kept) - 1} other evaluation(s)" if len(kept) > 1 else "")
                     + " kept, though older than their run's policy.pt (a fresh clone's file times, or a run trained "
                     "again since): --force evaluates them again")
    out = Path(out_dir) if out_dir else runs_dir
    tables = dict(zip(("bench.csv", "bench.md"), bench_tables(rows)))
    changed = {name: text for name, text in tables.items()
               if not (out / name).is_file() or (out / name).read_text() != text}
    stale = [name for name in changed if (out / name).exists()]
    if stale and not (force or replace_tables):
        raise UavsecError(f"{out / stale[0]}: exists and this comparison differs from it; pass --force to replace "
                          f"{' and '.join(stale)}, or --out DIR to write them elsewhere")
    for name, text in changed.items():
        write_text_atomic(out / name, text)
    return out
