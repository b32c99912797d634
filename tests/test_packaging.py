"""The installed distribution holds every subpackage, and no top-level ``cli`` package."""
import importlib
import importlib.metadata
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _source_packages():
    names = []
    for base, prefix in ((ROOT / "hopperhet", "hopperhet"), (ROOT / "cli", "hopperhet.cli")):
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            names.append(".".join([prefix, *rel.parts]))
    return sorted(names)


def test_every_subpackage_is_installed():
    names = _source_packages()
    assert "hopperhet.cli" in names and "hopperhet.engine" in names
    for name in names:
        module = importlib.import_module(name)
        assert module.__file__ is not None, name


def test_no_plain_cli_package_in_the_distribution():
    files = importlib.metadata.files("hopperhet") or []
    tops = {f.parts[0] for f in files if f.suffix == ".py" or f.name == "__init__.py"}
    assert "cli" not in tops
    # when installed as a wheel, hopperhet/cli/app.py must be listed
    if any(f.parts[0] == "hopperhet" for f in files if f.suffix == ".py"):
        assert any(f.as_posix().endswith("hopperhet/cli/app.py") for f in files)


def test_help_does_not_import_taichi(tmp_path):
    code = "import sys; import hopperhet.cli.app; print('taichi' in sys.modules, 'h5py' in sys.modules)"
    # run outside the work tree, so the installed package is imported, not the source folder
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=tmp_path).stdout
    assert out.split() == ["False", "False"]
