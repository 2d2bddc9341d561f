"""The per-frame statistics of a run plotted: ``OUT/stats.csv`` to ``OUT/stats.png``.

Drawn with matplotlib's Agg canvas (a ``Figure`` with a ``FigureCanvasAgg``; pyplot and its global
state are never used). The file names are those of :mod:`vfbubbles.io.runfolder`; the columns are
``models.base.STATS_COLUMNS``.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vfbubbles.io.ply import StatsCsv, atomic_write_bytes
from vfbubbles.io.runfolder import STATS_CSV, STATS_PNG

#: Figure size, inches (width, height), and resolution, dots per inch.
FIGURE_SIZE = (8.0, 11.0)
DPI = 100
#: Up to this many frames the points are marked as well as joined.
MARKED_FRAMES = 60
#: Zeros of the log-scale residuals are drawn at this fraction of the smallest positive value...
FLOOR_FRACTION = 0.1
#: ...or here when no value is positive.
DEFAULT_FLOOR = 1e-16

#: A column of the statistics as floats (NaN where empty or not a number), None when absent.
Column = Callable[[str], "np.ndarray | None"]


def run_title(out_dir: Path) -> str:
    """What the run is, for a title: the scene's name, else the source's (``run.json``), else
    ``"vfbubbles run"``; never the run folder's name, so the picture does not depend on where the
    run was written."""
    import json

    from vfbubbles.io.runfolder import RUN_JSON, RunFolder

    scene = RunFolder.of(out_dir).manifest.identity("scene")
    if isinstance(scene, dict) and scene.get("scene"):
        return str(scene["scene"])
    try:
        run = json.loads((Path(out_dir) / RUN_JSON).read_text())
        return str(run.get("scene") or Path(str(run["source"])).name)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return "vfbubbles run"


def plot_stats(out_dir: str | os.PathLike) -> Path:
    """Plot ``out_dir/stats.csv`` to ``out_dir/stats.png`` (atomically).

    Four panels against time: bubble counts (small, medium, total); bubble and gas volume (m^3);
    how long bubbles last (``churn`` and ``median_age``); ``eq1_residual`` and
    ``eq1_residual_output`` on a log axis, zeros drawn at a floor below the smallest positive
    value. Columns that are missing are left out.

    Args:
        out_dir: Run folder holding ``stats.csv``.

    Returns:
        The path of the plot.

    Raises:
        FileNotFoundError: there is no ``stats.csv``.
    """
    out_dir = Path(out_dir)
    path = out_dir / STATS_CSV
    if not path.is_file():
        raise FileNotFoundError(f"plot_stats: no statistics file {path}")
    rows = StatsCsv.read(path)

    def col(name: str) -> np.ndarray | None:
        if not rows or name not in rows[0]:
            return None
        return np.array([_float(r.get(name)) for r in rows])

    t = col("time")
    if t is None or not np.isfinite(t).any():
        t, xlabel = col("frame"), "frame"
    else:
        xlabel = "time [s]"
    if t is None:
        t = np.arange(len(rows), dtype=np.float64)
    style = {"marker": "." if len(rows) <= MARKED_FRAMES else None, "linewidth": 1.2}

    fig = Figure(figsize=FIGURE_SIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    ax_n, ax_v, ax_l, ax_r = fig.subplots(4, 1, sharex=True)
    _counts_panel(ax_n, t, col, style)
    _volume_panel(ax_v, t, col, style)
    _lifetime_panel(ax_l, t, col, style)
    _residual_panel(ax_r, t, col, style)
    ax_r.set_xlabel(xlabel)
    for ax in (ax_n, ax_v, ax_l, ax_r):
        ax.grid(True, alpha=0.3)
        if ax.get_lines():
            ax.legend(fontsize=9, loc="upper left" if ax is ax_l else "best")
    fig.suptitle(f"{run_title(out_dir)}: {len(rows)} frames")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", facecolor="white")
    out = out_dir / STATS_PNG
    atomic_write_bytes(out, buf.getvalue())
    return out


def _counts_panel(ax: Axes, t: np.ndarray, col: Column, style: dict) -> None:
    """Bubble counts: small, medium and their total."""
    small, medium = col("n_small"), col("n_medium")
    for values, label in ((small, "small"), (medium, "medium")):
        if values is not None:
            ax.plot(t, values, label=label, **style)
    if small is not None and medium is not None:
        ax.plot(t, small + medium, label="total", color="k", **style)
    ax.set_ylabel("bubbles")
    ax.set_title("bubble counts", fontsize=10)


def _volume_panel(ax: Axes, t: np.ndarray, col: Column, style: dict) -> None:
    """Bubble and gas volume, m^3."""
    for name, label in (("bubble_volume", "bubble volume"), ("gas_volume", "gas volume")):
        values = col(name)
        if values is not None:
            ax.plot(t, values, label=label, **style)
    ax.set_ylabel("volume [m$^3$]")
    ax.set_title("bubble and gas volume", fontsize=10)


def _lifetime_panel(ax: Axes, t: np.ndarray, col: Column, style: dict) -> None:
    """How long bubbles last: ``churn`` (spawned over live, left axis) and the small bubbles'
    ``median_age`` (s, right axis)."""
    churn, age = col("churn"), col("median_age")
    if churn is not None:
        ax.plot(t, churn, label="churn (spawned / live)", color="C3", **style)
    ax.set_ylabel("churn")
    ax.set_title("how long bubbles last", fontsize=10)
    if age is not None and np.isfinite(age).any():
        twin = ax.twinx()
        twin.plot(t, age, label="median age", color="C4", **style)
        twin.set_ylabel("median age [s]")
        twin.legend(fontsize=9, loc="upper right")


def _residual_panel(ax: Axes, t: np.ndarray, col: Column, style: dict) -> None:
    """The Eq. 1 residuals on a log axis, zeros (and below) drawn at a floor."""
    res = {name: col(name) for name in ("eq1_residual", "eq1_residual_output")}
    known = [v for v in res.values() if v is not None]
    positive = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in known]) if known else []
    floor = FLOOR_FRACTION * float(np.min(positive)) if len(positive) else DEFAULT_FLOOR
    for name, values in res.items():
        if values is not None:
            ax.plot(t, np.maximum(values, floor), label=name, **style)
    ax.set_yscale("log")
    ax.set_ylabel("Eq. 1 residual")
    ax.set_title(f"Eq. 1 residual (zeros drawn at {floor:.1e})", fontsize=10)


def _float(s: str | None) -> float:
    """A CSV cell as a float; NaN when empty or not a number."""
    try:
        return float(s)
    except (TypeError, ValueError):
        return float("nan")
