"""`uavsec sweep`: trial expansion and names, sweep.json bookkeeping, summary/aggregate numbers,
resuming on the local pool, and the Ray backend on a 2-CPU local Ray."""
from __future__ import annotations

import csv
import json
import math
import os
import sys
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest
from conftest import UAVSEC, cli_env, pause_env
from conftest import cli_subprocess as run_cli

from uavsec import sweep as sw
from uavsec.errors import ConfigError, InputFileError, UavsecError
from uavsec.sweep.runner import _prepare_dir, sweep_spec

TINY = ["train.batch_size=32", "train.buffer_size=1000", "scenario.max_slots=15"]


# ---------------------------------------------------------------- parsing and expansion

def test_parse_seeds() -> None:
    assert sw.parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert sw.parse_seeds("0,2,5") == [0, 2, 5]
    assert sw.parse_seeds("0-2, 7") == [0, 1, 2, 7]
    assert sw.parse_seeds("3") == [3]
    for bad, why in [("x", "0-4 or 0,2,5"), ("4-0", "backwards"), ("1,0-2", "twice"), ("-1", "0-4"), ("", "0-4")]:
        with pytest.raises(ConfigError, match=why):
            sw.parse_seeds(bad)


def test_parse_grid_values_and_errors() -> None:
    g = sw.parse_grid("scenario.jammer_max_power=0.1,0.3,0.5")
    assert (g.key, g.raw, g.values) == ("scenario.jammer_max_power", ["0.1", "0.3", "0.5"], [0.1, 0.3, 0.5])
    # commas inside brackets and quotes belong to the value
    assert sw.parse_grid("scenario.eve_start=[0,300], [0, 100]").values == [[0, 300], [0, 100]]
    assert sw.parse_grid('scenario.user_layout=random,"explicit"').values == ["random", "explicit"]
    for bad, why in [("scenario.jammer_max_power=0.1,abc", "value abc: expected a number"),
                     ("scenario.jamer_max_power=1", "unknown key"), ("seed=0,1", "use --seeds"),
                     ("scenario.num_users=10,10", "given twice"), ("scenario.num_users", "KEY=V1,V2"),
                     ("scenario.num_users=10,", "empty value")]:
        with pytest.raises(ConfigError, match=why):
            sw.parse_grid(bad)


def test_trial_expansion_names_and_precedence() -> None:
    spec = sw.SweepSpec.build("sctpd,ben2", "0-1", ["scenario.jammer_max_power=0.1,0.3,0.5",
                                                    'scenario.user_layout="random",explicit'],
                              ["scenario.jammer_max_power=0.9", "train.episodes=7"], profile="quick")
    trials = spec.trials()
    assert len(trials) == 2 * 2 * 3 * 2
    names = [t.name for t in trials]
    assert names[0] == "sctpd-s0-jammer_max_power=0.1-user_layout=random"
    assert names[1] == "sctpd-s0-jammer_max_power=0.1-user_layout=explicit"
    assert names[-1] == "ben2-s1-jammer_max_power=0.5-user_layout=explicit"
    assert len(set(names)) == len(names)
    t = next(t for t in trials if t.name == "ben2-s1-jammer_max_power=0.3-user_layout=random")
    assert (t.scheme, t.seed) == ("ben2", 1)
    assert t.grid == {"scenario.jammer_max_power": 0.3, "scenario.user_layout": "random"}
    cfg = spec.config_of(t)
    # grid beats --set, --set train.episodes beats the profile (as in `uavsec train`)
    assert (cfg.scheme, cfg.seed, cfg.scenario.jammer_max_power, cfg.scenario.user_layout) == ("ben2", 1, 0.3, "random")
    from uavsec.config import PROFILES

    assert cfg.train.episodes == t.episodes == 7 != PROFILES["quick"]["train"]["episodes"]
    # --episodes beats the profile
    assert sw.SweepSpec.build("sctpd", "0", profile="quick", episodes=3).trials()[0].episodes == 3
    assert [t.name for t in sw.SweepSpec.build("ben1", "4").trials()] == ["ben1-s4"]


