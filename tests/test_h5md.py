"""Tests of the H5MD run file: layout, validation, overwrite refusal, kills, checkpoints, resume."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hopperhet
from hopperhet.io import h5md
from hopperhet.io.h5md import CheckpointError, TrajectoryFile, is_h5md

DISK_OBS = {"collisions": np.int64, "present": np.int8, "reinsertions": np.int32}
SCENE_OBS = {"outflow": (np.int64, ()), "flux": (np.float64, (3,))}
CONFIG = '[particles]\nn = 7\n'
PROVENANCE = {"seed": 1, "note": "test"}


def make_run(path, n=7, **options) -> TrajectoryFile:
    """A new run file of ``n`` disks with the observables above."""
    kwargs = dict(species=np.arange(n) % 2, diameter=1.0 + 0.2 * (np.arange(n) % 2), mass=np.linspace(1, 2, n),
                  box_lo=[-12.5, 0.0], box_hi=[12.5, 80.0], config_toml=CONFIG, provenance=PROVENANCE,
                  disk_observables=DISK_OBS, scene_observables=SCENE_OBS)
    kwargs.update(options)
    return TrajectoryFile.create(path, **kwargs)


def frame(i: int, n: int = 7) -> dict:
    """Deterministic contents of frame ``i`` (arguments of append_frame)."""
    rng = np.random.default_rng(1000 + i)
    return dict(step=10 * i, time=0.05 * i, position=rng.normal(size=(n, 2)), velocity=rng.normal(size=(n, 2)),
                disk_observables={"collisions": rng.integers(0, 2**40, n), "present": rng.integers(0, 2, n).astype(np.int8),
                                  "reinsertions": rng.integers(0, 9, n).astype(np.int32)},
                scene_observables={"outflow": np.int64(i * 3), "flux": rng.normal(size=3)})


def state(i: int) -> dict:
    """Deterministic checkpoint contents taken at frame ``i``."""
    return dict(arrays={"position": np.full((7, 2), float(i)), "counter": np.array(i, dtype=np.uint64)},
                attrs={"time": 0.05 * i, "step": 10 * i, "label": f"ckpt {i}"}, n_frames=i)


def write_frames(run: TrajectoryFile, start: int, stop: int, n: int = 7) -> None:
    for i in range(start, stop):
        run.append_frame(**frame(i, n))


def datasets(path) -> dict[str, tuple]:
    """Every dataset of the file as {name: (dtype, shape, raw bytes)} and every attribute as {name@attr: repr}."""
    found = {}

    def visit(name, obj):
        for key, value in obj.attrs.items():
            found[f"{name}@{key}"] = repr(value)
        if isinstance(obj, h5py.Dataset):
            data = obj[()]
            found[name] = (obj.dtype, obj.shape, np.asarray(data).tobytes())

    with h5py.File(path, "r") as h5:
        visit("/", h5)
        h5.visititems(visit)
    return found


def series_length(h5: h5py.File) -> int:
    return min(len(ds) for ds in _frame_datasets(h5))


def _frame_datasets(h5):
    groups = ["particles/disks/position", "particles/disks/velocity", "observables/outflow", "observables/flux"]
    groups += [f"observables/disks/{k}" for k in DISK_OBS]
    return [h5[g][k] for g in groups for k in ("step", "time", "value")]


def assert_frames_equal(h5: h5py.File, n_frames: int, n: int = 7) -> None:
    """Frames 0 .. n_frames-1 of an open h5py file equal frame(i) bit for bit."""
    data = {g: {k: h5[g][k][:n_frames] for k in ("step", "time", "value")} for g in
            ["particles/disks/position", "particles/disks/velocity", "observables/outflow", "observables/flux",
             *[f"observables/disks/{k}" for k in DISK_OBS]]}
    for i in range(n_frames):
        want = frame(i, n)
        values = {"particles/disks/position": want["position"], "particles/disks/velocity": want["velocity"],
                  **{f"observables/disks/{k}": v for k, v in want["disk_observables"].items()},
                  **{f"observables/{k}": v for k, v in want["scene_observables"].items()}}
        for group, value in values.items():
            assert data[group]["step"][i] == want["step"], (group, i)
            assert data[group]["time"][i] == want["time"], (group, i)
            got = data[group]["value"][i]
            assert np.asarray(value).astype(got.dtype).tobytes() == np.asarray(got).tobytes(), (group, i)


# --------------------------------------------------------------------------- layout and round trip
def test_layout_and_round_trip(tmp_path):
    path = tmp_path / "run.h5"
    with make_run(path, author="A. Tester") as run:
        write_frames(run, 0, 5)
        run.write_parameter_array("analysis_region", [1.0, 2.0, 3.0, 4.0])
        run.write_parameter_array("analysis_region", [2.0, 3.0, 4.0, 5.0])
        run.set_text("provenance_json", json.dumps({"end": "now"}))
        assert (run.n_frames, run.n_disks) == (5, 7)
        assert run.disk_observables == {k: np.dtype(v) for k, v in DISK_OBS.items()}
        assert run.scene_observables == {"outflow": (np.dtype(np.int64), ()), "flux": (np.dtype(np.float64), (3,))}
    assert is_h5md(path)
    with h5py.File(path, "r") as h5:
        assert list(h5["h5md"].attrs["version"]) == [1, 1]
        assert h5["h5md"].attrs["version"].dtype.kind == "i"
        assert h5["h5md/author"].attrs["name"] == b"A. Tester"
        assert h5["h5md/creator"].attrs["name"] == b"hopperhet"
        assert h5["h5md/creator"].attrs["version"] == hopperhet.__version__.encode()
        box = h5["particles/disks/box"]
        assert box.attrs["dimension"] == 2
        assert list(box.attrs["boundary"]) == [b"none", b"none"] and box.attrs["boundary"].dtype.kind == "S"
        assert box["edges"][:].tolist() == [25.0, 80.0]
        assert box["lo"][:].tolist() == [-12.5, 0.0] and box["hi"][:].tolist() == [12.5, 80.0]
        disks = h5["particles/disks"]
        assert disks["species"].dtype == np.int32 and disks["species"][:].tolist() == [0, 1, 0, 1, 0, 1, 0]
        assert disks["diameter"].dtype == np.float64 and disks["diameter"][1] == 1.2
        assert disks["mass"][:].tolist() == np.linspace(1, 2, 7).tolist()
        assert disks["position/value"].shape == (5, 7, 2) and disks["position/value"].dtype == np.float64
        assert disks["velocity/value"].shape == (5, 7, 2)
        for name, dtype in DISK_OBS.items():
            assert h5[f"observables/disks/{name}/value"].dtype == dtype
            assert h5[f"observables/disks/{name}/value"].shape == (5, 7)
        assert h5["observables/outflow/value"].shape == (5,)
        assert h5["observables/flux/value"].shape == (5, 3)
        assert_frames_equal(h5, 5)
        params = h5["parameters"]
        assert params.attrs["config_toml"] == CONFIG
        assert json.loads(params.attrs["provenance_json"]) == {"end": "now"}
        assert params["analysis_region"][:].tolist() == [2.0, 3.0, 4.0, 5.0]


def test_frame_datasets_are_separate_chunked_and_resizable(tmp_path):
    path = tmp_path / "run.h5"
    with make_run(path, n=1000) as run:
        write_frames(run, 0, 2, n=1000)
    with h5py.File(path, "r") as h5:
        frame_sets = _frame_datasets(h5)
        assert len({ds.id for ds in frame_sets}) == len(frame_sets), "step/time must not be shared links"
        for ds in frame_sets:
            assert ds.maxshape[0] is None and ds.chunks is not None and ds.compression is None
        assert h5["particles/disks/position/step"].chunks == (h5md.TIME_CHUNK,)
        value = h5["particles/disks/position/value"]
        assert value.chunks[1:] == (1000, 2)
        chunk_bytes = np.prod(value.chunks) * 8
        assert 16_000 <= chunk_bytes <= 1 << 20


def test_gzip_option_round_trips(tmp_path):
    path = tmp_path / "run.h5"
    with make_run(path, gzip=4) as run:
        write_frames(run, 0, 4)
    with h5py.File(path, "r") as h5:
        assert h5["particles/disks/position/value"].compression == "gzip"
        assert_frames_equal(h5, 4)


def test_is_h5md(tmp_path):
    (tmp_path / "text.h5").write_text("not hdf5")
    with h5py.File(tmp_path / "plain.h5", "w") as h5:
        h5["x"] = 1
    assert not is_h5md(tmp_path / "missing.h5")
    assert not is_h5md(tmp_path / "text.h5")
    assert not is_h5md(tmp_path / "plain.h5")
    with pytest.raises(ValueError, match="not an H5MD"):
        TrajectoryFile.open_append(tmp_path / "plain.h5")


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize("change, message", [
    (dict(position=np.zeros((6, 2))), r"position has shape \(6, 2\); expected \(7, 2\)"),
    (dict(velocity=np.zeros((7, 3))), r"velocity has shape \(7, 3\)"),
    (dict(position=np.zeros((7, 2), dtype=complex)), "position has dtype complex128"),
    (dict(disk_observables={"collisions": np.zeros(7), "present": np.zeros(7, np.int8),
                            "reinsertions": np.zeros(7, np.int32)}), "'collisions' has dtype float64"),
    (dict(disk_observables={"collisions": np.zeros(7, int), "present": np.full(7, 300),
                            "reinsertions": np.zeros(7, np.int32)}), "'present' holds values outside the range of int8"),
    (dict(disk_observables={"collisions": np.zeros(7, int)}), "expected exactly"),
    (dict(scene_observables={"outflow": np.int64(1)}), "scene observables .* expected exactly"),
    (dict(scene_observables={"outflow": np.int64(1), "flux": np.zeros(2)}), r"'flux' has shape \(2,\); expected \(3,\)"),
    (dict(step=1.5), "step = 1.5"),
    (dict(time=float("nan")), "time = nan"),
])
def test_bad_frames_are_refused_and_write_nothing(tmp_path, change, message):
    with make_run(tmp_path / "run.h5") as run:
        write_frames(run, 0, 2)
        with pytest.raises(ValueError, match=message):
            run.append_frame(**{**frame(2), **change})
        assert run.n_frames == 2
        write_frames(run, 2, 3)
    with h5py.File(tmp_path / "run.h5", "r") as h5:
        assert {len(ds) for ds in _frame_datasets(h5)} == {3}
        assert_frames_equal(h5, 3)


@pytest.mark.parametrize("change, message", [
    (dict(species=np.zeros((7, 1), int)), "species has shape"),
    (dict(diameter=np.ones(6)), r"diameter has shape \(6,\)"),
    (dict(box_hi=[12.5, -1.0]), "box_hi > box_lo"),
    (dict(box_lo=[0.0]), "box_lo has shape"),
    (dict(disk_observables={"a/b": np.int64}), "name 'a/b'"),
    (dict(disk_observables={"label": np.dtype("U4")}), "expected a bool, integer or float dtype"),
    (dict(scene_observables={"disks": (np.int64, ())}), "reserved"),
    (dict(scene_observables={"grid": (np.int64, (2, 2))}), r"shape \(2, 2\)"),
    (dict(gzip=12), "gzip"),
])
def test_bad_layouts_are_refused_before_creating(tmp_path, change, message):
    with pytest.raises(ValueError, match=message):
        make_run(tmp_path / "run.h5", **change)
    assert not (tmp_path / "run.h5").exists()


def test_closed_file_and_bad_truncation(tmp_path):
    run = make_run(tmp_path / "run.h5")
    write_frames(run, 0, 3)
    for bad in (-1, 4, 1.0, True):
        with pytest.raises(ValueError, match="n_frames"):
            run.truncate_frames(bad)
    run.close()
    run.close()
    with pytest.raises(ValueError, match="closed"):
        run.append_frame(**frame(3))


# --------------------------------------------------------------------------- overwrite refusal
@pytest.mark.parametrize("existing", ["run file", "other bytes"])
def test_existing_file_is_refused_and_untouched(tmp_path, existing):
    path = tmp_path / "run.h5"
    if existing == "run file":
        with make_run(path) as run:
            write_frames(run, 0, 3)
    else:
        path.write_bytes(b"precious data \x00\x01" * 100)
    before, mtime = path.read_bytes(), path.stat().st_mtime_ns
    with pytest.raises(FileExistsError, match="--overwrite") as err:
        make_run(path)
    assert str(path) in str(err.value)
    assert path.read_bytes() == before and path.stat().st_mtime_ns == mtime
    with make_run(path, overwrite=True) as run:
        assert run.n_frames == 0
    assert is_h5md(path)


# --------------------------------------------------------------------------- kills
WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {tests!r})
    from test_h5md import frame, make_run
    pause = {pause!r}
    run = make_run({path!r})
    i = 0
    while True:
        run.append_frame(**frame(i))
        i += 1
        if i % 8 == 0:
            run.write_checkpoint({{"x": np.full(50, i)}}, {{"k": i}}, i)
        print(i, flush=True)
        time.sleep(pause)
""")


