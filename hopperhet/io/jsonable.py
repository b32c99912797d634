"""Plain-JSON form of results: what ``json.dumps`` can write, with no NaN or Infinity in it."""
from __future__ import annotations

import math
from pathlib import PurePath

import numpy as np


def to_jsonable(obj):
    """``obj`` with dicts (keys as str), lists, tuples and arrays made lists, NumPy scalars made
    Python numbers, non-finite floats made None (strict JSON has no NaN) and paths made str."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, PurePath):
        return str(obj)
    return obj
