"""Learner ablations: one row per sweep folder (same scheme, same seeds, one change switched off).

Each row is summarised per seed from what its trials saved: the training metrics of the
last ``last`` episodes (FST, how often each D arrived home, the fraction of saturated
actor outputs) and the evaluation of the final actors (FST, how many D's got home).
Rows are compared seed by seed, so the table also says whether a change helps on every
seed or only on average.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from ..errors import UavsecError
from ..runfiles.runs import RunData, find_runs

COLUMNS = ("row", "seeds", "train_fst_mbit", "train_fst_per_seed", "arrival_rate", "arrival_lowest", "saturation",
           "saturation_highest", "eval_fst_mbit", "eval_fst_per_seed", "eval_arrived")


def run_numbers(run: RunData, last: int, until: int | None = None) -> dict[str, float]:
    """One trial: training means over its last ``last`` episodes (up to episode ``until``) and its evaluation."""
    df = run.metrics if until is None else run.metrics[run.metrics["episode"] <= until]
    df = df.tail(last)
    ds = [a for a in run.agents if a.startswith("D")]
    sat = [c for c in df.columns if c.startswith("saturation_")]
    arrival = [float(df[f"arrived_{d}"].mean()) for d in ds]
    out = {"train_fst": float(df["fst_mbit"].mean()), "arrival": float(np.mean(arrival)),
           "arrival_lowest": min(arrival),
           "saturation": float(df[sat].to_numpy().mean()) if sat else float("nan"),
           "eval_fst": float("nan"), "eval_arrived": float("nan")}
    if run.has_summary():
        s = run.summary()
        out |= {"eval_fst": float(s["fst_mbit"]), "eval_arrived": float(sum(s["uavs"][d]["arrived"] for d in ds))}
    return out


def ablation_table(rows: Mapping[str, str | Path], scheme: str = "sctpd", last: int = 20,
                   until: int | None = None) -> pd.DataFrame:
    """One line per row folder: means over its seeds, and the per-seed FSTs (training and evaluation).

    ``until`` cuts longer trials to a common horizon for the training columns (their evaluation
    is still of their final actors)."""
    lines = []
    for label, folder in rows.items():
        runset = find_runs(folder, schemes=[scheme])
        if not runset.has(scheme):
            raise UavsecError(f"ablation row {label}: no finished {scheme} trial in {folder}")
        per = {r.seed: run_numbers(r, last, until) for r in runset.require(scheme)}
        seeds = sorted(per)

        def col(key: str) -> list[float]:
            return [per[s][key] for s in seeds]
        lines.append({"row": label, "seeds": ",".join(map(str, seeds)),
                      "train_fst_mbit": np.mean(col("train_fst")),
                      "train_fst_per_seed": " / ".join(f"{v:.0f}" for v in col("train_fst")),
                      "arrival_rate": np.mean(col("arrival")), "arrival_lowest": min(col("arrival_lowest")),
                      "saturation": _mean_or_nan(col("saturation")),
                      "saturation_highest": max(col("saturation"), default=float("nan")),
                      "eval_fst_mbit": _mean_or_nan(col("eval_fst")),
                      "eval_fst_per_seed": " / ".join(f"{v:.0f}" for v in col("eval_fst")),
                      "eval_arrived": " / ".join(f"{v:.0f}" for v in col("eval_arrived"))})
    return pd.DataFrame(lines, columns=list(COLUMNS))


def _mean_or_nan(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def ablation_markdown(table: pd.DataFrame, last: int = 20) -> str:
    """The table as Markdown, with the column meanings in the header."""
    head = (f"| row | seeds | training FST, last {last} ep. (Mbit): mean (per seed) | D's home, last {last} ep.: "
            f"mean (lowest D) | saturated outputs, last {last} ep.: mean (highest seed) "
            f"| evaluated FST (Mbit): mean (per seed) | D's home in evaluation |")
    out = [head, "|---|---|---|---|---|---|---|"]
    for r in table.itertuples():
        sat = "-" if np.isnan(r.saturation) else \
            f"{r.saturation:.1%} ({r.saturation_highest:.1%})"  # "-": runs from before the diagnostic
        out.append(f"| {r.row} | {r.seeds} | {r.train_fst_mbit:.0f} ({r.train_fst_per_seed}) "
                   f"| {r.arrival_rate:.0%} ({r.arrival_lowest:.0%}) "
                   f"| {sat} | {r.eval_fst_mbit:.0f} ({r.eval_fst_per_seed}) | {r.eval_arrived} |")
    return "\n".join(out) + "\n"
