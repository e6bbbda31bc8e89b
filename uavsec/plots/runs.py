"""Finding runs and loading what they saved: moved to :mod:`uavsec.runfiles.runs` (the run-files layer).

The names stay importable from here for callers of the old location.
"""
from __future__ import annotations

from ..runfiles.runs import (FINAL_METRICS, EpisodeMap, RunData, RunSet, Trial, agents_of, final_metrics,  # noqa: F401
                    find_runs, load_run, read_metrics, read_sweep, sweep_frame)
