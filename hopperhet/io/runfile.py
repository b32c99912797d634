"""Reading a run file: :class:`RunFile`, the one reader of hopperhet's run files.

The layout is described in :mod:`hopperhet.io.h5md`, whose writer
:class:`~hopperhet.io.h5md.TrajectoryFile` is a RunFile opened for appending, so what it has
written reads back through the same methods.  A RunFile also reads the parts that exist of
another program's H5MD file or of a partial run file: an element or dataset that is asked
for and missing raises :class:`~hopperhet.io.hdf5.FileError` naming it, while the
configuration dict, the provenance and the text attributes of a file without them are
empty (``{}``, ``None``).

    with RunFile.open("run.h5") as run:
        config = run.config_dict
        y = run.positions(slice(-10, None))[..., 1]
"""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from hopperhet.io.hdf5 import FileError, open_hdf5

#: The particles group of hopperhet's run files (/particles/disks, /observables/disks).
DISKS = "disks"
PARAMETERS = "/parameters"
OBSERVABLES = "/observables"
CHECKPOINT = "/checkpoint"
#: Checkpoint slot names, written alternately.
SLOTS = ("a", "b")
#: Slot attribute holding the number of frames written when the checkpoint was taken.
N_FRAMES_ATTR = "n_frames"
#: The layout version of the run files this hopperhet writes, and the newest it reads (the
#: ``format_version`` attribute of /parameters; a file without one is format 1).
RUN_FORMAT = 1
#: The prefix of the run-history series in /parameters (``history_time``, ``history_exited``, ...).
HISTORY_PREFIX = "history_"


class CheckpointError(RuntimeError):
    """The run file holds no valid checkpoint to resume from."""


