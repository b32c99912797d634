"""hopperhet.io.RunFile, the reader of the run file, and the plain-value HDF5 trees of
hopperhet.io.hdf5 (issue 14, item 1: hopperhet.io owns the run file)."""
from __future__ import annotations

import subprocess
import sys

import h5py
import numpy as np
import pytest

from hopperhet.io import CheckpointError, FileError, RunFile, TrajectoryFile, read_tree, write_tree

N = 5
CONFIG = 'scene = "box"\n\n[particles]\nn = 5\n'


def frame(i: int) -> dict:
    rng = np.random.default_rng(i)
    present = np.ones(N, np.int8)
    present[i % N] = 0
    position = rng.normal(size=(N, 2))
    position[i % N] = np.nan
    return dict(step=i, time=0.5 * i, position=position, velocity=rng.normal(size=(N, 2)),
                disk_observables={"present": present}, scene_observables={"queue": np.int32(i)})


@pytest.fixture
def run_path(tmp_path):
    path = tmp_path / "run.h5"
    with TrajectoryFile.create(path, species=np.zeros(N, np.int32), diameter=np.linspace(1, 1.2, N),
                               mass=np.ones(N), box_lo=[-3.0, 0.0], box_hi=[3.0, 9.0], config_toml=CONFIG,
                               provenance={"seed": 4}, disk_observables={"present": np.int8},
                               scene_observables={"queue": (np.int32, ())}) as f:
        for i in range(6):
            f.append_frame(**frame(i))
        f.write_parameter_series("history_time", np.arange(8.0), 8)
        f.write_parameter_array("analysis_region", np.array([-1.0, 1.0, 2.0, 5.0]))
        f.set_text("flow_analysis_json", '{"v_f": 1.0}')
        f.write_checkpoint({"pos": np.zeros((N, 2))}, {"k": 5}, 6)
    return path


def test_reads_back_what_the_writer_wrote(run_path):
    with RunFile.open(run_path) as run:
        assert (run.n_frames, run.n_disks) == (6, N)
        assert run.config_toml == CONFIG and run.config_dict == {"scene": "box", "particles": {"n": 5}}
        assert run.provenance == {"seed": 4} and run.text("flow_analysis_json") == '{"v_f": 1.0}'
        assert run.text("clogged") is None
        np.testing.assert_array_equal(run.times(), 0.5 * np.arange(6))
        for i, (p, v, here) in enumerate(zip(run.positions(), run.velocities(), run.present())):
            want = frame(i)
            np.testing.assert_array_equal(p, want["position"])
            np.testing.assert_array_equal(v, want["velocity"])
            np.testing.assert_array_equal(here, want["disk_observables"]["present"] != 0)
        np.testing.assert_array_equal(run.positions(slice(2, 4)), run.positions()[2:4])
        np.testing.assert_array_equal(run.positions(np.array([1, 4])), run.positions()[[1, 4]])
        np.testing.assert_array_equal(run.diameter, np.linspace(1, 1.2, N))
        lo, hi = run.box
        assert list(lo) == [-3.0, 0.0] and list(hi) == [3.0, 9.0]
        assert run.has_parameter("analysis_region") and not run.has_parameter("flow_vf")
        assert list(run.parameter("analysis_region")) == [-1.0, 1.0, 2.0, 5.0]
        assert list(run.history(["time"], 3)["time"]) == [0.0, 1.0, 2.0]
        assert len(run.history(["time"])["time"]) == 8
        arrays, attrs, n_frames = run.read_checkpoint()
        assert attrs == {"k": 5} and n_frames == 6 and arrays["pos"].shape == (N, 2)
        assert set(run.datasets("observables")) == {f"observables/{g}/{k}" for g in ("disks/present", "queue")
                                                    for k in ("step", "time", "value")}
    with pytest.raises(ValueError, match="closed"):
        run.times()


def test_the_writer_reads_what_it_has_written(run_path):
    with TrajectoryFile.open_append(run_path) as f:
        f.append_frame(**frame(6))
        assert f.n_frames == 7 and len(f.times()) == 7
        np.testing.assert_array_equal(f.positions(slice(6, 7))[0], frame(6)["position"])
        assert f.provenance == {"seed": 4}


def test_frames_of_a_killed_write_are_cut_to_the_complete_ones(run_path):
    with h5py.File(run_path, "r+") as h5:
        h5["particles/disks/position/value"].resize(4, axis=0)
    with RunFile.open(run_path) as run:
        assert run.n_frames == 4 and run.times().shape == (4,) and run.present().shape == (4, N)


def test_a_file_without_the_layout_reads_as_empty_or_one_line_errors(tmp_path):
    path = tmp_path / "bare.h5"
    with h5py.File(path, "w") as h5:
        h5.create_group("parameters")
    with RunFile.open(path) as run:
        assert run.config_dict == {} and run.provenance == {} and run.n_frames == 0
        assert run.diameter is None and run.present() is None
        with pytest.raises(FileError, match=r"bare.h5: not a hopperhet run file \(no /parameters config_toml\)"):
            run.config_toml
        with pytest.raises(FileError, match="no /particles/disks/position"):
            run.positions()
        with pytest.raises(FileError, match="no dataset /parameters/analysis_region"):
            run.parameter("analysis_region")
        with pytest.raises(CheckpointError):
            run.read_checkpoint()
    with pytest.raises(FileError, match="no such file"):
        RunFile.open(tmp_path / "missing.h5")


def test_another_particles_group_and_a_diameter_element(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as h5:
        for key, value in (("step", np.arange(3)), ("time", np.arange(3.0)), ("value", np.zeros((3, 2, 2)))):
            h5[f"particles/grains/position/{key}"] = value
        h5["particles/grains/diameter/value"] = np.array([[2.0], [3.0], [4.0]])
    with RunFile.open(path) as run:
        assert run.n_frames == 3 and list(run.diameter) == [2.0, 2.0]


def test_tree_round_trip(tmp_path):
    path = tmp_path / "tree.h5"
    datasets = {"grid/r": np.arange(3.0), "n": np.array([1, 2], np.int64)}
    attrs = {"": {"name": "x", "flag": True}, "grid": {"count": 3}, "empty": {}}
    write_tree(path, datasets, attrs)
    with h5py.File(path, "r") as h5:
        got_datasets, got_attrs = read_tree(h5)
    assert got_datasets.keys() == datasets.keys() and all(np.array_equal(got_datasets[k], v) for k, v in datasets.items())
    assert got_attrs == attrs


def test_the_simulator_does_not_import_the_analysis():
    code = ("import sys, hopperhet.simulation, hopperhet.flow; "
            "print([m for m in sys.modules if m.startswith('hopperhet.analysis')])")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "[]"
