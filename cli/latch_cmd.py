"""`uavsec latch`: what the fairness latch (eqn:4.17) is worth along a plan, and to a discounting learner."""
from __future__ import annotations

import click

from .common import config_options, echo_path, resolve_config

DEFAULT_AT = "1,10,20,30,40,50"


def _numbers(text: str, what: str, cast: type) -> list:
    try:
        return [cast(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated numbers, got {text!r}", param_hint=what) from None


@click.command("latch")
@click.option("--plan", "plan_path", required=True, type=click.Path(dir_okay=False),
              help="Plan CSV (slot,uav,speed,heading,power), e.g. the plan.csv that `uavsec optimise` wrote.")
@config_options
@click.option("--gamma", "gammas", default="0.9", show_default=True, metavar="G[,G...]",
              help="Discount factors to value the latch's gain with (the paper's train.gamma is 0.9).")
@click.option("--at", "at", default=DEFAULT_AT, show_default=True, metavar="SLOT[,SLOT...]",
              help="Slots at which to give the discounted worth (each D's latch slot is added; slots outside "
                   "the flown episode are left out).")
@click.option("--out", "out_file", default=None, type=click.Path(dir_okay=False),
              help="Also write the tables to this Markdown file (atomically).")
def command(plan_path: str, config_path: str | None, overrides: tuple[str, ...], gammas: str, at: str,
            out_file: str | None) -> None:
    """Fly a plan with the fairness latch and with it disabled; print what the latch adds.

    The latch (eqn:4.17) changes only the fairness factors and the schedule, so both
    flights have the same trajectories; the difference of each D's FST is the
    latch's gain. Discounted with gamma to an earlier slot n (sum of
    gamma^(n'-n) times the gain at n'), it is what the latch is worth to a learner
    deciding at slot n, e.g. whether a detour to a far user pays.

    \b
    Examples:
      uavsec latch --plan figures/paper5/data/optimised/plan.csv \\
                   --config figures/paper5/data/optimised/config.toml --gamma 0.9,0.99
      uavsec latch --plan examples/tour_plan.csv --at 1,25,50,75
    """
    from uavsec.atomic import write_text_atomic
    from uavsec.model.scenario import build_scenario
    from uavsec.stages.latch import latch_table, latch_value
    from uavsec.stages.plan_csv import read_plan

    gamma_list = _numbers(gammas, "--gamma", float)
    if not gamma_list or not all(0 <= g <= 1 for g in gamma_list):
        raise click.BadParameter(f"each must be in [0, 1], got {gammas!r}", param_hint="--gamma")
    slots = _numbers(at, "--at", int)
    cfg = resolve_config(config_path, overrides)
    plan = read_plan(plan_path, cfg)
    value = latch_value(cfg, build_scenario(cfg), plan)
    slots = sorted(set(slots) | {s for s in value.latched_from.values() if s is not None})
    if not cfg.fair_scheduling:
        click.echo(f"note: {cfg.scheme} is rewarded on the total secrecy throughput: the latch changes its FST, "
                   "not its reward", err=True)
    table = latch_table(value, gamma_list, slots)
    if out_file:
        write_text_atomic(out_file, table)
    click.echo(table, nl=False)
    if out_file:
        echo_path("table", out_file)
