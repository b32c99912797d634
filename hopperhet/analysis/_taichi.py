"""Taichi start-up for the analysis kernels: one tiny helper, swappable for hopperhet.runtime.

Nothing here runs at import time.  :func:`ensure_taichi` initialises Taichi on the CPU in f64
the first time a kernel is needed, unless someone (the engine, a test) has initialised it
already, in which case the existing runtime is used as it is.
"""
from __future__ import annotations

import contextlib
import os
import sys
import warnings

_DEFAULT_CACHE = os.path.join(os.path.expanduser("~"), ".cache", "hopperhet", "taichi")


def taichi_initialised() -> bool:
    """True when a Taichi program exists (someone already called ``ti.init``)."""
    if "taichi" not in sys.modules:
        return False
    import taichi as ti

    return ti.lang.impl.get_runtime().prog is not None


def ensure_taichi(threads: int | None = None):
    """Initialise Taichi for the analysis if it is not initialised yet; return the module.

    ``ti.init(arch=ti.cpu, default_fp=ti.f64, fast_math=False, offline_cache=True, ...)`` with
    the cache in ``$HOPPERHET_TI_CACHE`` (default ``~/.cache/hopperhet/taichi``) and
    ``cpu_max_num_threads`` from ``threads``, else ``$HOPPERHET_THREADS``, else Taichi's
    default.  Integer defaults stay i32; kernels use i64 for counters explicitly.  Taichi's
    start-up lines are sent to stderr, so the library never writes to stdout.  When Taichi
    is already initialised, ``threads`` is ignored and that runtime is used; kernels declare
    f64 explicitly, so a default_fp=f32 runtime gives the same numbers, but fast_math=True
    may change the last bits (a RuntimeWarning says so).
    """
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    import taichi as ti

    if taichi_initialised():
        if ti.lang.impl.current_cfg().fast_math:
            warnings.warn("Taichi was initialised elsewhere with fast_math=True: analysis results may differ "
                          "in the last bits from a fast_math=False run", RuntimeWarning, stacklevel=2)
        return ti
    with contextlib.redirect_stdout(sys.stderr):
        if threads is None and os.environ.get("HOPPERHET_THREADS"):
            threads = int(os.environ["HOPPERHET_THREADS"])
        kwargs = {}
        if threads is not None:
            if threads < 1:
                raise ValueError(f"threads = {threads} is not allowed: expected an integer >= 1")
            kwargs["cpu_max_num_threads"] = int(threads)
        ti.init(
            arch=ti.cpu,
            default_fp=ti.f64,
            fast_math=False,
            offline_cache=True,
            offline_cache_file_path=os.environ.get("HOPPERHET_TI_CACHE", _DEFAULT_CACHE),
            log_level=os.environ.get("HOPPERHET_TI_LOG_LEVEL", "warn"),
            **kwargs,
        )
    return ti
