"""`uavsec config`: show and check configurations."""
from __future__ import annotations

import click

from uavsec.config import SCHEMES, to_toml

from .common import config_options, resolve_config


@click.group("config")
def command() -> None:
    """Show or check the resolved configuration (scenario, rewards, training)."""


@command.command("show")
@config_options
@click.option("--scheme", type=click.Choice(SCHEMES), default=None, help="Scheme to resolve for.")
def show(config_path: str | None, overrides: tuple[str, ...], scheme: str | None) -> None:
    """Print the resolved configuration as TOML with unit and provenance comments.

    The output is a valid config file: `uavsec config show > my.toml`, edit, and
    pass it back with --config my.toml.
    """
    click.echo(to_toml(resolve_config(config_path, overrides, scheme=scheme)), nl=False)


@command.command("check")
@config_options
def check(config_path: str | None, overrides: tuple[str, ...]) -> None:
    """Validate a configuration; prints 'ok' or one line per problem (exit 2)."""
    resolve_config(config_path, overrides)
    click.echo("ok")