def test_trial_configs_checked_up_front() -> None:
    with pytest.raises(ConfigError, match=r"trial sctpd-s0-num_uavs=4: scenario\.uav_start: 2 positions"):
        sw.SweepSpec.build("sctpd", "0", ["scenario.num_uavs=2,4"], ["scenario.uav_start=[[1, 0], [60, 0]]"])
    ok = sw.SweepSpec.build("sctpd", "0", ["scenario.num_uavs=1,6", "scenario.num_users=10,60"],
                            ['scenario.uav_layout="line"', 'scenario.user_layout="random"'])
    assert [sw.SweepSpec.config_of(ok, t).scenario.num_uavs for t in ok.trials()] == [1, 1, 6, 6]
    with pytest.raises(ConfigError, match="--schemes"):
        sw.SweepSpec.build("sctpd,ben3", "0")
    with pytest.raises(ConfigError, match="--grid scenario.num_users: given twice"):
        sw.SweepSpec.build("sctpd", "0", ["scenario.num_users=10", "scenario.num_users=20"])


def test_spec_round_trip_and_difference() -> None:
    a = sw.SweepSpec.build("sctpd,ben2", "0-1", ["scenario.jammer_max_power=0.1,0.3"], TINY, episodes=2)
    b = sw.SweepSpec.from_json(json.loads(json.dumps(a.to_json())))
    assert a.difference(b) is None and [t.name for t in b.trials()] == [t.name for t in a.trials()]
    c = sw.SweepSpec.build("sctpd,ben2", "0-1", ["scenario.jammer_max_power=0.1,0.5"], TINY, episodes=2)
    msg = c.difference(a)
    assert msg.startswith("grid: --grid scenario.jammer_max_power=0.1,0.5 here vs --grid scenario.jammer_max_power=0.1,0.3")
    assert "seeds: 0 here vs 0,1" in sw.SweepSpec.build("sctpd,ben2", "0").difference(sw.SweepSpec.build("sctpd,ben2", "0-1"))


def test_more_seeds_or_schemes_extend_a_stored_sweep(tmp_path: Path) -> None:
    stored = sw.SweepSpec.build("sctpd", "0-1", overrides=TINY, episodes=2)
    assert sw.SweepSpec.build("sctpd,ben1", "0-2", overrides=TINY, episodes=2).extends(stored)
    assert stored.extends(stored)
    assert not sw.SweepSpec.build("sctpd", "0", overrides=TINY, episodes=2).extends(stored)       # fewer seeds
    assert not sw.SweepSpec.build("sctpd", "0-2", overrides=TINY, episodes=3).extends(stored)     # other episodes
    assert not sw.SweepSpec.build("sctpd", "0-2", overrides=TINY[:-1], episodes=2).extends(stored)  # other --set
    t0 = stored.trials()[0]
    _touch(tmp_path / t0.name / "policy.pt", 1000.0)
    _touch(tmp_path / t0.name / "eval/summary.json", 2000.0)
    _touch(tmp_path / t0.name / "eval/episode.mcap", 2000.0)
    t0.attempts = 1
    sw.write_sweep_file(tmp_path, stored, [t0, *stored.trials()[1:]], {})
    got = _prepare_dir(tmp_path, sw.SweepSpec.build("sctpd", "0-2", overrides=TINY, episodes=2), force=False)
    assert [(t.name, t.status, t.attempts) for t in got] == [("sctpd-s0", "done", 1), ("sctpd-s1", "pending", 0),
                                                             ("sctpd-s2", "pending", 0)]
    with pytest.raises(UavsecError, match=r"seeds: 0 here vs 0,1 in sweep.json.*more seeds or schemes extend it"):
        _prepare_dir(tmp_path, sw.SweepSpec.build("sctpd", "0", overrides=TINY, episodes=2), force=False)


def test_sweep_spec_continues_the_stored_sweep_unless_told_otherwise(tmp_path: Path) -> None:
    """sweep_spec (what `uavsec sweep` calls): `--out DIR` alone continues DIR's sweep; any option that
    defines a sweep, or --force, builds one from the options (default: all three schemes, seed 0)."""
    from uavsec.sweep.store import write_sweep_file

    out = tmp_path / "sw"
    assert [t.name for t in sweep_spec(out).trials()] == ["sctpd-s0", "ben1-s0", "ben2-s0"]   # nothing stored
    stored = sw.SweepSpec.build("ben2", "3-4", overrides=TINY, episodes=2)
    out.mkdir()
    write_sweep_file(out, stored, stored.trials(), {})
    assert sweep_spec(out).difference(stored) is None
    assert [t.name for t in sweep_spec(out, seeds="7").trials()] == ["sctpd-s7", "ben1-s7", "ben2-s7"]
    assert sweep_spec(out, force=True).difference(sw.SweepSpec.build("sctpd,ben1,ben2", "0")) is None


# ---------------------------------------------------------------- summary and aggregate

