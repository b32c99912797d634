"""The H5MD loader and Trajectory validation: good files, every bad file's clear error."""
import h5py
import numpy as np
import pytest

from hopperhet.analysis import Trajectory, TrajectoryError, load_trajectory
from hopperhet.analysis.region import region_from_profile

F, N = 12, 5


def write_run(path, *, n_value=F, n_time=F, n_step=None, dim=2, time_mode="array", times=None,
              observables=True, velocity=True, region=True, groups=("disks",), h5md=True):
    """A small hopperhet-style H5MD file, written with h5py directly; knobs make it broken."""
    rng = np.random.default_rng(0)
    n_step = n_time if n_step is None else n_step
    t = np.arange(n_time) * 0.5 if times is None else np.asarray(times, dtype=float)
    with h5py.File(path, "w") as f:
        if h5md:
            f.create_group("h5md").attrs["version"] = np.array([1, 1])
        for g in groups:
            p = f.create_group(f"particles/{g}")
            pos = p.create_group("position")
            pos["value"] = rng.uniform(0, 10, (n_value, N, dim))
            if time_mode == "array":
                pos["step"] = np.arange(n_step, dtype=np.int64) * 10
                pos["time"] = t
            elif time_mode == "fixed":
                pos["step"] = 10
                pos["time"] = 0.5
            if velocity:
                v = p.create_group("velocity")
                v["value"] = rng.normal(size=(n_value, N, dim))
                v["step"] = np.arange(n_step, dtype=np.int64) * 10
                v["time"] = t
            p["diameter"] = np.where(np.arange(N) % 2, 1.2, 1.0)
            if observables:
                for name, value in (("present", np.ones((n_value, N), np.int8)),
                                    ("reinsertions", np.zeros((n_value, N), np.int32))):
                    if name == "present":
                        value[3, 1] = 0
                    else:
                        value[4, 2] = 1
                    o = f.create_group(f"observables/{g}/{name}")
                    o["value"] = value
                    o["step"] = np.arange(n_step, dtype=np.int64) * 10
                    o["time"] = t
        par = f.create_group("parameters")
        par.attrs["config_toml"] = 'scene = "hopper"\n'
        if region:
            par["analysis_region"] = np.array([1.0, 9.0, 2.0, 8.0])
    return path


def test_reads_a_hopperhet_file(tmp_path):
    traj = load_trajectory(write_run(tmp_path / "run.h5"))
    assert traj.positions.shape == (F, N, 2) and traj.times.shape == (F,)
    assert traj.region == (1.0, 9.0, 2.0, 8.0)
    assert traj.present[3, 1] == False and traj.present.sum() == F * N - 1  # noqa: E712
    assert traj.reinserted[4, 2] and traj.reinserted.sum() == 1
    np.testing.assert_array_equal(traj.diameters, [1.0, 1.2, 1.0, 1.2, 1.0])
    assert traj.velocities.shape == (F, N, 2)
    assert traj.source.endswith("run.h5")


def test_missing_observables_are_none(tmp_path):
    traj = load_trajectory(write_run(tmp_path / "bare.h5", observables=False, velocity=False, region=False))
    assert traj.present is None and traj.reinserted is None and traj.velocities is None and traj.region is None


def test_not_hdf5(tmp_path):
    p = tmp_path / "text.h5"
    p.write_text("hello")
    with pytest.raises(TrajectoryError, match="not an HDF5 file"):
        load_trajectory(p)


def test_not_h5md(tmp_path):
    with pytest.raises(TrajectoryError, match="not an H5MD file"):
        load_trajectory(write_run(tmp_path / "x.h5", h5md=False))


def test_missing_file(tmp_path):
    with pytest.raises(TrajectoryError, match="no such file"):
        load_trajectory(tmp_path / "nothing.h5")


def test_no_position(tmp_path):
    p = tmp_path / "nopos.h5"
    with h5py.File(p, "w") as f:
        f.create_group("h5md").attrs["version"] = [1, 1]
        f.create_group("particles/disks")["diameter"] = np.ones(3)
    with pytest.raises(TrajectoryError, match="no /particles/disks/position"):
        load_trajectory(p)


def test_no_time_array(tmp_path):
    with pytest.raises(TrajectoryError, match="no time array"):
        load_trajectory(write_run(tmp_path / "t.h5", time_mode="none", velocity=False, observables=False))


def test_fixed_time_step_form_is_named(tmp_path):
    with pytest.raises(TrajectoryError, match="fixed time-step"):
        load_trajectory(write_run(tmp_path / "fixed.h5", time_mode="fixed", velocity=False, observables=False))


