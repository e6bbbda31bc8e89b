"""Shared CLI pieces: configuration options and the one-line error contract."""
from __future__ import annotations

from typing import Any, Callable

import click

from uavsec.config import Config, load_config


def config_options(func: Callable) -> Callable:
    """Add ``--config FILE`` and repeatable ``--set KEY=VALUE`` to a command."""
    func = click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                        help="Override one field, e.g. --set scenario.num_users=20 (repeatable; value read as TOML).")(func)
    func = click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
                        help="TOML configuration file (see `uavsec config show`).")(func)
    return func


def resolve_config(config_path: str | None, overrides: tuple[str, ...], **fixed: Any) -> Config:
    """Load the configuration; ``fixed`` sets top-level fields given as their own options (scheme, seed)."""
    extra = [f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in fixed.items() if v is not None]
    extra = [e.replace("'", '"') for e in extra]
    return load_config(config_path, list(overrides) + extra)


def echo_path(label: str, path: Any) -> None:
    click.echo(f"{label:<14} {path}")