def run_and_kill(path, *, pause: float, min_frames: int) -> int:
    """Start a writer subprocess, SIGKILL it once it reports ``min_frames``; return the last count it reported."""
    script = WRITER.format(tests=os.path.dirname(__file__), path=str(path), pause=pause)
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    reported = 0
    try:
        for line in child.stdout:
            reported = int(line)
            if reported >= min_frames:
                break
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
        child.stdout.close()
    assert reported >= min_frames, "the writer stopped early"
    return reported


@pytest.mark.parametrize("pause", [0.02, 0.0], ids=["between-frames", "busy-loop"])
def test_sigkill_leaves_every_flushed_frame_readable(tmp_path, pause):
    path = tmp_path / "killed.h5"
    reported = run_and_kill(path, pause=pause, min_frames=40 if pause == 0 else 12)
    with h5py.File(path, "r") as h5:  # an ordinary reader, no SWMR, no h5clear
        n = series_length(h5)
        assert n >= reported
        assert_frames_equal(h5, n)
        current = h5["checkpoint"].attrs["current"].decode()
        k = h5["checkpoint"][current].attrs["k"]
        assert np.all(h5["checkpoint"][current]["x"][:] == k) and h5["checkpoint"][current].attrs["n_frames"] == k
    with TrajectoryFile.open_append(path) as run:  # and --resume can carry on
        assert run.n_frames == n
        _, attrs, n_ckpt = run.read_checkpoint()
        run.truncate_frames(n_ckpt)
        write_frames(run, n_ckpt, n_ckpt + 5)
    with h5py.File(path, "r") as h5:
        assert_frames_equal(h5, n_ckpt + 5)
        assert {len(ds) for ds in _frame_datasets(h5)} == {n_ckpt + 5}