def test_three_dimensional_data(tmp_path):
    with pytest.raises(TrajectoryError, match="3D"):
        load_trajectory(write_run(tmp_path / "3d.h5", dim=3))


def test_times_not_increasing(tmp_path):
    times = np.arange(F) * 0.5
    times[6] = times[5]
    with pytest.raises(TrajectoryError, match="not strictly increasing"):
        load_trajectory(write_run(tmp_path / "t.h5", times=times))


@pytest.mark.parametrize("n_value,n_time", [(F, F - 3), (F - 4, F)])
def test_truncated_file_warns_and_uses_complete_frames(tmp_path, n_value, n_time):
    path = write_run(tmp_path / "cut.h5", n_value=n_value, n_time=n_time)
    with pytest.warns(RuntimeWarning, match="truncated"):
        traj = load_trajectory(path)
    assert traj.n_frames == min(n_value, n_time)
    with h5py.File(path) as f:
        np.testing.assert_array_equal(traj.positions, f["particles/disks/position/value"][: traj.n_frames])


def test_several_groups_need_a_choice(tmp_path):
    path = write_run(tmp_path / "two.h5", groups=("big", "small"))
    with pytest.raises(TrajectoryError, match="several particles groups"):
        load_trajectory(path)
    assert load_trajectory(path, group="small").n_disks == N
    with pytest.raises(TrajectoryError, match="no particles group 'medium'"):
        load_trajectory(path, group="medium")


def test_frame_slice_with_step_breaks_segments_over_gaps(tmp_path):
    traj = load_trajectory(write_run(tmp_path / "run.h5"), frames=slice(0, None, 2))
    assert traj.n_frames == F // 2
    # disk 1 was absent at frame 3 and disk 2 re-inserted at frame 4: both break at kept frame 4 (index 2)
    assert traj.reinserted[2, 1] and traj.reinserted[2, 2]
    assert traj.reinserted.sum() == 2


def test_select_frames_in_memory_equals_selecting_on_load(tmp_path):
    path = write_run(tmp_path / "run.h5")
    full, loaded = load_trajectory(path), load_trajectory(path, frames=slice(0, None, 2))
    picked = full.select_frames(slice(0, None, 2))
    for name in ("positions", "times", "present", "reinserted", "velocities"):
        a, b = getattr(picked, name), getattr(loaded, name)
        assert (a is None and b is None) or np.array_equal(a, b), name
    assert picked.region == full.region
    assert (picked.diameters is None and full.diameters is None) or np.array_equal(picked.diameters, full.diameters)
    with pytest.raises(TrajectoryError, match="forward"):
        full.select_frames(slice(None, None, -1))


# ----------------------------------------------------------------------------- Trajectory validation
def good(**changes):
    base = dict(positions=np.zeros((4, 3, 2)), times=np.arange(4.0))
    base.update(changes)
    return base


@pytest.mark.parametrize("changes,message", [
    (dict(positions=np.zeros((4, 3))), "shape \\[F, N, 2\\]"),
    (dict(positions=np.zeros((4, 3, 3))), "2D"),
    (dict(times=np.array([0.0, 1.0, 1.0, 2.0])), "strictly increasing"),
    (dict(times=np.arange(5.0)), "times must have shape"),
    (dict(present=np.ones((4, 2), bool)), "present must have shape"),
    (dict(reinserted=np.ones((3, 3), bool)), "reinserted must have shape"),
    (dict(velocities=np.zeros((4, 3, 1))), "velocities must have the shape"),
    (dict(diameters=np.ones(2)), "diameters must have shape"),
    (dict(region=(1.0, 0.0, 0.0, 1.0)), "x0 < x1"),
    (dict(positions=np.zeros((1, 3, 2)), times=np.zeros(1)), "at least 2 frames"),
])
def test_trajectory_rejects_bad_input(changes, message):
    with pytest.raises(TrajectoryError, match=message):
        Trajectory(**good(**changes))


def test_nan_positions_only_where_absent():
    pos = np.zeros((4, 3, 2))
    pos[2, 1] = np.nan
    with pytest.raises(TrajectoryError, match="NaN or infinite where the disk is present \\(frame 2, disk 1\\)"):
        Trajectory(**good(positions=pos))
    present = np.ones((4, 3), bool)
    present[2, 1] = False
    traj = Trajectory(**good(positions=pos, present=present))
    assert not traj.positions.flags.writeable


