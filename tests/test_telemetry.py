"""The MCAP episode log: topics, Foxglove scene messages, crash safety, bad files."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from uavsec.cli.main import main
from uavsec.config import load_config
from uavsec.env import SecureUavEnv
from uavsec.errors import InputFileError
from uavsec.stages.metrics import run_episode
from uavsec.stages.plan_csv import plan_policy, read_plan
from uavsec.model.scenario import build_scenario
from uavsec.runfiles.telemetry import EpisodeLogWriter
from uavsec.runfiles.telemetry_read import TruncatedLogWarning, read_slots

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "tour_plan.csv"
SLOTS = 30

# Required fields of the official Foxglove JSON schema, copied as lists from
# foxglove/foxglove-sdk, schemas/jsonschema/SceneUpdate.json (commit 40ea5eb; the same
# schema ships in the npm package @foxglove/schemas, export "jsonschema"):
REQUIRED = {
    "SceneUpdate": ["deletions", "entities"],
    "SceneEntity": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows", "cubes",
                    "spheres", "cylinders", "lines", "triangles", "texts", "models"],
    "SceneEntityDeletion": ["timestamp", "type", "id"],
    "KeyValuePair": ["key", "value"],
    "SpherePrimitive": ["pose", "size", "color"],
    "CubePrimitive": ["pose", "size", "color"],
    "LinePrimitive": ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"],
    "TextPrimitive": ["pose", "billboard", "font_size", "scale_invariant", "color", "text"],
    "Pose": ["position", "orientation"],
    "Vector3": ["x", "y", "z"],
    "Point3": ["x", "y", "z"],
    "Quaternion": ["x", "y", "z", "w"],
    "Color": ["r", "g", "b", "a"],
}
LINE_TYPES = {0, 1, 2}       # foxglove.LineType: LINE_STRIP, LINE_LOOP, LINE_LIST
DELETION_TYPES = {0, 1}      # foxglove.SceneEntityDeletionType: MATCHING_ID, ALL


def has(obj: dict, kind: str) -> None:
    missing = [f for f in REQUIRED[kind] if f not in obj]
    assert not missing, f"{kind} lacks {missing}"


def check_time(t: dict) -> None:
    assert set(t) == {"sec", "nsec"} and all(isinstance(v, int) for v in t.values()) and 0 <= t["nsec"] < 10**9


def check_pose(p: dict) -> None:
    has(p, "Pose")
    has(p["position"], "Vector3")
    has(p["orientation"], "Quaternion")


def check_scene(msg: dict) -> None:
    has(msg, "SceneUpdate")
    for d in msg["deletions"]:
        has(d, "SceneEntityDeletion")
        check_time(d["timestamp"])
        assert d["type"] in DELETION_TYPES
    for ent in msg["entities"]:
        has(ent, "SceneEntity")
        check_time(ent["timestamp"])
        check_time(ent["lifetime"])
        assert isinstance(ent["frame_id"], str) and isinstance(ent["frame_locked"], bool)
        for kv in ent["metadata"]:
            has(kv, "KeyValuePair")
        for kind, key in (("SpherePrimitive", "spheres"), ("CubePrimitive", "cubes")):
            for prim in ent[key]:
                has(prim, kind)
                check_pose(prim["pose"])
                has(prim["size"], "Vector3")
                has(prim["color"], "Color")
        for line in ent["lines"]:
            has(line, "LinePrimitive")
            assert isinstance(line["type"], int) and line["type"] in LINE_TYPES  # enums as integers
            check_pose(line["pose"])
            has(line["color"], "Color")
            for pt in line["points"]:
                has(pt, "Point3")
            for c in line["colors"]:
                has(c, "Color")
        for text in ent["texts"]:
            has(text, "TextPrimitive")
            check_pose(text["pose"])
        assert ent["arrows"] == [] and ent["cylinders"] == [] and ent["triangles"] == [] and ent["models"] == []


def fly(path: Path, slots: int = SLOTS) -> Path:
    cfg = load_config()
    plan = read_plan(EXAMPLE, cfg)
    env = SecureUavEnv(cfg, build_scenario(cfg))
    env.reset()
    with EpisodeLogWriter(path, env) as log:
        log.write_start()
        run_episode(env, plan_policy(plan), on_slot=log.write, max_slots=slots)
    return path


@pytest.fixture(scope="module")
def log_file(tmp_path_factory) -> Path:
    return fly(tmp_path_factory.mktemp("log") / "episode.mcap")


def test_complete_log_reads_without_warning(log_file):
    assert not log_file.with_name("episode.mcap.partial").exists()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        meta, slots = read_slots(log_file)
    assert [s["slot"] for s in slots] == list(range(SLOTS + 1))
    assert meta["agents"] == ["D1", "D2", "J"] and meta["nodes"] == ["D1", "D2", "J", "E"]
    assert meta["scheme"] == "sctpd" and "[scenario]" in meta["config_toml"]
    assert meta["clusters"]["U1"] == "D1" and meta["clusters"]["U6"] == "D2"
    s0 = {u["name"]: u for u in slots[0]["uavs"]}
    assert s0["D1"]["energy_j"] == 13000.0 and (s0["D1"]["x"], s0["D1"]["y"]) == (200.0, 0.0)
    assert s0["J"]["speed"] == 0.0 and (s0["E"]["x"], s0["E"]["y"]) == (0.0, 300.0)
    assert s0["E"]["power_w"] is None and s0["D1"]["scheduled_user"] == ""
    s5 = {u["name"]: u for u in slots[5]["uavs"]}
    assert s5["D1"]["scheduled_user"].startswith("U") and s5["D1"]["secrecy_rate_mbps"] > 0
    assert len(slots[5]["users"]) == 10


def test_meta_config_round_trips(log_file, tmp_path):
    meta, _ = read_slots(log_file)
    p = tmp_path / "c.toml"
    p.write_text(meta["config_toml"])
    assert load_config(p) == load_config()


def test_topics_schemas_and_log_times(log_file):
    with open(log_file, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        schemas = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id]
                   for c in summary.channels}
        assert schemas["/uavsec/scene"].name == "foxglove.SceneUpdate"
        assert all(s.encoding == "jsonschema" for s in schemas.values())
        assert all(ch.message_encoding == "json" for ch in summary.channels.values())
        json.loads(schemas["/uavsec/scene"].data)  # a JSON schema document
        times = {"/uavsec/slot": [], "/uavsec/scene": [], "/uavsec/meta": []}
        scenes = []
        for _, ch, msg in reader.iter_messages():
            times[ch.topic].append(msg.log_time)
            data = json.loads(msg.data)
            if ch.topic == "/uavsec/slot":
                assert msg.log_time == data["slot"] * 1_000_000_000       # slot n -> n s
                assert data["time"] == {"sec": data["slot"], "nsec": 0}
            if ch.topic == "/uavsec/scene":
                scenes.append((msg.log_time, data))
    assert times["/uavsec/meta"] == [0]
    assert times["/uavsec/scene"] == times["/uavsec/slot"] == [n * 10**9 for n in range(SLOTS + 1)]
    for t, scene in scenes:
        check_scene(scene)
        assert all(e["timestamp"] == {"sec": t // 10**9, "nsec": 0} for e in scene["entities"])


def test_scene_content(log_file):
    with open(log_file, "rb") as fh:
        scenes = [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=["/uavsec/scene"])]
    _, slots = read_slots(log_file)
    last = {e["id"]: e for e in scenes[-1]["entities"]}
    assert {"uav/D1", "uav/D2", "uav/J", "uav/E", "users", "trajectories"} <= set(last)
    colour = {k: last[f"uav/{k}"]["spheres"][0]["color"] for k in ("D1", "J", "E")}
    assert colour["E"] != colour["D1"] and colour["E"] != colour["J"]
    # users as cubes, coloured by whether they were scheduled in this slot
    cubes = last["users"]["cubes"]
    served = [u["scheduled"] for u in slots[-1]["users"]]
    assert len(cubes) == 10 and sum(served) == 2
    assert len({json.dumps(c["color"]) for c, s in zip(cubes, served) if s}) == 1
    assert {json.dumps(c["color"]) for c, s in zip(cubes, served) if s}.isdisjoint(
        {json.dumps(c["color"]) for c, s in zip(cubes, served) if not s})
    # trajectories: one line strip per node through every position so far
    strips = [ln for ln in last["trajectories"]["lines"] if ln["type"] == 0]
    assert len(strips) == 4 and all(len(s["points"]) == SLOTS + 1 for s in strips)
    d1 = {u["name"]: u for u in slots[-1]["uavs"]}["D1"]
    assert strips[0]["points"][-1]["x"] == pytest.approx(d1["x"])
    sphere = last["uav/D1"]["spheres"][0]["pose"]["position"]
    assert (sphere["x"], sphere["y"], sphere["z"]) == pytest.approx((d1["x"], d1["y"], 70.0))


KILL_SCRIPT = textwrap.dedent("""
    import os, signal, sys
    from uavsec.config import load_config
    from uavsec.env import SecureUavEnv
    from uavsec.stages.plan_csv import plan_policy, read_plan
    from uavsec.model.scenario import build_scenario
    from uavsec.runfiles.telemetry import EpisodeLogWriter
    cfg = load_config()
    plan = read_plan(sys.argv[2], cfg)
    env = SecureUavEnv(cfg, build_scenario(cfg))
    env.reset()
    log = EpisodeLogWriter(sys.argv[1], env, flush_every=5)
    log.write_start()
    policy = plan_policy(plan)
    obs = env.observe()
    for _ in range(23):
        obs, rec = env.step(*policy(obs))
        log.write(rec)
    os.kill(os.getpid(), signal.SIGKILL)   # killed mid-episode: no close(), no summary