CHECKPOINT_KILLER = textwrap.dedent("""
    import sys, time
    import h5py, numpy as np
    sys.path.insert(0, {tests!r})
    from test_h5md import frame, make_run, state
    from hopperhet.io.h5md import TrajectoryFile
    run = make_run({path!r})
    for i in range(3):
        run.append_frame(**frame(i))
    run.write_checkpoint(**state(1))      # slot a
    run.write_checkpoint(**state(2))      # slot b
    def hang(*args, **kwargs):
        print("hanging", flush=True)
        time.sleep(60)
    if {where!r} == "mid-slot":           # after the first in-place array overwrite of slot a
        original = h5py.Dataset.__setitem__
        def partial(self, key, value):
            original(self, key, value)
            self.file.flush()
            hang()
        h5py.Dataset.__setitem__ = partial
    else:                                 # every array written, "current" not yet switched
        TrajectoryFile._mark_current = staticmethod(hang)
    run.write_checkpoint(**state(3))
""")


@pytest.mark.parametrize("where", ["mid-slot", "before-current"])
def test_checkpoint_survives_kill_during_write(tmp_path, where):
    path = tmp_path / "ckpt.h5"
    script = CHECKPOINT_KILLER.format(tests=os.path.dirname(__file__), path=str(path), where=where)
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "hanging"
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
        child.stdout.close()
    with h5py.File(path, "r") as h5:
        assert h5["checkpoint/a/position"][0, 0] == 3.0, "slot a was being overwritten when killed"
    with TrajectoryFile.open_append(path) as run:
        arrays, attrs, n_frames = run.read_checkpoint()
        want = state(2)
        assert n_frames == 2 and attrs == want["attrs"]
        assert arrays.keys() == want["arrays"].keys()
        for name, value in want["arrays"].items():
            assert arrays[name].dtype == value.dtype and np.array_equal(arrays[name], value)
        run.write_checkpoint(**state(3))
        arrays, attrs, n_frames = run.read_checkpoint()
        assert n_frames == 3 and attrs == state(3)["attrs"]


