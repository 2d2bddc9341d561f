"""The figures of *Bubbles that last* for one run folder, from its ``stats.csv``.

    .venv/bin/python tools/persistence_figures.py RUN [--from S] [--churn-from S] [--churn-frame N]

Prints, one ``key=value`` a line: the small bubbles' volume over the small region's gas (median
and worst over the frames from ``--from`` seconds), ``eq1_residual`` (median over those frames and
worst), the median age of the live small bubbles at the last frame, and the median ``churn`` over
the frames from ``--churn-from`` seconds (or from frame position ``--churn-frame``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vfbubbles.io.ply import StatsCsv
from vfbubbles.io.runfolder import STATS_CSV


def figures(run: Path, start: float, churn_from: float | None, churn_frame: int | None) -> dict:
    """The figures of ``run`` (see the module docstring)."""
    rows = StatsCsv.read(run / STATS_CSV)

    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r[name] not in ("", "nan") else np.nan for r in rows])

    t = col("time")
    late = t >= start - 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):  # frames without small gas: NaN
        ratio = col("small_bubble_volume")[late] / col("small_gas_volume")[late]
    off = np.abs(ratio - 1.0)
    eq1 = col("eq1_residual")[late]
    churn = col("churn")
    pick = np.arange(len(rows)) >= churn_frame if churn_frame is not None else t >= churn_from
    return {
        "frames": len(rows),
        "volume_ratio_median": float(np.nanmedian(ratio)),
        "volume_off_median": float(np.nanmedian(off)),
        "volume_off_worst": float(np.nanmax(off)),
        "eq1_residual_median": float(np.nanmedian(eq1)),
        "eq1_residual_worst": float(np.nanmax(eq1)),
        "median_age_last_s": float(col("median_age")[-1]),
        "churn_median": float(np.nanmedian(churn[pick])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="run folder")
    ap.add_argument("--from", dest="start", type=float, default=0.4,
                    help="volume and residual over frames from this time, s (default 0.4)")  # fmt: skip
    ap.add_argument("--churn-from", type=float, default=0.8,
                    help="churn over frames from this time, s (default 0.8)")  # fmt: skip
    ap.add_argument("--churn-frame", type=int, help="churn over frames from this position instead")
    args = ap.parse_args()
    for key, value in figures(args.run, args.start, args.churn_from, args.churn_frame).items():
        print(f"{key}={value:.4g}" if isinstance(value, float) else f"{key}={value}")


if __name__ == "__main__":
    main()
