"""`uavsec ablation`: per-seed numbers recomputed independently from the committed 3-seed sweep."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from uavsec.stages.ablation import ablation_markdown, ablation_table
from uavsec.errors import UavsecError

SWEEP = Path(__file__).resolve().parents[1] / "figures" / "seeds" / "data"


def test_rows_match_the_saved_metrics_and_summaries():
    table = ablation_table({"old": SWEEP, "again": SWEEP}, last=20, until=120)
    assert list(table["row"]) == ["old", "again"] and table.loc[0, "seeds"] == "0,1,2"
    fst, home, lowest, evals = [], [], [], []
    for seed in (0, 1, 2):
        m = pd.read_csv(SWEEP / f"sctpd-s{seed}" / "metrics.csv")
        m = m[m["episode"] <= 120].tail(20)
        fst.append(m["fst_mbit"].mean())
        home.append((m["arrived_D1"].mean() + m["arrived_D2"].mean()) / 2)
        lowest.append(min(m["arrived_D1"].mean(), m["arrived_D2"].mean()))
        evals.append(json.loads((SWEEP / f"sctpd-s{seed}" / "eval" / "summary.json").read_text())["fst_mbit"])
    assert table.loc[0, "train_fst_mbit"] == pytest.approx(sum(fst) / 3)
    assert table.loc[0, "arrival_rate"] == pytest.approx(sum(home) / 3)
    assert table.loc[0, "arrival_lowest"] == pytest.approx(min(lowest))
    assert table.loc[0, "eval_fst_mbit"] == pytest.approx(sum(evals) / 3)
    assert table.loc[0, "train_fst_per_seed"] == " / ".join(f"{v:.0f}" for v in fst)
    md = ablation_markdown(table)
    assert md.count("\n") == 4 and "| old | 0,1,2 |" in md and "| - |" in md   # no saturation column: "-"


def test_saturation_mean_and_highest_seed():
    full = SWEEP.parents[1] / "ablation" / "data" / "full"
    table = ablation_table({"all": full}, last=20)
    per_seed = [pd.read_csv(full / f"sctpd-s{seed}" / "metrics.csv").tail(20).filter(like="saturation_").to_numpy().mean()
                for seed in (0, 1, 2)]
    assert table.loc[0, "saturation"] == pytest.approx(sum(per_seed) / 3)
    assert table.loc[0, "saturation_highest"] == pytest.approx(max(per_seed))
    assert f"({max(per_seed):.1%})" in ablation_markdown(table)


def test_a_row_without_trials_is_one_clear_error(tmp_path):
    with pytest.raises(UavsecError, match="ablation row empty"):
        ablation_table({"empty": tmp_path})
