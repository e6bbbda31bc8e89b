"""What the diagnostic scripts of examples/ share: a bad input is one ``error:`` line with exit code 2, and
slot numbers printed as runs ('80-86, 90')."""
from __future__ import annotations

import sys
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from uavsec.errors import UavsecError


def one_line_errors(work: Callable[[], None]) -> int:
    """Run ``work``; an input error becomes one line on stderr and its exit code (2), as in the ``uavsec``
    commands; else 0."""
    try:
        work()
    except UavsecError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


def print_tables(paths: Sequence[str], table_of: Callable[[str], pd.DataFrame], decimals: int) -> int:
    """Print ``table_of(path)`` under a ``== path`` line for each path (:func:`one_line_errors`)."""
    pd.set_option("display.width", 200)

    def work() -> None:
        for path in paths:
            print(f"== {path}\n{table_of(path).round(decimals).to_string(index=False)}")
    return one_line_errors(work)


def consecutive_runs(slots: Sequence[int]) -> list[np.ndarray]:
    """The maximal runs of consecutive numbers in the sorted ``slots``."""
    slots = np.asarray(slots)
    return np.split(slots, np.flatnonzero(np.diff(slots) != 1) + 1) if slots.size else []


def format_runs(runs: Sequence[Sequence[int]], sep: str = ", ") -> str:
    """'28-29, 71-76' for runs of slots ('-' when there is none)."""
    return sep.join(f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs) or "-"
