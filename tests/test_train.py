"""Training stage: run layout, refusing to overwrite, resume equality, determinism, scheme differences."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import torch
from conftest import TINY, flat_tensors as flat

from uavsec.config import load_config
from uavsec.env import SecureUavEnv
from uavsec.errors import UavsecError
from uavsec.model.scenario import build_scenario
from uavsec.stages.checkpoint import load_checkpoint
from uavsec.stages.train import train

# a short episode (about 12 slots on 2 kJ) and a small learner keep these tests fast


def tiny(scheme: str = "sctpd", episodes: int = 4, seed: int = 0, extra: tuple[str, ...] = ()) -> object:
    return load_config(None, [*TINY, f'scheme="{scheme}"', f"seed={seed}", f"train.episodes={episodes}", *extra])


def weights(run: Path) -> dict[str, torch.Tensor]:
    return torch.load(run / "policy.pt", weights_only=True)


def test_run_layout_and_metrics_columns(tmp_path: Path) -> None:
    run = train(tiny(episodes=3), tmp_path / "run", progress=False)
    for name in ("config.toml", "clusters.json", "metrics.csv", "checkpoint.pt", "policy.pt"):
        assert (run / name).is_file(), name
    m = pd.read_csv(run / "metrics.csv")
    assert list(m["episode"]) == [1, 2, 3]
    for col in ("episode", "slots", "avg_cum_reward", "avg_cum_secrecy_mbit", "avg_fairness", "fst_mbit",
                "avg_speed"):
        assert col in m.columns
    for a in ("D1", "D2", "J"):
        for p in ("actor_loss", "critic_loss", "accel_violation", "distance_violation", "arrived", "energy_left"):
            assert f"{p}_{a}" in m.columns
    assert (m["slots"] > 5).all() and m["accel_violation_D1"].between(0, 1).all()
    # losses exist once the buffer holds a batch (32 transitions ~ 3 episodes of 12 slots)
    assert m["critic_loss_D1"].notna().iloc[-1]


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    train(tiny(episodes=1), tmp_path / "run", progress=False)
    with pytest.raises(UavsecError, match="already exists.*--resume.*--force"):
        train(tiny(episodes=1), tmp_path / "run", progress=False)
    train(tiny(episodes=1), tmp_path / "run", progress=False, force=True)


def test_force_replaces_a_run_and_what_uavsec_left_but_nothing_else(tmp_path: Path) -> None:
    # a sweep trial that failed before its config.toml leaves error.log (and maybe a hidden temp): --force
    # (the sweep's "fresh" start) goes on; a folder with someone's notes is refused, the notes kept
    left = tmp_path / "trial"
    left.mkdir()
    (left / "error.log").write_text("Traceback ...\n")
    (left / ".metrics.csv.abc.tmp").write_text("")
    train(tiny(episodes=1), left, progress=False, force=True)
    assert (left / "policy.pt").exists() and not (left / "error.log").exists()
    (left / "notes.txt").write_text("mine")    # a user's file inside a run is not the run's to delete
    (left / ".git").mkdir()
    with pytest.raises(UavsecError, match=r"trial: is a uavsec run, but it also holds .git, notes.txt"):
        train(tiny(episodes=1), left, progress=False, force=True)
    assert (left / "notes.txt").exists() and (left / ".git").is_dir()
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("mine")
    with pytest.raises(UavsecError, match=r"notes: is not a uavsec run \(it holds todo.txt\)"):
        train(tiny(episodes=1), notes, progress=False, force=True)
    assert [p.name for p in notes.iterdir()] == ["todo.txt"]


def test_a_folder_being_trained_is_refused(tmp_path: Path) -> None:
    """Two trainings in one folder would interleave their checkpoints: while one holds the folder's lock,
    another is refused in one line, also with --force (which must not delete the other's files)."""
    from uavsec.atomic import exclusive_lock
    from uavsec.runfiles.folder import RunFiles

    run = tmp_path / "run"
    train(tiny(episodes=1), run, progress=False)
    before = sorted((p.name, p.stat().st_mtime_ns) for p in run.iterdir())
    with exclusive_lock(RunFiles(run).lock, "held by the test"):   # as a training in another process
        for kwargs in ({"resume": True}, {"force": True}):
            with pytest.raises(UavsecError, match="another `uavsec train` is training in this folder"):
                train(tiny(episodes=2), run, progress=False, **kwargs)
    assert sorted((p.name, p.stat().st_mtime_ns) for p in run.iterdir()) == before
    train(tiny(episodes=2), run, progress=False, resume=True)   # the lock went with its holder
    assert len(pd.read_csv(run / "metrics.csv")) == 2


def test_resume_equals_uninterrupted(tmp_path: Path) -> None:
    full = train(tiny(episodes=6), tmp_path / "full", progress=False)
    part = train(tiny(episodes=6), tmp_path / "part", progress=False, stop_after=3)
    assert load_checkpoint(part / "checkpoint.pt")["episode"] == 3 and not (part / "policy.pt").exists()
    train(tiny(episodes=6), part, progress=False, resume=True)
    assert (full / "metrics.csv").read_text() == (part / "metrics.csv").read_text()
    for a, b in zip(flat(weights(full)), flat(weights(part)), strict=True):
        assert torch.equal(a, b)


def test_resume_after_crash_rewinds_metrics(tmp_path: Path) -> None:
    """Episodes after the last checkpoint are replayed, never duplicated."""
    full = train(tiny(episodes=5), tmp_path / "full", progress=False)
    part = train(tiny(episodes=5), tmp_path / "part", progress=False, stop_after=2)
    with open(part / "metrics.csv", "a") as f:  # a crash after episode 3's row, before its checkpoint
        f.write((full / "metrics.csv").read_text().splitlines()[3] + "\n")
    train(tiny(episodes=5), part, progress=False, resume=True)
    assert (full / "metrics.csv").read_text() == (part / "metrics.csv").read_text()


def test_same_seed_same_numbers_other_seed_differs(tmp_path: Path) -> None:
    a = train(tiny(episodes=4, seed=3), tmp_path / "a", progress=False)
    b = train(tiny(episodes=4, seed=3), tmp_path / "b", progress=False)
    c = train(tiny(episodes=4, seed=4), tmp_path / "c", progress=False)
    assert (a / "metrics.csv").read_text() == (b / "metrics.csv").read_text()
    assert (a / "metrics.csv").read_text() != (c / "metrics.csv").read_text()


def test_scheme_differences() -> None:
    envs = {s: SecureUavEnv(c, build_scenario(c)) for s in ("sctpd", "ben1", "ben2") for c in [tiny(s)]}
    assert envs["sctpd"].agents == ["D1", "D2", "J"] and envs["ben1"].agents == ["D1", "D2", "J"]
    assert envs["ben2"].agents == ["D1", "D2"]  # Ben2: no jammer agent
    assert envs["ben2"].obs_dim == envs["sctpd"].obs_dim - 2  # J's position is not observed
    assert envs["sctpd"].fair and envs["ben2"].fair and not envs["ben1"].fair


def test_ben2_run_has_no_j_columns(tmp_path: Path) -> None:
    run = train(tiny("ben2", episodes=1), tmp_path / "b2", progress=False)
    cols = pd.read_csv(run / "metrics.csv").columns
    assert "arrived_D2" in cols and not any(c.endswith("_J") for c in cols)


def test_resume_rejects_other_scheme(tmp_path: Path) -> None:
    train(tiny("ben1", episodes=2), tmp_path / "r", progress=False, stop_after=1)
    with pytest.raises(UavsecError, match="is a ben1 run"):
        train(tiny("sctpd", episodes=2), tmp_path / "r", progress=False, resume=True)


def test_cli_resume_keeps_the_runs_scheme_and_target(tmp_path: Path) -> None:
    """`uavsec train --resume --out RUN` alone continues a ben1 run to its own 3 episodes (not the
    default scheme sctpd or the default 1000 episodes); --episodes extends it."""
    from click.testing import CliRunner

    from uavsec.cli.main import cli

    run = tmp_path / "ben1"
    train(tiny("ben1", episodes=3), run, progress=False, stop_after=1)
    res = CliRunner().invoke(cli, ["train", "--resume", "--out", str(run), "--quiet"])
    assert res.exit_code == 0, res.output
    assert list(pd.read_csv(run / "metrics.csv")["episode"]) == [1, 2, 3]
    assert load_config(run / "config.toml").scheme == "ben1"
    res = CliRunner().invoke(cli, ["train", "--resume", "--episodes", "4", "--out", str(run), "--quiet"])
    assert res.exit_code == 0, res.output
    assert len(pd.read_csv(run / "metrics.csv")) == 4


def test_an_extended_run_says_its_new_target_in_config_toml(tmp_path: Path) -> None:
    """A run resumed to more episodes (Run 7's seed 0 went from 400 to 1000) stores the target it trained to,
    as an uninterrupted run of that length does, so a later `--resume` alone keeps it."""
    full = train(tiny(episodes=4), tmp_path / "full", progress=False)
    part = train(tiny(episodes=2), tmp_path / "part", progress=False)
    train(tiny(episodes=4), part, progress=False, resume=True)
    assert (part / "config.toml").read_text() == (full / "config.toml").read_text()
    assert load_config(part / "config.toml").train.episodes == 4
    assert (part / "metrics.csv").read_text() == (full / "metrics.csv").read_text()


def test_resume_defaults_come_from_the_stored_run(tmp_path: Path) -> None:
    """resume_defaults: the stored scheme and episode target fill what the command leaves out."""
    from uavsec.stages.training_folder import resume_defaults

    run = tmp_path / "ben1"
    train(tiny("ben1", episodes=3), run, progress=False, stop_after=1)
    assert resume_defaults(run, None, None, target_given=False) == ("ben1", 3)
    assert resume_defaults(run, "ben2", 7, target_given=False) == ("ben2", 7)
    assert resume_defaults(run, None, None, target_given=True) == ("ben1", None)   # a profile or --set decides
    assert resume_defaults(tmp_path / "none", None, None, target_given=False) == (None, None)
    assert resume_defaults(None, "sctpd", None, target_given=False) == ("sctpd", None)


def test_resume_conflicts_name_changed_fields_but_not_episodes_threads_or_device() -> None:
    from uavsec.config import with_overrides
    from uavsec.stages.training_folder import resume_conflicts

    stored = tiny(episodes=3)
    cfg = with_overrides(stored, {"train": {"episodes": 9, "threads": 2, "device": "cpu"},
                                  "scenario": {"e_0": 100.0}})
    keys = {("train", "episodes"), ("train", "threads"), ("train", "device"), ("scenario", "e_0"), ("seed",)}
    assert resume_conflicts(stored, cfg, keys) == [f"scenario.e_0 = 100.0 (the run has {stored.scenario.e_0!r})"]
    assert resume_conflicts(stored, cfg, {("train", "threads")}) == []   # runtime: resuming may change it
