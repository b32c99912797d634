"""The benchmark scripts of hopperhet.  Each one runs from the repository root as a module of this
package, ``python -m benchmarks.bench_X`` (``HOPPERHET_THREADS=1`` for the timings), and writes a
JSON record under ``benchmarks/results/`` that names the machine, the software versions, the source
revision and the date (see benchmarks/README.md); the code they share is :mod:`benchmarks.common`.
"""
