"""What the fairness latch (eqn:4.17) adds along a plan, per slot, and its discounted worth (`uavsec latch --figure`).

Drawn from arrays (:class:`uavsec.stages.latch.LatchValue`'s gain and its discounted worth), so this
module needs neither the environment nor the learner.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .style import FORMATS, PAGE_IN, Drawn, agent_color, finish, new_figure, panel_title, style

GAMMA_STYLES = ("-", "--", ":", "-.")


def latch_figure(gain: np.ndarray, worth: Mapping[float, np.ndarray], ds: Sequence[str],
                 latched_from: Mapping[str, int | None], out_base: str | Path | None = None, *,
                 formats: Sequence[str] = FORMATS) -> Drawn:
    """(a) each D's per-slot gain from the latch (Mbit); (b) that gain discounted to each slot, one line
    style per gamma of ``worth`` ({gamma: (N, M)}); dotted verticals at each D's latch slot."""
    slots = np.arange(1, gain.shape[0] + 1)
    with style():
        fig, (ax_gain, ax_worth) = new_figure(2, 2, PAGE_IN)
        for m, d in enumerate(ds):
            color = agent_color(d)
            ax_gain.plot(slots, gain[:, m], color=color, label=d)
            for k, (gamma, w) in enumerate(worth.items()):
                ax_worth.plot(slots, w[:, m], color=color, ls=GAMMA_STYLES[k % len(GAMMA_STYLES)],
                              label=f"{d}, gamma = {gamma:g}")
            if latched_from.get(d) is not None:
                for ax in (ax_gain, ax_worth):
                    ax.axvline(latched_from[d], color=color, lw=0.6, ls=":")
        top = max([float(np.nanmax(w)) for w in worth.values()] + [0.0])
        if top > 0:
            ax_worth.set_ylim(top=1.45 * top)   # room for the legend above the curves
        ax_gain.set_ylabel("FST the latch adds (Mbit per slot)")
        ax_worth.set_ylabel("discounted worth of the latch (Mbit)")
        for i, (ax, title) in enumerate(((ax_gain, "Gain per slot (latched minus latch disabled)."),
                                         (ax_worth, "Worth to a learner deciding at the slot."))):
            ax.set_xlabel("slot n")
            ax.legend(loc="upper left", ncol=1 if ax is ax_gain else 2)   # (b): the top left stays empty longest
            panel_title(ax, i, title)
        return finish(fig, out_base, formats)
