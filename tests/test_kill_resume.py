"""Crashes and resume (issue 5): SIGKILL at a random moment, Ctrl-C, a killed evaluation, NaN.

The reference for "nothing lost" is always an uninterrupted run with the same seed, in its
own process: the interrupted-then-resumed run must end with the same ``metrics.csv`` bytes
and the same tensors (policy, and the whole final checkpoint: targets, optimisers, buffer).
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

import uavsec.env
from uavsec.config import load_config
from uavsec.errors import TrainingDiverged
from uavsec.export import episode_tables
from uavsec.telemetry import TruncatedLogWarning
from uavsec.train import load_checkpoint, train

EXE = Path(sys.executable).with_name("uavsec")
TINY = ["scenario.e_max=2000.0", "train.batch_size=32", "train.buffer_size=600", "train.hidden=[32, 32]",
        "train.checkpoint_every=2", "train.threads=1"]
EPISODES = 10
SEED = 7


def train_args(out: Path, *extra: str) -> list[str]:
    sets = [a for s in TINY for a in ("--set", s)]
    return [str(EXE), "train", "--quiet", "--episodes", str(EPISODES), "--seed", str(SEED), *sets,
            "--out", str(out), *extra]


def env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "UAVSEC_DEBUG"} | {"OMP_NUM_THREADS": "1"}


def flat(state: object) -> list[torch.Tensor]:
    """Every tensor of a nested state, in a fixed order (numbers as 0-d tensors)."""
    if isinstance(state, torch.Tensor):
        return [state]
    if isinstance(state, dict):
        return [t for k in sorted(state, key=str) for t in flat(state[k])]
    if isinstance(state, (list, tuple)):
        return [t for v in state for t in flat(v)]
    if isinstance(state, (int, float)):
        return [torch.tensor(state)]
    return []


def assert_same_tensors(a: object, b: object) -> None:
    ta, tb = flat(a), flat(b)
    assert len(ta) == len(tb) and len(ta) > 0
    for x, y in zip(ta, tb, strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape and torch.equal(x, y)


def wait_for(path: Path, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, f"training ended (rc {proc.returncode}) before {path.name} appeared"
        assert time.monotonic() < end, f"no {path} after {timeout} s"
        time.sleep(0.01)


def assert_equal_runs(ref: Path, run: Path) -> None:
    assert (run / "metrics.csv").read_text() == (ref / "metrics.csv").read_text()
    assert len(pd.read_csv(run / "metrics.csv")) == EPISODES
    assert_same_tensors(torch.load(ref / "policy.pt", weights_only=True),
                        torch.load(run / "policy.pt", weights_only=True))
    a, b = load_checkpoint(ref / "checkpoint.pt"), load_checkpoint(run / "checkpoint.pt")
    assert a["episode"] == b["episode"] == EPISODES
    assert_same_tensors([a["agent"], a["buffer"], a["torch_rng"]], [b["agent"], b["buffer"], b["torch_rng"]])


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The uninterrupted run, in its own process."""
    out = tmp_path_factory.mktemp("ref") / "run"
    res = subprocess.run(train_args(out), capture_output=True, text=True, env=env(), timeout=120)
    assert res.returncode == 0, res.stderr
    return out


# ---------------------------------------------------------------- SIGKILL and SIGINT

