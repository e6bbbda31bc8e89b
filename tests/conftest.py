"""Helpers shared by the test files (import them with ``from conftest import ...``).

- :func:`cli_in_process`: the console entry point in this process (monkeypatch + capsys), so a
  traceback surfaces as an exception;
- :func:`cli_subprocess`: ``python -m uavsec.cli.main`` in a child process;
- :func:`cli_env`: the environment for a child ``uavsec`` (no debug tracebacks, no test hooks);
- :func:`pause_env`: what :func:`cli_env` adds so that a child ``uavsec`` holds its training after a chosen slot
  (``tests/hooks/sitecustomize.py`` injects the hold into :func:`uavsec.stages.train.train`);
- :data:`TINY`: the tiny training configuration; :func:`plan_text`: a small plan CSV;
- fixtures built once per test run: ``tiny_config`` (:data:`TINY` loaded) and ``tiny_run`` (a finished
  2-episode sctpd run of it; read it only, copy it into ``tmp_path`` to change it: the session checks);
- :func:`flat_tensors`: every tensor of a nested state, for comparing checkpoints and policies;
- :func:`module_from_file`: a script that is not in a package (``examples/``, ``tests/data/``), imported.
"""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from uavsec.config import Config, load_config, with_overrides
from uavsec.stages.train import train

UAVSEC = [sys.executable, "-m", "uavsec.cli.main"]
EXE = Path(sys.executable).with_name("uavsec")   # the installed console script
HOOKS = Path(__file__).resolve().parent / "hooks"  # sitecustomize.py: the crash tests' pause (pause_env)
# the tiny training configuration (--set / load_config overrides) the training, resume and CLI tests share
TINY = ["scenario.e_max=2000.0", "train.batch_size=32", "train.buffer_size=600", "train.learning_starts=32",
        "train.hidden=[32, 32]", "train.checkpoint_every=2", "train.threads=1"]


TINY_RUN_EPISODES = 2   # tiny_run: every metrics row and the final policy.pt of a short run


@pytest.fixture(scope="session")
def tiny_config() -> Config:
    """:data:`TINY` as a configuration (a frozen :class:`Config`: sharing it is safe)."""
    return load_config(None, TINY)


def _fingerprint(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="session")
def tiny_run(tiny_config: Config, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished sctpd run of :data:`TINY` (:data:`TINY_RUN_EPISODES` episodes), trained once per test run
    for the tests that only read a trained run; one that changes a run copies it first. The session ends
    with a check that nobody wrote into it."""
    cfg = with_overrides(tiny_config, {"train": {"episodes": TINY_RUN_EPISODES}})
    run = train(cfg, tmp_path_factory.mktemp("tiny") / "sctpd", progress=False)
    before = _fingerprint(run)
    yield run
    assert _fingerprint(run) == before, "a test wrote into the shared tiny_run: copy it to tmp_path first"


REPO = Path(__file__).resolve().parents[1]


def module_from_file(path: Path):
    """The Python file ``path`` imported as a module of its own name (for scripts outside the package), as
    running it would: its folder importable (examples/_cli.py), the module registered (dataclasses need it)."""
    if str(path.parent) not in sys.path:
        sys.path.append(str(path.parent))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def cli_env(**extra: str) -> dict[str, str]:
    """This process's environment without ``UAVSEC_DEBUG`` (one-line errors) and without the
    crash tests' ``UAVSEC_TEST_*`` hooks, plus ``extra``."""
    keep = {k: v for k, v in os.environ.items() if k != "UAVSEC_DEBUG" and not k.startswith("UAVSEC_TEST_")}
    return keep | extra


def pause_env(episode: int, slot: int, marker: Path) -> dict[str, str]:
    """Environment for a child ``uavsec`` (and the sweep workers it spawns) whose training holds right after
    ``slot`` of ``episode`` (1-based) and creates ``marker``, until a signal asks it to stop."""
    path = os.pathsep.join(p for p in (str(HOOKS), os.environ.get("PYTHONPATH", "")) if p)
    return {"UAVSEC_TEST_PAUSE": f"{episode}:{slot}", "UAVSEC_TEST_PAUSE_MARKER": str(marker), "PYTHONPATH": path}


def plan_text(n: int = 3, agents: tuple[str, ...] = ("D1", "D2", "J"), rows: list[str] | None = None) -> str:
    """A plan CSV of ``n`` slots flying every agent of ``agents`` at one command (J at 0.3 of its power), plus
    ``rows`` as they are."""
    lines = ["slot,uav,speed,heading,power"]
    for s in range(1, n + 1):
        lines += [f"{s},{a},3.0,0.5,{0.3 if a == 'J' else 1.0}" for a in agents]
    return "\n".join(lines + (rows or [])) + "\n"


def cli_in_process(args: list[str], monkeypatch: pytest.MonkeyPatch,
                   capsys: pytest.CaptureFixture) -> tuple[int, str, str]:
    """The console entry point in-process: (exit code, stdout, stderr)."""
    from uavsec.cli.main import main

    monkeypatch.delenv("UAVSEC_DEBUG", raising=False)
    monkeypatch.setattr(sys, "argv", ["uavsec", *args])
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    out = capsys.readouterr()
    return code, out.out, out.err


def cli_subprocess(*args: str, cwd: Path | None = None, timeout: float | None = None) -> subprocess.CompletedProcess:
    """``uavsec ARGS`` in a child process (text output captured, environment from :func:`cli_env`)."""
    return subprocess.run([*UAVSEC, *args], capture_output=True, text=True, cwd=cwd, env=cli_env(), timeout=timeout)


def flat_tensors(state: object) -> list[torch.Tensor]:
    """Every tensor of a nested state, in a fixed order (dict keys sorted; numbers as 0-d tensors)."""
    if isinstance(state, torch.Tensor):
        return [state]
    if isinstance(state, dict):
        return [t for k in sorted(state, key=str) for t in flat_tensors(state[k])]
    if isinstance(state, (list, tuple)):
        return [t for v in state for t in flat_tensors(v)]
    if isinstance(state, (int, float)):
        return [torch.tensor(state)]
    return []
