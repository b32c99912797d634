"""What the benchmark scripts share: the machine record, the benchmark box and its warm-up, and how a
script starts a benchmark in a child process.

Only the standard library is imported here at module level (hopperhet inside the functions that
need it), so that a child importing a script of this package still imports the hopperhet its
parent chose (``bench_c_reference.py --hopperhet-rev``), whatever its revision.
"""
from __future__ import annotations

import math
import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent  # the repository root: where ``python -m benchmarks.X`` runs
MEAN_DISK_AREA = math.pi / 4.0 * (1.0**2 + 1.2**2) / 2.0  # 50:50 bidisperse, d = 1 and 1.2
POPPED = ("pair", "wall", "corner", "cell", "outlet", "stale")
COLLISIONS = ("pair", "wall", "corner")
INELASTIC_GRAVITY = ["box.gravity=1", "collisions.mu=0.8", "collisions.mu_wall=0.5"]  # the scaling box
ELASTIC_NO_GRAVITY = ["box.gravity=0", "collisions.mu=1", "collisions.mu_wall=1"]  # the specialisation box
DYNAMO_SCENE = [*ELASTIC_NO_GRAVITY, 'box.periodic="xy"']  # DynamO's scene: periodic, no walls


# --------------------------------------------------------------------------- child processes
def module_command(module: str, *args) -> list[str]:
    """The command line that runs ``benchmarks.<module>`` with ``args`` in a fresh interpreter (this
    one's).  Run it with ``cwd=ROOT``, so that the child finds this package."""
    return [sys.executable, "-m", f"benchmarks.{module}", *(str(a) for a in args)]


def child_json(module: str, *args, what: str) -> dict:
    """Run :func:`module_command` (``module``, ``args``) from ROOT and return the last JSON object
    it printed; RuntimeError naming ``what`` with its exit code and stderr's tail if it failed."""
    import json

    p = subprocess.run(module_command(module, *args), capture_output=True, text=True, cwd=str(ROOT))
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode != 0 or not lines:
        raise RuntimeError(f"{what}: exit {p.returncode}\n{p.stderr[-3000:]}")
    return json.loads(lines[-1])


# --------------------------------------------------------------------------- machine record
def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def package_versions(names) -> dict:
    """The installed version of each distribution in ``names`` (None if absent; nothing is imported)."""
    from importlib import metadata

    versions = {}
    for pkg in names:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return versions


def machine_info() -> dict:
    """CPU model, cores, load, software versions, source revision and date."""
    versions = package_versions(("hopperhet", "taichi", "numpy", "h5py"))
    try:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5).stdout.strip()
        dirty = bool(subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, timeout=5).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        rev, dirty = "unknown", None
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = None
    return {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": {"cpu_model": cpu_model(), "cores": os.cpu_count(), "cores_available": affinity,
                    "load_average_at_start": list(os.getloadavg()), "platform": platform.platform()},
        "versions": {"python": platform.python_version(), **versions},
        "source": {"git_commit": rev, "uncommitted_changes": dirty},
        "threads": int(os.environ.get("HOPPERHET_THREADS", "1")),
    }


# --------------------------------------------------------------------------- the benchmark box
def box_width(n: int, area_fraction: float) -> float:
    return math.sqrt(n * MEAN_DISK_AREA / area_fraction)


def box_overrides(n: int, area_fraction: float) -> list[str]:
    """The benchmark box: N disks at ``area_fraction`` in a square-ish box, an endless run from t = 0."""
    return ['scene="box"', f"particles.n={n}", f"box.width={box_width(n, area_fraction)!r}",
            f"box.area_fraction={area_fraction}", "run.total_time=1e6", "run.discard_time=0"]


def box_simulation(n: int, area_fraction: float, overrides: list[str], general: bool = False):
    """The benchmark box as a :class:`hopperhet.simulation.Simulation` (Taichi started, one thread)."""
    from hopperhet.config import SimulationConfig
    from hopperhet.runtime import ensure_taichi
    from hopperhet.simulation import Simulation

    ensure_taichi(1)
    cfg = SimulationConfig().with_overrides([*box_overrides(n, area_fraction), *overrides])
    return Simulation(cfg, general=general)


def warm_up(e, warmup_time: float, max_events: float = math.inf) -> tuple[int, float]:
    """Run engine ``e`` to ``warmup_time`` (at most ``max_events``), synchronise and prepare
    there; returns (events run, time reached)."""
    warm = 0
    while warm < max_events:
        want = int(min(1_000_000, max_events - warm))
        got = e.run(warmup_time, want)
        warm += got
        if got < want:  # reached warmup_time
            break
    t = float(e.clock[None])
    e.synchronise(t)
    e.prepare(t)
    return warm, t
