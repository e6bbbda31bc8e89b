"""`uavsec export`: an episode log (MCAP) as two tables, uav_slots and user_slots."""
from __future__ import annotations

import warnings

import click

from .common import echo_path


@click.command("export")
@click.argument("mcap_file", metavar="FILE.mcap", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["csv", "parquet"]), default="csv", show_default=True,
              help="Table format.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Folder for uav_slots.<fmt> and user_slots.<fmt>.")
@click.option("--force", is_flag=True, help="Replace tables of this format already in --out.")
def command(mcap_file: str, fmt: str, out_dir: str, force: bool) -> None:
    """Export an episode log to uav_slots and user_slots tables.

    \b
    uav_slots:  slot,uav,x,y,speed,heading,power_w,energy_j,accel_violation,
                distance_violation,scheduled_user,secrecy_rate_mbps,fairness_index,
                fairness_met   (slot 0 = start state; one row per D1..DM, J, E)
    user_slots: slot,user,cluster,x,y,secrecy_rate_mbps,fairness_factor,
                cum_secrecy_mbit,scheduled   (slots from 1)

    A log whose writer was killed (episode.mcap.partial) is read up to its last
    flushed chunk, with a warning. Tables already in --out are kept unless
    --force is given.
    """
    from uavsec.runfiles.export import export_tables
    from uavsec.runfiles.telemetry_read import TruncatedLogWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedLogWarning)
        paths = export_tables(mcap_file, fmt, out_dir, force)
    for w in caught:
        if issubclass(w.category, TruncatedLogWarning):
            click.echo(f"warning: {w.message}", err=True)
    for p in paths:
        echo_path(p.stem, p)
