import math

import pytest

from hopperhet.config import ConfigError, SimulationConfig


def test_toml_round_trip():
    cfg = SimulationConfig().with_overrides(["collisions.mu=0.9", "run.seed=7", 'scene="box"'])
    assert SimulationConfig.from_toml(cfg.to_toml()) == cfg
    assert cfg.collisions.mu == 0.9 and cfg.run.seed == 7 and cfg.scene == "box"


@pytest.mark.parametrize("item,param", [
    ("collisions.mu=1.5", "collisions.mu"),
    ("collisions.mu=-0.1", "collisions.mu"),
    ("particles.d_small=-1", "particles.d_small"),
    ("box.area_fraction=0.95", "box.area_fraction"),
    ("collisions.v_cut=nan", "collisions.v_cut"),
    ("collisions.v_cut=inf", "collisions.v_cut"),
    ("hopper.opening=30", "hopper.opening"),
    ("hopper.funnel_angle=90", "hopper.funnel_angle"),
    ("hopper.funnel_angle=0", "hopper.funnel_angle"),
    ("nonsense=1", "nonsense"),
    ("run.dt_snap=0", "run.dt_snap"),
])
def test_bad_values_name_the_parameter(item, param):
    with pytest.raises(ConfigError) as info:
        SimulationConfig().with_overrides([item])
    assert info.value.parameter == param
    assert param in str(info.value)


def test_ambiguous_bare_key_is_refused():
    with pytest.raises(ConfigError, match="box.width|hopper.width"):
        SimulationConfig().with_overrides(["width=10"])


def test_unique_bare_key_is_accepted():
    assert SimulationConfig().with_overrides(["mu=0.5"]).collisions.mu == 0.5


def test_narrow_channel_is_refused():
    with pytest.raises(ConfigError, match="hopper.width"):
        SimulationConfig().with_overrides(["hopper.width=2", "hopper.opening=1"])


def test_sync_schedule():
    run = SimulationConfig().run
    assert run.n_sync == 20000 and run.first_recorded == 10000
    assert math.isclose(run.sync_time(run.first_recorded), 500.0)


# --------------------------------------------------------------------------- hopperhet config
def test_every_key_is_listed_with_unit_range_and_source():
    from dataclasses import fields

    from hopperhet.config import ASSUMED, PAPER, UNITS, parameters

    listed = parameters()
    cfg = SimulationConfig()
    keys = ["scene"] + [f"{s}.{f.name}" for s in ("particles", "collisions", "box", "hopper", "run")
                        for f in fields(getattr(cfg, s))]
    assert [p.key for p in listed] == keys and set(UNITS) == set(keys)
    assert PAPER <= set(keys)
    for p in listed:
        assert p.unit and p.allowed and p.source in ("paper", "assumed", "method")
        assert (p.source == "assumed") == (p.key in ASSUMED and p.key not in PAPER)


def test_the_listed_range_is_the_one_the_check_enforces():
    import re

    from hopperhet.config import parameters

    checked = 0
    for p in parameters():
        m = re.fullmatch(r"a number in ([\[(])(\S+), (\S+)([\])])", p.allowed)
        if not m or p.key.startswith("box.") or not re.fullmatch(r"[-+0-9.e]+", m.group(3)):
            continue  # only plain numeric bounds (box.* need the box scene)
        too_big = float(m.group(3)) * 2 + 1
        with pytest.raises(ConfigError) as info:
            SimulationConfig().with_overrides([f"{p.key}={too_big!r}"])
        assert info.value.parameter == p.key and info.value.allowed == p.allowed
        checked += 1
    assert checked >= 15


def test_config_command_lists_keys_and_prints_a_default_toml():
    from typer.testing import CliRunner

    from hopperhet.cli.app import app

    out = CliRunner().invoke(app, ["config", "hopper.width", "run"])
    assert out.exit_code == 0, out.output
    lines = out.output.splitlines()
    assert lines[0].split() == ["key", "default", "unit", "allowed", "default", "is"]
    assert any(ln.split()[:3] == ["hopper.width", f"{SimulationConfig().hopper.width:g}", "d_s"] for ln in lines)
    assert sum(ln.startswith("run.") for ln in lines) == 9 and "hopper.width:" in out.output  # its assumption
    bad = CliRunner().invoke(app, ["config", "hopper.widht"])
    assert bad.exit_code == 2 and "hopper.widht" in bad.output
    toml = CliRunner().invoke(app, ["config", "--toml"])
    assert toml.exit_code == 0 and SimulationConfig.from_toml(toml.output) == SimulationConfig()


@pytest.mark.parametrize("command", ["simulate", "analyze", "calibrate", "sweep", "figures", "config"])
def test_help_shows_flags_as_flags(command):
    """On/off options take no value, and the help says so: no ``<bool>`` beside them, while
    options with a value keep their type."""
    from typer.testing import CliRunner

    from hopperhet.cli.app import app

    import re

    text = CliRunner().invoke(app, [command, "--help"], terminal_width=120).output
    assert "<bool>" not in text
    flag = re.search(r"--(quiet|overwrite|toml)\s+(\S+)", text)
    assert flag and flag.group(2)[0].isupper()  # the flag's description follows it, no value label
    assert command == "config" or re.search(r"--\S+\s+-?\w?\s*<(int|float|path|text)>", text)


def test_a_run_is_the_same_run_whatever_the_unused_scene_section_says():
    """A finished hopper run stays the same run when a box default changes (and the other way round):
    sweeps and calibrations skip it instead of refusing or redoing it."""
    hopper = SimulationConfig()
    assert hopper.same_run(hopper.with_overrides(["box.width=40", "box.area_fraction=0.6"]))
    assert not hopper.same_run(hopper.with_overrides(["hopper.width=25"]))
    assert "box.width" not in hopper.run_identity() and "hopper.width" in hopper.run_identity()
    box = SimulationConfig().with_overrides(['scene="box"'])
    assert box.same_run(box.with_overrides(["hopper.opening=7"]))
    assert not box.same_run(box.with_overrides(["box.area_fraction=0.6"]))
    assert not box.same_run(hopper)
