"""Tests of the run provenance: fields, JSON, git revision, no Taichi import, no host name."""
from __future__ import annotations

import json
import platform
import shutil
import socket
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

import pytest

from hopperhet.config import ASSUMED
from hopperhet.io import provenance
from hopperhet.io.provenance import collect_provenance, finish_provenance

FIELDS = {"packages", "python", "platform", "machine", "source", "seed", "threads", "command_line",
          "config_sha256", "start_time", "assumed_parameters"}


def collect(**options) -> dict:
    kwargs = dict(seed=7, threads=2, command_line=["hopperhet", "run", "--seed", "7"], config_toml="[box]\n")
    return collect_provenance(**{**kwargs, **options})


def test_fields_present_and_json_serialisable():
    prov = collect()
    assert FIELDS <= set(prov)
    assert json.loads(json.dumps(prov)) == prov
    assert set(prov["packages"]) == {"hopperhet", "taichi", "numpy", "h5py", "typer", "matplotlib"}
    assert all(isinstance(v, str) and v for v in prov["packages"].values())
    assert prov["packages"]["numpy"] == __import__("numpy").__version__
    assert (prov["seed"], prov["threads"]) == (7, 2)
    assert prov["command_line"] == ["hopperhet", "run", "--seed", "7"]
    assert prov["assumed_parameters"] == ASSUMED
    assert prov["python"] == ".".join(map(str, sys.version_info[:3]))
    assert {"processor", "cpu_count"} <= set(prov["machine"])
    assert {"commit", "dirty"} <= set(prov["source"]) <= {"commit", "dirty", "recorded"}  # recorded: an installed copy
    assert len(prov["config_sha256"]) == 64
    start = datetime.fromisoformat(prov["start_time"])
    assert start.utcoffset() == timezone.utc.utcoffset(None)


def test_command_line_defaults_to_sys_argv():
    assert collect(command_line=None)["command_line"] == [str(a) for a in sys.argv]


def test_finish_adds_end_time_without_changing_the_input():
    prov = collect()
    done = finish_provenance(prov)
    assert "end_time" not in prov
    assert datetime.fromisoformat(done["end_time"]) >= datetime.fromisoformat(prov["start_time"])
    assert done["wall_time_s"] >= 0
    assert json.loads(json.dumps(done)) == done


def test_missing_package_is_reported():
    assert provenance.package_versions(["surely-not-a-package-hopperhet"]) == {
        "surely-not-a-package-hopperhet": "not installed"}


def test_no_host_name_recorded(monkeypatch):
    host = socket.gethostname()
    monkeypatch.setattr(socket, "gethostname", lambda: "xyzzy-host-marker")
    monkeypatch.setattr(platform, "node", lambda: "xyzzy-host-marker")
    text = json.dumps(collect())
    assert "xyzzy-host-marker" not in text
    assert len(host) < 4 or host not in text


def test_taichi_is_not_imported():
    code = ("import sys; from hopperhet.io.provenance import collect_provenance; "
            "collect_provenance(seed=1, threads=1, command_line=[], config_toml=''); "
            "print('taichi' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"


def test_outside_a_git_work_tree_is_unknown(tmp_path):
    assert provenance.source_revision(tmp_path) == {"commit": "unknown", "dirty": "unknown"}
    assert provenance.source_revision(tmp_path / "site-packages" / "hopperhet") == {
        "commit": "unknown", "dirty": "unknown"}


def test_an_installed_copy_reports_the_commit_it_was_built_from(tmp_path):
    package = tmp_path / "site-packages" / "hopperhet"
    package.mkdir(parents=True)
    (package / "_build_revision.json").write_text('{"commit": "abc123", "dirty": false}')
    assert provenance.source_revision(package) == {"commit": "abc123", "dirty": False, "recorded": "at install"}
    (package / "_build_revision.json").write_text("not json")
    assert provenance.source_revision(package) == {"commit": "unknown", "dirty": "unknown"}


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_git_commit_and_dirty_flag(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True, timeout=30)

    git("init", "-q")
    (tmp_path / "module.py").write_text("x = 1\n")
    assert provenance.source_revision(tmp_path) == {"commit": "unknown", "dirty": True}
    git("add", "module.py")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
    clean = provenance.source_revision(tmp_path)
    head = subprocess.run(["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    assert clean == {"commit": head, "dirty": False}
    (tmp_path / "module.py").write_text("x = 2\n")
    assert provenance.source_revision(tmp_path) == {"commit": head, "dirty": True}


def test_git_missing_is_unknown(monkeypatch):
    monkeypatch.setenv("PATH", "")
    assert provenance.source_revision(Path(provenance.__file__).parent) == {"commit": "unknown", "dirty": "unknown"}
