"""The one typed configuration: scenario (Table II + docs/model.md), rewards, training.

Every field carries its unit, its provenance (``paper`` = Table II / Section IV,
``assumption`` = a reading of the paper recorded in ``docs/model.md``, or uavsec's own) and a one-line
description. Configurations are data: TOML in (``tomllib``), TOML out
(:func:`to_toml`, ``tomli-w``), never code.

A configuration is resolved once (defaults, file, profile, ``--set``) and is then
immutable: every dataclass is frozen and every list is a tuple. A changed copy is
made with :func:`with_overrides`, which validates it again.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import tomli_w

from .errors import ConfigError

SCHEMES = ("sctpd", "ben1", "ben2")
PRECISIONS = ("auto", "fp32", "bf16")

Point = tuple[float, float]          # [x, y] in TOML
Points = tuple[Point, ...]           # [[x, y], ...]
Sizes = tuple[int, ...]              # [256, 128, 64]
Names = tuple[str, ...]              # ["tour", "plan.csv"]


def F(default: Any, unit: str, prov: str, doc: str) -> Any:
    """A configuration field with unit, provenance and description (defaults are immutable)."""
    return field(default=default, metadata={"unit": unit, "prov": prov, "doc": doc})


PAPER_USERS: Points = (
    (60.0, 120.0), (100.0, 420.0), (150.0, 230.0), (40.0, 320.0), (190.0, 70.0),
    (300.0, 110.0), (360.0, 420.0), (430.0, 260.0), (460.0, 70.0), (290.0, 200.0),
)
PAPER_UAV_ENDS: Points = ((200.0, 0.0), (300.0, 0.0))   # q_Dm^I = q_Dm^F of D1, D2


@dataclass(frozen=True)
class ScenarioConfig:
    """Geometry, radio and energy parameters of the system model (Section II)."""

    num_uavs: int = F(2, "-", "paper", "M, number of communication UAVs D1..DM")
    num_users: int = F(10, "-", "paper", "K, number of ground users")
    user_layout: str = F("explicit", "-", "assumption",
                         "'explicit' (user_positions) or 'random' (seeded uniform in the area; set by itself when "
                         "num_users differs from the paper's 10 listed positions)")
    user_positions: Points = F(PAPER_USERS, "m", "assumption", "U1..UK horizontal positions (docs/model.md sec. 2)")
    layout_seed: int = F(0, "-", "assumption", "seed of the random user layout")
    uav_layout: str = F("explicit", "-", "assumption",
                        "'explicit' (uav_start/uav_end) or 'line' (evenly spaced on y=0, start = end; set by itself "
                        "when num_uavs differs from the paper's 2 listed starts)")
    uav_start: Points = F(PAPER_UAV_ENDS, "m", "paper", "q_Dm^I, start of D1..DM")
    uav_end: Points = F(PAPER_UAV_ENDS, "m", "paper", "q_Dm^F, end of D1..DM")
    jammer_start: Point = F((250.0, 250.0), "m", "paper", "q_J^I")
    jammer_end: Point = F((250.0, 250.0), "m", "paper", "q_J^F")
    eve_start: Point = F((0.0, 300.0), "m", "paper", "q_E^I, start of the eavesdropper's straight line")
    eve_end: Point = F((510.0, 300.0), "m", "paper", "q_E^F, end of the eavesdropper's straight line")
    eve_speed: float = F(5.0, "m/s", "assumption", "v_E, eavesdropper speed (docs/model.md sec. 2)")
    area_size: float = F(510.0, "m", "assumption", "side of the square area; normalises positions and bounds random layouts")
    altitude: float = F(70.0, "m", "paper", "H, common UAV altitude")
    slot_s: float = F(1.0, "s", "paper", "delta_t, slot length")
    max_slots: int = F(200, "slot", "assumption", "safety cap on an episode (energy ends it first)")
    v_max: float = F(20.0, "m/s", "paper", "v_max (C6)")
    a_min: float = F(-5.0, "m/s^2", "paper", "a_min (C7)")
    a_max: float = F(5.0, "m/s^2", "paper", "a_max (C7)")
    uav_max_power: float = F(1.0, "W", "paper", "P_u^max (C8)")
    jammer_max_power: float = F(0.3, "W", "paper", "P_J^max (C9)")
    min_distance: float = F(50.0, "m", "paper", "D, minimum UAV separation (C3)")
    bandwidth_hz: float = F(1e6, "Hz", "paper", "B")
    noise_dbm_per_hz: float = F(-170.0, "dBm/Hz", "assumption", "N0 (paper prints '-170 dB')")
    beta0_db: float = F(-50.0, "dB", "paper", "beta_0, A2A gain at 1 m")
    carrier_hz: float = F(2e9, "Hz", "assumption", "f_c (Al-Hourani dense-urban values are for 2 GHz)")
    eta_a: float = F(12.08, "-", "paper", "eta_a (eqn:4)")
    eta_b: float = F(0.11, "-", "paper", "eta_b (eqn:4)")
    eta_los_db: float = F(1.6, "dB", "paper", "eta_LoS (eqn:4.5)")
    eta_nlos_db: float = F(23.0, "dB", "paper", "eta_NLoS (eqn:4.5)")
    k_f: float = F(0.95, "-", "paper", "k_f, target Jain index of the latch (eqn:4.17)")
    r_max: float = F(150.0, "Mbit", "paper", "R_max, secrecy throughput threshold (eqn:4.18)")
    k_gp: float = F(0.05, "1/Mbit", "assumption", "k_gp, attenuation of the fairness factor (eqn:4.18)")
    e_max: float = F(13000.0, "J", "paper", "E_max, initial energy (eqn:4.15)")
    e_0: float = F(500.0, "J", "assumption", "E_0, energy compensation of the return threshold (eqn:4.29)")
    arrival_radius: float = F(20.0, "m", "assumption", "xi_ar = 1 within this distance of q^F (eqn:4.31)")
    p_blade: float = F(79.86, "W", "paper", "P_B, blade profile power at hover (Zeng 2019)")
    p_induced: float = F(88.63, "W", "paper", "P_I, induced power at hover (Zeng 2019)")
    u_tip: float = F(120.0, "m/s", "paper", "U_tip, rotor tip speed (Zeng 2019)")
    v0_hover: float = F(4.03, "m/s", "paper", "v_0, mean rotor induced velocity at hover (Zeng 2019)")
    d0_drag: float = F(0.6, "-", "paper", "d_0, fuselage drag ratio (Zeng 2019)")
    rho_air: float = F(1.225, "kg/m^3", "paper", "rho, air density (Zeng 2019)")
    solidity: float = F(0.05, "-", "paper", "s, rotor solidity (Zeng 2019)")
    rotor_area: float = F(0.503, "m^2", "paper", "A, rotor disc area (Zeng 2019)")


@dataclass(frozen=True)
class RewardConfig:
    """The kappa constants of eqn:4.27 - eqn:4.35."""

    kappa_ec: float = F(1.0, "1/J", "assumption", "energy-consumption weight (eqn:4.27); Table II prints '1 s'")
    kappa_rd1: float = F(10.0, "1/m", "assumption", "incremental return-distance weight (eqn:4.30)")
    kappa_rd2: float = F(50.0, "-", "assumption", "return-distance reward (eqn:4.30)")
    kappa_rd3: float = F(0.01, "1/m", "assumption", "slope of the return-distance reward (eqn:4.30)")
    kappa_ar: float = F(500.0, "-", "assumption", "arrival reward (eqn:4.31); Table II prints '1 s'")
    kappa_nar: float = F(-500.0, "-", "assumption", "no-arrival penalty (eqn:4.31); Table II prints '1 s'")
    kappa_th: float = F(25.0, "1/Mbit", "paper", "FST weight with enough energy (eqn:4.32)")
    kappa_nth: float = F(1.0, "1/Mbit", "paper", "FST weight while returning (eqn:4.32)")
    kappa_a: float = F(-5.0, "-", "paper", "acceleration-violation penalty (conAcce)")
    kappa_l: float = F(-10.0, "-", "paper", "distance-violation penalty (conDis)")
    reward_scale: float = F(0.01, "-", "assumption", "global scale of every reward seen by the learner (metrics are unscaled)")


@dataclass(frozen=True)
class TrainConfig:
    """MADDPG hyper-parameters (Section IV, docs/model.md sec. 10)."""

    episodes: int = F(1000, "episode", "paper", "M_ep, training episodes (paper profile)")
    hidden: Sizes = F((256, 128, 64), "-", "paper", "hidden layers of actors and critics")
    expand_dims: Sizes = F((2, 2, 2), "-", "paper", "N_d, N_v, N_e of the dimension expansion")
    lr_actor: float = F(1e-3, "-", "paper", "Adam learning rate of the actors")
    lr_critic: float = F(1e-3, "-", "paper", "Adam learning rate of the critics")
    gamma: float = F(0.9, "-", "paper", "discount factor")
    buffer_size: int = F(40000, "transition", "paper", "replay buffer capacity")
    batch_size: int = F(512, "transition", "paper", "minibatch M_b")
    noise_sigma: float = F(0.1, "-", "paper", "Gaussian exploration std on the tanh outputs")
    tau: float = F(0.01, "-", "assumption", "soft target update rate")
    updates_per_step: int = F(1, "-", "paper", "updates of every agent per environment step")
    learning_starts: int = F(5000, "transition", "assumption",
                             "warm-up: uniform-random actions, no update, until the buffer holds this many (at most buffer_size)")
    actor_preact_penalty: float = F(1e-3, "-", "assumption",
                                    "weight of mean(pre-tanh actor output^2) in the actor loss (keeps tanh unsaturated)")
    grad_clip: float = F(0.5, "-", "assumption", "per-agent gradient-norm clip of actors and critics (0 = off)")
    precision: str = F("auto", "-", "assumption",
                       "'fp32', 'bf16' (bfloat16 matmuls, float32 weights/losses/Adam/buffer) or 'auto' (bf16 with AMX or CUDA)")
    n_step: int = F(1, "slot", "assumption",
                    "n-step TD targets: the critics' target sums n discounted rewards, then bootstraps gamma^n Q' "
                    "(1 = the paper's one-step target)")
    noise_sigma_start: float = F(0.0, "-", "assumption",
                                 "if > noise_sigma: the exploration std starts here and decays linearly to noise_sigma "
                                 "over the first noise_decay_episodes episodes (0 = constant noise_sigma)")
    noise_decay_episodes: int = F(0, "episode", "assumption", "episodes of the exploration decay")
    observe_latch: bool = F(False, "-", "assumption",
                            "the D's observations include their cluster's fairness latch I_m (eqn:4.17); J's a 0")
    demo_plans: Names = F((), "-", "assumption",
                          "demonstrations in the replay buffer before the warm-up: 'tour' (the nearest-user tour of "
                          "the run's scenario) and/or plan CSV paths (e.g. an `uavsec optimise` plan.csv)")
    demo_episodes: int = F(0, "episode", "assumption", "noisy episodes flown from each demonstration plan")
    demo_sigma: float = F(0.1, "-", "assumption", "Gaussian std added to a demonstration's lambda (eqn:4.26)")
    demo_keep: bool = F(False, "-", "assumption",
                        "the demonstrations stay in the replay buffer for the whole run (the FIFO cycles over the "
                        "other rows); false: the oldest rows, demonstrations first, are overwritten as usual")
    compile: bool = F(False, "-", "assumption",
                      "torch.compile the update's losses (inductor): faster after a compile of about half a minute "
                      "(benchmarks/README.md); numbers differ from eager in the last bits")
    checkpoint_every: int = F(10, "episode", "assumption", "checkpoint period")
    threads: int = F(0, "-", "assumption", "torch intra-op threads (0 = all cores)")
    device: str = F("cpu", "-", "assumption", "'cpu' or 'cuda'")


def agent_names(num_uavs: int, has_jammer: bool) -> list[str]:
    """D1..DM, then J when there is a jammer: the agents' names everywhere (env, metrics.csv, plans, logs)."""
    return [f"D{m + 1}" for m in range(num_uavs)] + (["J"] if has_jammer else [])


