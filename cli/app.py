"""Root of the ``hopperhet`` command line: registers the commands and nothing else.

Each command module imports the heavy libraries (Taichi, HDF5, matplotlib) inside its
function, so ``hopperhet --help`` answers without importing them.
"""
from __future__ import annotations

import os

import typer

def _flags_as_flags() -> None:
    """Show on/off options as plain flags in ``--help`` (this typer labels every one ``<bool>``,
    which reads as if the flag took a value)."""
    from typer.core import TyperOption

    shown = TyperOption.display_type_rich

    def display_type_rich(self, ctx):
        return None if self.is_flag and not self.count else shown(self, ctx)

    TyperOption.display_type_rich = display_type_rich


_flags_as_flags()

app = typer.Typer(
    name="hopperhet",
    help="Event-driven simulation of dense granular hopper flow and its heterogeneous dynamics.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _register() -> None:
    for name in ("simulate", "analyze", "calibrate", "sweep", "figures", "config"):
        try:
            module = __import__(f"hopperhet.cli.{name}", fromlist=[name])
        except ModuleNotFoundError as exc:  # a command not built yet
            if exc.name != f"hopperhet.cli.{name}":
                raise
            continue
        app.command(name)(getattr(module, name))


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="Show the traceback of a file error instead of its "
                                                            "one-line message (for bug reports).")) -> None:
    """Event-driven simulation of dense granular hopper flow and its heterogeneous dynamics."""
    from hopperhet.cli import DEBUG_ENV

    if debug:
        os.environ[DEBUG_ENV] = "1"


_register()


def main() -> None:
    """Console-script entry point (without Taichi's start-up banner: run files record its version)."""
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    app()
