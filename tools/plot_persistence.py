"""How long bubbles last in two runs: the age histogram of the last frame and churn over time.

    .venv/bin/python tools/plot_persistence.py RUN_A RUN_B [--labels A,B] --out PICTURE.png

Each ``RUN`` is a run folder (``vfbubbles bubbles ... --out RUN``). The left panel is the
histogram of the small bubbles' ages at the last frame (the ``age`` column of its bubble PLY),
the right panel ``churn`` (bubbles spawned since the previous frame over the live ones, from
``stats.csv``) against time. Used for the README's *Bubbles that last* picture.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vfbubbles.io.ply import StatsCsv, atomic_write_bytes, read_bubbles_ply
from vfbubbles.io.runfolder import BUBBLES, STATS_CSV, frame_files

#: Histogram bins of the ages, s.
AGE_BINS = 20


def last_ages(run: Path) -> tuple[np.ndarray, float]:
    """The ages (s) of the small bubbles of the last frame of ``run``, and that frame's time."""
    frames = frame_files(run / BUBBLES, "ply")
    if not frames:
        raise SystemExit(f"{run}: no bubble frames in {run / BUBBLES}")
    cols, time = read_bubbles_ply(frames[-1][1])
    return np.asarray(cols["age"])[np.asarray(cols["kind"]) == 0], float(time)


def churn(run: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(time, churn)`` of every frame after the first of ``run``'s ``stats.csv``."""
    rows = StatsCsv.read(run / STATS_CSV)[1:]
    return (np.array([float(r["time"]) for r in rows]),
            np.array([float(r["churn"]) for r in rows]))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run folders")
    ap.add_argument("--labels", help="comma-separated names of the runs (default: folder names)")
    ap.add_argument("--out", type=Path, required=True, help="picture to write (.png)")
    args = ap.parse_args()
    labels = args.labels.split(",") if args.labels else [r.name for r in args.runs]
    fig = Figure(figsize=(10.0, 3.6), dpi=100)
    FigureCanvasAgg(fig)
    ax_age, ax_churn = fig.subplots(1, 2)
    ages = [last_ages(r) for r in args.runs]
    top = max(float(a.max()) for a, _ in ages if a.size)
    bins = np.linspace(0.0, top, AGE_BINS + 1)
    for (a, _), label in zip(ages, labels, strict=True):
        ax_age.hist(a, bins=bins, histtype="step", linewidth=1.6,
                    label=f"{label}: median {np.median(a):.2f} s")  # fmt: skip
    ax_age.set_xlabel(f"age of the small bubbles at t = {ages[0][1]:g} s [s]")
    ax_age.set_ylabel("bubbles")
    ax_age.legend(fontsize=9)
    for run, label in zip(args.runs, labels, strict=True):
        t, c = churn(run)
        ax_churn.plot(t, c, marker=".", label=label)
    ax_churn.set_xlabel("time [s]")
    ax_churn.set_ylabel("churn (spawned / live per frame)")
    ax_churn.set_ylim(bottom=0.0)
    ax_churn.grid(True, alpha=0.3)
    ax_churn.legend(fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", facecolor="white")
    atomic_write_bytes(args.out, buf.getvalue())
    print(args.out)


if __name__ == "__main__":
    main()
