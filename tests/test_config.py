"""Configuration: defaults from the paper, TOML round trip, --set overrides, one-line validation errors."""
from __future__ import annotations

from pathlib import Path

import pytest
from conftest import cli_subprocess as run_cli

from uavsec.config import Config, load_config, to_toml
from uavsec.errors import ConfigError



def test_paper_defaults() -> None:
    c = Config()
    s, t, k = c.scenario, c.train, c.rewards
    assert (s.num_uavs, s.num_users, s.altitude, s.v_max, s.e_max) == (2, 10, 70.0, 20.0, 13000.0)
    assert (s.uav_max_power, s.jammer_max_power, s.min_distance, s.k_f, s.r_max) == (1.0, 0.3, 50.0, 0.95, 150.0)
    assert s.uav_start == ((200.0, 0.0), (300.0, 0.0)) and s.jammer_start == (250.0, 250.0)
    assert s.eve_start == (0.0, 300.0) and s.eve_end == (510.0, 300.0)
    assert (t.lr_actor, t.gamma, t.buffer_size, t.batch_size, t.noise_sigma) == (1e-3, 0.9, 40000, 512, 0.1)
    assert t.hidden == (256, 128, 64) and t.expand_dims == (2, 2, 2)
    assert (k.kappa_th, k.kappa_nth, k.kappa_a, k.kappa_l) == (25.0, 1.0, -5.0, -10.0)


def test_toml_round_trip(tmp_path: Path) -> None:
    cfg = load_config(None, ["scenario.num_users=12", "scenario.user_layout='random'", "train.tau=0.05"])
    text = to_toml(cfg)
    assert "# [m/s] paper:" in text  # unit and provenance comments
    path = tmp_path / "c.toml"
    path.write_text(text)
    again = load_config(path)
    assert again == cfg
    assert to_toml(again) == text


@pytest.mark.parametrize("override, fragment", [
    ("scenario.num_userz=3", "did you mean 'num_users'"),
    ("scenario.v_max=0", "scenario.v_max: must be > 0"),
    ("scenario.uav_max_power=-1", "scenario.uav_max_power: must be >= 0"),
    ("scenario.a_min=6", "a_min: must be below a_max"),
    ("scenario.num_users=1", "must be >= M=2"),
    ("scenario.user_positions=[[1,2],[3,4],[5,6]]", "3 positions given for num_users=10"),
    ("scenario.uav_start=[[1,2],[3,4],[5,6]]", "3 positions given for num_uavs=2"),
    ("scenario.v_max='fast'", "expected a number"),
    ("train.batch_size=1.5", "expected an integer"),
    ("scheme='ben3'", "scheme: must be one of"),
    ("scenario.uav_start=[[1,2,3]]", "expected an [x, y] pair"),
    ("novalue", "expected KEY=VALUE"),
])
def test_bad_overrides(override: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(None, [override])
    assert fragment in str(err.value)


def test_malformed_toml_names_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[scenario]\nnum_uavs = 2\nv_max = = 3\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert "bad.toml" in str(err.value) and "line 3" in str(err.value)


def test_unknown_section_in_file(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[scenaro]\nnum_uavs = 2\n")
    with pytest.raises(ConfigError, match="did you mean 'scenario'"):
        load_config(path)


def test_cli_config_show_round_trip(tmp_path: Path) -> None:
    out = run_cli("config", "show", "--set", "scenario.eve_speed=7.5")
    assert out.returncode == 0, out.stderr
    (tmp_path / "c.toml").write_text(out.stdout)
    again = run_cli("config", "show", "--config", str(tmp_path / "c.toml"))
    assert again.stdout == out.stdout


def test_cli_bad_config_is_one_line_exit_2(tmp_path: Path) -> None:
    out = run_cli("config", "check", "--set", "scenario.v_max=-3")
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == ["error: scenario.v_max: must be > 0, got -3.0"]
    assert "Traceback" not in out.stderr
    missing = run_cli("config", "check", "--config", str(tmp_path / "nope.toml"))
    assert missing.returncode == 2 and "config file not found" in missing.stderr


def test_a_bad_value_from_the_config_file_names_the_file(tmp_path):
    path = tmp_path / "neg.toml"
    path.write_text("[scenario]\nnum_users = -5\n[train]\ngamma = 0.5\n")
    with pytest.raises(ConfigError) as exc:
        load_config(path, ["train.gamma=2"])
    msg = str(exc.value)
    assert msg.startswith(f"{path}: scenario.num_users: K=-5")          # the file's value, named with it
    assert "; train.gamma: must be in [0, 1), got 2.0" in msg            # the --set one, which the user just typed
    assert f"{path}: train.gamma" not in msg


def test_e0_profile_is_the_paper_profile_with_e0_1000():
    """Run 6 was started as `--profile paper --set scenario.e_0=1000.0`; the named profile resolves to the same."""
    assert load_config(None, profile="e0-1000") == load_config(None, ["scenario.e_0=1000.0"], profile="paper")
    assert load_config(None, profile="e0-1000").scenario.e_0 == 1000.0


def test_run7_profile_is_horizon_demos_with_e0_1000():
    """Run 7 was started as `--profile horizon-demos --set scenario.e_0=1000.0`; the named profile resolves to the same."""
    named = load_config(None, profile="horizon-demos-e0-1000")
    assert named == load_config(None, ["scenario.e_0=1000.0"], profile="horizon-demos")
    assert (named.scenario.e_0, named.train.gamma, named.train.n_step) == (1000.0, 0.99, 5)


def test_with_sets_applies_and_validates_set_expressions():
    from uavsec.config import with_sets
    cfg = with_sets(load_config(None), ["scenario.e_0=1000.0", "train.gamma=0.95"])
    assert (cfg.scenario.e_0, cfg.train.gamma) == (1000.0, 0.95)
    with pytest.raises(ConfigError, match="train.gamma"):
        with_sets(cfg, ["train.gamma=2"])
