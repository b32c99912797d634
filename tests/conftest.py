"""Shared test set-up: one Taichi runtime per test process, a cache inside the work tree, and the
slowest test files collected first."""
import os

import pytest

os.environ.setdefault("HOPPERHET_TI_CACHE", os.path.join(os.path.dirname(__file__), "..", ".taichi_cache"))

#: The slowest files (cold kernel compiles, child processes, the end-to-end chain), longest first,
#: by the suite's --durations.  pytest-xdist's --dist loadfile hands files to the workers in
#: collection order, so starting with these keeps one of them from being left to run alone at
#: the end (a clean-clone run once spent its last 7 minutes on test_chain.py by itself).
SLOW_FIRST = ("test_chain.py", "test_reproducibility.py", "test_stress.py", "test_hopper.py",
              "test_bench_error.py", "test_engine_invariants.py", "test_sweep.py", "test_figures.py")


def pytest_collection_modifyitems(config, items):
    """Reorder whole files (each file's tests keep their order, so module fixtures are shared)."""
    rank = {name: k for k, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(scope="session")
def taichi_runtime():
    from hopperhet.runtime import ensure_taichi

    return ensure_taichi()
