"""The box placement: disks fill the box at exactly the asked area fraction, apart and inside its
walls, or the scene is refused naming the parameter."""
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hopperhet.config import ConfigError, SimulationConfig
from hopperhet.placement import fill_box, species_and_diameters, stretched_lattice
from hopperhet.scenes import build_scene


def _gaps(pos, diameter, width, height):
    """Smallest pair gap and smallest gap to a wall."""
    r = 0.5 * diameter
    d = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1)) - (r[:, None] + r[None, :])
    np.fill_diagonal(d, np.inf)
    wall = np.min(np.concatenate([pos[:, 0] - r, width - pos[:, 0] - r, pos[:, 1] - r, height - pos[:, 1] - r]))
    return float(d.min()) if len(pos) > 1 else math.inf, float(wall)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 400), width=st.floats(2.0, 60.0), phi=st.floats(0.05, 0.9),
       fraction_small=st.sampled_from([0.0, 0.5, 1.0]), seed=st.integers(0, 2**31))
@example(n=2, width=7.0, phi=0.125, fraction_small=1.0, seed=0)  # two disks in a thin box: jitter past the floor
def test_fill_box_places_apart_and_inside_or_refuses(n, width, phi, fraction_small, seed):
    _, diameter = species_and_diameters(n, 1.0, 1.2, fraction_small, seed)
    height = float(np.sum(np.pi * diameter**2 / 4.0)) / (phi * width)
    try:
        pos = fill_box(width, height, diameter, seed)
    except ValueError as exc:
        assert "box" in str(exc)
        return
    assert pos.shape == (n, 2) and np.all(np.isfinite(pos))
    pair, wall = _gaps(pos, diameter, width, height)
    assert pair >= 0.0 and wall >= -1e-12


@pytest.mark.parametrize("n,width,phi", [(1000, 40.0, 0.7), (1000, 40.5, 0.584), (300, 20.0, 0.8), (1000, 30.0, 0.85)])
def test_box_scene_is_at_exactly_the_asked_area_fraction(n, width, phi):
    cfg = SimulationConfig().with_overrides(['scene="box"', f"particles.n={n}", f"box.width={width}",
                                             f"box.area_fraction={phi}"])
    scene = build_scene(cfg)
    lo, hi = scene.geometry.lo, scene.geometry.hi
    area = float(np.sum(np.pi * scene.diameter**2 / 4.0))
    assert hi[0] - lo[0] == width
    assert area / ((hi[0] - lo[0]) * (hi[1] - lo[1])) == pytest.approx(phi, rel=1e-12)
    pair, wall = _gaps(scene.pos, scene.diameter, width, hi[1])
    assert pair >= 0.0 and wall >= -1e-12


def test_a_taller_box_holds_the_disks_at_the_fraction_in_its_lower_part():
    cfg = SimulationConfig().with_overrides(['scene="box"', "particles.n=300", "box.width=20", "box.height=60",
                                             "box.area_fraction=0.7"])
    scene = build_scene(cfg)
    fill = float(np.sum(np.pi * scene.diameter**2 / 4.0)) / (0.7 * 20.0)
    assert scene.geometry.hi[1] == 60.0
    assert np.max(scene.pos[:, 1] + 0.5 * scene.diameter) <= fill + 1e-12
    assert np.max(scene.pos[:, 1] + 0.5 * scene.diameter) > 0.9 * fill  # filled to the top of its part


@pytest.mark.parametrize("overrides,name", [
    (["particles.n=50", "box.width=40"], "box.area_fraction"),  # a box 1.7 tall: one row cannot hold 50
    (["particles.n=300", "box.width=20", "box.area_fraction=0.88"], "box.area_fraction"),
    (["particles.n=300", "box.width=20", "box.height=10"], "box.height"),
])
def test_a_box_that_cannot_hold_its_disks_is_refused_by_name(overrides, name):
    cfg = SimulationConfig().with_overrides(['scene="box"', *overrides])
    with pytest.raises(ConfigError, match=name):
        build_scene(cfg)


def test_stretched_lattice_spans_its_rectangle_and_spreads_its_vacancies():
    sites, a = stretched_lattice(97, 0.0, 10.0, 0.0, 8.0)
    assert len(np.unique(sites, axis=0)) == 97
    assert sites[:, 0].min() == 0.0 and sites[:, 0].max() == pytest.approx(10.0)
    assert sites[:, 1].min() == 0.0 and sites[:, 1].max() == pytest.approx(8.0)
    d = np.sqrt(((sites[:, None] - sites[None]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    assert d.min() == pytest.approx(a, rel=1e-12)


@pytest.mark.parametrize("n", [50, 300, 1000])
def test_the_default_box_is_square_and_holds_any_number_of_disks(n):
    cfg = SimulationConfig().with_overrides(['scene="box"', f"particles.n={n}"])
    scene = build_scene(cfg)
    (x0, y0), (x1, y1) = scene.geometry.lo, scene.geometry.hi
    assert x1 - x0 == pytest.approx(y1 - y0, rel=1e-12)
    area = float(np.sum(np.pi * scene.diameter**2 / 4.0))
    assert area / ((x1 - x0) * (y1 - y0)) == pytest.approx(cfg.box.area_fraction, rel=1e-12)