# --------------------------------------------------------------------------- checkpoints in process
def test_checkpoint_slots_alternate_in_place(tmp_path):
    path = tmp_path / "run.h5"
    with make_run(path) as run:
        with pytest.raises(CheckpointError, match="no checkpoint"):
            run.read_checkpoint()
        write_frames(run, 0, 30)
        slots, sizes = [], []
        for i in range(1, 30):
            run.write_checkpoint(**state(i))
            slots.append(run._h5["checkpoint"].attrs["current"].decode())  # the file is open here
            sizes.append(os.path.getsize(path))
            arrays, attrs, n_frames = run.read_checkpoint()
            assert n_frames == i and attrs == state(i)["attrs"]
            assert type(attrs["time"]) is float and type(attrs["step"]) is int and type(attrs["label"]) is str
            assert arrays["counter"].dtype == np.uint64 and arrays["counter"] == i
        assert slots[:4] == ["a", "b", "a", "b"] and len(set(slots[::2])) == 1
        assert sizes[-1] == sizes[3], f"the file grew with repeated checkpoints: {sizes}"
        run.write_checkpoint({"position": np.zeros((3, 2)), "extra": np.arange(4)}, {"time": 1}, 5)
        arrays, attrs, _ = run.read_checkpoint()
        assert arrays["position"].shape == (3, 2) and set(arrays) == {"position", "extra"} and attrs == {"time": 1}
        with pytest.raises(ValueError, match="reserved"):
            run.write_checkpoint({}, {"n_frames": 3}, 3)
        with pytest.raises(ValueError, match="checkpoint n_frames"):
            run.write_checkpoint({}, {}, 31)


