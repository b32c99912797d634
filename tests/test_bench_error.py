"""benchmarks/bench_error.py in its quick form: the tables are complete, the errors are sane, and a
second call re-uses the run files."""
import importlib
import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _bench_error():
    """benchmarks.bench_error, the benchmarks package imported from its folder: it is not
    installed, and putting the repository root on sys.path would shadow the installed
    hopperhet (whose cli subpackage lives in cli/ there) with its source folder."""
    if "benchmarks" not in sys.modules:
        spec = importlib.util.spec_from_file_location("benchmarks", BENCHMARKS / "__init__.py",
                                                      submodule_search_locations=[str(BENCHMARKS)])
        package = importlib.util.module_from_spec(spec)
        sys.modules["benchmarks"] = package
        spec.loader.exec_module(package)
    return importlib.import_module("benchmarks.bench_error")


bench_error = _bench_error()


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bench_error")
    args = ["--quick", "--quiet", "--workdir", str(tmp / "runs"), "--output", str(tmp / "error.json")]
    first = bench_error.main(args)
    second = bench_error.main(args + ["--no-plot"])
    return {"bench": bench_error, "tmp": tmp, "first": first, "second": second}


def _finite(v):
    return v is not None and math.isfinite(v)


def test_sampling_table_has_every_dt_and_the_finest_is_exact(quick):
    bench, rec = quick["bench"], quick["first"]
    rows = rec["sampling"]["rows"]
    assert [r["dt_snap"] for r in rows] == bench.QUICK["dt_snaps"]
    n_fine = rec["sampling"]["reference"]["frames"]
    for r in rows:
        k = round(r["dt_snap"] / bench.FINE_DT)
        assert r["k"] == k and r["frames"] == (n_fine - 1) // k + 1
        assert r["same_times_as_fine"] and r["same_origins_as_reference"]
        assert r["n_t0"] == rec["sampling"]["reference"]["n_t0"]
        for key in ("tau_rel_err_max", "tau_rel_err_rms", "xi_err_max_over_xi_star", "r_c_abs_err",
                    "xi_star_rel_err", "analysis_wall_s"):
            assert _finite(r[key]) and r[key] >= 0, (r["dt_snap"], key, r[key])
    finest = rows[0]
    assert finest["dt_snap"] == bench.FINE_DT
    # the subsampling path at k = 1 against the reference loaded without frames=: identical analyses
    for key in ("tau_rel_err_max", "tau_rel_err_rms", "xi_err_max_over_xi_star", "r_c_abs_err", "xi_star_rel_err"):
        assert finest[key] == 0.0, key
    assert finest["r_c"] == rec["sampling"]["reference"]["r_c"]
    # coarser sampling does change the relaxation times
    assert rows[-1]["tau_rel_err_max"] > 0


def test_run_length_table_and_cost(quick):
    bench, rec = quick["bench"], quick["first"]
    rows = rec["run_length"]["rows"]
    assert [r["length"] for r in rows] == bench.QUICK["lengths"]
    for r in rows:
        assert r["n_runs"] == len(bench.QUICK["seeds"])
        assert _finite(r["r_c_std"]) and _finite(r["xi_star_std"])
        assert r["r_c_se"] == pytest.approx(r["r_c_std"] / math.sqrt(r["r_c_n_finite"]))
    assert len(rec["run_length"]["per_run"]) == len(bench.QUICK["seeds"]) * len(bench.QUICK["lengths"])
    for key in ("dt_snap_0.01", "dt_snap_0.05"):
        c = rec["cost"][key]
        assert _finite(c["cpu_s_per_recorded_time"]) and c["cpu_s_per_recorded_time"] > 0
    assert rec["seeds"] == {"fine": bench.QUICK["fine_seed"], "run_length": bench.QUICK["seeds"]}
    assert all(len(row) > 10 for row in rec["table"].splitlines()[:3])


def test_record_files_and_reuse(quick):
    tmp, first, second = quick["tmp"], quick["first"], quick["second"]
    on_disk = json.loads((tmp / "error.json").read_text())
    assert on_disk["machine"]["cores"] and on_disk["versions"]["hopperhet"] and on_disk["command"]
    assert (tmp / "error.png").stat().st_size > 0
    assert not any(r["reused"] for r in first["runs"])
    assert all(r["reused"] for r in second["runs"])
    # the same files give the same numbers (the analysis is deterministic)
    assert [r["r_c"] for r in second["sampling"]["rows"]] == [r["r_c"] for r in first["sampling"]["rows"]]
    assert [r["xi_star"] for r in second["run_length"]["per_run"]] == \
        [r["xi_star"] for r in first["run_length"]["per_run"]]
