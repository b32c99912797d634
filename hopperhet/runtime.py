"""Taichi runtime set-up: the one place that calls ``ti.init``.

hopperhet never initialises Taichi at import.  :func:`ensure_taichi` initialises it on the
CPU with f64 defaults, ``fast_math=False`` (bitwise reproducible trajectories) and an
explicit offline kernel cache (``HOPPERHET_TI_CACHE``, default ``~/.cache/hopperhet/taichi``).
Taichi's start-up lines go to stderr, so the library never writes to stdout.
"""
from __future__ import annotations

import contextlib
import io
import os
import sys
import warnings
from pathlib import Path

_state: dict[str, int | None] = {"threads": None}


def default_threads() -> int:
    env = os.environ.get("HOPPERHET_THREADS")
    if env:
        return max(1, int(env))
    return max(1, os.cpu_count() or 1)


SYNC_LOOPS = ("auto", "serial", "parallel")


def sync_loops() -> str:
    """How the engine's synchronisation kernels loop over disks: ``HOPPERHET_SYNC_LOOPS``, one
    of SYNC_LOOPS (default "auto": serialized up to engine.SERIAL_SYNC_MAX_N disks, parallel
    above).  Either gives bitwise the same state; "parallel" exists so that tests can run the
    parallel kernels on small scenes, "serial" for timing them."""
    mode = os.environ.get("HOPPERHET_SYNC_LOOPS", "auto").strip().lower() or "auto"
    if mode not in SYNC_LOOPS:
        raise ValueError(f"HOPPERHET_SYNC_LOOPS = {mode!r} is not allowed: expected one of {', '.join(SYNC_LOOPS)}")
    return mode


def cache_dir() -> Path:
    return Path(os.environ.get("HOPPERHET_TI_CACHE", Path.home() / ".cache" / "hopperhet" / "taichi"))


def _initialised_elsewhere() -> bool:
    if "taichi" not in sys.modules:
        return False
    import taichi as ti

    return ti.lang.impl.get_runtime().prog is not None


def ensure_taichi(threads: int | None = None, *, debug: bool = False, keep_existing: bool = False) -> int:
    """Initialise Taichi once per process; returns the CPU thread count in use.

    Asking again with a different thread count resets Taichi (fields made before are lost),
    unless ``keep_existing``, which uses whatever runtime is live.  A runtime that someone
    else initialised is adopted (with a warning if it runs with fast_math).
    """
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    import taichi as ti

    if threads is not None and threads < 1:
        raise ValueError(f"threads = {threads} is not allowed: expected an integer >= 1")
    if _state["threads"] is None and _initialised_elsewhere():
        if ti.lang.impl.current_cfg().fast_math:
            warnings.warn("Taichi was initialised elsewhere with fast_math=True: results may differ in the "
                          "last bits from a fast_math=False run", RuntimeWarning, stacklevel=2)
        _state["threads"] = int(ti.lang.impl.current_cfg().cpu_max_num_threads)
    if _state["threads"] is not None and (keep_existing or threads is None or threads == _state["threads"]):
        return int(_state["threads"])
    threads = threads or default_threads()
    if _state["threads"] is not None:
        ti.reset()
    said = io.StringIO()  # ti.init prints "[Taichi] Starting on arch=x64" unconditionally: keep it quiet
    with contextlib.redirect_stdout(said):
        ti.init(
            arch=ti.cpu,
            default_fp=ti.f64,
            fast_math=False,
            cpu_max_num_threads=int(threads),
            offline_cache=True,
            offline_cache_file_path=str(cache_dir()),
            debug=debug,
            log_level=os.environ.get("HOPPERHET_TI_LOG_LEVEL", "warn"),
        )
    rest = [line for line in said.getvalue().splitlines() if not line.startswith("[Taichi] Starting on arch=")]
    if rest:  # anything else it says goes to stderr, as before
        print("\n".join(rest), file=sys.stderr)
    _state["threads"] = int(threads)
    return int(threads)


def taichi_threads() -> int | None:
    """Thread count of the live Taichi runtime, or None before :func:`ensure_taichi`."""
    return _state["threads"]
