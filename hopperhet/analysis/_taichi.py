"""Taichi start-up for the analysis kernels, through :mod:`hopperhet.runtime`.

Nothing here runs at import time.  The analysis uses whatever runtime is live (the engine's,
a test's); only when none is, it initialises one with ``threads`` (else
``$HOPPERHET_THREADS``, else all cores).
"""
from __future__ import annotations

from hopperhet.runtime import _initialised_elsewhere, ensure_taichi as _ensure


def taichi_initialised() -> bool:
    """True when a Taichi program exists (someone already called ``ti.init``)."""
    return _initialised_elsewhere()


def ensure_taichi(threads: int | None = None):
    """Initialise Taichi for the analysis if it is not initialised yet; return the module."""
    import taichi as ti

    _ensure(threads, keep_existing=True)
    return ti
