"""What every figure shares: runs grouped by v_f, means across runs, provenance captions, output files.

* :func:`group_by_vf` -- runs whose v_f (the summary's ``v_f_mean``) agree within 10% are
  seeds of one flow velocity: a :class:`VfGroup`, sorted by v_f.
* :func:`mean_sem` -- the mean of curves over runs and its standard error (std / sqrt(n),
  ddof 1), NaN-aware: a point missing in a run is left out of that point's mean.
* :func:`run_info` / :func:`caption` -- the scene, seeds, run length, v_f values and versions,
  read from each result's provenance (``input_path``, ``settings``, the summary) and, when
  the input run file still exists, from its ``/parameters`` ``config_toml``.
* :func:`new_figure` / :func:`save_figure` -- a matplotlib Figure on the Agg backend (no
  pyplot, so no global figure state) and its NAME.png, NAME.pdf, NAME.data.npz (the arrays
  plotted) and NAME.caption.txt.

Nothing here prints; the callers report progress through their own callbacks.
"""
from __future__ import annotations

import math
import os
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..analysis.results import AnalysisResult

#: Runs whose v_f agree within this relative tolerance are one flow velocity (several seeds).
VF_TOLERANCE = 0.10
#: Suffixes of the files one figure writes.
FIGURE_SUFFIXES = (".png", ".pdf", ".data.npz", ".caption.txt")
PNG_DPI = 150
#: Axis-label units (lengths are in small-disk diameters, written "/ $d_s$"): times in
#: sqrt(d_s / g), speeds in sqrt(g d_s).
TIME_UNIT = r"$\sqrt{d_s/g}$"
SPEED_UNIT = r"$\sqrt{g d_s}$"
#: A figure is printed at most this wide (inches: a two-column journal page), scaled down if wider.
PRINT_WIDTH = 7.0
#: The smallest legible type once printed (points).
MIN_PRINTED_POINTS = 6.0


# ----------------------------------------------------------------------------- groups of runs
@dataclass(frozen=True)
class VfGroup:
    """The runs (seeds) of one flow velocity.

    ``v_f`` is the mean of the runs' ``v_f_mean`` (NaN when unknown), ``v_f_err`` its
    standard error over runs (NaN for one run).
    """

    v_f: float
    v_f_err: float
    results: tuple[AnalysisResult, ...]

    @property
    def n_runs(self) -> int:
        return len(self.results)

    @property
    def label(self) -> str:
        return f"$v_f = {self.v_f:.2f}$" if math.isfinite(self.v_f) else "$v_f$ unknown"

    @property
    def text(self) -> str:
        return f"v_f = {self.v_f:.3g}" if math.isfinite(self.v_f) else "v_f unknown"


def _vf(result: AnalysisResult) -> float:
    v = float(result.v_f_mean)
    return v if math.isfinite(v) else math.nan


def cluster_by_value(items: Iterable, value: Callable[[object], float], tolerance: float) -> list[list]:
    """Items sorted by ``value`` and split into runs of near-equal values: an item joins the
    current cluster when its value is within ``tolerance`` (relative) of the cluster's first
    (smallest) value.  Items whose value is not finite form one last cluster, in input order."""
    items = list(items)
    known = sorted((x for x in items if math.isfinite(value(x))), key=value)
    clusters: list[list] = []
    for x in known:
        if clusters:
            ref, v = value(clusters[-1][0]), value(x)
            if abs(v - ref) <= tolerance * max(abs(ref), abs(v)) or (ref == 0 and v == 0):
                clusters[-1].append(x)
                continue
        clusters.append([x])
    unknown = [x for x in items if not math.isfinite(value(x))]
    if unknown:
        clusters.append(unknown)
    return clusters


def group_by_vf(results: Iterable[AnalysisResult], tolerance: float = VF_TOLERANCE) -> list[VfGroup]:
    """Group runs by v_f (:func:`cluster_by_value` on the measured mean v_f).  Order within a
    group follows the input order."""
    items = list(results)
    groups = cluster_by_value(items, _vf, tolerance)
    out = []
    for g in groups:
        order = {id(r): k for k, r in enumerate(items)}
        g = sorted(g, key=lambda r: order[id(r)])
        v = np.array([_vf(r) for r in g])
        mean = float(v.mean()) if np.isfinite(v).all() else math.nan
        err = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 and math.isfinite(mean) else math.nan
        out.append(VfGroup(mean, err, tuple(g)))
    return out


