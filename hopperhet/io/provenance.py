"""Provenance of a run: software versions, machine, source revision, seed, command line and times.

The result is a JSON-serialisable dict stored in every run file (``/parameters`` attribute
``provenance_json``).  Nothing here imports Taichi or records the host name.
"""
from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

#: Distributions whose versions are recorded.
PACKAGES = ("hopperhet", "taichi", "numpy", "h5py", "typer", "matplotlib")
#: Seconds allowed for each git query.
GIT_TIMEOUT_S = 5.0
UNKNOWN = "unknown"


def collect_provenance(*, seed: int, threads: int, command_line: list[str] | None, config_toml: str) -> dict:
    """Provenance at the start of a run.

    command_line is the argument list of the command that started the run (None: ``sys.argv``).
    The configuration itself is stored beside the provenance; here only its SHA-256 is kept.
    """
    from hopperhet.config import ASSUMED

    return {
        "packages": package_versions(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": machine_description(),
        "source": source_revision(Path(__file__).resolve().parents[1]),
        "seed": int(seed),
        "threads": int(threads),
        "command_line": [str(a) for a in (sys.argv if command_line is None else command_line)],
        "config_sha256": hashlib.sha256(config_toml.encode("utf-8")).hexdigest(),
        "start_time": utc_now(),
        "assumed_parameters": dict(ASSUMED),
    }


def finish_provenance(prov: dict) -> dict:
    """A copy of ``prov`` with ``end_time`` (UTC ISO 8601) and ``wall_time_s`` since ``start_time``."""
    end = datetime.now(timezone.utc)
    done = dict(prov, end_time=end.isoformat(timespec="milliseconds"))
    try:
        done["wall_time_s"] = (end - datetime.fromisoformat(prov["start_time"])).total_seconds()
    except (KeyError, TypeError, ValueError):
        done["wall_time_s"] = None
    return done


def utc_now() -> str:
    """The current UTC time as ISO 8601 with milliseconds, e.g. 2025-01-31T12:00:00.000+00:00."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def package_versions(names=PACKAGES) -> dict[str, str]:
    """Installed version of each distribution, "not installed" if absent (nothing is imported)."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def machine_description() -> dict:
    """Processor and CPU count of this machine, without its host name."""
    return {
        "architecture": platform.machine(),
        "processor": platform.processor() or UNKNOWN,
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
    }


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as cpuinfo:
            for line in cpuinfo:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return UNKNOWN


def source_revision(directory: Path) -> dict:
    """Git commit of the work tree holding ``directory`` and whether it has local changes.

    {"commit": sha or "unknown", "dirty": bool or "unknown"}; "unknown" outside a git work tree,
    without git, or in a repository with no commit yet (then "dirty" still says whether files
    differ from an empty tree).  An installed copy (site-packages) reports the commit it was
    built from, recorded by setup.py, with ``"recorded": "at install"``, or "unknown".
    """
    unknown = {"commit": UNKNOWN, "dirty": UNKNOWN}
    if any(part in ("site-packages", "dist-packages") for part in directory.parts):
        return _installed_revision(directory) or unknown
    if _git(directory, "rev-parse", "--is-inside-work-tree") != "true":
        return unknown
    status = _git(directory, "status", "--porcelain")
    return {"commit": _git(directory, "rev-parse", "--verify", "--quiet", "HEAD") or UNKNOWN,
            "dirty": UNKNOWN if status is None else bool(status)}


def _installed_revision(directory: Path) -> dict | None:
    """The commit an installed copy was built from (``_build_revision.json``, written by
    setup.py's build step), marked ``"recorded": "at install"``; None if absent or unreadable."""
    import json

    try:
        info = json.loads((directory / "_build_revision.json").read_text(encoding="utf-8"))
        return {"commit": str(info["commit"]), "dirty": info["dirty"], "recorded": "at install"}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _git(directory: Path, *args: str) -> str | None:
    """Stripped stdout of ``git -C directory args``, None if git fails, is missing or times out."""
    try:
        done = subprocess.run(["git", "-C", str(directory), *args], capture_output=True, text=True,
                              timeout=GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None