def test_aggregate_against_hand_computed_t_interval() -> None:
    rows = [{"scheme": "sctpd", "p": 0.1, "x": v} for v in (1.0, 2.0, 3.0, 4.0)]
    rows += [{"scheme": "ben2", "p": 0.1, "x": 5.0}, {"scheme": "sctpd", "p": 0.3, "x": 2.0},
             {"scheme": "sctpd", "p": 0.3, "x": 6.0}, {"scheme": "sctpd", "p": 0.3, "x": None}]
    agg = sw.aggregate(rows, ["scheme", "p"], ["x"])
    assert [(r["scheme"], r["p"], r["n"], r["x_n"]) for r in agg] == [("sctpd", 0.1, 4, 4), ("ben2", 0.1, 1, 1),
                                                                        ("sctpd", 0.3, 3, 2)]
    a, b, c = agg
    # n = 4: mean 2.5, s = sqrt(5/3), t_{0.975,3} = 3.182446305 (Student-t table)
    assert a["x_mean"] == pytest.approx(2.5)
    assert a["x_std"] == pytest.approx(math.sqrt(5.0 / 3.0))
    assert a["x_ci95"] == pytest.approx(3.182446305 * math.sqrt(5.0 / 3.0) / 2.0, rel=1e-8)
    # n = 1: no spread
    assert (b["x_mean"], b["x_std"], b["x_ci95"]) == (5.0, None, None)
    # n = 2: mean 4, s = 2*sqrt(2), t_{0.975,1} = 12.70620474
    assert c["x_ci95"] == pytest.approx(12.70620474 * 2 * math.sqrt(2) / math.sqrt(2), rel=1e-8)


def _fake_run(run: Path, fst: list[float], eval_fst: float | None) -> None:
    """A run folder with hand-made metrics.csv (and eval/summary.json)."""
    run.mkdir(parents=True)
    cols = ["episode", "fst_mbit", "avg_cum_secrecy_mbit", "avg_fairness", "avg_speed"]
    lines = [",".join(cols)] + [f"{i + 1},{v},{2 * v},{v / 100},{10 + v}" for i, v in enumerate(fst)]
    (run / "metrics.csv").write_text("\n".join(lines) + "\n")
    if eval_fst is not None:
        (run / "eval").mkdir()
        (run / "eval" / "summary.json").write_text(json.dumps(
            {"fst_mbit": eval_fst, "total_secrecy_mbit": eval_fst + 1, "avg_fairness": 0.5}))


