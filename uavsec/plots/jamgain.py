"""The jamming-gain map: what J could add to the secrecy rate in each slot of a logged episode.

For one slot, the D positions, powers and schedule are taken from the episode log; J is put at
every point of a grid with every power of a grid in [0, P_J^max] (C9), and the sum over the D's of
the scheduled user's secrecy rate [R_{m,u} - R_{m,E}]^+ (eqn:4.9 - eqn:4.11) is recomputed with
the environment's per-equation functions (:mod:`uavsec.model.channel`, :mod:`uavsec.model.kinematics`).
The map shows, per point, the best power's change against a silent J (p_J = 0, so the change is >= 0:
the best power may be 0). Points closer than D = 50 m to E or to a D (C3) are not allowed for J and
are left out of the best.

What the map holds fixed: the schedule of the slot (eqn:4.19 would re-pick users under other
jamming), the fairness factors (so this is the secrecy rate, not the FST of eqn:4.20) and J's
reachability from its previous position. It is therefore an upper bound per slot on what a
jammer can add to the rate the D's deliver, not a plan.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ..atomic import write_text_atomic
from ..model.channel import ChannelParams, a2a_gain, a2g_gain, eavesdropper_rates, secrecy_rates, user_rates
from ..model.kinematics import horizontal_distances
from ..config import Config
from ..errors import InputFileError
from ..runfiles.export import episode_tables
from ..runfiles.folder import display, resolve_episode
from .provenance import parameters
from .style import COLUMN_IN, EVE_COLOR, FORMATS, JAMMER_COLOR, Drawn, agent_color, finish, footer, new_figure, \
    panel_title, scheme_label, style

POWER_LEVELS = 31   # grid of p_J in [0, P_J^max]
MAP_STEP_M = 5.0    # grid spacing of the one-slot map
CURVE_STEP_M = 10.0  # grid spacing of the per-slot best gain


@dataclass
class SlotState:
    """What the map needs from one logged slot."""

    slot: int
    d_pos: np.ndarray      # (M, 2)
    d_power: np.ndarray    # (M,) W
    scheduled: np.ndarray  # (M,) user index, -1 = none
    eve: np.ndarray        # (2,)
    users: np.ndarray      # (K, 2)
    j_pos: np.ndarray | None
    j_power: float


def sum_secrecy(st: SlotState, chan: ChannelParams, j_pos: np.ndarray, j_power: np.ndarray,
                weights: np.ndarray | None = None) -> np.ndarray:
    """Sum of the scheduled users' secrecy rates [R_{m,u} - R_{m,E}]^+ (eqn:4.9 - eqn:4.11) for J at ``j_pos``
    (G, 2) with power ``j_power`` (P,): shape (P, G), Mbit/s. The environment's functions (its gains and
    distances too), for every J position and power at once, restricted to the scheduled (D, user) pairs.
    ``weights`` (M,): each D's term times its weight, e.g. its user's fairness factor for the FST rate (eqn:4.20)."""
    on = np.flatnonzero(st.scheduled >= 0)
    if on.size == 0:
        return np.zeros((j_power.size, j_pos.shape[0]))
    users = st.users[st.scheduled[on]]                                            # (S, 2) user of each serving D
    g_du = a2g_gain(horizontal_distances(st.d_pos, users), chan)                  # (M, S) every D at those users
    g_de = a2a_gain(horizontal_distances(st.d_pos, st.eve[None])[:, 0], chan)     # (M,)
    g_ju = a2g_gain(horizontal_distances(j_pos, users), chan)                     # (G, S)
    g_je = a2a_gain(horizontal_distances(j_pos, st.eve[None])[:, 0], chan)        # (G,)
    p_j = j_power[:, None, None, None]                                            # (P, 1, 1, 1): over G, M, S
    r_u = user_rates(st.d_power, g_du, p_j, g_ju[:, None, :], chan)               # (P, G, M, S) eqn:4.9
    r_e = eavesdropper_rates(st.d_power, g_de, p_j[..., 0], g_je[:, None], chan)  # (P, G, M)   eqn:4.10
    # secrecy_rates wants D first and the users second: (M, S, P, G) against (M, P, G)
    sec = secrecy_rates(np.moveaxis(r_u, (2, 3), (0, 1)), np.moveaxis(r_e, 2, 0))  # eqn:4.11
    own = np.moveaxis(sec[on, np.arange(on.size)], 0, -1)                         # (P, G, S) each D's own user
    return (own if weights is None else own * weights[on]).sum(axis=-1)


def allowed(st: SlotState, pts: np.ndarray, min_distance: float) -> np.ndarray:
    """Grid points J may occupy: at least D from E and from every D (C3)."""
    nodes = np.vstack([st.d_pos, st.eve[None]])
    return (horizontal_distances(pts, nodes) >= min_distance).all(axis=-1)


def grid(area: float, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs = np.arange(0.0, area + 1e-9, step)
    gx, gy = np.meshgrid(xs, xs)
    return xs, xs, np.stack([gx.ravel(), gy.ravel()], axis=1)


@dataclass
class SlotGain:
    """Best-power gain over a grid for one slot, and the logged J's own gain."""

    gain: np.ndarray       # (G,) Mbit/s, NaN where J may not be
    power: np.ndarray      # (G,) best p_J, W
    baseline: float        # sum secrecy rate with J silent, Mbit/s
    logged_gain: float     # logged J position and power minus the baseline, Mbit/s (can be < 0)
    logged_sum: float