""")


def test_killed_writer_leaves_partial_file_readable_to_last_flush(tmp_path):
    target = tmp_path / "episode.mcap"
    res = subprocess.run([sys.executable, "-c", KILL_SCRIPT, str(target), str(EXAMPLE)], timeout=120)
    assert res.returncode == -signal.SIGKILL
    partial = tmp_path / "episode.mcap.partial"
    assert partial.exists() and not target.exists()
    with pytest.warns(TruncatedLogWarning, match="up to slot 20"):
        meta, slots = read_slots(partial)
    # flushed after slots 0, 5, 10, 15, 20: slots 21-23 were still in the open chunk
    assert [s["slot"] for s in slots] == list(range(21))
    assert meta["agents"] == ["D1", "D2", "J"]


def test_truncated_copies_read_linearly(log_file, tmp_path):
    data = log_file.read_bytes()
    _, full = read_slots(log_file)
    counts = []
    for frac in (0.35, 0.6, 0.85, 0.999):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        with pytest.warns(TruncatedLogWarning, match="read linearly up to slot"):
            _, slots = read_slots(cut)
        assert [s["slot"] for s in slots] == list(range(len(slots)))
        assert slots == full[: len(slots)]
        counts.append(len(slots))
    assert counts == sorted(counts) and counts[0] >= 1 and counts[-1] >= SLOTS - 5


def test_a_damaged_finished_log_is_refused_not_read_in_part(log_file, tmp_path):
    data = bytearray(log_file.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 200] = bytes(b ^ 0xFF for b in data[mid:mid + 200])   # its end (summary, magic) intact
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match="flipped.mcap: a finished episode log, but damaged"):
        read_slots(bad)


def test_truncated_before_first_chunk(log_file, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log_file.read_bytes()[:100])
    with pytest.raises(InputFileError, match="no /uavsec/meta message"):
        read_slots(cut)


def test_not_an_mcap_and_missing_topics(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_text("slot,uav\n1,D1\n")
    with pytest.raises(InputFileError, match="not an MCAP file"):
        read_slots(bad)
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(InputFileError, match="not an MCAP file"):
        read_slots(tmp_path / "empty.mcap")
    with pytest.raises(InputFileError, match="not found"):
        read_slots(tmp_path / "nope.mcap")
    other = tmp_path / "other.mcap"
    with open(other, "wb") as fh:
        w = Writer(fh)
        w.start()
        channel = w.register_channel("/other", "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(channel, log_time=0, publish_time=0, data=b"{}")
        w.finish()
    with pytest.raises(InputFileError, match="no /uavsec/meta"):
        read_slots(other)


def test_exception_inside_with_keeps_partial_name_but_readable(tmp_path):
    cfg = load_config()
    env = SecureUavEnv(cfg, build_scenario(cfg))
    env.reset()
    target = tmp_path / "episode.mcap"
    with pytest.raises(RuntimeError):
        with EpisodeLogWriter(target, env) as log:
            log.write_start()
            for _ in range(3):
                _, rec = env.step(np.full(3, 2.0), np.zeros(3), env.p_max)
                log.write(rec)
            raise RuntimeError("boom")
    assert not target.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, slots = read_slots(tmp_path / "episode.mcap.partial")
    assert [s["slot"] for s in slots] == [0, 1, 2, 3]


def test_export_cli_warns_on_killed_log(log_file, tmp_path, monkeypatch, capsys):
    cut = tmp_path / "episode.mcap.partial"
    cut.write_bytes(log_file.read_bytes()[: int(os.path.getsize(log_file) * 0.7)])
    monkeypatch.setattr(sys, "argv", ["uavsec", "export", str(cut), "--format", "csv", "--out", str(tmp_path / "t")])
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    assert code == 0
    assert len(out.err.strip().splitlines()) == 1 and out.err.startswith("warning: ")
    assert (tmp_path / "t" / "uav_slots.csv").is_file() and (tmp_path / "t" / "user_slots.csv").is_file()
