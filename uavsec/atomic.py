"""Files: atomic outputs (write into a temporary sibling, then rename into place) and checked reads.

A crash or a bad input therefore never leaves a half-written file or folder, and a
missing or malformed input is one line that names the file. A base module beside ``errors``:
the clustering stage, the learner and every layer above write through it.
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator

from .errors import InputFileError, UavsecError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def file_in_the_way(path: str | Path) -> Path | None:
    """The first of ``path``'s ancestors (or ``path`` itself) that exists but is not a folder."""
    path = Path(path)
    for p in reversed([path, *path.parents]):
        if p.exists() and not p.is_dir():
            return p
    return None


def check_folder(path: str | Path, purpose: str = "") -> None:
    """Refuse (one UavsecError line) a folder that cannot be created or written, before anything is written.

    Creates nothing: a missing folder is fine when its nearest existing ancestor is writable.
    """
    path = Path(path)
    for_what = f" for {purpose}" if purpose else ""
    blocker = file_in_the_way(path)
    if blocker is not None:
        raise UavsecError(f"{blocker}: is a file, but a folder is needed here{for_what} ({path})")
    existing = next(p for p in [path, *path.parents] if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UavsecError(f"{existing}: folder is not writable{for_what}")


def _check_parent(path: Path) -> None:
    parent = path.parent
    check_folder(parent, path.name)
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UavsecError(f"{parent}: cannot create folder ({exc.strerror})") from None
    if not os.access(parent, os.W_OK):
        raise UavsecError(f"{parent}: folder is not writable")


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    _check_parent(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


@contextlib.contextmanager
def atomic_dir(path: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces ``path``.

    An existing ``path`` is only replaced when ``force`` is set.
    """
    path = Path(path)
    if path.exists() and not force:
        raise UavsecError(f"{path}: already exists; pass --force to replace it")
    if path.exists() and not path.is_dir():
        raise UavsecError(f"{path}: is a file, but a folder is needed here")
    _check_parent(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        if path.exists():
            old = path.with_name(f".{path.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def exclusive_lock(lock_file: str | Path, busy: str) -> Iterator[None]:
    """Hold an advisory lock on ``lock_file`` (created if missing) for the block; when another process
    holds it, one :class:`UavsecError` line ``busy``. The lock goes with the process (also on SIGKILL)."""
    try:
        import fcntl  # noqa: PLC0415
    except ImportError:  # pragma: no cover (not POSIX)
        yield
        return
    with open(lock_file, "a") as fh:   # "a": an existing lock file is not touched
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise UavsecError(busy) from None
        yield


def lock_is_held(lock_file: str | Path) -> bool:
    """Whether a process holds :func:`exclusive_lock` on ``lock_file`` now (False if the file is missing).
    Probes with a shared lock, released at once, so it never blocks and never creates the file."""
    try:
        import fcntl  # noqa: PLC0415
    except ImportError:  # pragma: no cover (not POSIX)
        return False
    try:
        with open(lock_file, "rb") as fh:
            fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    return False


def read_json(path: str | Path, missing: str | None = None) -> Any:
    """The parsed JSON file ``path``; a one-line :class:`InputFileError` naming it if it is
    missing (followed by the hint ``missing``) or is not valid JSON."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputFileError(f"{path}: not found" + (f"; {missing}" if missing else "")) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: not valid JSON ({exc})") from None
