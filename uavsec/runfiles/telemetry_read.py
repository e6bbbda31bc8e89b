"""Reading the per-slot episode log (MCAP) that :mod:`uavsec.runfiles.telemetry` writes.

Reading imports neither the environment nor the writer, so figures, ``uavsec
export`` and the claims check can read a run's ``eval/episode.mcap`` without
loading the simulator. Topics and messages: see :mod:`uavsec.runfiles.telemetry`.
"""
from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from ..errors import InputFileError

TOPIC_META, TOPIC_SLOT, TOPIC_SCENE = "/uavsec/meta", "/uavsec/slot", "/uavsec/scene"
PARTIAL_SUFFIX = ".partial"
MCAP_MAGIC = b"\x89MCAP0\r\n"
LOG_FORMAT = "uavsec-episode-log/1"


class TruncatedLogWarning(UserWarning):
    """An MCAP log was read linearly because it has no usable summary (a killed writer)."""


def _decode(path: Path, topic: str, data: bytes) -> dict:
    try:
        out = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: a {topic} message is not valid JSON ({exc})") from None
    if not isinstance(out, dict):
        raise InputFileError(f"{path}: a {topic} message is not a JSON object")
    return out


def _read_indexed(fh: io.BufferedReader, path: Path) -> list[tuple[str, bytes]] | None:
    """Messages via the summary and chunk index; None if the file has no end (a killed writer, a cut copy:
    read linearly instead). A file that ends as a finished log but does not read back is damaged: refused."""
    fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
    if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return None
    fh.seek(0)
    try:
        reader = make_reader(fh, validate_crcs=True)
        if reader.get_summary() is None:
            return None
        return [(ch.topic, msg.data) for _, ch, msg in reader.iter_messages(topics=[TOPIC_META, TOPIC_SLOT])]
    except Exception as exc:  # noqa: BLE001 - the mcap library raises many kinds for damaged records
        raise InputFileError(f"{path}: a finished episode log, but damaged ({exc.__class__.__name__}: "
                             f"{str(exc).splitlines()[0][:100] if str(exc) else 'unreadable'}); evaluate again") from None


def _read_linear(fh: io.BufferedReader) -> list[tuple[str, bytes]]:
    """Messages of every complete chunk from the start, stopping at the first damaged record."""
    fh.seek(0)
    topics: dict[int, str] = {}
    out: list[tuple[str, bytes]] = []
    try:
        for rec in StreamReader(fh, validate_crcs=True).records:
            if isinstance(rec, Channel):
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message) and topics.get(rec.channel_id) in (TOPIC_META, TOPIC_SLOT):
                out.append((topics[rec.channel_id], rec.data))
    except Exception:  # noqa: BLE001 - a truncated/damaged tail ends the linear read by design
        pass
    return out


def read_slots(path: str | Path) -> tuple[dict, list[dict]]:
    """Read an episode log: (meta, slot messages sorted by slot, slot 0 first).

    Uses the summary and index when present; otherwise (a killed writer, a cut
    copy: no end magic, or no summary) reads linearly up to the last complete chunk
    and warns (:class:`TruncatedLogWarning`) up to which slot it read. A file that
    ends as a finished log but does not read back (damaged records) is refused.
    """
    path = Path(path)
    try:
        fh = open(path, "rb")
    except FileNotFoundError:
        raise InputFileError(f"{path}: episode log not found") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read the episode log ({exc.strerror})") from None
    with fh:
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise InputFileError(f"{path}: not an MCAP file (no MCAP magic); expected a uavsec episode log")
        msgs = _read_indexed(fh, path)
        complete = msgs is not None
        if msgs is None:
            msgs = _read_linear(fh)
    metas = [_decode(path, t, d) for t, d in msgs if t == TOPIC_META]
    if not metas:
        raise InputFileError(f"{path}: no {TOPIC_META} message (truncated before its first chunk, "
                             "or not a uavsec episode log)")
    meta = metas[0]
    if meta.get("format") != LOG_FORMAT or "nodes" not in meta:
        raise InputFileError(f"{path}: {TOPIC_META} is not a uavsec episode log header (format {meta.get('format')!r})")
    by_slot: dict[int, dict] = {}
    for t, d in msgs:
        if t == TOPIC_SLOT:
            m = _decode(path, t, d)
            if not isinstance(m.get("slot"), int) or not isinstance(m.get("uavs"), list):
                raise InputFileError(f"{path}: a {TOPIC_SLOT} message lacks 'slot' or 'uavs'")
            by_slot[m["slot"]] = m
    if not by_slot:
        raise InputFileError(f"{path}: no {TOPIC_SLOT} messages (truncated before the first slot was flushed)")
    slots = [by_slot[k] for k in sorted(by_slot)]
    if not complete:
        warnings.warn(f"{path}: no usable summary (writer killed or file truncated); read linearly up to "
                      f"slot {slots[-1]['slot']} ({len(slots)} slot messages)", TruncatedLogWarning, stacklevel=2)
    return meta, slots
