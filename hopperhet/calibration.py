"""The hopper calibration table: opening width D against the measured flow velocity v_f.

The table ships in ``hopperhet/data/calibration.json``; :func:`opening_for_vf` interpolates it.
"""
from __future__ import annotations

import json
from importlib import resources

from hopperhet.config import ConfigError


def load_table() -> dict:
    try:
        text = resources.files("hopperhet").joinpath("data/calibration.json").read_text()
    except FileNotFoundError:
        return {"entries": []}
    return json.loads(text)


def opening_for_vf(vf: float) -> float:
    """Opening D giving flow velocity ``vf``, by linear interpolation in the shipped table."""
    entries = sorted(load_table().get("entries", []), key=lambda e: e["v_f"])
    if len(entries) < 2:
        raise ConfigError("--vf", vf, "a value covered by the calibration table (no table is shipped yet: "
                                      "set hopper.opening instead)")
    lo, hi = entries[0]["v_f"], entries[-1]["v_f"]
    if not lo <= vf <= hi:
        raise ConfigError("--vf", vf, f"a flow velocity in [{lo:g}, {hi:g}] (the calibrated range)")
    for a, b in zip(entries, entries[1:]):
        if a["v_f"] <= vf <= b["v_f"]:
            w = (vf - a["v_f"]) / (b["v_f"] - a["v_f"]) if b["v_f"] > a["v_f"] else 0.0
            return a["opening"] + w * (b["opening"] - a["opening"])
    return entries[-1]["opening"]
