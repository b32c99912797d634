"""The ``hopperhet`` command line (installed as :mod:`hopperhet.cli`).

Every command turns a file it cannot use into one ``Error:`` line; ``hopperhet --debug
COMMAND ...`` lets that error propagate with its traceback instead (for bug reports).
"""
import os

#: Set by ``hopperhet --debug``: file errors are raised, not turned into one line.
DEBUG_ENV = "HOPPERHET_DEBUG"


def debug_enabled() -> bool:
    """True when ``--debug`` was given (or HOPPERHET_DEBUG=1 is set)."""
    return os.environ.get(DEBUG_ENV, "") not in ("", "0")