# --------------------------------------------------------------------------- resume
def uninterrupted(path, total: int, checkpoints: list[int], **options) -> None:
    with make_run(path, **options) as run:
        for i in range(total):
            run.append_frame(**frame(i))
            if i + 1 in checkpoints:
                run.write_checkpoint(**state(i + 1))


def resumed(path, total: int, checkpoints: list[int], stop: int, **options) -> None:
    """Run to ``stop`` frames, reopen, drop frames after the last checkpoint, run on to ``total``."""
    with make_run(path, **options) as run:
        for i in range(stop):
            run.append_frame(**frame(i))
            if i + 1 in checkpoints:
                run.write_checkpoint(**state(i + 1))
    with TrajectoryFile.open_append(path) as run:
        _, _, start = run.read_checkpoint()
        run.truncate_frames(start)
        for i in range(start, total):
            run.append_frame(**frame(i))
            if i + 1 in checkpoints and i + 1 > stop:
                run.write_checkpoint(**state(i + 1))


@pytest.mark.parametrize("gzip", [None, 1])
def test_resumed_run_equals_uninterrupted_run_bitwise(tmp_path, gzip):
    uninterrupted(tmp_path / "full.h5", 40, [10, 25, 35], gzip=gzip)
    resumed(tmp_path / "resumed.h5", 40, [10, 25, 35], stop=31, gzip=gzip)
    assert datasets(tmp_path / "full.h5") == datasets(tmp_path / "resumed.h5")


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(total=st.integers(2, 23), data=st.data())
def test_resume_across_chunk_boundaries(tmp_path_factory, monkeypatch, total, data):
    """Small chunks (3 frames of value, 4 of step/time) so cuts fall inside and on chunk edges."""
    monkeypatch.setattr(h5md, "TIME_CHUNK", 4)
    monkeypatch.setattr(h5md, "CHUNK_BYTES", 3 * 7 * 2 * 8)
    checkpoint = data.draw(st.integers(1, total - 1))
    stop = data.draw(st.integers(checkpoint, total))
    tmp = tmp_path_factory.mktemp("resume")
    uninterrupted(tmp / "full.h5", total, [checkpoint])
    resumed(tmp / "resumed.h5", total, [checkpoint], stop=stop)
    with h5py.File(tmp / "full.h5", "r") as h5:
        assert h5["particles/disks/position/value"].chunks[0] == 3
    assert datasets(tmp / "full.h5") == datasets(tmp / "resumed.h5")


