"""2 single-thread sweep workers vs 1 two-thread process, on the same 2 short trials (issue 6).

    .venv/bin/python benchmarks/bench_sweep_workers.py [--episodes 8] [--repeat 2] [--set KEY=VALUE ...]

Both variants start a fresh Python (imports included) and train + evaluate the
trials sctpd-s0 and sctpd-s1:

- pool:   `uavsec sweep --workers 2` (spawn pool, torch.set_num_threads(1) per worker)
- serial: one process, torch.set_num_threads(2), the two trials one after the other

and report episodes/s overall (2 x episodes / wall time) and the training-only
rate (episodes / train seconds: the longer trial for the pool, the sum for serial), with
the CPU seconds the training used and the 1-minute load average (the machine may be shared).
Outputs go under --out (default /tmp).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable


def _spec_args(episodes: int, sets: list[str]) -> list[str]:
    args = ["--schemes", "sctpd", "--seeds", "0-1", "--episodes", str(episodes)]
    for s in sets:
        args += ["--set", s]
    return args


def run_pool(out: Path, episodes: int, sets: list[str], timeout: float) -> dict:
    cmd = [PYTHON, "-m", "uavsec.cli.main", "sweep", *_spec_args(episodes, sets), "--workers", "2", "--quiet",
           "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT, timeout=timeout)
    wall = time.perf_counter() - t0
    trials = json.loads((out / "sweep.json").read_text())["trials"]
    return {"wall_s": wall, "train_s": [t["train_s"] for t in trials], "cpu_s": [t["train_cpu_s"] for t in trials],
            "episodes": 2 * episodes}


def run_serial(out: Path, episodes: int, sets: list[str], timeout: float) -> dict:
    """A child process: two threads, both trials in turn (the same code path a worker runs)."""
    code = (
        "import json, sys, torch; torch.set_num_threads(2)\n"
        "from uavsec import sweep as sw\n"
        "from uavsec.config import to_toml\n"
        f"spec = sw.SweepSpec.build('sctpd', '0-1', [], {sets!r}, episodes={episodes})\n"
        "res = [sw.run_trial({'run_dir': sys.argv[1] + '/' + t.name, 'config_toml': to_toml(spec.config_of(t)),"
        " 'threads': 2}) for t in spec.trials()]\n"
        "assert all(r['status'] == 'done' for r in res), res\n"
        "print(json.dumps([[r['train_s'] for r in res], [r['train_cpu_s'] for r in res]]))\n"
    )
    out.mkdir(parents=True)
    t0 = time.perf_counter()
    proc = subprocess.run([PYTHON, "-c", code, str(out)], check=True, capture_output=True, text=True, cwd=ROOT,
                          env=os.environ | {"OMP_NUM_THREADS": "2"}, timeout=timeout)
    wall = time.perf_counter() - t0
    train_s, cpu_s = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"wall_s": wall, "train_s": train_s, "cpu_s": cpu_s, "episodes": 2 * episodes}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--out", default=None, help="scratch folder (default: a new one under /tmp)")
    ap.add_argument("--timeout", type=float, default=240.0, help="seconds per variant before giving up")
    args = ap.parse_args()
    base = Path(args.out or tempfile.mkdtemp(prefix="uavsec-bench-sweep-"))
    print(f"cpus={os.cpu_count()} load={os.getloadavg()[0]:.2f} episodes/trial={args.episodes} sets={args.sets}")
    for r in range(args.repeat):
        for mode, fn in (("pool 2x1 thread", run_pool), ("serial 1x2 threads", run_serial)):
            out = base / f"{mode.split()[0]}-{r}"
            shutil.rmtree(out, ignore_errors=True)
            try:
                res = fn(out, args.episodes, args.sets, args.timeout)
            except subprocess.TimeoutExpired:
                print(f"{mode:<20} wall > {args.timeout:.0f} s (stopped; load {os.getloadavg()[0]:.2f})", flush=True)
                continue
            rate = res["episodes"] / res["wall_s"]
            # per-process training rate: a pool runs both trials at once, serial one after the other
            span = max(res["train_s"]) if mode.startswith("pool") else sum(res["train_s"])
            print(f"{mode:<20} wall {res['wall_s']:7.1f} s  overall {rate:6.3f} ep/s  "
                  f"training {res['episodes'] / span:6.3f} ep/s  (train_s {[round(t, 1) for t in res['train_s']]}, "
                  f"train CPU s {[round(t, 1) for t in res['cpu_s']]}, load {os.getloadavg()[0]:.2f})", flush=True)


if __name__ == "__main__":
    main()
