"""Package discovery for hopperhet.

The CLI lives in the top-level ``cli/`` folder but is installed as ``hopperhet.cli``, so no
import package named plain ``cli`` lands in site-packages.  Packages are discovered, never
listed by hand, so a new subpackage cannot be dropped silently (tests/test_packaging.py
checks that every one is installed).
"""
import json
import subprocess
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


def _git(*args):
    """stdout of ``git -C HERE args`` (stripped), None when git fails or is missing."""
    try:
        done = subprocess.run(["git", "-C", str(HERE), *args], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


class BuildWithRevision(build_py):
    """Also write hopperhet/_build_revision.json, the git commit (and whether the tree had local
    changes) the package was built from: an installed copy has no git work tree to ask, and
    run files record this in their provenance (hopperhet.io.provenance.source_revision)."""

    def run(self):
        super().run()
        commit = _git("rev-parse", "--verify", "--quiet", "HEAD")
        status = _git("status", "--porcelain", "--untracked-files=no")
        info = {"commit": commit or "unknown", "dirty": "unknown" if commit is None or status is None else bool(status)}
        target = Path(self.build_lib) / "hopperhet" / "_build_revision.json"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(info) + "\n")


library = find_packages(include=["hopperhet", "hopperhet.*"])
cli = ["hopperhet.cli"] + ["hopperhet.cli." + name for name in find_packages(where="cli")]

setup(
    packages=library + cli,
    package_dir={"hopperhet.cli": "cli"},
    package_data={"hopperhet": ["data/*.toml", "data/*.json"]},
    cmdclass={"build_py": BuildWithRevision},
)