# ----------------------------------------------------------------------------- region heuristic
def test_region_from_profile_finds_the_uniform_dense_channel():
    """A channel x in [0, 20] above y = 10 flowing at v_y = -1; a funnel (narrower, faster)
    below y = 10; a dilute layer above y = 40.  A must avoid all three and the walls."""
    rng = np.random.default_rng(1)
    n_frames, n = 50, 3000
    y = np.concatenate([np.linspace(10, 40, int(0.8 * n)), rng.uniform(0, 10, int(0.15 * n)),
                        rng.uniform(40, 50, n - int(0.8 * n) - int(0.15 * n))])
    y = np.broadcast_to(y, (n_frames, n)) + rng.normal(0, 0.01, (n_frames, n))
    half = np.minimum(np.where(y < 10, 3.0 + y, 9.5), 9.5)  # funnel: half-width 3 at y = 0, the channel's 9.5 above
    x = 10.0 + rng.uniform(-1, 1, (n_frames, n)) * half
    vy = np.where(y < 10, -1.0 - (10 - y) * 0.3, -1.0) + rng.normal(0, 0.05, (n_frames, n))
    pos = np.stack([x, y], axis=-1)
    vel = np.stack([np.zeros_like(vy), vy], axis=-1)
    (x0, x1, y0, y1), prof = region_from_profile(pos, vel, np.ones((n_frames, n), bool))
    wall_lo, wall_hi = x.min() - 0.5, x.max() + 0.5
    assert x0 == pytest.approx(wall_lo + 2.0) and x1 == pytest.approx(wall_hi - 2.0)
    # the funnel's top and the free surface found, and A at least 5 d from each
    assert 3.0 <= prof.funnel_top <= 10.0 and 38.0 <= prof.surface <= 42.0
    assert y0 >= prof.funnel_top + 5.0 and y1 <= prof.surface - 5.0 and y1 - y0 >= 18.0


def test_region_checks_flag_a_temperature_gradient():
    """The same dense channel, but hot at the bottom: granular temperature 4x across A.  The
    heuristic keeps A where T is uniform within 25%, and the checks flag a given region that
    spans the gradient, naming the temperature."""
    from hopperhet.analysis.region import RegionTolerances, channel_profile, check_region

    rng = np.random.default_rng(2)
    n_frames, n = 120, 4000
    x = rng.uniform(0, 20, (n_frames, n))
    y = rng.uniform(0, 40, (n_frames, n))
    spread = np.where(y < 20, 0.2, 0.1)  # T = spread^2: 4x hotter below y = 20
    vel = np.stack([rng.normal(0, 1, (n_frames, n)) * spread, -1.0 + rng.normal(0, 1, (n_frames, n)) * spread], -1)
    pos = np.stack([x, y], axis=-1)
    valid = np.ones((n_frames, n), bool)
    tol = RegionTolerances(margin=0.0)
    (_, _, y0, y1), _ = region_from_profile(pos, vel, valid, tolerances=tol)
    assert y0 >= 20.0 - 0.01 or y1 <= 20.0 + 0.01  # on one side of the step (rows start at the lowest disk)
    given = (2.0, 18.0, 4.0, 36.0)
    checks = check_region(channel_profile(pos, vel, valid, given, tolerances=tol), given, tol)
    assert not checks["passed"] and checks["failed"] == ["temperature"]
    assert checks["temperature_deviation"] > 0.5


def test_reads_a_file_written_by_the_io_layer(tmp_path):
    """Round trip through hopperhet.io.h5md.TrajectoryFile, the simulator's writer."""
    h5md = pytest.importorskip("hopperhet.io.h5md")
    rng = np.random.default_rng(3)
    n = 6
    path = tmp_path / "sim.h5"
    with h5md.TrajectoryFile.create(path, species=np.zeros(n, np.int32), diameter=np.ones(n), mass=np.ones(n),
                                    box_lo=[0.0, 0.0], box_hi=[10.0, 10.0], config_toml='scene = "box"\n',
                                    provenance={}, disk_observables={"present": np.int8, "reinsertions": np.int32}) as run:
        for f in range(8):
            present = np.ones(n, np.int8)
            present[2] = 0 if f == 3 else 1
            reins = np.zeros(n, np.int32)
            reins[4] = 1 if f == 5 else 0
            run.append_frame(10 * f, 0.05 * f, rng.uniform(0, 10, (n, 2)), rng.normal(size=(n, 2)),
                             {"present": present, "reinsertions": reins})
        run.write_parameter_array("analysis_region", np.array([1.0, 9.0, 1.0, 9.0]))
    traj = load_trajectory(path)
    assert traj.n_frames == 8 and traj.n_disks == n and traj.region == (1.0, 9.0, 1.0, 9.0)
    assert not traj.present[3, 2] and traj.present.sum() == 8 * n - 1
    assert traj.reinserted[5, 4] and traj.reinserted.sum() == 1
    np.testing.assert_allclose(traj.times, 0.05 * np.arange(8))