def test_open_append_cuts_unequal_lengths_to_the_shortest(tmp_path):
    path = tmp_path / "run.h5"
    with make_run(path) as run:
        write_frames(run, 0, 6)
    with h5py.File(path, "r+") as h5:  # as if killed half way through writing frame 5
        h5["observables/disks/present/value"].resize(5, axis=0)
    with TrajectoryFile.open_append(path) as run:
        assert run.n_frames == 5
        write_frames(run, 5, 8)
    with h5py.File(path, "r") as h5:
        assert {len(ds) for ds in _frame_datasets(h5)} == {8}
        assert_frames_equal(h5, 8)


def test_parameter_series_appends_cuts_back_and_survives_reopening(tmp_path):
    """write_parameter_series: values[:n] whatever was stored before (a prefix is appended to,
    a longer series cut back), across chunk boundaries, a reopened file and a replaced name."""
    path = tmp_path / "series.h5"
    values = list(np.random.default_rng(5).normal(size=9000))
    with make_run(path) as run:
        for n in (0, 3, 3, 4095, 4097, 8200):
            run.write_parameter_series("history_x", values, n)
        run.write_parameter_series("history_x", values, 5000)  # a resumed run cuts back
    with h5py.File(path, "r") as f:
        ds = f["parameters/history_x"]
        assert ds.dtype == np.float64 and ds.maxshape == (None,)
        np.testing.assert_array_equal(ds[()], np.asarray(values[:5000]))
    with TrajectoryFile.open_append(path) as run:
        other = [2.0 * v for v in values]
        run.write_parameter_series("history_x", other, 6000)  # a stored prefix is kept as it is
        run.write_parameter_array("history_y", np.arange(3.0))
        run.write_parameter_series("history_y", values, 10)  # a fixed-size array is replaced by a series
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["parameters/history_x"][()], np.asarray(values[:5000] + other[5000:6000]))
        np.testing.assert_array_equal(f["parameters/history_y"][()], np.asarray(values[:10]))
    with TrajectoryFile.open_append(path) as run:
        run.write_parameter_series("history_x", values, 6001)
        run.write_parameter_array("history_x", np.arange(4))  # and a series by an array
        run.write_parameter_series("history_y", values, 12)
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["parameters/history_x"][()], np.arange(4))
        np.testing.assert_array_equal(f["parameters/history_y"][()], np.asarray(values[:12]))