def test_summary_and_aggregate_files_from_hand_made_runs(tmp_path: Path) -> None:
    spec = sw.SweepSpec.build("sctpd", "0-2", ["scenario.jammer_max_power=0.1"], episodes=20)
    trials = spec.trials()
    # 20 episodes -> the last 2 count; 25 -> the last ceil(2.5) = 3; 1 -> that one
    _fake_run(tmp_path / trials[0].name, [float(i) for i in range(1, 21)], 100.0)
    _fake_run(tmp_path / trials[1].name, [float(i) for i in range(1, 26)], 110.0)
    _fake_run(tmp_path / trials[2].name, [7.0], None)
    trials[0].status = trials[1].status = "done"
    trials[2].status = "failed"
    sw.write_sweep_file(tmp_path, spec, trials, {})
    sw.summarize(tmp_path)
    summary = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert [r["trial"] for r in summary] == [t.name for t in trials]
    assert summary[0]["scenario.jammer_max_power"] == "0.1" and summary[0]["seed"] == "0"
    got = [float(r["train_fst_mbit"]) for r in summary]
    assert got == [19.5, 24.0, 7.0]
    assert float(summary[1]["train_avg_cum_secrecy_mbit"]) == 48.0
    assert float(summary[1]["train_avg_fairness"]) == pytest.approx(0.24)
    assert float(summary[1]["train_avg_speed"]) == 34.0
    assert [r["eval_fst_mbit"] for r in summary] == ["100.0", "110.0", ""]
    assert summary[0]["eval_total_secrecy_mbit"] == "101.0" and summary[2]["episodes"] == "1"
    agg = list(csv.DictReader((tmp_path / "aggregate.csv").open()))
    assert len(agg) == 1 and agg[0]["n"] == "2"  # the failed trial is not aggregated
    assert float(agg[0]["eval_fst_mbit_mean"]) == 105.0
    assert float(agg[0]["eval_fst_mbit_std"]) == pytest.approx(math.sqrt(50.0))
    assert float(agg[0]["eval_fst_mbit_ci95"]) == pytest.approx(12.70620474 * math.sqrt(50.0) / math.sqrt(2))
    assert float(agg[0]["train_fst_mbit_mean"]) == 21.75
    # the CLI writes the same files and prints a table
    (tmp_path / "summary.csv").unlink()
    res = run_cli("sweep", "--summary", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "2 of 3 trial(s) done" in res.stdout and "105.0 +- " in res.stdout
    # every trial's progress, also the unfinished one's episodes (read from its metrics.csv)
    progress = {line.split()[0]: line.split()[1:3] for line in res.stdout.splitlines()[1:4]}
    assert progress[summary[2]["trial"]] == [summary[2]["status"], "1"], res.stdout
    assert (tmp_path / "summary.csv").exists()


def test_pace_and_time_left_of_running_trials() -> None:
    now = datetime(2026, 1, 1, 12, 0, 0, tzinfo=timezone.utc)

    def row(status: str, episodes: int, at_start: int | None, started_s_ago: float) -> dict:
        started = (now - timedelta(seconds=started_s_ago)).isoformat()
        return {"trial": f"t{episodes}", "status": status, "episodes": episodes, "episodes_target": 50,
                "episodes_at_start": at_start, "started_at": started}

    rows = [row("running", 30, 10, 100.0),   # 20 episodes in 100 s: 5 s each, 20 left
            row("running", 30, 0, 300.0),    # 10 s each, 20 left
            row("pending", 0, 0, 1e4),       # 50 left
            row("done", 50, 0, 1e4),
            row("running", 12, 12, 60.0),    # no episode yet in this attempt: no pace
            row("running", 20, None, 60.0)]  # written by a runner that did not record the start count
    assert [sw.trial_pace(r, now) for r in rows] == [5.0, 10.0, None, None, None, None]
    # 20 + 20 + 50 + 38 + 30 = 158 episodes at 7.5 s, two at a time: 592.5 s
    assert sw.time_left(rows, now) == ("about 10 min left: 158 episode(s) to train at the running trials' "
                                       "7.5 s per episode, 2 at a time")
    assert sw.time_left(rows[2:], now) is None
    table = sw.progress_table(rows, now).splitlines()
    assert table[1].rstrip().endswith("5.0 s/episode, 2 min left") and table[3].rstrip().endswith("-")


def test_a_trial_of_a_killed_sweep_is_not_running(tmp_path: Path) -> None:
    from uavsec.atomic import exclusive_lock, lock_is_held

    lock = tmp_path / ".sweep.lock"
    assert not lock_is_held(lock) and not lock.exists()  # probing creates nothing
    spec = sw.SweepSpec.build("sctpd", "0", episodes=20)
    trials = spec.trials()
    _fake_run(tmp_path / trials[0].name, [1.0, 2.0, 3.0], None)
    trials[0].status, trials[0].started_at = "running", datetime.now(timezone.utc).isoformat()
    sw.write_sweep_file(tmp_path, spec, trials, {})
    assert [r["status"] for r in sw.summarize(tmp_path)[0]] == ["pending"]  # nothing holds the sweep's lock
    with exclusive_lock(lock, "busy"):
        assert lock_is_held(lock)
        rows = sw.summarize(tmp_path)[0]
        assert [r["status"] for r in rows] == ["running"]
        assert sw.trial_pace(rows[0], datetime.now(timezone.utc) + timedelta(seconds=30)) == pytest.approx(10.0, rel=0.1)
    assert not lock_is_held(lock)


def test_bad_metrics_and_missing_sweep_are_one_line(tmp_path: Path) -> None:
    res = run_cli("sweep", "--summary", str(tmp_path))
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "sweep.json: not found" in res.stderr
    spec = sw.SweepSpec.build("sctpd", "0", episodes=2)
    trials = spec.trials()
    _fake_run(tmp_path / trials[0].name, [1.0, 2.0], None)
    metrics = tmp_path / trials[0].name / "metrics.csv"
    metrics.write_text("episode,fst_mbit,avg_cum_secrecy_mbit,avg_fairness,avg_speed\n1,oops,1,1,1\n")
    sw.write_sweep_file(tmp_path, spec, trials, {})
    with pytest.raises(UavsecError, match=r"metrics.csv: row 2 column fst_mbit"):
        sw.summarize(tmp_path)
    metrics.write_text("episode,fst_mbit,avg_cum_secrecy_mbit,avg_fairness,avg_speed\n1,inf,1,1,1\n")
    with pytest.raises(UavsecError, match=r"row 2 column fst_mbit: expected a finite number, got 'inf'"):
        sw.summarize(tmp_path)
    metrics.write_text("x\n")   # not a metrics table at all: not a trial with 0 episodes
    with pytest.raises(UavsecError, match=r"metrics.csv: missing column\(s\) episode, fst_mbit"):
        sw.summarize(tmp_path)
    res = run_cli("sweep", "--seeds", "3-1", "--out", str(tmp_path / "new"))
    assert res.returncode == 2 and res.stderr.strip() == "error: --seeds: range 3-1 runs backwards (write 1-3)"
    assert not (tmp_path / "new").exists()


# ---------------------------------------------------------------- sweep.json bookkeeping (no training)

def _touch(path: Path, mtime: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x")
    os.utime(path, (mtime, mtime))


def test_trial_state_and_status_recovery(tmp_path: Path) -> None:
    spec = sw.SweepSpec.build("sctpd", "0-3", episodes=2)
    t0, t1, t2, t3 = spec.trials()
    # t0: finished and evaluated; t1: finished, evaluation older than the policy; t2: checkpoint only; t3: nothing
    for name in ("policy.pt", "eval/summary.json", "eval/episode.mcap"):
        _touch(tmp_path / t0.name / name, 2000.0)
    _touch(tmp_path / t1.name / "policy.pt", 3000.0)
    _touch(tmp_path / t1.name / "eval/summary.json", 1000.0)
    _touch(tmp_path / t1.name / "eval/episode.mcap", 1000.0)
    _touch(tmp_path / t2.name / "checkpoint.pt", 1000.0)
    states = [sw.trial_state(tmp_path / t.name) for t in (t0, t1, t2, t3)]
    assert states == ["done", "evaluate", "resume", "fresh"]
    # sweep.json said: t0 running (parent killed), t1 done (but its eval is stale), t2 failed
    t0.status, t1.status, t2.status, t2.error, t2.attempts = "running", "done", "failed", "boom", 1
    sw.write_sweep_file(tmp_path, spec, [t0, t1, t2, t3], {})
    got = _prepare_dir(tmp_path, spec, force=False)
    # t1's evaluation is kept, not replaced without --force (a fresh clone's file times look like this too)
    assert [(t.status, t.attempts) for t in got] == [("done", 0), ("done", 0), ("failed", 1), ("pending", 0)]
    # another command on this directory: one line, nothing touched
    other = sw.SweepSpec.build("sctpd", "0-3", ["scenario.jammer_max_power=0.1,0.5"], episodes=2)
    with pytest.raises(UavsecError, match=r"holds a different sweep \(grid: --grid scenario.jammer_max_power=0.1,0.5 "
                                          r"here vs \(none\) in sweep.json\).*--force"):
        _prepare_dir(tmp_path, other, force=False)
    assert (tmp_path / t0.name / "policy.pt").exists()
    # --force starts over: the old trials' folders go
    _prepare_dir(tmp_path, other, force=True)
    assert not (tmp_path / t0.name).exists() and not (tmp_path / "sweep.json").exists()


def test_non_sweep_directory_refused(tmp_path: Path) -> None:
    (tmp_path / "something").write_text("x")
    spec = sw.SweepSpec.build("sctpd", "0", episodes=2)
    _touch(tmp_path / "sctpd-s0" / "checkpoint.pt", 1000.0)  # someone else's run where our trial would go
    with pytest.raises(UavsecError, match="is not a sweep"):
        _prepare_dir(tmp_path, spec, force=False)
    # --force: that folder is replaced (never resumed from a foreign checkpoint), other files stay
    assert [t.status for t in _prepare_dir(tmp_path, spec, force=True)] == ["pending"]
    assert not (tmp_path / "sctpd-s0").exists() and (tmp_path / "something").exists()


def test_ray_missing_message(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail
    with pytest.raises(UavsecError) as exc:
        sw.make_backend("ray", 2, None)
    assert str(exc.value) == "the ray backend needs `pip install 'uavsec[ray]'`"
    with pytest.raises(ConfigError, match="--address: only with --backend ray"):
        sw.make_backend("local", 2, "auto")


# ---------------------------------------------------------------- real trials

def _tiny_spec() -> sw.SweepSpec:
    return sw.SweepSpec.build("sctpd,ben2", "0", [], TINY, episodes=2)


def _run_layout_ok(run: Path) -> None:
    for name in ("config.toml", "clusters.json", "metrics.csv", "checkpoint.pt", "policy.pt",
                 "eval/summary.json", "eval/episode.mcap"):
        assert (run / name).exists(), name
    assert len((run / "metrics.csv").read_text().splitlines()) == 3  # header + 2 episodes


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-trial local sweep whose first trial was interrupted after 1 of 2 episodes beforehand."""
    from uavsec.stages.train import train

    out = tmp_path_factory.mktemp("sweep")
    spec = _tiny_spec()
    trials = spec.trials()
    first = trials[0]
    # as if the parent was killed while the first trial was running: sweep.json says running, 1 of 2 episodes done
    first.status, first.attempts = "running", 1
    sw.write_sweep_file(out, spec, trials, {})
    train(spec.config_of(first), out / first.name, progress=False, stop_after=1)
    assert not (out / first.name / "policy.pt").exists()
    pre = {"clusters": (out / first.name / "clusters.json").stat().st_mtime_ns,
           "row1": (out / first.name / "metrics.csv").read_text().splitlines()[1]}
    result = sw.run_sweep(spec, out, workers=2, progress=False)
    assert [t.status for t in result.trials] == ["done", "done"], [t.error for t in result.trials]
    (out.parent / f"{out.name}-pre.json").write_text(json.dumps(pre))
    return out


@pytest.mark.slow
def test_local_sweep_resumes_and_skips(local_sweep: Path) -> None:
    out = local_sweep
    pre = json.loads((out.parent / f"{out.name}-pre.json").read_text())
    first, second = [t.name for t in _tiny_spec().trials()]
    # the interrupted trial was resumed from its checkpoint, not restarted
    assert (out / first / "clusters.json").stat().st_mtime_ns == pre["clusters"]
    assert (out / first / "metrics.csv").read_text().splitlines()[1] == pre["row1"]
    for name in (first, second):
        _run_layout_ok(out / name)
    data = json.loads((out / "sweep.json").read_text())
    assert [(t["name"], t["status"], t["attempts"], t["episodes_done"], t["episodes_at_start"])
            for t in data["trials"]] == [(first, "done", 2, 2, 1), (second, "done", 1, 2, 0)]
    assert all(t["eval"]["fst_mbit"] > 0 and t["train_s"] > 0 for t in data["trials"])
    summary = list(csv.DictReader((out / "summary.csv").open()))
    ev = json.loads((out / first / "eval" / "summary.json").read_text())
    assert float(summary[0]["eval_fst_mbit"]) == ev["fst_mbit"]
    # the same sweep again: nothing is retrained or re-evaluated
    stamps = {p: p.stat().st_mtime_ns for n in (first, second) for p in
              (out / n / "policy.pt", out / n / "metrics.csv", out / n / "eval" / "summary.json")}
    result = sw.run_sweep(_tiny_spec(), out, workers=2, progress=False)
    assert [t.status for t in result.trials] == ["done", "done"]
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert [t["attempts"] for t in json.loads((out / "sweep.json").read_text())["trials"]] == [2, 1]


@pytest.mark.slow
def test_ray_backend_two_tiny_trials(local_sweep: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="ray is not installed (pip install 'uavsec[ray]')")
    result = sw.run_sweep(_tiny_spec(), tmp_path, backend="ray", workers=2, progress=False)
    assert [t.status for t in result.trials] == ["done", "done"], [t.error for t in result.trials]
    for t in result.trials:
        _run_layout_ok(tmp_path / t.name)
        # same configuration, same seed, one thread: the same numbers as on the local pool
        local = json.loads((local_sweep / t.name / "eval" / "summary.json").read_text())
        assert t.eval["fst_mbit"] == local["fst_mbit"]
    import ray

    assert not ray.is_initialized()  # the local Ray started for the sweep is shut down


@pytest.mark.slow
def test_collect_copies_done_trials_small_files_only(local_sweep: Path, tmp_path: Path) -> None:
    import shutil

    from uavsec.sweep.collect import collect_results

    src, dest = tmp_path / "sweep", tmp_path / "results"
    shutil.copytree(local_sweep, src)   # copy2: mtimes kept, so both evaluations stay current
    first, second = [t.name for t in _tiny_spec().trials()]
    # the second trial as if still training: no policy yet, sweep.json says running
    (src / second / "policy.pt").unlink()
    data = json.loads((src / "sweep.json").read_text())
    data["trials"][1] |= {"status": "running", "error": "x"}
    (src / "sweep.json").write_text(json.dumps(data))
    assert collect_results(src, dest) == [first]
    assert sorted(p.relative_to(dest / first).as_posix() for p in (dest / first).rglob("*") if p.is_file()) == \
        ["clusters.json", "config.toml", "eval/episode.mcap", "eval/summary.json", "metrics.csv", "policy.pt"]
    assert not (dest / second).exists()
    for name in ("policy.pt", "metrics.csv", "eval/episode.mcap"):
        assert (dest / first / name).read_bytes() == (src / first / name).read_bytes()
    assert sw.trial_state(dest / first) == "done"
    stored = json.loads((dest / "sweep.json").read_text())
    assert [(t["name"], t["status"], t["error"]) for t in stored["trials"]] == \
        [(first, "done", None), (second, "pending", None)]
    assert [r["trial"] for r in csv.DictReader((dest / "summary.csv").open()) if r["status"] == "done"] == [first]
    # a trial started over in the sweep keeps its collected copy; other folders in DEST are left alone
    (dest / "tour").mkdir()
    (src / first / "policy.pt").rename(src / "policy.bak")
    assert collect_results(src, dest) == []
    assert json.loads((dest / "sweep.json").read_text())["trials"][0]["status"] == "done"
    assert (dest / "tour").is_dir()
    (src / "policy.bak").rename(src / first / "policy.pt")
    # a trial whose files are done is collected before the sweep records it (trained outside the sweep)
    data["trials"][0] |= {"status": "running", "eval": {}}
    (src / "sweep.json").write_text(json.dumps(data))
    assert collect_results(src, dest) == [first]
    record = json.loads((dest / "sweep.json").read_text())["trials"][0]
    assert record["status"] == "done" and record["eval"]["fst_mbit"] == \
        json.loads((src / first / "eval" / "summary.json").read_text())["fst_mbit"]
    # one that lacks a file is not copied (the collected copy stays)
    (src / first / "clusters.json").unlink()
    assert collect_results(src, dest) == [] and (dest / first / "clusters.json").exists()
    # refusals: the sweep itself, a folder of something else, another sweep's collection
    with pytest.raises(UavsecError, match="the sweep itself"):
        collect_results(src, src)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(UavsecError, match="holds no sweep.json"):
        collect_results(src, tmp_path / "other")
    stored["spec"]["episodes"] = 99
    (dest / "sweep.json").write_text(json.dumps(stored))
    res = run_cli("sweep", "--out", str(src), "--collect", str(dest))
    assert res.returncode == 2 and "another sweep" in res.stderr and "Traceback" not in res.stderr


def test_trials_start_seed_by_seed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The scheduler hands out every scheme of seed 0 before any trial of seed 1, so a sweep cut
    short still compares all schemes at the seeds it reached, and a trial already under way before
    both (a fake backend records the order)."""
    import uavsec.sweep.runner as runner

    started: list[str] = []

    class Recorder:
        capacity = 1

        def submit(self, task: dict, gpus: float = 0) -> int:
            started.append(Path(task["run_dir"]).name)
            return len(started)

        def wait(self, handles: list, timeout: float) -> list:
            return list(handles)

        def result(self, handle: int) -> dict:
            return {"status": "failed", "error": "not run (recorder)"}

        def close(self, abort: bool = False) -> None:
            pass

    monkeypatch.setattr(runner, "make_backend", lambda *a, **k: Recorder())
    spec = sw.SweepSpec.build("sctpd,ben2", "0-1", episodes=1)
    result = sw.run_sweep(spec, tmp_path / "sw", progress=False)
    assert started == ["sctpd-s0", "ben2-s0", "sctpd-s1", "ben2-s1"]
    assert [t.name for t in result.trials] == ["sctpd-s0", "sctpd-s1", "ben2-s0", "ben2-s1"]  # sweep.json order
    assert result.count("failed") == 4
    # a trial already under way (its checkpoint) goes first when the sweep is run again (Run 7's seed 4 had
    # waited behind two new trials of seed 0)
    (tmp_path / "sw" / "ben2-s1").mkdir(exist_ok=True)
    (tmp_path / "sw" / "ben2-s1" / "checkpoint.pt").write_bytes(b"")
    started.clear()
    sw.run_sweep(spec, tmp_path / "sw", progress=False)
    assert started == ["ben2-s1", "sctpd-s0", "ben2-s0", "sctpd-s1"]


def test_a_worker_interrupted_mid_trial_starts_no_other(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C that lands inside a trial's set-up (e.g. torch's import): that trial and every later one
    the worker is handed come back pending, none failed."""
    from uavsec.sweep import backends

    def interrupted(_: dict) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(backends, "_WORKER", {"busy": False, "stop": False})
    monkeypatch.setattr(backends, "config_from_dict", interrupted)
    task = {"run_dir": str(tmp_path / "t"), "config_toml": "", "threads": 1}
    first, second = backends.run_trial(task), backends.run_trial(task)
    assert (first["status"], second["status"]) == ("pending", "pending")
    assert second["error"] == "interrupted before it started"



def test_a_busy_worker_stops_its_trial_on_the_first_signal_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stop sent to a worker and to its group arrives twice: the second must not land in the clean-up."""
    from uavsec.sweep import backends

    monkeypatch.setitem(backends._WORKER, "busy", True)
    monkeypatch.setitem(backends._WORKER, "stop", False)
    with pytest.raises(KeyboardInterrupt):
        backends._on_stop_signal(15, None)
    backends._on_stop_signal(15, None)
    assert backends._WORKER["stop"]


@pytest.mark.slow
def test_sigterm_to_the_sweep_alone_checkpoints_its_trial_and_stops(tmp_path: Path) -> None:
    """`kill PID` of a (background) sweep: it tells its worker, whose trial finishes the episode,
    checkpoints and goes back to pending; the sweep exits 130; the same command resumes it."""
    import signal
    import subprocess
    import time

    from uavsec.stages.checkpoint import load_checkpoint

    out, marker = tmp_path / "sweep", tmp_path / "held"
    sets = [a for s in TINY for a in ("--set", s)]
    args = [*UAVSEC, "sweep", "--schemes", "sctpd", "--episodes", "3", *sets, "--workers", "1", "--quiet",
            "--out", str(out)]
    proc = subprocess.Popen(args, env=cli_env(**pause_env(2, 3, marker)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 300
    while not marker.exists():   # the worker holds after slot 3 of episode 2 until it is told to stop
        assert proc.poll() is None and time.monotonic() < end, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)   # to the sweep process only, not to its group
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    trial = json.loads((out / "sweep.json").read_text())["trials"][0]
    assert trial["status"] == "pending" and "resume" in trial["error"]
    assert load_checkpoint(out / "sctpd-s0" / "checkpoint.pt")["episode"] == 2
    assert not (out / "sctpd-s0" / "policy.pt").exists()
    res = subprocess.run(args, env=cli_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert len((out / "sctpd-s0" / "metrics.csv").read_text().splitlines()) == 4   # header + 3 episodes


def test_summary_has_the_reproduction_bars_per_trial(tmp_path: Path) -> None:
    # 20 episodes -> the last 2: D1 home 1/2, D2 2/2 -> lowest D 0.5 (J's 0/2 is not a D's);
    # saturation means D1 0.01, D2 0.05, J 0.2 -> most saturated 0.2
    spec = sw.SweepSpec.build("sctpd", "0-1", episodes=20)
    trials = spec.trials()
    run = tmp_path / trials[0].name
    _fake_run(run, [1.0] * 20, 5.0)
    text = (run / "metrics.csv").read_text().splitlines()
    agents = ["arrived_D1,arrived_D2,arrived_J,saturation_D1,saturation_D2,saturation_J"]
    per_row = ["0,0,1,0.5,0.5,0.5"] * 18 + ["1,1,0,0.02,0.0,0.4", "0,1,0,0.0,0.1,0.0"]
    (run / "metrics.csv").write_text("\n".join(f"{a},{b}" for a, b in zip(text, agents + per_row)) + "\n")
    _fake_run(tmp_path / trials[1].name, [1.0] * 20, None)   # a table without per-agent columns
    trials[0].status = "done"
    sw.write_sweep_file(tmp_path, spec, trials, {})
    rows, agg = sw.summarize(tmp_path)
    assert rows[0]["train_min_d_home"] == 0.5 and rows[0]["train_max_saturation"] == pytest.approx(0.2)
    assert rows[1]["train_min_d_home"] is None and rows[1]["train_max_saturation"] is None
    summary = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert summary[0]["train_min_d_home"] == "0.5" and summary[1]["train_max_saturation"] == ""
    assert agg[0]["train_min_d_home_mean"] == 0.5
    table = sw.progress_table(rows).splitlines()
    assert "D home (min)" in table[0] and " 50% " in table[1] and " 20.0% " in table[1]
    # a bad per-agent cell is named, like a bad FST
    (run / "metrics.csv").write_text((run / "metrics.csv").read_text().replace("0.02,0.0,0.4", "0.02,x,0.4"))
    with pytest.raises(InputFileError, match=r"row 20 column saturation_D2"):
        sw.summarize(tmp_path)
