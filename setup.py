"""Package discovery for hopperhet.

The CLI lives in the top-level ``cli/`` folder but is installed as ``hopperhet.cli``, so no
import package named plain ``cli`` lands in site-packages.  Packages are discovered, never
listed by hand, so a new subpackage cannot be dropped silently (tests/test_packaging.py
checks that every one is installed).
"""
from setuptools import find_packages, setup

library = find_packages(include=["hopperhet", "hopperhet.*"])
cli = ["hopperhet.cli"] + ["hopperhet.cli." + name for name in find_packages(where="cli")]

setup(
    packages=library + cli,
    package_dir={"hopperhet.cli": "cli"},
    package_data={"hopperhet": ["data/*.toml", "data/*.json"]},
)
