"""The scene names the engine's event families (EngineSpec.events); the engine compiles in those
and refuses a list that would let disks through a boundary the geometry has."""
import numpy as np
import pytest

from hopperhet.config import SimulationConfig
from hopperhet.engine.engine import EngineSpec, default_families
from hopperhet.engine.kernels import FAMILIES
from hopperhet.geometry import box_geometry, hopper_geometry
from hopperhet.scenes import BOX_EVENTS, HOPPER_EVENTS, PERIODIC_BOX_EVENTS, build_scene


def _spec(geometry, events):
    return EngineSpec(geometry=geometry, radius=np.full(4, 0.5), mass=np.ones(4), events=events)


def test_scenes_name_their_families_and_the_defaults_agree():
    hopper = build_scene(SimulationConfig())
    box = build_scene(SimulationConfig(scene="box").with_overrides(["particles.n=50"]))
    periodic = build_scene(SimulationConfig(scene="box").with_overrides(["particles.n=50", "box.gravity=0",
                                                                         'box.periodic="xy"']))
    assert hopper.spec.features.families == HOPPER_EVENTS == default_families(hopper.geometry)
    assert box.spec.features.families == BOX_EVENTS == default_families(box.geometry)
    assert periodic.spec.features.families == PERIODIC_BOX_EVENTS == default_families(periodic.geometry)
    assert set(HOPPER_EVENTS) == set(FAMILIES)
    for name in FAMILIES:  # every family module has its kind and its two funcs' builder
        assert isinstance(FAMILIES[name].KIND, int) and callable(FAMILIES[name].build)


@pytest.mark.parametrize("events, words", [
    (("cell", "wall", "outlet", "pair"), "has corners"),  # a hopper without its corners
    (("cell", "wall", "corner", "outlet", "pair", "pair"), "distinct"),
    (("cell", "wall", "corner", "outlet", "pair", "spring"), "distinct names among"),
    (("wall", "corner", "outlet", "pair"), "'cell'"),
])
def test_a_family_list_that_does_not_fit_the_geometry_is_refused(events, words):
    with pytest.raises(ValueError, match=words):
        _spec(hopper_geometry(20.0, 6.0, 30.0, 40.0), events).features


def test_a_family_the_geometry_lacks_is_refused():
    with pytest.raises(ValueError, match="has no outlets"):
        _spec(box_geometry(10.0, 10.0), ("cell", "wall", "outlet", "pair")).features
