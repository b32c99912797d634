"""The ``hopperhet`` command line (installed as :mod:`hopperhet.cli`)."""