def slot_gain(st: SlotState, cfg: Config, pts: np.ndarray) -> SlotGain:
    s = cfg.scenario
    chan = ChannelParams.from_config(s)
    powers = np.linspace(0.0, s.jammer_max_power, POWER_LEVELS)
    table = sum_secrecy(st, chan, pts, powers)                           # (P, G)
    baseline = float(table[0, 0]) if pts.shape[0] else 0.0
    best = table.argmax(axis=0)
    gain = table.max(axis=0) - baseline
    gain = np.where(allowed(st, pts, s.min_distance), gain, np.nan)
    logged = baseline
    if st.j_pos is not None:
        logged = float(sum_secrecy(st, chan, st.j_pos[None], np.array([st.j_power]))[0, 0])
    return SlotGain(gain, powers[best], baseline, logged - baseline, logged)


# ---------------------------------------------------------------- reading an episode

def slot_states(uav: pd.DataFrame, user: pd.DataFrame) -> dict[int, SlotState]:
    """Per logged slot (from 1) the :class:`SlotState` of the episode tables of :mod:`uavsec.runfiles.export`."""
    names = sorted(user["user"].unique(), key=lambda u: int(u[1:]))
    index = {u: k for k, u in enumerate(names)}
    first = user[user["slot"] == user["slot"].min()].set_index("user").loc[names]
    users = first[["x", "y"]].to_numpy(float)
    out = {}
    for n, g in uav[uav["slot"] >= 1].groupby("slot"):
        d = g[g["uav"].str.startswith("D")].sort_values("uav", key=lambda c: c.str[1:].astype(int))
        e, j = g[g["uav"] == "E"], g[g["uav"] == "J"]
        sched = np.array([index.get(u, -1) if isinstance(u, str) else -1 for u in d["scheduled_user"]])
        j_pos = j[["x", "y"]].to_numpy(float)[0] if len(j) else None
        out[int(n)] = SlotState(int(n), d[["x", "y"]].to_numpy(float), np.nan_to_num(d["power_w"].to_numpy(float)),
                                sched, e[["x", "y"]].to_numpy(float)[0], users, j_pos,
                                float(np.nan_to_num(j["power_w"].to_numpy(float)[0])) if len(j) else 0.0)
    return out


def episode_curve(states: dict[int, SlotState], cfg: Config, step: float = CURVE_STEP_M) -> pd.DataFrame:
    """Per slot: baseline sum secrecy rate, the best allowed J's gain (where and with what power),
    and the logged J's gain, Mbit/s."""
    _, _, pts = grid(cfg.scenario.area_size, step)
    rows = []
    for n, st in sorted(states.items()):
        sg = slot_gain(st, cfg, pts)
        ok = np.isfinite(sg.gain)
        b = int(np.nanargmax(sg.gain)) if ok.any() else 0
        rows.append({"slot": n, "baseline_mbps": sg.baseline, "best_gain_mbps": float(sg.gain[b]) if ok.any() else 0.0,
                     "best_x": pts[b, 0], "best_y": pts[b, 1], "best_power_w": float(sg.power[b]),
                     "logged_gain_mbps": sg.logged_gain})
    return pd.DataFrame(rows)


# ---------------------------------------------------------------- the figure

