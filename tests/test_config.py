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
