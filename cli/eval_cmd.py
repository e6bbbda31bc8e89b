"""`uavsec eval`: fly a scripted plan (later also trained policies) and log every slot."""
from __future__ import annotations

from pathlib import Path

import click

from uavsec.clustering import save_clustering

from .common import config_options, echo_path, resolve_config


def _headline(summary: dict) -> str:
    fair = ", ".join(f"{k} {v:.3f}" for k, v in summary["final_fairness"].items())
    arrived = ", ".join(f"{a} {'yes' if u['arrived'] else 'no'}" for a, u in summary["uavs"].items())
    return (f"slots {summary['slots']} (ended by {summary['ended_by']})  FST {summary['fst_mbit']:.1f} Mbit  "
            f"total ST {summary['total_secrecy_mbit']:.1f} Mbit\nfinal Jain index: {fair}\narrived: {arrived}")


@click.command("eval")
@click.option("--plan", "plan_path", type=click.Path(dir_okay=False), default=None,
              help="Plan CSV with columns slot,uav,speed,heading,power (one row per slot from 1 and UAV "
                   "D1..DM, J; speed m/s, heading rad, power W). See examples/tour_plan.csv.")
@config_options
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Folder for episode.mcap, summary.json and clusters.json.")
@click.option("--force", is_flag=True, help="Replace an existing DIR/episode.mcap.")
def command(plan_path: str | None, config_path: str | None, overrides: tuple[str, ...], out_dir: str,
            force: bool) -> None:
    """Evaluate a scripted plan: fly it through the paper's physics and log every slot.

    The episode ends at the plan's last slot or when every UAV's energy is spent,
    whichever comes first. Writes DIR/episode.mcap (per-slot log, opens in
    Foxglove; export it with `uavsec export`), DIR/summary.json (FST, total secrecy
    throughput, fairness, energy, arrival, violations) and DIR/clusters.json.

    \b
    Example:
      uavsec eval --plan examples/tour_plan.csv --out runs/tour
    """
    from uavsec.evaluate import MCAP_NAME, SUMMARY_NAME, check_can_write, evaluate_plan
    from uavsec.plan import read_plan
    from uavsec.scenario import build_scenario

    if plan_path is None:
        raise click.UsageError("give --plan PLAN.csv (a plan to evaluate)")
    cfg = resolve_config(config_path, overrides)
    plan = read_plan(plan_path, cfg)          # a bad plan fails here, before anything is written
    check_can_write(out_dir, force)
    scenario = build_scenario(cfg)
    out = Path(out_dir)
    save_clustering(scenario.clustering, out / "clusters.json")
    summary = evaluate_plan(cfg, plan, out, clustering=scenario.clustering, force=force)
    echo_path("episode log", out / MCAP_NAME)
    echo_path("summary", out / SUMMARY_NAME)
    echo_path("clusters", out / "clusters.json")
    click.echo(_headline(summary))