def _map_panel(ax, st: SlotState, sg: SlotGain, xs: np.ndarray, cfg: Config) -> None:
    """(a) best-power gain of J at each allowed point of the grid, in slot ``st.slot``."""
    from matplotlib.patches import Circle  # noqa: PLC0415

    s = cfg.scenario
    img = sg.gain.reshape(xs.size, xs.size)
    mesh = ax.pcolormesh(xs, xs, img, cmap="viridis", shading="nearest", vmin=0.0, rasterized=True)
    ax.figure.colorbar(mesh, ax=ax, label="Gain of J at best power (Mbit/s)", shrink=0.9)
    for q, color in [(st.eve, EVE_COLOR)] + [(p, agent_color(f"D{m + 1}")) for m, p in enumerate(st.d_pos)]:
        ax.add_patch(Circle(q, s.min_distance, fill=False, ls="--", lw=0.7, color=color))
    ax.scatter(st.users[:, 0], st.users[:, 1], marker="^", s=10, c="white", edgecolors="k", lw=0.4, label="users")
    for m, p in enumerate(st.d_pos):
        ax.scatter(*p, marker="o", s=16, color=agent_color(f"D{m + 1}"), edgecolors="w", lw=0.4, label=f"D{m + 1}")
        if st.scheduled[m] >= 0:
            ax.plot(*np.stack([p, st.users[st.scheduled[m]]]).T, color=agent_color(f"D{m + 1}"), lw=0.6)
    ax.scatter(*st.eve, marker="X", s=18, color=EVE_COLOR, edgecolors="w", lw=0.4, label="E (50 m disc)")
    if st.j_pos is not None:
        ax.scatter(*st.j_pos, marker="s", s=14, color=JAMMER_COLOR, edgecolors="w", lw=0.4,
                   label=f"J logged ({st.j_power:.2f} W, {sg.logged_gain:+.2f})")
    if np.isfinite(sg.gain).any():
        b = int(np.nanargmax(sg.gain))
        xx, yy = np.meshgrid(xs, xs)
        ax.scatter(xx.ravel()[b], yy.ravel()[b], marker="*", s=40, color="w", edgecolors="k", lw=0.4,
                   label=f"best J ({sg.power[b]:.2f} W, +{sg.gain[b]:.2f})")
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(xs[0], xs[-1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", fontsize=4.5, ncol=2)
    panel_title(ax, 0, f"Slot {st.slot}: sum secrecy rate {sg.baseline:.2f} Mbit/s with J silent.")


def _curve_panel(ax, curve: pd.DataFrame, slot: int) -> None:
    """(b) per slot, the best allowed J's gain and the logged J's gain."""
    ax.plot(curve["slot"], curve["best_gain_mbps"], color="#2ca02c",
            label=f"best J per slot: +{curve['best_gain_mbps'].sum():.0f} Mbit in all")
    ax.plot(curve["slot"], curve["logged_gain_mbps"], color=JAMMER_COLOR,
            label=f"logged J: {curve['logged_gain_mbps'].sum():+.0f} Mbit in all")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.axvline(slot, color="k", lw=0.5, ls=":")
    ax.set_xlabel("Slot")
    ax.set_ylabel("Change of sum secrecy rate (Mbit/s)")
    ax.legend(loc="best")
    panel_title(ax, 1, f"Against J silent; baseline {curve['baseline_mbps'].sum():.0f} Mbit in all.")


def jamgain_figure(states: dict[int, SlotState], cfg: Config, slot: int, out_base: str | Path | None = None, *,
                   formats: Sequence[str] = FORMATS, curve: pd.DataFrame | None = None,
                   footer_lines: Sequence[str] = ()) -> tuple[Drawn, pd.DataFrame]:
    """The map of slot ``slot`` and the episode-level curve; returns (drawn, curve table). ``footer_lines``:
    what episode it is (:func:`jamgain` names the log, scheme, seed and non-default parameters)."""
    if slot not in states:
        raise InputFileError(f"--slot {slot}: the episode has slots {min(states)}..{max(states)}")
    curve = episode_curve(states, cfg) if curve is None else curve
    xs, _, pts = grid(cfg.scenario.area_size, MAP_STEP_M)
    sg = slot_gain(states[slot], cfg, pts)
    with style():
        fig, axes = new_figure(2, 2, 2 * COLUMN_IN, 2.9)
        _map_panel(axes[0], states[slot], sg, xs, cfg)
        _curve_panel(axes[1], curve, slot)
        footer(fig, footer_lines)
        return finish(fig, out_base, formats), curve


def check_slot(states: dict[int, SlotState], slot: int | None) -> None:
    """``--slot`` must be a logged slot of the episode (one line naming the range otherwise)."""
    if slot is not None and slot not in states:
        raise InputFileError(f"--slot {slot}: the episode has slots {min(states)}..{max(states)}")


def load_episode(episode: str | Path) -> tuple[Path, Config, dict[int, SlotState]]:
    """(episode.mcap, config, :class:`SlotState` per slot) of a run or evaluation folder."""
    mcap, cfg = resolve_episode(episode)
    tables = episode_tables(mcap)
    states = slot_states(tables["uav_slots"], tables["user_slots"])
    if not states:
        raise InputFileError(f"{mcap}: the episode has no slots")
    return mcap, cfg, states


def jamgain(episode: str | Path, out_dir: str | Path, slot: int | None = None, *,
            formats: Sequence[str] = FORMATS,
            loaded: tuple[Path, Config, dict[int, SlotState]] | None = None) -> list[Path]:
    """``jamgain.<fmt>`` and ``jamgain.csv`` (the per-slot curve) for a run or evaluation folder.

    ``slot`` defaults to the slot where the best J would add the most. ``loaded``: :func:`load_episode`'s
    result when the caller has checked the episode already (``uavsec plot``, before its progress bar).
    """
    mcap, cfg, states = loaded or load_episode(episode)
    check_slot(states, slot)
    curve = episode_curve(states, cfg)
    slot = int(curve.loc[curve["best_gain_mbps"].idxmax(), "slot"]) if slot is None else slot
    out = Path(out_dir)
    lines = [f"episode: {display(mcap)} ({scheme_label(cfg.scheme)} seed {cfg.seed})",
             f"non-default parameters: {parameters(cfg)}"]
    drawn, curve = jamgain_figure(states, cfg, slot, out / "jamgain", formats=formats, curve=curve, footer_lines=lines)
    write_text_atomic(out / "jamgain.csv", curve.to_csv(index=False, float_format="%.6g"))
    return drawn.paths + [out / "jamgain.csv"]
