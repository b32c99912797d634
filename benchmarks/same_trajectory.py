"""Do two run files hold the same trajectory, bit for bit?

    python -m benchmarks.same_trajectory A.h5 B.h5

Compares every dataset under /particles and /observables (positions, velocities, per-disk
and scene observables, with their step and time arrays) by dtype, shape and bytes, and lists
the lines in which the two stored configurations differ (a newer hopperhet writes keys added
since, at their defaults).  Exit status 0 when every dataset is identical.  Used to show that
an engine change left the paper's trajectories as they were (README, "The paper's full run").
"""
from __future__ import annotations

import argparse
import difflib
import sys

from hopperhet.io import RunFile


def datasets(path: str, groups=("particles", "observables")) -> dict:
    with RunFile.open(path) as run:
        return run.datasets(*groups)


def config_text(path: str) -> str:
    with RunFile.open(path) as run:
        return run.config_toml


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", metavar="A.h5")
    ap.add_argument("b", metavar="B.h5")
    args = ap.parse_args(argv)
    a_path, b_path = args.a, args.b
    a, b = datasets(a_path), datasets(b_path)
    differ = sorted(k for k in set(a) | set(b)
                    if k not in a or k not in b or a[k].dtype != b[k].dtype or a[k].shape != b[k].shape
                    or a[k].tobytes() != b[k].tobytes())
    print(f"{len(set(a) & set(b))} datasets in both; {len(differ)} differ" + (f": {differ}" if differ else ""))
    diff = [ln for ln in difflib.unified_diff(config_text(a_path).splitlines(), config_text(b_path).splitlines(),
                                              lineterm="", n=0) if ln[:1] in "+-" and ln[:3] not in ("+++", "---")]
    print("configuration differences:", ", ".join(diff) if diff else "none")
    return 0 if not differ else 1


if __name__ == "__main__":
    sys.exit(main())
