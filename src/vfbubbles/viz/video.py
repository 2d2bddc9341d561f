"""Run-folder helpers beside the renderer: bubble frame files, views, the video and a stats plot.

The frame pictures themselves are drawn by :mod:`vfbubbles.render` (pyvista); this module holds
what that renderer and ``vfbubbles render`` share and do not draw in 3D:

- :func:`ply_files`: the bubble frame files of a run, by index;
- :func:`bubble_extent`: the box around the bubbles of some frames (when no domain is known);
- :func:`view_axes`: the (horizontal, depth, up) world axes of a view, up the longest side;
- :func:`write_video`: the frame PNGs encoded to an MP4 (imageio / ffmpeg);
- :func:`plot_stats`: the per-frame statistics plotted with matplotlib's Agg canvas (a ``Figure``
  with a ``FigureCanvasAgg``; pyplot and its global state are never used).

Layout of a run folder (``out_dir``)::

    bubbles/frame_NNNNNN.ply   input: bubbles of each frame (vfbubbles.writers.write_bubbles_ply)
    stats.csv                  input: per-frame statistics (vfbubbles.models.base.STATS_COLUMNS)
    frames/frame_NNNNNN.png    input: pictures (vfbubbles.render.render_frames)
    video.mp4                  output of write_video
    stats.png                  output of plot_stats
"""

from __future__ import annotations

import io
import os
import re
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vfbubbles.io.ply import StatsCsv, atomic_write_bytes, read_bubbles_ply

#: Names of the world axes.
AXIS_NAMES = ("x", "y", "z")

_PLY_RE = re.compile(r"frame_(\d+)\.ply$")

# --------------------------------------------------------------------------------------------------
# views


def view_axes(up: str | None, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int]:
    """World axes (horizontal, depth, up) of a view of the domain ``lo`` .. ``hi``.

    ``up`` names the vertical axis (``"x"``, ``"y"`` or ``"z"``); None picks the longest side of
    the domain (columns and tanks are taller than wide: OpenFOAM tutorials have y up, our scenes
    z up). The horizontal axis is the first of the other two, the depth the second.
    """
    if up is None:
        u = int(np.argmax(np.asarray(hi) - np.asarray(lo)))
    elif up in AXIS_NAMES:
        u = AXIS_NAMES.index(up)
    else:
        raise ValueError(f"up = {up!r}: expected one of {list(AXIS_NAMES)} or None")
    h, d = (a for a in range(3) if a != u)
    return h, d, u


# --------------------------------------------------------------------------------------------------
# bubble frame files


def ply_files(out_dir: str | os.PathLike) -> list[tuple[int, Path]]:
    """``(index, path)`` of every ``bubbles/frame_NNNNNN.ply``, by index."""
    folder = Path(out_dir) / "bubbles"
    if not folder.is_dir():
        raise FileNotFoundError(f"no bubble folder {folder} (expected bubbles/frame_NNNNNN.ply)")
    found = []
    for p in folder.glob("frame_*.ply"):
        m = _PLY_RE.fullmatch(p.name)
        if m:
            found.append((int(m.group(1)), p))
    return sorted(found)


