"""Taichi runtime set-up: the one place that calls ``ti.init``.

hopperhet never initialises Taichi at import.  :func:`ensure_taichi` initialises it on the
CPU with f64 defaults, ``fast_math=False`` (bitwise reproducible trajectories) and an
explicit offline kernel cache (``HOPPERHET_TI_CACHE``, default ``~/.cache/hopperhet/taichi``).
"""
from __future__ import annotations

import os
from pathlib import Path

_state: dict[str, int | None] = {"threads": None}


def default_threads() -> int:
    env = os.environ.get("HOPPERHET_THREADS")
    if env:
        return max(1, int(env))
    return max(1, os.cpu_count() or 1)


def cache_dir() -> Path:
    return Path(os.environ.get("HOPPERHET_TI_CACHE", Path.home() / ".cache" / "hopperhet" / "taichi"))


def ensure_taichi(threads: int | None = None, *, debug: bool = False) -> int:
    """Initialise Taichi once per process; returns the CPU thread count in use.

    Asking again with a different thread count resets Taichi (fields made before are lost).
    """
    import taichi as ti

    threads = threads or _state["threads"] or default_threads()
    if _state["threads"] == threads:
        return threads
    if _state["threads"] is not None:
        ti.reset()
    ti.init(
        arch=ti.cpu,
        default_fp=ti.f64,
        fast_math=False,
        cpu_max_num_threads=int(threads),
        offline_cache=True,
        offline_cache_file_path=str(cache_dir()),
        debug=debug,
        log_level=ti.WARN,
    )
    _state["threads"] = threads
    return threads


def taichi_threads() -> int | None:
    """Thread count of the live Taichi runtime, or None before :func:`ensure_taichi`."""
    return _state["threads"]
