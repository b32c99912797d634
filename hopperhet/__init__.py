"""hopperhet: event-driven granular hopper flow and its spatially heterogeneous dynamics.

Importing the package is cheap: Taichi is imported and initialised only by the objects that
need it (see :mod:`hopperhet.runtime`).
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