def bubble_extent(plys: list[Path]) -> tuple[np.ndarray, np.ndarray]:
    """Box around the bubbles (centre +- radius) of all ``plys``, padded by 2 %."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for p in plys:
        cols, _ = read_bubbles_ply(p)
        if cols["x"].size == 0:
            continue
        pos = np.column_stack([cols["x"], cols["y"], cols["z"]]).astype(np.float64)
        r = cols["radius"].astype(np.float64)[:, None]
        lo = np.minimum(lo, (pos - r).min(axis=0))
        hi = np.maximum(hi, (pos + r).max(axis=0))
    if not np.all(np.isfinite(lo)):  # no bubble at all
        return np.zeros(3), np.ones(3)
    span = hi - lo
    pad = np.where(span > 0, 0.02 * span, 0.5 * max(float(span.max()), 1e-3))
    return lo - pad, hi + pad


# --------------------------------------------------------------------------------------------------
# video


def write_video(out_dir: str | os.PathLike, fps: float = 25.0) -> Path:
    """Encode ``out_dir/frames/frame_*.png`` (in name order) to ``out_dir/video.mp4``.

    H.264 (libx264), yuv420p; every frame is cropped or padded (white) to the size of the first
    frame rounded up to even width and height. The video is written to a temporary name in
    ``out_dir`` and renamed into place.

    Args:
        out_dir: Run folder holding ``frames/``.
        fps: Frames per second.

    Returns:
        The path of the video.

    Raises:
        RuntimeError: there are no frames.
        ValueError: ``fps`` is not > 0.
    """
    import imageio.v2 as iio

    out_dir = Path(out_dir)
    if not fps > 0:
        raise ValueError(f"write_video: fps must be > 0, got {fps}")
    frames = sorted((out_dir / "frames").glob("frame_*.png"))
    if not frames:
        raise RuntimeError(
            f"write_video: no frames in {out_dir / 'frames'} (draw them first: vfbubbles render)"
        )
    first = _rgb(iio.imread(frames[0]))
    h, w = first.shape[0] + first.shape[0] % 2, first.shape[1] + first.shape[1] % 2
    final = out_dir / "video.mp4"
    tmp = out_dir / f".video.{os.getpid()}.tmp.mp4"
    try:
        writer = iio.get_writer(
            tmp,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
            ffmpeg_log_level="error",
        )
        try:
            for p in frames:
                writer.append_data(_fit(_rgb(iio.imread(p)), h, w))
        finally:
            writer.close()
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return final


def _rgb(img: np.ndarray) -> np.ndarray:
    """uint8 RGB image from grey, RGB or RGBA (composited over white)."""
    img = np.asarray(img)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 4:
        a = img[:, :, 3:4].astype(np.float64) / 255.0
        img = img[:, :, :3] * a + 255.0 * (1.0 - a)
    return np.clip(np.rint(img[:, :, :3]), 0, 255).astype(np.uint8)


def _fit(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Crop or pad (white, at the bottom and right) to ``h x w``."""
    img = img[:h, :w]
    if img.shape[:2] != (h, w):
        out = np.full((h, w, 3), 255, dtype=np.uint8)
        out[: img.shape[0], : img.shape[1]] = img
        img = out
    return np.ascontiguousarray(img)


# --------------------------------------------------------------------------------------------------
# statistics


def plot_stats(out_dir: str | os.PathLike) -> Path:
    """Plot ``out_dir/stats.csv`` to ``out_dir/stats.png`` (atomically).

    Three panels against time: bubble counts (small, medium, total); bubble and gas volume (m^3);
    ``eq1_residual`` and ``eq1_residual_output`` on a log axis, zeros drawn at a floor below the
    smallest positive value. Columns that are missing are left out.

    Args:
        out_dir: Run folder holding ``stats.csv``.

    Returns:
        The path of the plot.

    Raises:
        FileNotFoundError: there is no ``stats.csv``.
    """
    out_dir = Path(out_dir)
    path = out_dir / "stats.csv"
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
    style = {"marker": "." if len(rows) <= 60 else None, "linewidth": 1.2}

    fig = Figure(figsize=(8.0, 9.0), dpi=100)
    FigureCanvasAgg(fig)
    ax_n, ax_v, ax_r = fig.subplots(3, 1, sharex=True)
    small, medium = col("n_small"), col("n_medium")
    for values, label in ((small, "small"), (medium, "medium")):
        if values is not None:
            ax_n.plot(t, values, label=label, **style)
    if small is not None and medium is not None:
        ax_n.plot(t, small + medium, label="total", color="k", **style)
    ax_n.set_ylabel("bubbles")
    ax_n.set_title("bubble counts", fontsize=10)

    for name, label in (("bubble_volume", "bubble volume"), ("gas_volume", "gas volume")):
        values = col(name)
        if values is not None:
            ax_v.plot(t, values, label=label, **style)
    ax_v.set_ylabel("volume [m$^3$]")
    ax_v.set_title("bubble and gas volume", fontsize=10)

    res = {name: col(name) for name in ("eq1_residual", "eq1_residual_output")}
    known = [v for v in res.values() if v is not None]
    positive = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in known]) if known else []
    floor = 0.1 * float(np.min(positive)) if len(positive) else 1e-16
    for name, values in res.items():
        if values is not None:
            ax_r.plot(t, np.maximum(values, floor), label=name, **style)
    ax_r.set_yscale("log")
    ax_r.set_ylabel("Eq. 1 residual")
    ax_r.set_title(f"Eq. 1 residual (zeros drawn at {floor:.1e})", fontsize=10)
    ax_r.set_xlabel(xlabel)

    for ax in (ax_n, ax_v, ax_r):
        ax.grid(True, alpha=0.3)
        if ax.get_lines():
            ax.legend(fontsize=9)
    fig.suptitle(f"{out_dir.name}: {len(rows)} frames")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", facecolor="white")
    out = out_dir / "stats.png"
    atomic_write_bytes(out, buf.getvalue())
    return out


def _float(s: str | None) -> float:
    try:
        return float(s)
    except (TypeError, ValueError):
        return float("nan")
