"""Shared test set-up: one Taichi runtime per test process, a cache inside the work tree."""
import os

import pytest

os.environ.setdefault("HOPPERHET_TI_CACHE", os.path.join(os.path.dirname(__file__), "..", ".taichi_cache"))


@pytest.fixture(scope="session")
def taichi_runtime():
    from hopperhet.runtime import ensure_taichi

    return ensure_taichi()