class RunFile:
    """An open run file, read-only.  Make one with :meth:`open`; use as a context manager, or
    call :meth:`close`.

    Frames are the complete ones (:attr:`n_frames`); positions in d_s, velocities in
    d_s / sqrt(d_s / g), times in sqrt(d_s / g), all as f64 arrays.
    """

    def __init__(self, h5: h5py.File, group: str | None = None):
        """Wrap an open h5py file (internal).  ``group`` names the particles group; None:
        ``disks``, else the file's first group under /particles."""
        self._h5 = h5
        self._group = group if group is not None else _default_group(h5)

    @classmethod
    def open(cls, path, *, group: str | None = None) -> "RunFile":
        """Open ``path`` for reading (:class:`FileError`, one line, when it cannot be opened or
        is a run file of a newer format).  ``group`` as for the constructor.  Always a plain
        reader, also called on a subclass."""
        h5 = open_hdf5(path, what="a hopperhet run file")
        try:
            check_run_format(h5)
        except FileError:
            h5.close()
            raise
        return RunFile(h5, group)

    @property
    def path(self) -> Path:
        return Path(self._h5.filename)

    # ----------------------------------------------------------------- /parameters
    @property
    def config_toml(self) -> str:
        """The stored configuration (TOML text); :class:`FileError` when the file has none."""
        text = self.text("config_toml")
        if text is None:
            kind = "an analysis results file" if "summary_json" in self._h5.attrs else "no /parameters config_toml"
            raise FileError(f"{self._h5.filename}: not a hopperhet run file ({kind})")
        return text

    @property
    def config_dict(self) -> dict:
        """The stored configuration parsed as TOML ({} for a file that stores none)."""
        import tomllib

        text = self.text("config_toml")
        return tomllib.loads(text) if text else {}

    @property
    def provenance(self) -> dict:
        """The stored provenance (:mod:`hopperhet.io.provenance`; {} for a file that stores none)."""
        text = self.text("provenance_json")
        return json.loads(text) if text else {}

    def text(self, name: str) -> str | None:
        """The string attribute ``name`` of /parameters (``config_toml``, ``provenance_json``,
        ``flow_analysis_json``, ``clogged``); None when it is not there."""
        self._require_open()
        parameters = self._h5.get(PARAMETERS)
        value = None if parameters is None else parameters.attrs.get(name)
        if value is None:
            return None
        return value.decode("utf-8") if isinstance(value, bytes) else str(value)

    def has_parameter(self, name: str) -> bool:
        """True if /parameters holds the dataset ``name``."""
        self._require_open()
        parameters = self._h5.get(PARAMETERS)
        return parameters is not None and isinstance(parameters.get(name), h5py.Dataset)

    def parameter(self, name: str) -> np.ndarray:
        """The dataset /parameters/<name> read whole (``analysis_region``, ``flow_vf``,
        ``history_time``, ...); :class:`FileError` when it is not there."""
        return np.asarray(self._parameter(name)[()])

    def history(self, names, n: int | None = None) -> dict[str, np.ndarray]:
        """The run-history series ``history_<name>`` for each of ``names``: their first ``n``
        entries (synchronisations 0 .. n-1), all of them when ``n`` is None."""
        return {name: np.asarray(self._parameter(HISTORY_PREFIX + name)[:n]) for name in names}

    def _parameter(self, name: str) -> h5py.Dataset:
        if not self.has_parameter(name):
            raise FileError(f"{self._h5.filename}: no dataset {PARAMETERS}/{name}")
        return self._h5[PARAMETERS][name]

    # ----------------------------------------------------------------- frames
    @property
    def n_frames(self) -> int:
        """Number of complete frames: the shortest frame dataset of the particles group and the
        observables (a killed writer can leave them at unequal lengths); 0 when there are none."""
        lengths = [dataset.shape[0] for dataset in self._frame_datasets()]
        return min(lengths) if lengths else 0

    @property
    def n_disks(self) -> int:
        return int(self._element("position")["value"].shape[1])

    def times(self) -> np.ndarray:
        """[F] the time of every complete frame."""
        return np.asarray(self._element("position")["time"][: self.n_frames], dtype=np.float64)

    def positions(self, frames=slice(None)) -> np.ndarray:
        """[F', N, 2] disk centres at ``frames``: a slice of the complete frames, or increasing
        frame indices.  NaN where a disk is not in the hopper."""
        return self._values(self._element("position"), frames).astype(np.float64, copy=False)

    def velocities(self, frames=slice(None)) -> np.ndarray:
        """[F', N, 2] disk velocities at ``frames`` (as for :meth:`positions`)."""
        return self._values(self._element("velocity"), frames).astype(np.float64, copy=False)

    def present(self, frames=slice(None)) -> np.ndarray | None:
        """[F', N] bool: the disk is in the hopper, at ``frames`` (as for :meth:`positions`);
        None when the file records no ``present`` observable."""
        group = self._h5.get(f"{OBSERVABLES}/{self._group}")
        element = None if group is None else group.get("present")
        return None if element is None else self._values(element, frames) != 0

    @property
    def diameter(self) -> np.ndarray | None:
        """[N] f64 disk diameters (d_s; a time-dependent element's first frame, a single value
        broadcast to every disk); None when the file has none."""
        dataset = self._h5.get(f"/particles/{self._group}/diameter")
        if dataset is None:
            return None
        value = dataset["value"][0] if isinstance(dataset, h5py.Group) else dataset[()]
        return np.broadcast_to(np.asarray(value, dtype=np.float64), (self.n_disks,)).copy()

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) [2] f64: the corners of the simulation box (d_s)."""
        box = self._element("box")
        return np.asarray(box["lo"][()], dtype=np.float64), np.asarray(box["hi"][()], dtype=np.float64)

    def datasets(self, *groups: str) -> dict[str, np.ndarray]:
        """Every dataset under the top-level ``groups`` ("particles", "observables"), read whole,
        by its path without the leading slash."""
        self._require_open()
        out: dict[str, np.ndarray] = {}
        for top in groups:
            self._h5[top].visititems(lambda name, obj, top=top: out.__setitem__(f"{top}/{name}", obj[()])
                                     if isinstance(obj, h5py.Dataset) else None)
        return out

    def _element(self, name: str) -> h5py.Group:
        """The group /particles/<group>/<name>; :class:`FileError` when it is not there."""
        self._require_open()
        where = f"/particles/{self._group}/{name}"
        element = self._h5.get(where)
        if not isinstance(element, h5py.Group):
            raise FileError(f"{self._h5.filename}: no {where} (not a hopperhet run file)")
        return element

    def _values(self, element: h5py.Group, frames) -> np.ndarray:
        if isinstance(frames, slice):
            frames = slice(*frames.indices(self.n_frames))
        return np.asarray(element["value"][frames])

    def _frame_datasets(self) -> list[h5py.Dataset]:
        """The step, time and value datasets of every time-dependent element of the particles
        group and of the observables (scalar step and time of H5MD's fixed form excluded)."""
        self._require_open()
        parents = [self._h5.get(f"/particles/{self._group}"), self._h5.get(f"{OBSERVABLES}/{self._group}"),
                   self._h5.get(OBSERVABLES)]
        out = []
        for parent in (p for p in parents if isinstance(p, h5py.Group)):
            for element in parent.values():
                if isinstance(element, h5py.Group) and isinstance(element.get("value"), h5py.Dataset):
                    out += [d for d in (element.get(k) for k in ("step", "time", "value"))
                            if isinstance(d, h5py.Dataset) and d.ndim > 0]
        return out

    # ----------------------------------------------------------------- checkpoints
    def read_checkpoint(self) -> tuple[dict[str, np.ndarray], dict, int]:
        """The current checkpoint: (arrays, attrs, n_frames).  Raises CheckpointError if there is none."""
        self._require_open()
        root = self._h5.get(CHECKPOINT)
        slot = _current_slot(root) if root is not None else None
        if slot is None:
            raise CheckpointError(f"{self.path} holds no checkpoint to resume from")
        group = root[slot]
        arrays = {name: np.asarray(dataset[()]) for name, dataset in group.items()}
        attrs = {name: _python_scalar(value) for name, value in group.attrs.items()}
        return arrays, attrs, int(attrs.pop(N_FRAMES_ATTR))

    # ----------------------------------------------------------------- closing
    def close(self) -> None:
        """Close the file (flushing what a writer wrote); closing twice is harmless."""
        if self._h5.id.valid:
            self._h5.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _require_open(self) -> None:
        if not self._h5.id.valid:
            raise ValueError("the run file is closed")


def peek_time(path) -> tuple[float, float] | None:
    """(simulated time reached, total time) of a run file that another process may be writing
    (``hopperhet sweep`` watching its runs), from the run history and the configuration; None
    while the file is missing, has no history yet, or cannot be read at this moment.

    Opens the file read-only without HDF5's file locking, so it never blocks or disturbs the
    writer; a read that meets a frame being written fails and gives None (try again later).
    """
    try:
        with RunFile(h5py.File(path, "r", locking=False)) as run:
            total = float(run.config_dict["run"]["total_time"])
            times = run.history(["time"])["time"] if run.has_parameter(HISTORY_PREFIX + "time") else ()
            return (float(times[-1]) if len(times) else 0.0), total
    except Exception:  # missing, being created, mid-write: no reading this time
        return None


def check_run_format(h5: h5py.File) -> None:
    """:class:`FileError` naming the file when its ``/parameters`` ``format_version`` is newer
    than :data:`RUN_FORMAT` (a file of a later hopperhet, whose layout this one may misread)."""
    parameters = h5.get(PARAMETERS)
    found = None if parameters is None else parameters.attrs.get("format_version")
    if found is not None and int(found) > RUN_FORMAT:
        import hopperhet

        raise FileError(f"{h5.filename}: a hopperhet run file of format {int(found)}, newer than hopperhet "
                        f"{hopperhet.__version__} reads (formats up to {RUN_FORMAT}): upgrade hopperhet to read it")


def _default_group(h5: h5py.File) -> str:
    """``disks`` if the file has /particles/disks (or no particles group at all), else the first."""
    particles = h5.get("/particles")
    names = list(particles.keys()) if isinstance(particles, h5py.Group) else []
    return DISKS if DISKS in names or not names else names[0]


def _current_slot(root: h5py.Group) -> str | None:
    """Slot named by the ``current`` attribute of /checkpoint, None if unset."""
    value = root.attrs.get("current")
    if value is None:
        return None
    slot = value.decode() if isinstance(value, bytes) else str(value)
    return slot if slot in SLOTS and slot in root else None


def _python_scalar(value):
    if isinstance(value, bytes):
        return value.decode("utf-8")
    return value.item() if isinstance(value, np.generic) else value