@pytest.mark.slow
@pytest.mark.timeout(180)
def test_sigkill_at_random_moment_then_resume_equals_uninterrupted(reference: Path, tmp_path: Path) -> None:
    rng = random.Random(20240605)  # seeded: the "random moment" is reproducible
    run = tmp_path / "run"
    killed_at = None
    for attempt in range(4):
        proc = subprocess.Popen(train_args(run, *(["--force"] if attempt else [])), env=env(),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        wait_for(run / "checkpoint.pt", proc)
        delay = rng.uniform(0.0, 0.8) / (attempt + 1) if attempt < 3 else 0.0  # a faster machine: kill sooner
        time.sleep(delay)   # somewhere in the remaining episodes
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        if proc.returncode == -signal.SIGKILL and not (run / "policy.pt").exists():
            killed_at = load_checkpoint(run / "checkpoint.pt")["episode"]
            break
    assert killed_at is not None, "could not kill the training before it finished"
    assert 2 <= killed_at < EPISODES and killed_at % 2 == 0   # checkpoint_every = 2
    res = subprocess.run(train_args(run, "--resume"), capture_output=True, text=True, env=env(), timeout=120)
    assert res.returncode == 0, res.stderr
    assert_equal_runs(reference, run)


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_sigint_checkpoints_then_resume_equals_uninterrupted(reference: Path, tmp_path: Path) -> None:
    """Ctrl-C: the current episode is finished and checkpointed, the command exits 130 with a hint, and
    ``--resume`` ends where the uninterrupted run ends."""
    run = tmp_path / "run"
    proc = subprocess.Popen(train_args(run), env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(run / "checkpoint.pt", proc)   # the SIGINT handler is installed before the first episode
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err      # a graceful stop, reported as an interruption
    assert "Traceback" not in err and "--resume" in err
    state = load_checkpoint(run / "checkpoint.pt")
    rows = pd.read_csv(run / "metrics.csv")
    # the checkpoint is of the episode during which Ctrl-C came, and metrics.csv agrees with it
    assert 2 <= state["episode"] < EPISODES and list(rows["episode"]) == list(range(1, state["episode"] + 1))
    assert not (run / "policy.pt").exists()
    res = subprocess.run(train_args(run, "--resume"), capture_output=True, text=True, env=env(), timeout=120)
    assert res.returncode == 0, res.stderr
    assert_equal_runs(reference, run)


# ---------------------------------------------------------------- a killed evaluation

def _long_plan(path: Path, slots: int = 150) -> None:
    """D1, D2 circle slowly (the default 13 kJ lasts ~100 slots), J hovers: an episode long enough to kill."""
    lines = ["slot,uav,speed,heading,power"]
    for n in range(1, slots + 1):
        h = (0.05 * n) % (2 * np.pi) - np.pi
        lines += [f"{n},D1,6.0,{h:.6f},1.0", f"{n},D2,6.0,{-h:.6f},1.0", f"{n},J,0.0,0.0,0.3"]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.timeout(180)
def test_killed_evaluation_is_exported_up_to_last_flushed_slot(tmp_path: Path) -> None:
    plan = tmp_path / "plan.csv"
    _long_plan(plan)
    full = tmp_path / "full"
    res = subprocess.run([str(EXE), "eval", "--plan", str(plan), "--out", str(full)], capture_output=True,
                         text=True, env=env(), timeout=120)
    assert res.returncode == 0, res.stderr
    complete = episode_tables(full / "episode.mcap")
    n_full = int(complete["uav_slots"]["slot"].max())

    out = tmp_path / "killed"
    partial = out / "episode.mcap.partial"
    proc = subprocess.Popen([str(EXE), "eval", "--plan", str(plan), "--out", str(out)], env=env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 90
    while proc.poll() is None and not (partial.exists() and partial.stat().st_size > 20_000):
        assert time.monotonic() < end
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    if proc.returncode == -signal.SIGKILL and partial.exists():
        assert not (out / "episode.mcap").exists() and not (out / "summary.json").exists()
    else:  # the episode outran the kill on this machine: simulate the kill by cutting the finished log
        data = (out / "episode.mcap").read_bytes()
        partial.write_bytes(data[: len(data) // 2])
    tables = tmp_path / "tables"
    res = subprocess.run([str(EXE), "export", str(partial), "--out", str(tables)], capture_output=True, text=True,
                         env=env(), timeout=120)
    assert res.returncode == 0, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "episode.mcap.partial" in lines[0]
    uav = pd.read_csv(tables / "uav_slots.csv")
    last = int(uav["slot"].max())
    assert f"up to slot {last}" in lines[0]
    assert 1 <= last < n_full
    assert sorted(set(uav["slot"])) == list(range(last + 1))      # no gaps: complete slots only
    # what survived is exactly the start of the uninterrupted evaluation (same plan, same numbers)
    ref = complete["uav_slots"][complete["uav_slots"]["slot"] <= last].reset_index(drop=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedLogWarning)
        got = episode_tables(partial)["uav_slots"]
    pd.testing.assert_frame_equal(got, ref)


# ---------------------------------------------------------------- NaN / inf

@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("bad", [float("nan"), float("inf")], ids=["nan", "inf"])
def test_nan_reward_stops_with_last_good_checkpoint(bad: float, tmp_path: Path, monkeypatch) -> None:
    """A reward that turns NaN/inf in episode 4 stops training with TrainingDiverged naming the last good
    checkpoint (episode 2), which still loads, is from before the NaN, and resumes cleanly."""
    cfg = load_config(None, [*TINY, f"seed={SEED}", "train.episodes=6"])
    clean = train(cfg, tmp_path / "clean", progress=False, stop_after=2)
    original = uavsec.env.SecureUavEnv.step
    episodes = {"n": 0}

    def poisoned_step(self, *args):  # type: ignore[no-untyped-def]
        episodes["n"] += self.slot == 0   # the first step of an episode
        obs, rec = original(self, *args)
        if episodes["n"] == 4 and rec.slot == 3:
            rec.reward = rec.reward.copy()
            rec.reward[0] = bad
        return obs, rec

    monkeypatch.setattr(uavsec.env.SecureUavEnv, "step", poisoned_step)
    run = tmp_path / "run"
    with pytest.raises(TrainingDiverged) as err:
        train(cfg, run, progress=False)
    msg = str(err.value)
    assert "\n" not in msg and "episode 4" in msg and "checkpoint (episode 2)" in msg and str(run) in msg
    state = load_checkpoint(run / "checkpoint.pt")
    assert state["episode"] == 2 and not (run / "policy.pt").exists()
    assert all(torch.isfinite(t).all() for t in flat(state["agent"]) if t.is_floating_point())
    # the kept checkpoint is the one an un-poisoned run has after 2 episodes: from before the NaN
    assert_same_tensors(state["agent"], load_checkpoint(clean / "checkpoint.pt")["agent"])
    monkeypatch.setattr(uavsec.env.SecureUavEnv, "step", original)
    train(cfg, run, progress=False, resume=True)   # the kept state continues as if nothing happened
    train(cfg, clean, progress=False, resume=True)
    assert (run / "metrics.csv").read_text() == (clean / "metrics.csv").read_text()
    assert len(pd.read_csv(run / "metrics.csv")) == 6


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_nan_before_first_checkpoint_does_not_claim_one(tmp_path: Path, monkeypatch) -> None:
    cfg = load_config(None, [*TINY, f"seed={SEED}", "train.episodes=4"])
    original = uavsec.env.SecureUavEnv.step

    def poisoned_step(self, *args):  # type: ignore[no-untyped-def]
        obs, rec = original(self, *args)
        rec.reward = rec.reward * float("nan")
        return obs, rec

    monkeypatch.setattr(uavsec.env.SecureUavEnv, "step", poisoned_step)
    with pytest.raises(TrainingDiverged) as err:
        train(cfg, tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "checkpoint.pt").exists()
    assert "checkpoint (episode 0) is kept" not in str(err.value)


def test_nan_through_the_cli_is_one_line(tmp_path: Path) -> None:
    """The same stop through the console script: exit 2, one `error:` line naming the checkpoint."""
    script = (
        "import sys, uavsec.env as e\n"
        "orig, n = e.SecureUavEnv.step, [0]\n"
        "def step(self, *a):\n"
        "    n[0] += self.slot == 0\n"
        "    obs, rec = orig(self, *a)\n"
        "    rec.reward = rec.reward * float('inf') if n[0] >= 3 else rec.reward\n"
        "    return obs, rec\n"
        "e.SecureUavEnv.step = step\n"
        "from uavsec.cli.main import main\n"
        "sys.argv = ['uavsec'] + sys.argv[1:]\n"
        "main()\n")
    run = tmp_path / "run"
    res = subprocess.run([sys.executable, "-c", script, *train_args(run)[1:]], capture_output=True, text=True,
                         env=env(), timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "NaN or inf" in lines[0], res.stderr
    assert "episode 3" in lines[0] and "last good checkpoint (episode 2)" in lines[0] and str(run) in lines[0]
    assert load_checkpoint(run / "checkpoint.pt")["episode"] == 2 and not (run / "policy.pt").exists()