def pick_group(groups: Sequence[VfGroup], which: str) -> VfGroup:
    """"slowest", "middle" (the median group, the upper one of two) or "fastest" of groups
    sorted by v_f; groups of unknown v_f are used only when nothing else is there."""
    known = [g for g in groups if math.isfinite(g.v_f)] or list(groups)
    if not known:
        raise ValueError("no results given")
    return {"slowest": known[0], "middle": known[len(known) // 2], "fastest": known[-1]}[which]


# ----------------------------------------------------------------------------- numbers
def nearest_index(values: np.ndarray, target: float) -> int:
    """Index of the value nearest ``target`` (the first on ties)."""
    values = np.asarray(values, dtype=np.float64)
    return int(np.nanargmin(np.abs(values - target)))


def on_grid(x_src: np.ndarray, y_src: np.ndarray, x_dst: np.ndarray) -> np.ndarray:
    """``y_src(x_src)`` on ``x_dst``: as is when the grids agree, else linear interpolation
    over the finite points (NaN outside their range)."""
    x_src, y_src, x_dst = (np.asarray(a, dtype=np.float64) for a in (x_src, y_src, x_dst))
    if x_src.shape == x_dst.shape and np.allclose(x_src, x_dst, rtol=1e-9, atol=1e-12):
        return y_src.copy()
    ok = np.isfinite(x_src) & np.isfinite(y_src)
    if ok.sum() < 2:
        return np.full(x_dst.shape, np.nan)
    return np.interp(x_dst, x_src[ok], y_src[ok], left=np.nan, right=np.nan)


def mean_sem(curves: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, standard error, count) over runs, point by point, ignoring NaN.

    The standard error is std(ddof=1) / sqrt(n) where n >= 2 finite values, else NaN; the
    mean is NaN where no run has a finite value.
    """
    stack = np.asarray(np.stack([np.asarray(c, dtype=np.float64) for c in curves]), dtype=np.float64)
    finite = np.isfinite(stack)
    n = finite.sum(axis=0)
    safe = np.where(finite, stack, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, safe.sum(axis=0) / n, np.nan)
        dev2 = np.where(finite, (stack - mean) ** 2, 0.0).sum(axis=0)
        sem = np.where(n > 1, np.sqrt(dev2 / np.maximum(n - 1, 1)) / np.sqrt(np.maximum(n, 1)), np.nan)
    return mean, sem, n


def scalar_mean_sem(values: Sequence[float]) -> tuple[float, float]:
    """(mean, standard error) of the finite values; (NaN, NaN) for none, error NaN for one."""
    v = np.asarray([x for x in values if math.isfinite(float(x))], dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), (float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan)


# ----------------------------------------------------------------------------- provenance
@dataclass(frozen=True)
class RunInfo:
    """What a caption says about one run.  Unknown entries are None.

    ``recorded_span`` and ``n_frames`` come from the results (/flow/time), so they are
    always known; the rest of the run protocol comes from the input run file when found.
    """

    input_path: str
    input_found: bool
    scene: str | None
    seed: int | None
    n_particles: int | None
    opening: float | None
    total_time: float | None
    discard_time: float | None
    dt_snap: float | None
    recorded_span: float
    n_frames: int
    v_f: float
    r_c: float
    region: tuple[float, float, float, float]
    analysis_version: str

    def describe(self) -> str:
        parts = []
        if self.input_found:
            scene = self.scene or "unknown"
            bits = [f"scene {scene}", f"seed {self.seed if self.seed is not None else 'unknown'}"]
            if self.n_particles is not None:
                bits.append(f"N = {self.n_particles}")
            if self.opening is not None and scene == "hopper":
                bits.append(f"opening D = {self.opening:g}")
            if self.total_time is not None:
                bits.append(f"total time {self.total_time:g}")
            if self.discard_time is not None:
                bits.append(f"discarded {self.discard_time:g}")
            if self.dt_snap is not None:
                bits.append(f"dt_snap {self.dt_snap:g}")
            parts.append(f"input {self.input_path} ({', '.join(bits)})")
        else:
            where = self.input_path or "not recorded"
            parts.append(f"input {where} (run file not found: scene, seed and run protocol unknown)")
        parts.append(f"recorded {self.recorded_span:.4g} time units in {self.n_frames} frames")
        region = ", ".join(f"{x:.3g}" for x in self.region)
        parts.append(f"v_f = {self.v_f:.4g}, r_c = {self.r_c:.3g}, region A = ({region})")
        parts.append(f"analysed with hopperhet {self.analysis_version or 'unknown'}")
        return "; ".join(parts)


def _read_run_parameters(path: str) -> tuple[dict, dict] | None:
    """(config dict from /parameters config_toml, provenance dict) of a run file, or None."""
    if not path or not os.path.isfile(path):
        return None
    try:
        from hopperhet.io.runfile import RunFile

        with RunFile.open(path) as run:
            return run.config_dict, run.provenance
    except Exception:  # an unreadable run file only costs the caption its details
        return None


def run_info(result: AnalysisResult) -> RunInfo:
    """Provenance of one result (see :class:`RunInfo`)."""
    found = _read_run_parameters(result.input_path)
    config, prov = found if found is not None else ({}, {})
    run = config.get("run", {}) if isinstance(config.get("run"), dict) else {}
    particles = config.get("particles", {}) if isinstance(config.get("particles"), dict) else {}
    hopper = config.get("hopper", {}) if isinstance(config.get("hopper"), dict) else {}
    seed = run.get("seed", prov.get("seed"))
    t = np.asarray(result.flow_time, dtype=np.float64)
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0

    def num(d, key, kind=float):
        v = d.get(key)
        return kind(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    return RunInfo(
        input_path=result.input_path, input_found=found is not None, scene=config.get("scene"),
        seed=int(seed) if isinstance(seed, int) else None, n_particles=num(particles, "n", int),
        opening=num(hopper, "opening"), total_time=num(run, "total_time"), discard_time=num(run, "discard_time"),
        dt_snap=num(run, "dt_snap"), recorded_span=span, n_frames=int(t.size), v_f=float(result.v_f_mean),
        r_c=float(result.r_c), region=tuple(float(x) for x in result.region),
        analysis_version=result.hopperhet_version)


def runs_block(groups: Sequence[VfGroup]) -> list[str]:
    """Caption lines listing every group (v_f, runs) and every run's provenance."""
    n = sum(g.n_runs for g in groups)
    values = ", ".join(f"{g.v_f:.3g}" if math.isfinite(g.v_f) else "unknown" for g in groups)
    lines = [f"Data: {n} run{'s' if n != 1 else ''} in {len(groups)} v_f group{'s' if len(groups) != 1 else ''} "
             f"(v_f = {values}; runs whose v_f agree within {VF_TOLERANCE:.0%} are combined as seeds)."]
    for g in groups:
        err = f" +- {g.v_f_err:.2g}" if math.isfinite(g.v_f_err) else ""
        lines.append(f"  {g.text}{err}: {g.n_runs} run{'s' if g.n_runs != 1 else ''}")
        infos = [run_info(r) for r in g.results]
        seeds = [i.seed for i in infos]
        known = [s for s in seeds if s is not None]
        lines.append(f"    seeds: {', '.join(map(str, known)) if known else 'unknown'}"
                     + (f" ({seeds.count(None)} unknown)" if known and None in seeds else ""))
        for k, info in enumerate(infos, 1):
            lines.append(f"    run {k}: {info.describe()}")
    return lines


def caption(title: str, description: str, groups: Sequence[VfGroup], notes: Sequence[str] = ()) -> str:
    """The caption text: title, what is drawn, notes on missing data, the runs, the versions."""
    from .. import __version__

    out = [title, "", description.strip()]
    if notes:
        out += ["", "Notes:"] + [f"  - {n}" for n in notes]
    out += [""] + runs_block(groups)
    versions = sorted({r.hopperhet_version or "unknown" for g in groups for r in g.results})
    out += ["", f"Made with hopperhet {__version__} (figures); results from hopperhet {', '.join(versions)}."]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- output
def new_figure(figsize: tuple[float, float]):
    """A matplotlib Figure (constrained layout) rendered by Agg, outside pyplot's state.

    Selects the Agg backend when pyplot is not imported yet (so nothing later opens a
    window); the Figure itself never needs pyplot.
    """
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


class FigureLayoutWarning(UserWarning):
    """A figure has text outside its canvas or too small to read once printed."""


def layout_problems(fig) -> list[str]:
    """What is wrong with the drawn layout of ``fig``: every visible, non-empty text that
    reaches outside the canvas (beyond half a pixel), and every text smaller than
    :data:`MIN_PRINTED_POINTS` once the figure is printed :data:`PRINT_WIDTH` wide (or at
    its own width when narrower).  Empty when the figure is fine."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    renderer = canvas.get_renderer()
    drawn: list[Text] = []  # the texts really drawn (tick labels outside the view limits are not)
    draw_text = renderer.draw_text

    def recording_draw_text(gc, x, y, s, prop, angle, ismath=False, mtext=None):
        if mtext is not None:
            drawn.append(mtext)
        return draw_text(gc, x, y, s, prop, angle, ismath=ismath, mtext=mtext)

    renderer.draw_text = recording_draw_text
    try:
        fig.draw(renderer)
    finally:
        del renderer.draw_text
    width, height = fig.bbox.width, fig.bbox.height
    scale = min(1.0, PRINT_WIDTH / fig.get_figwidth())
    problems = []
    for text in dict.fromkeys(drawn):
        if not text.get_text().strip():
            continue
        box = text.get_window_extent(renderer)
        if box.width == 0 and box.height == 0:
            continue
        label = text.get_text().strip().replace("\n", " ")[:40]
        if box.x0 < -0.5 or box.y0 < -0.5 or box.x1 > width + 0.5 or box.y1 > height + 0.5:
            problems.append(f"text {label!r} reaches outside the canvas ({box.x0:.0f}, {box.y0:.0f}, "
                            f"{box.x1:.0f}, {box.y1:.0f} px; canvas {width:.0f} x {height:.0f})")
        printed = text.get_fontsize() * scale
        if printed < MIN_PRINTED_POINTS - 1e-9:
            problems.append(f"text {label!r} is {printed:.1f} pt when printed {fig.get_figwidth() * scale:.3g} in "
                            f"wide (at least {MIN_PRINTED_POINTS:g} pt)")
    return problems


def figure_paths(outdir: str | os.PathLike, name: str, suffixes: Sequence[str] = FIGURE_SUFFIXES) -> list[Path]:
    return [Path(outdir) / f"{name}{s}" for s in suffixes]


def _replace_atomically(target: Path, write) -> None:
    """``write(tmp_path)`` next to ``target``, then move it into place."""
    # a plain new file (not mkstemp's 0600), so the figure gets the umask's permissions
    tmp = str(target.parent / f".{target.name}.{os.getpid()}.tmp{target.suffix}")
    try:
        write(tmp)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _npz_value(value: Any) -> np.ndarray:
    if isinstance(value, str):
        return np.array(value)
    arr = np.asarray(value)
    if arr.dtype == object:
        raise TypeError(f"figure data must be numeric arrays or strings, got {type(value).__name__}")
    return arr


def write_data(path: Path, data: dict[str, Any]) -> None:
    arrays = {k: _npz_value(v) for k, v in data.items()}

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    _replace_atomically(path, write)


def write_caption(path: Path, text: str) -> None:
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    _replace_atomically(path, write)


def save_figure(fig, outdir: str | os.PathLike, name: str, data: dict[str, Any], caption_text: str) -> list[Path]:
    """Write NAME.png, NAME.pdf, NAME.data.npz and NAME.caption.txt into ``outdir`` (created
    when missing; existing files of these names are replaced, nothing else is touched).

    A :class:`FigureLayoutWarning` names each of :func:`layout_problems` (clipped or
    unreadably small text); the files are written anyway."""
    for problem in layout_problems(fig):
        warnings.warn(f"{name}: {problem}", FigureLayoutWarning, stacklevel=2)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    png, pdf, npz, txt = figure_paths(outdir, name)
    _replace_atomically(png, lambda tmp: fig.savefig(tmp, format="png", dpi=PNG_DPI))
    _replace_atomically(pdf, lambda tmp: fig.savefig(tmp, format="pdf"))
    write_data(npz, data)
    write_caption(txt, caption_text)
    return [png, pdf, npz, txt]


def group_colors(n: int) -> list:
    """One colour per v_f group, slow (dark) to fast (light)."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(0.1 + 0.75 * k / max(1, n - 1)) for k in range(n)]
