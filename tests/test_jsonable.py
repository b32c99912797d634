"""hopperhet.io.jsonable: results become strict JSON (no NaN) without losing finite values."""
import json
import math
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hopperhet.io.jsonable import to_jsonable


def test_nested_results_become_strict_json():
    obj = {"a": np.float64(1.5), 2: [np.int32(3), (np.nan, math.inf)], "arr": np.array([[1.0, np.nan]]),
           "path": Path("/x/y.h5"), "flag": np.bool_(True), "none": None, "text": "t"}
    out = to_jsonable(obj)
    text = json.dumps(out, allow_nan=False)  # raises on NaN or Infinity
    assert json.loads(text) == {"a": 1.5, "2": [3, [None, None]], "arr": [[1.0, None]], "path": "/x/y.h5",
                                "flag": True, "none": None, "text": "t"}
    assert type(out["a"]) is float and type(out["2"][0]) is int


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=20))
def test_finite_floats_survive_exactly(values):
    out = to_jsonable(np.array(values, dtype=np.float64))
    assert out == [v if math.isfinite(v) else None for v in values]
    json.dumps(out, allow_nan=False)