@dataclass(frozen=True)
class Config:
    """Resolved configuration of one run."""

    scheme: str = F("sctpd", "-", "paper", "'sctpd', 'ben1' (no fairness) or 'ben2' (no jammer)")
    seed: int = F(0, "-", "assumption", "seed of clustering, networks, exploration and replay")
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    @property
    def has_jammer(self) -> bool:
        return self.scheme != "ben2"

    @property
    def agents(self) -> list[str]:
        """The controlled UAVs in env order: D1..DM, then J unless the scheme has no jammer (Ben2)."""
        return agent_names(self.scenario.num_uavs, self.has_jammer)

    @property
    def fair_scheduling(self) -> bool:
        return self.scheme != "ben1"


SECTIONS = {"scenario": ScenarioConfig, "rewards": RewardConfig, "train": TrainConfig}


# ---------------------------------------------------------------- loading

def _suggest(name: str, options: list[str]) -> str:
    close = difflib.get_close_matches(name, options, n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _coerce(where: str, typ: Any, value: Any) -> Any:
    """Check and convert one TOML value to the field's type (tuples from TOML arrays)."""
    if typing.get_origin(typ) is tuple:
        return _coerce_tuple(where, typing.get_args(typ), value)
    if typ is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported type")  # pragma: no cover


def _coerce_tuple(where: str, args: tuple, value: Any) -> tuple:
    """``tuple[T, ...]`` (any length) or ``tuple[float, float]`` (an [x, y] pair)."""
    pair = args == (float, float)
    if not isinstance(value, (list, tuple)) or (pair and len(value) != 2):
        raise ConfigError(f"{where}: expected {'an [x, y] pair' if pair else 'a list'}, got {value!r}")
    item_types = args if pair else (args[0],) * len(value)
    return tuple(_coerce(f"{where}[{i}]", t, v) for i, (t, v) in enumerate(zip(item_types, value)))


def _apply_section(obj: Any, data: dict, prefix: str) -> Any:
    """A copy of the (frozen) section ``obj`` with the TOML table ``data`` applied, every key checked."""
    hints = typing.get_type_hints(type(obj))
    names = [f.name for f in fields(obj)]
    changes: dict[str, Any] = {}
    for key, value in data.items():
        where = f"{prefix}{key}"
        if key not in names:
            raise ConfigError(f"{where}: unknown key{_suggest(key, names)}")
        typ = hints[key]
        if dataclasses.is_dataclass(typ):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: expected a [{key}] table")
            changes[key] = _apply_section(getattr(obj, key), value, f"{where}.")
        else:
            changes[key] = _coerce(where, typ, value)
    return dataclasses.replace(obj, **changes)


def parse_set(expr: str) -> tuple[list[str], Any]:
    """Parse one ``--set section.key=value`` override; the value is read as TOML."""
    if "=" not in expr:
        raise ConfigError(f"--set {expr!r}: expected KEY=VALUE, e.g. scenario.num_users=20")
    key, raw = expr.split("=", 1)
    key = key.strip()
    if not key or "" in key.split("."):
        raise ConfigError(f"--set {expr!r}: the key before '=' is empty or has an empty part, e.g. scenario.num_users=20")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def _apply_set(cfg: Config, expr: str) -> Config:
    """``cfg`` with one ``--set section.key=value`` applied (not yet validated)."""
    keys, value = parse_set(expr)
    nested: Any = value
    for k in reversed(keys):
        nested = {k: nested}
    try:
        return _apply_section(cfg, nested, "")
    except ConfigError as exc:
        raise ConfigError(f"--set {expr}: {exc}") from None


def _toml_error(text: str, exc: tomllib.TOMLDecodeError) -> str:
    """tomllib's message, with a line number also when the error is at the end of the document."""
    msg = str(exc)
    if "at end of document" in msg:
        lines = text.splitlines()
        last = max((i + 1 for i, line in enumerate(lines) if line.strip()), default=1)
        msg = msg.replace("at end of document", f"at line {last}, end of file: an unclosed bracket, table or string?")
    return msg


def read_toml(path: str | Path, what: str = "TOML file") -> dict:
    """Parse a TOML file as data (``tomllib``: never evaluated); every problem is one ConfigError line."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder; cannot read {what}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc.strerror or exc.__class__.__name__})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at line {line}); "
                          "TOML files must be UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: malformed TOML: {_toml_error(text, exc)}") from None


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = (),
                profile: str | None = None, options: dict | None = None) -> Config:
    """Resolve a configuration; later layers win (:data:`PRECEDENCE`): the defaults, the TOML file ``path``,
    the named ``profile`` (:data:`PROFILES`), each ``--set`` override in order, then ``options`` (a nested
    table of the values a command's own options were given, e.g. ``{"train": {"episodes": 5}}``). A profile's
    derived fields (:data:`PROFILE_DERIVED`) are computed last from the result, unless --set or an option
    gave them; layouts are fitted to num_users / num_uavs (:func:`fit_layouts`); then validated."""
    cfg = Config()
    if path is not None:
        path = Path(path)
        data = read_toml(path, "config file")
        try:
            cfg = _apply_section(cfg, data, "")
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    if profile is not None:
        cfg = _apply_section(cfg, _profile_table(profile), "")
    for expr in overrides:
        cfg = _apply_set(cfg, expr)
    if options:
        cfg = _apply_section(cfg, options, "")
    given = {tuple(parse_set(e)[0]) for e in overrides} | set(_flat_keys(options or {}))
    cfg = fit_layouts(_derive(cfg, profile, given))
    try:
        validate(cfg)
    except ConfigError as exc:
        raise ConfigError(_name_the_file(str(exc), path, overrides)) from None
    return cfg


PRECEDENCE = ("the defaults < the config file (--config) < the profile (--profile) < each --set (in order) "
              "< the command's own options (--episodes, --seed, --scheme, --threads, ...)")


def fit_layouts(cfg: Config) -> Config:
    """Layouts that follow ``scenario.num_users`` and ``num_uavs`` when either is changed on its own.

    The default user_positions list the paper's 10 users and uav_start/uav_end its 2 UAVs. When num_users
    is not 10 and user_positions is still that list, the users become K seeded uniform positions
    (``user_layout = 'random'``, ``layout_seed``); when num_uavs is not 2 and uav_start/uav_end are still
    the paper's, the UAVs start and end on a line (``uav_layout = 'line'``,
    :func:`uavsec.model.scenario.uav_endpoints`). Positions a user listed are never replaced: a count that
    does not match them stays an error. The default scenario is unchanged.
    """
    s = cfg.scenario
    changes: dict[str, str] = {}
    if s.user_layout == "explicit" and s.num_users != len(PAPER_USERS) and s.user_positions == PAPER_USERS:
        changes["user_layout"] = "random"
    if (s.uav_layout == "explicit" and s.num_uavs != len(PAPER_UAV_ENDS) and s.uav_start == PAPER_UAV_ENDS
            and s.uav_end == PAPER_UAV_ENDS):
        changes["uav_layout"] = "line"
    return dataclasses.replace(cfg, scenario=dataclasses.replace(s, **changes)) if changes else cfg


def layout_notes(cfg: Config) -> list[str]:
    """One line per layout that :func:`fit_layouts` chose (for ``uavsec config show``)."""
    s, notes = cfg.scenario, []
    if s.user_layout == "random" and s.user_positions == PAPER_USERS and s.num_users != len(PAPER_USERS):
        notes.append(f"scenario.user_layout = 'random': num_users = {s.num_users} is not the {len(PAPER_USERS)} "
                     f"listed user_positions, so U1..U{s.num_users} are drawn uniformly over the "
                     f"{s.area_size:g} m square with layout_seed = {s.layout_seed} (list your own positions, "
                     "or set user_layout = 'explicit' with one [x, y] per user)")
    if s.uav_layout == "line" and s.uav_start == PAPER_UAV_ENDS and s.num_uavs != len(PAPER_UAV_ENDS):
        notes.append(f"scenario.uav_layout = 'line': num_uavs = {s.num_uavs} is not the {len(PAPER_UAV_ENDS)} "
                     "listed uav_start/uav_end, so D1..DM start and end evenly spaced on y = 0 between 20% and "
                     "80% of the area (in rows min_distance apart when they would be closer than min_distance)")
    return notes


def _name_the_file(problems: str, path: Path | None, overrides: list[str] | tuple[str, ...]) -> str:
    """validate()'s problems, each one about a field the config file set (and no --set changed) named with it."""
    if path is None:
        return problems
    from_file = {".".join(k) for k in _flat_keys(read_toml(path, "config file"))}
    from_set = {".".join(parse_set(e)[0]) for e in overrides}
    out = []
    for problem in problems.split("; "):
        key = problem.split(":", 1)[0]
        out.append(f"{path}: {problem}" if key in from_file and key not in from_set else problem)
    return "; ".join(out)


def _flat_keys(table: dict, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    return [k for name, v in table.items()
            for k in (_flat_keys(v, (*prefix, name)) if isinstance(v, dict) else [(*prefix, name)])]


def config_from_dict(data: dict) -> Config:
    """A validated configuration from a parsed TOML table."""
    cfg = fit_layouts(_apply_section(Config(), data, ""))
    validate(cfg)
    return cfg


def with_scheme(cfg: Config, scheme: str) -> Config:
    """A fresh copy of ``cfg`` with ``scheme`` set (through its table, so every field is re-read and checked)."""
    data = to_dict(cfg)
    data["scheme"] = scheme
    return config_from_dict(data)


def with_sets(cfg: Config, exprs: list[str] | tuple[str, ...]) -> Config:
    """A validated copy of ``cfg`` with each ``--set section.key=value`` applied in order (e.g. a run's
    configuration scored again under another ``scenario.e_0``)."""
    for expr in exprs:
        cfg = _apply_set(cfg, expr)
    return with_overrides(cfg, {})


def with_overrides(cfg: Config, changes: dict) -> Config:
    """A validated copy of ``cfg`` with a nested table applied, e.g. ``{"train": {"episodes": 5}}``."""
    new = fit_layouts(_apply_section(cfg, changes, ""))
    validate(new)
    return new


# ---------------------------------------------------------------- profiles

# Run 5's learner options (issue 25; docs/model.md sec. 10), shared by the two horizon-demos profiles
HORIZON_DEMOS: dict[str, Any] = {"episodes": 1000, "gamma": 0.99, "n_step": 5, "noise_sigma_start": 0.3,
                                 "noise_decay_episodes": 300, "observe_latch": True,
                                 "demo_plans": ("tour", "figures/paper5/data/optimised/plan.csv"), "demo_episodes": 20}

PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    # a smoke test that visibly learns: the paper's networks with a quarter of its batch, a short warm-up,
    # 300 episodes, and the paper profile's E_0 = 2000 J (with 500 J no D learned to come home); about 7.5
    # CPU minutes per scheme (reproduce trains the three at once, one thread each: `make reproduce` took
    # 10 min 44 s on a fresh 2-core clone, README); not the paper's hyper-parameters. Tried for issue 26
    # (SCTPD seed 0): at 150 episodes the D's tour but do not come home (5% and 25% of the last 20
    # episodes); from about episode 220 each D does in most episodes;
    # 64-64 networks fly out of the area and reach about 720 Mbit; batch 512, gamma 0.99 with 5-step targets,
    # or 10 tour demonstrations did not bring the D's home at 150 episodes. Its warm-up, train.learning_starts,
    # follows its length (PROFILE_DERIVED).
    "quick": {"train": {"episodes": 300, "hidden": (256, 128, 64), "batch_size": 128, "threads": 1},
              "scenario": {"e_0": 2000.0}},
    # the paper's 1000 episodes (convergence reported around 700) with its hyper-parameters, and
    # E_0 = 2000 J instead of docs/model.md's 500 J: with 500 J (about 3 slots of flight) no D learned to
    # arrive home (docs/reproduction.md, the E_0 ablation row); the default config keeps docs/model.md's value
    "paper": {"train": {"episodes": 1000}, "scenario": {"e_0": 2000.0}},
    # Run 5 (issue 25): the paper profile with a longer horizon and demonstrations, named for what it
    # changes. Under gamma = 0.9 the fairness latch's payoff (eqn:4.17), 20-30 slots after the service that
    # earns it, is worth about 1 Mbit to the learner (`uavsec latch`); the screen (docs/reproduction.md,
    # Run 5) found the latch learned only with noisy demonstrations of the tour and the optimised plan
    # in the replay buffer. Paper values changed: gamma (0.9 -> 0.99) and the exploration schedule.
    "horizon-demos": {"train": dict(HORIZON_DEMOS), "scenario": {"e_0": 2000.0}},
    # Run 6 (issue 25): the paper profile with E_0 = 1000 J instead of 2000, named for what it changes; every
    # hyper-parameter the paper states is kept. E_0 (not given by the paper) decides when a D enters return
    # mode, where FST counts 1 per Mbit instead of 25 (eqn:4.32): with 2000 J the optimised plan, which latches
    # both clusters, earns less reward than the learned flights that skip a user, with 1000 J more
    # (docs/model.md sec. 5, docs/reproduction.md Run 6)
    "e0-1000": {"train": {"episodes": 1000}, "scenario": {"e_0": 1000.0}},
    # Run 7 (issue 25): horizon-demos with e0-1000's E_0. Run 6's gamma = 0.9 learner skips D2's far user U7
    # on 3 of 4 seeds although the reward pays for serving it, and demonstrations alone did not change that
    # (docs/reproduction.md, Run 6); the horizon-demos options taught D2 its latch on every screened seed
    "horizon-demos-e0-1000": {"train": dict(HORIZON_DEMOS), "scenario": {"e_0": 1000.0}},
}


QUICK_WARMUP_CAP, QUICK_WARMUP_DIVISOR = 1000, 30


def quick_warmup(cfg: Config) -> int:
    """The quick profile's warm-up (train.learning_starts): episodes x scenario.max_slots / 30 transitions
    (about a 15th of the run's transitions: an episode flies about half of max_slots), at least one
    batch and at most 1000 (reached from 150 episodes on), so a short run still learns."""
    t = cfg.train
    return min(QUICK_WARMUP_CAP, max(t.batch_size, t.episodes * cfg.scenario.max_slots // QUICK_WARMUP_DIVISOR))


# fields a profile computes from the resolved configuration (after --set and the options, which win over
# them): (section, key) -> (function of the config, how it is described in --help)
PROFILE_DERIVED: dict[str, dict[tuple[str, str], tuple[Any, str]]] = {
    "quick": {("train", "learning_starts"): (quick_warmup, "episodes x max_slots / 30 within [batch_size, 1000]")},
}


def _profile_table(profile: str) -> dict[str, dict[str, Any]]:
    if profile not in PROFILES:
        raise ConfigError(f"--profile: one of {', '.join(PROFILES)}, got {profile!r}")
    return PROFILES[profile]


def _derive(cfg: Config, profile: str | None, given: set[tuple[str, ...]]) -> Config:
    """``cfg`` with the profile's derived fields that nothing in ``given`` (--set, options) set."""
    table: dict[str, dict[str, Any]] = {}
    for key, (rule, _) in PROFILE_DERIVED.get(profile or "", {}).items():
        if key not in given:
            table.setdefault(key[0], {})[key[1]] = rule(cfg)
    return _apply_section(cfg, table, "") if table else cfg


def derived_overrides(profile: str | None, path: str | Path | None, overrides: list[str]) -> list[str]:
    """The profile's derived fields as ``--set`` expressions, computed from ``path`` + ``overrides`` (the
    profile's own fields among them), leaving out any that ``overrides`` set after the profile's; what a
    sweep appends to a trial's overrides. [] when the overrides do not resolve (their error comes later)."""
    rules = PROFILE_DERIVED.get(profile or "", {})
    if not rules:
        return []
    profile_sets = {f"{section}.{k}={toml_value(v)}" for section, table in _profile_table(profile).items()
                    for k, v in table.items()}
    given = {tuple(parse_set(e)[0]) for e in overrides if e not in profile_sets}
    try:
        cfg = load_config(path, overrides)
    except ConfigError:
        return []
    return [f"{section}.{k}={toml_value(rule(cfg))}" for (section, k), (rule, _) in rules.items()
            if (section, k) not in given]


def apply_profile(cfg: Config, profile: str | None) -> Config:
    """A copy of ``cfg`` with the settings of a named profile (:data:`PROFILES`, derived fields included)
    applied on top of everything in it; commands resolve with :func:`load_config` instead, where --set wins."""
    if profile is None:
        return cfg
    return with_overrides(_derive(with_overrides(cfg, _profile_table(profile)), profile, set()), {})


# ---------------------------------------------------------------- validation

SEED_MAX = 2**32 - 1  # what numpy's and scikit-learn's random states accept


def validate(cfg: Config) -> None:
    """Raise ConfigError with one line per physically impossible or inconsistent value."""
    s, t, problems = cfg.scenario, cfg.train, []

    def need(ok: bool, msg: str) -> None:
        if not ok:
            problems.append(msg)

    need(cfg.scheme in SCHEMES, f"scheme: must be one of {', '.join(SCHEMES)}, got {cfg.scheme!r}")
    for name, value in (("seed", cfg.seed), ("scenario.layout_seed", s.layout_seed)):  # numpy/sklearn seeds
        need(0 <= value <= SEED_MAX, f"{name}: must be in [0, {SEED_MAX}], got {value}")
    need(s.num_uavs >= 1, f"scenario.num_uavs: must be >= 1, got {s.num_uavs}")
    need(s.num_users >= s.num_uavs, f"scenario.num_users: K={s.num_users} must be >= M={s.num_uavs} (one cluster per UAV)")
    need(s.user_layout in ("explicit", "random"), f"scenario.user_layout: 'explicit' or 'random', got {s.user_layout!r}")
    need(s.uav_layout in ("explicit", "line"), f"scenario.uav_layout: 'explicit' or 'line', got {s.uav_layout!r}")
    if s.user_layout == "explicit":
        need(len(s.user_positions) == s.num_users,
             f"scenario.user_positions: {len(s.user_positions)} positions given for num_users={s.num_users} "
             "(give one [x, y] per user, or set user_layout = 'random')")
    if s.uav_layout == "explicit":
        for name in ("uav_start", "uav_end"):
            need(len(getattr(s, name)) == s.num_uavs,
                 f"scenario.{name}: {len(getattr(s, name))} positions given for num_uavs={s.num_uavs} "
                 "(give one [x, y] per UAV, or set uav_layout = 'line')")
    for name in ("jammer_start", "jammer_end", "eve_start", "eve_end"):
        need(len(getattr(s, name)) == 2, f"scenario.{name}: expected [x, y], got {getattr(s, name)}")
    for name in ("v_max", "altitude", "slot_s", "area_size", "bandwidth_hz", "carrier_hz", "e_max",
                 "u_tip", "v0_hover", "rho_air", "rotor_area", "r_max", "k_gp"):
        need(getattr(s, name) > 0, f"scenario.{name}: must be > 0, got {getattr(s, name)}")
    for name in ("uav_max_power", "jammer_max_power", "eve_speed", "min_distance", "e_0", "arrival_radius",
                 "p_blade", "p_induced", "d0_drag", "solidity"):
        need(getattr(s, name) >= 0, f"scenario.{name}: must be >= 0, got {getattr(s, name)}")
    need(s.a_min < s.a_max, f"scenario.a_min: must be below a_max, got a_min={s.a_min} >= a_max={s.a_max}")
    need(s.a_min <= 0 <= s.a_max, f"scenario.a_min/a_max: the range [{s.a_min}, {s.a_max}] must contain 0")
    need(0 < s.k_f <= 1, f"scenario.k_f: must be in (0, 1], got {s.k_f}")
    need(s.max_slots >= 1, f"scenario.max_slots: must be >= 1, got {s.max_slots}")
    need(cfg.rewards.reward_scale > 0, f"rewards.reward_scale: must be > 0, got {cfg.rewards.reward_scale}")
    need(t.episodes >= 1, f"train.episodes: must be >= 1, got {t.episodes}")
    need(t.batch_size >= 1, f"train.batch_size: must be >= 1, got {t.batch_size}")
    need(t.buffer_size >= t.batch_size, f"train.buffer_size: must be >= batch_size ({t.batch_size}), got {t.buffer_size}")
    need(0 <= t.gamma < 1, f"train.gamma: must be in [0, 1), got {t.gamma}")
    need(0 < t.tau <= 1, f"train.tau: must be in (0, 1], got {t.tau}")
    need(t.lr_actor > 0 and t.lr_critic > 0, "train.lr_actor/lr_critic: must be > 0")
    need(t.noise_sigma >= 0, f"train.noise_sigma: must be >= 0, got {t.noise_sigma}")
    need(len(t.hidden) >= 1 and all(h >= 1 for h in t.hidden), f"train.hidden: positive layer sizes, got {t.hidden}")
    need(len(t.expand_dims) == 3 and all(d >= 1 for d in t.expand_dims),
         f"train.expand_dims: three positive sizes [N_d, N_v, N_e], got {t.expand_dims}")
    need(t.updates_per_step >= 0, f"train.updates_per_step: must be >= 0, got {t.updates_per_step}")
    need(t.learning_starts >= 0, f"train.learning_starts: must be >= 0, got {t.learning_starts}")
    need(t.actor_preact_penalty >= 0, f"train.actor_preact_penalty: must be >= 0, got {t.actor_preact_penalty}")
    need(t.grad_clip >= 0, f"train.grad_clip: must be >= 0 (0 = off), got {t.grad_clip}")
    need(t.precision in PRECISIONS, f"train.precision: one of {', '.join(PRECISIONS)}, got {t.precision!r}")
    need(t.n_step >= 1, f"train.n_step: must be >= 1, got {t.n_step}")
    need(t.noise_sigma_start >= 0 and t.noise_decay_episodes >= 0,
         "train.noise_sigma_start / noise_decay_episodes: must be >= 0")
    need(t.demo_episodes >= 0 and t.demo_sigma >= 0, "train.demo_episodes / demo_sigma: must be >= 0")
    need(not (t.demo_episodes and not t.demo_plans), "train.demo_episodes: > 0 needs train.demo_plans")
    need(not (t.demo_keep and not t.demo_episodes), "train.demo_keep: needs train.demo_episodes > 0")
    need(t.checkpoint_every >= 1, f"train.checkpoint_every: must be >= 1, got {t.checkpoint_every}")
    need(t.threads >= 0, f"train.threads: must be >= 0, got {t.threads}")
    need(t.device in ("cpu", "cuda") or t.device.startswith("cuda:"), f"train.device: 'cpu' or 'cuda', got {t.device!r}")
    if problems:
        raise ConfigError("; ".join(problems))  # one line, every problem


# ---------------------------------------------------------------- TOML out

def _section_lines(obj: Any) -> list[str]:
    """``name = value  # [unit] provenance: doc`` per field; values formatted by tomli-w."""
    lines = []
    for f in fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            continue
        m = f.metadata
        text = tomli_w.dumps({f.name: value}).strip()
        text = _one_line(text) if isinstance(value, tuple) else text
        lines.append(f"{text}  # [{m['unit']}] {m['prov']}: {m['doc']}")
    return lines


def toml_value(value: Any) -> str:
    """One value as TOML text on one line (what ``--set KEY=VALUE`` reads back as the same value)."""
    return _one_line(tomli_w.dumps({"v": value}).strip())[len("v = "):]


def _one_line(toml_text: str) -> str:
    """tomli-w's ``key = value`` of a (nested) number array, folded onto one line."""
    text = re.sub(r"\s*\n\s*", " ", toml_text)
    return re.sub(r"\[ ", "[", re.sub(r",? \]", "]", text))


def to_toml(cfg: Config) -> str:
    """The configuration as valid TOML, each value commented with unit and provenance."""
    out = ["# uavsec configuration. [unit] provenance: description", *_section_lines(cfg)]
    for name in SECTIONS:
        out += ["", f"[{name}]", *_section_lines(getattr(cfg, name))]
    return "\n".join(out) + "\n"


def to_dict(cfg: Config) -> dict:
    """Plain nested dict (for JSON and hashing)."""
    return dataclasses.asdict(cfg)


def flat_fields(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Every field of a configuration as ``{"section.key": value}`` (top-level fields without a section)."""
    out: dict[str, Any] = {}
    for f in fields(obj):
        value = getattr(obj, f.name)
        out |= flat_fields(value, f"{prefix}{f.name}.") if dataclasses.is_dataclass(value) else {f"{prefix}{f.name}": value}
    return out


def differences(a: Config, b: Config) -> list[tuple[str, Any, Any]]:
    """(key, a's value, b's value) for every field on which two configurations differ, in field order."""
    fa, fb = flat_fields(a), flat_fields(b)
    return [(k, fa[k], fb[k]) for k in fa if fa[k] != fb[k]]
