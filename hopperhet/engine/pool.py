"""Compiled engines kept for reuse within a process.

Taichi compiles an engine's kernels anew for every :class:`~.engine.EventEngine` instance
(tens of seconds each), so a process that runs several scenes with the same compile key (a
sweep, a calibration, a test session) hands each the engine of a finished one, re-bound to
its spec.  The key holds the scene's features and capacities, not its sizes
(:meth:`~.engine.EventEngine.compile_key`), so scenes of other openings or disk counts share
it.  Re-binding loads the spec's constants and sizes; the state then comes from ``load`` or
``set_state`` as for a new engine, so results are bitwise those of a fresh engine
(tests/test_hopper.py compares a rerun on a re-bound engine with the first run;
tests/test_engine_invariants.py a box run before and after a larger box on the same engine).
"""
from __future__ import annotations

import weakref

from .engine import EngineSpec, EventEngine

_POOL: dict = {}  # compile key -> (EventEngine, weakref to the object that uses it)
_RUNTIME: list = [None]  # the Taichi runtime the pooled engines belong to


def _compile_key(spec: EngineSpec):
    """The engine's compile key plus the Taichi thread count (None: not hashable, not pooled)."""
    from hopperhet.runtime import taichi_threads

    key = (EventEngine.compile_key(spec), taichi_threads())
    try:
        hash(key)
    except TypeError:
        return None
    return key


def engine_for(spec: EngineSpec, owner: object) -> EventEngine:
    """An engine for ``spec``, used by ``owner``: a pooled one with the same compile key whose
    previous owner is gone, re-bound to ``spec``; else a new one.  The pool holds owners by
    weak reference (it never keeps one alive) and is emptied when the Taichi runtime changes
    (a new thread count resets it)."""
    import taichi as ti

    from hopperhet.runtime import taichi_threads

    runtime = (taichi_threads(), id(ti.lang.impl.get_runtime().prog))
    if _RUNTIME[0] != runtime:
        _POOL.clear()
        _RUNTIME[0] = runtime
    key = _compile_key(spec)
    held = _POOL.get(key) if key is not None else None
    if held is not None and held[1]() is None:
        engine = held[0]
        engine.rebind(spec)
    else:
        engine = EventEngine(spec)
    if key is not None:
        _POOL[key] = (engine, weakref.ref(owner))
    return engine
