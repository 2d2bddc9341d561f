"""Fast headless previews of a run: one PNG per bubble frame, an MP4 video and a stats plot.

The pictures are drawn with matplotlib's Agg canvas (a ``Figure`` with a ``FigureCanvasAgg``;
pyplot and its global state are never used), so no display and no 3D renderer are needed. Each
picture has two orthographic panels: a side view (horizontal axis and the up axis) and a top view
(looking down the up axis). The up axis is ``up`` or, by default, the domain's longest side: z for
our scenes, y for the OpenFOAM tutorials (see ``view_axes``). Bubbles are filled circles of their true radius in data units,
drawn far to near with some transparency, small and medium bubbles in different colours.

Layout of a run folder (``out_dir``)::

    bubbles/frame_NNNNNN.ply   input: bubbles of each frame (vfbubbles.writers.write_bubbles_ply)
    stats.csv                  input: per-frame statistics (vfbubbles.eulerian.STATS_COLUMNS)
    frames/frame_NNNNNN.png    output of render_frames (same index as the PLY)
    video.mp4                  output of write_video
    stats.png                  output of plot_stats
"""

from __future__ import annotations

import io
import math
import os
import re
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FixedLocator

from .categories import BubbleKind
from .frames import UniformGrid
from .writers import StatsCsv, atomic_write_bytes, frame_name, read_bubbles_ply

#: Colour (RGB) of each bubble kind; other kinds (none are expected in bubble files) are grey.
KIND_COLOURS: dict[int, tuple[float, float, float]] = {
    BubbleKind.SMALL: (0.12, 0.47, 0.71),  # blue
    BubbleKind.MEDIUM: (0.90, 0.38, 0.00),  # orange
}
OTHER_COLOUR = (0.35, 0.35, 0.35)
#: Opacity of a bubble disc.
BUBBLE_ALPHA = 0.6
#: Colour and opacity of the projected solid cells.
SOLID_COLOUR = (0.5, 0.5, 0.5)
SOLID_ALPHA = 0.6
#: Figure size of a frame picture, inches.
FIGSIZE = (10.0, 6.0)
#: Default most bubbles drawn per panel (every k-th by id beyond that).
MAX_BUBBLES = 60_000
#: Default smallest drawn radius, pixels, so that sub-pixel bubbles stay visible.
MIN_RADIUS_PX = 0.5

_PLY_RE = re.compile(r"frame_(\d+)\.ply$")


@dataclass(frozen=True)
class _Solid:
    """Solid cells seen in one panel (2D indices: the panel's horizontal and vertical axes)."""

    mask: np.ndarray  # (n_h, n_v) bool: some solid cell along the line of sight
    front: np.ndarray  # (n_h, n_v) depth of the nearest solid face (larger depth is farther)
    origin: np.ndarray  # (2,) lower corner of the grid in the panel's axes, m
    cell_size: np.ndarray  # (2,) cell size in the panel's axes, m

    def behind(self, xy: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Which bubbles (centres ``xy`` in the panel, ``depth``) a solid cell hides."""
        n = np.asarray(self.mask.shape)
        ij = np.clip(np.floor((xy - self.origin) / self.cell_size).astype(np.int64), 0, n - 1)
        return self.mask[ij[:, 0], ij[:, 1]] & (depth > self.front[ij[:, 0], ij[:, 1]])


@dataclass(frozen=True)
class _Scene:
    """What is the same for every frame of a run: domain box and solid cells per panel."""

    lo: np.ndarray  # (3,) lower corner of the drawn box, m, in view axes (horizontal, depth, up)
    hi: np.ndarray  # (3,) upper corner, m, in view axes
    side: _Solid | None  # side view: looking along +depth
    top: _Solid | None  # top view: looking down -up
    axes: tuple[int, int, int] = (0, 1, 2)  # world axis of (horizontal, depth, up)


AXIS_NAMES = ("x", "y", "z")


def view_axes(up: str | None, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int]:
    """World axes (horizontal, depth, up) of the two views.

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
# frames


def render_frames(
    out_dir: str | os.PathLike,
    grid: UniformGrid | None = None,
    *,
    every: int = 1,
    dpi: int = 100,
    progress: bool = True,
    solid: np.ndarray | None = None,
    max_bubbles: int | None = MAX_BUBBLES,
    min_radius_px: float = MIN_RADIUS_PX,
    workers: int = 1,
    up: str | None = None,
) -> list[Path]:
    """Render ``out_dir/bubbles/frame_*.ply`` to ``out_dir/frames/frame_NNNNNN.png``.

    A PNG that already exists and is at least as new as its PLY is kept (resume).

    Args:
        out_dir: Run folder holding ``bubbles/``.
        grid: Domain of the run: the axes limits are its box. None: the box around the bubbles
            of all the selected frames (so that every picture has the same limits).
        every: Render every ``every``-th PLY file (in index order).
        dpi: Resolution; the figure is ``FIGSIZE`` inches (10 x 6).
        progress: Show a tqdm progress bar.
        solid: Solid cells, bool ``grid.shape``, drawn as grey projected rectangles; needs ``grid``.
        max_bubbles: Most bubbles drawn per panel; beyond that every k-th bubble in id order is
            drawn and the title says "showing 1 in k". None draws all.
        min_radius_px: Smallest drawn radius, pixels (0 draws every bubble at its true size).
        workers: Number of processes rendering frames in parallel.
        up: Vertical axis of the side view, ``"x"``, ``"y"`` or ``"z"``; None: the domain's
            longest side (see :func:`view_axes`).

    Returns:
        The PNG path of every selected frame (rendered now or already up to date), in order.

    Raises:
        FileNotFoundError: ``out_dir/bubbles`` does not exist.
        ValueError: bad ``every``, ``workers`` or ``solid``.
    """
    out_dir = Path(out_dir)
    if every < 1:
        raise ValueError(f"render_frames: every must be >= 1, got {every}")
    if workers < 1:
        raise ValueError(f"render_frames: workers must be >= 1, got {workers}")
    plys = _ply_files(out_dir)[::every]
    pngs = [out_dir / "frames" / frame_name(i, "png") for i, _ in plys]
    todo = [
        (ply, png) for (_, ply), png in zip(plys, pngs, strict=True) if not _up_to_date(png, ply)
    ]
    if not todo:
        return pngs
    scene = _scene(grid, solid, [ply for _, ply in plys], up)
    jobs = [(ply, png, scene, dpi, max_bubbles, min_radius_px) for ply, png in todo]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="preview frames", unit="frame")
    try:
        if workers == 1 or len(jobs) == 1:
            for job in jobs:
                _render_job(job)
                if bar is not None:
                    bar.update()
        else:
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
                for _ in pool.map(_render_job, jobs):
                    if bar is not None:
                        bar.update()
    finally:
        if bar is not None:
            bar.close()
    return pngs


def render_frame(
    ply_path: str | os.PathLike,
    png_path: str | os.PathLike,
    grid: UniformGrid | None = None,
    *,
    dpi: int = 100,
    solid: np.ndarray | None = None,
    max_bubbles: int | None = MAX_BUBBLES,
    min_radius_px: float = MIN_RADIUS_PX,
    up: str | None = None,
) -> Path:
    """Render one bubble PLY file to a PNG (atomically), whatever the PNG's age.

    Args:
        ply_path: Bubble file written by :func:`vfbubbles.writers.write_bubbles_ply`.
        png_path: Picture to write.
        grid: Domain (axes limits); None: the box around this frame's bubbles.
        dpi: Resolution of the 10 x 6 inch figure.
        solid: Solid cells, bool ``grid.shape``; needs ``grid``.
        max_bubbles: Most bubbles drawn per panel (see :func:`render_frames`).
        min_radius_px: Smallest drawn radius, pixels.
        up: Vertical axis of the side view (see :func:`view_axes`).

    Returns:
        ``png_path``.
    """
    png_path = Path(png_path)
    scene = _scene(grid, solid, [Path(ply_path)], up)
    _render_job((Path(ply_path), png_path, scene, dpi, max_bubbles, min_radius_px))
    return png_path


def _ply_files(out_dir: Path) -> list[tuple[int, Path]]:
    """``(index, path)`` of every ``bubbles/frame_NNNNNN.ply``, by index."""
    folder = out_dir / "bubbles"
    if not folder.is_dir():
        raise FileNotFoundError(f"no bubble folder {folder} (expected bubbles/frame_NNNNNN.ply)")
    found = []
    for p in folder.glob("frame_*.ply"):
        m = _PLY_RE.fullmatch(p.name)
        if m:
            found.append((int(m.group(1)), p))
    return sorted(found)


def _up_to_date(png: Path, ply: Path) -> bool:
    try:
        return png.stat().st_mtime_ns >= ply.stat().st_mtime_ns
    except FileNotFoundError:
        return False


def _scene(
    grid: UniformGrid | None, solid: np.ndarray | None, plys: list[Path], up: str | None = None
) -> _Scene:
    """Domain box (from ``grid`` or the bubbles of ``plys``) and the projected solid cells, in
    view axes (horizontal, depth, up)."""
    if grid is not None:
        lo, hi = grid.origin.copy(), grid.upper
    else:
        lo, hi = _bubble_extent(plys)
    axes = view_axes(up, lo, hi)
    perm = list(axes)
    lo, hi = lo[perm], hi[perm]
    side = top = None
    if solid is not None:
        if grid is None:
            raise ValueError("solid cells need the grid they belong to (pass grid=...)")
        solid = np.asarray(solid, dtype=bool)
        if solid.shape != grid.shape:
            raise ValueError(f"solid has shape {solid.shape}, expected the grid's {grid.shape}")
        if solid.any():
            solid = np.transpose(solid, perm)
            o, h, nz = grid.origin[perm], grid.cell_size[perm], solid.shape[2]
            # side view: the nearest solid face is the low-y face of the first solid cell in y
            side = _Solid(
                solid.any(axis=1), o[1] + np.argmax(solid, axis=1) * h[1], o[[0, 2]], h[[0, 2]]
            )
            # top view: the nearest is the high-z face of the last solid cell in z; depth is -z
            last = nz - 1 - np.argmax(solid[:, :, ::-1], axis=2)
            top = _Solid(solid.any(axis=2), -(o[2] + (last + 1) * h[2]), o[[0, 1]], h[[0, 1]])
    return _Scene(lo, hi, side, top, axes)


def _bubble_extent(plys: list[Path]) -> tuple[np.ndarray, np.ndarray]:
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


def _render_job(job: tuple) -> None:
    """Read one PLY, draw it and write the PNG atomically (top level, so processes can run it)."""
    ply, png, scene, dpi, max_bubbles, min_radius_px = job
    cols, time = read_bubbles_ply(ply)
    m = _PLY_RE.fullmatch(Path(ply).name)
    index = int(m.group(1)) if m else None
    atomic_write_bytes(png, _frame_png(cols, time, index, scene, dpi, max_bubbles, min_radius_px))


def _frame_png(
    cols: dict[str, np.ndarray],
    time: float,
    index: int | None,
    scene: _Scene,
    dpi: int,
    max_bubbles: int | None,
    min_radius_px: float,
) -> bytes:
    """The PNG bytes of one frame's picture."""
    n = int(cols["x"].size)
    kind = cols["kind"].astype(np.int64)
    n_small = int(np.count_nonzero(kind == BubbleKind.SMALL))
    n_medium = int(np.count_nonzero(kind == BubbleKind.MEDIUM))
    n_other = n - n_small - n_medium

    step = 1
    sel = slice(None)
    if max_bubbles is not None and n > max_bubbles:
        step = math.ceil(n / max_bubbles)
        sel = np.argsort(cols["id"], kind="stable")[::step]
    names = [AXIS_NAMES[a] for a in scene.axes]  # horizontal, depth, up
    pos = np.column_stack([cols[a][sel] for a in names]).astype(np.float64)
    radius = cols["radius"][sel].astype(np.float64)
    k = kind[sel]
    table = np.array(
        [
            (*KIND_COLOURS[BubbleKind.SMALL], BUBBLE_ALPHA),
            (*KIND_COLOURS[BubbleKind.MEDIUM], BUBBLE_ALPHA),
            (*OTHER_COLOUR, BUBBLE_ALPHA),
        ]
    )
    rgba = table[np.where(k == BubbleKind.SMALL, 0, np.where(k == BubbleKind.MEDIUM, 1, 2))]

    lo, hi = scene.lo, scene.hi
    span = hi - lo
    fig = Figure(figsize=FIGSIZE, dpi=dpi)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(
        1,
        2,
        width_ratios=[span[0] / span[2], span[0] / span[1]],
        left=0.07,
        right=0.80,
        bottom=0.09,
        top=0.87,
        wspace=0.18,
    )
    # side view: looking along +depth, the far bubbles have the largest depth; top view:
    # looking down -up, the far bubbles have the smallest height.
    hn, dn, un = names
    views = (
        (gs[0], [0, 2], pos[:, 1], scene.side, f"side view ({hn}, {un})", f"{un} [m]"),
        (gs[1], [0, 1], -pos[:, 2], scene.top, f"top view ({hn}, {dn})", f"{dn} [m]"),
    )
    for cell, axes, depth, solid, name, ylabel in views:
        ax = fig.add_subplot(cell)
        _panel(ax, pos[:, axes], depth, radius, rgba, lo[axes], hi[axes], solid, min_radius_px)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(f"{hn} [m]")
        ax.set_ylabel(ylabel)

    head = "frame" if index is None else f"frame {index}"
    counts = f"small {n_small:,}   medium {n_medium:,}"
    if n_other:
        counts += f"   other {n_other:,}"
    title = f"{head}   t = {time:.4f} s   {counts}"
    if step > 1:
        title += f"   (showing 1 in {step})"
    fig.suptitle(title, fontsize=12)

    handles = [
        _legend_dot(KIND_COLOURS[BubbleKind.SMALL], f"small ({n_small:,})"),
        _legend_dot(KIND_COLOURS[BubbleKind.MEDIUM], f"medium ({n_medium:,})"),
    ]
    if n_other:
        handles.append(_legend_dot(OTHER_COLOUR, f"other ({n_other:,})"))
    if scene.side is not None:
        handles.append(Patch(facecolor=(*SOLID_COLOUR, SOLID_ALPHA), label="solid"))
    fig.legend(handles=handles, loc="center left", bbox_to_anchor=(0.81, 0.5), frameon=False)

    buf = io.BytesIO()
    fig.savefig(buf, format="png", facecolor="white", pil_kwargs={"compress_level": 3})
    return buf.getvalue()


def _legend_dot(colour, label: str) -> Line2D:
    """A legend entry: a dot in a bubble colour."""
    return Line2D([], [], linestyle="none", marker="o", markersize=10, markeredgecolor="none",
                  markerfacecolor=(*colour, BUBBLE_ALPHA), label=label)  # fmt: skip


def _panel(
    ax,
    xy: np.ndarray,
    depth: np.ndarray,
    radius: np.ndarray,
    rgba: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    solid: _Solid | None,
    min_radius_px: float,
) -> None:
    """One orthographic panel: bubbles far to near (larger depth is farther) and solid cells.

    The bubbles a solid cell hides (farther than the nearest solid face on their line of sight)
    are drawn before the solid cells, the others after them.
    """
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.apply_aspect()
    width_px = ax.get_window_extent().width
    # about one x tick label per 0.6 inch, so that the narrow side view stays legible
    ax.xaxis.set_major_locator(
        FixedLocator(_nice_ticks(lo[0], hi[0], int(width_px / ax.figure.dpi / 0.6)))
    )
    if solid is not None:
        img = np.zeros((*solid.mask.T.shape, 4))
        img[solid.mask.T] = (*SOLID_COLOUR, SOLID_ALPHA)
        extent = (
            solid.origin[0],
            solid.origin[0] + solid.cell_size[0] * solid.mask.shape[0],
            solid.origin[1],
            solid.origin[1] + solid.cell_size[1] * solid.mask.shape[1],
        )
        ax.imshow(img, extent=extent, origin="lower", interpolation="nearest", zorder=2)
    if xy.shape[0]:
        px_per_m = width_px / (hi[0] - lo[0])
        r = np.maximum(radius, min_radius_px / px_per_m) if min_radius_px > 0 else radius
        order = np.argsort(-depth, kind="stable")  # far first
        layers = [(3, order)]  # (zorder, bubbles); the solid cells are at zorder 2
        if solid is not None:
            hidden = solid.behind(xy[order], depth[order])
            layers = [(1, order[hidden]), (3, order[~hidden])]
        for z, g in layers:
            if g.size == 0:
                continue
            d = 2.0 * r[g]
            ax.add_collection(
                EllipseCollection(
                    d,
                    d,
                    np.zeros_like(d),
                    units="xy",
                    offsets=xy[g],
                    offset_transform=ax.transData,
                    facecolors=rgba[g],
                    edgecolors="none",
                    linewidths=0,
                    zorder=z,
                )
            )
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


def _nice_ticks(lo: float, hi: float, max_ticks: int) -> np.ndarray:
    """The densest ticks at 1, 2, 2.5 or 5 x 10^k multiples in ``[lo, hi]``, ``max_ticks`` at most.

    Two ticks at least where a step allows it, else one.
    """
    max_ticks = max(2, max_ticks)
    e = math.floor(math.log10(hi - lo))
    steps = [m * 10.0**k for k in range(e - 2, e + 2) for m in (1.0, 2.0, 2.5, 5.0)]
    for fewest in (2, 1):
        for step in steps:
            ticks = np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1) * step
            if fewest <= ticks.size <= max_ticks:
                return ticks
    return np.array([lo, hi])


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
            f"write_video: no frames in {out_dir / 'frames'} (render them first with render_frames)"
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


# --------------------------------------------------------------------------------------------------
# all of it


def render_preview(
    out_dir: str | os.PathLike,
    grid: UniformGrid | None = None,
    *,
    fps: float = 25.0,
    solid: np.ndarray | None = None,
    progress: bool = True,
    up: str | None = None,
) -> dict[str, Path | list[Path]]:
    """Frames, video and statistics plot of a run folder.

    Args:
        out_dir: Run folder holding ``bubbles/`` and ``stats.csv``.
        grid: Domain of the run (axes limits), see :func:`render_frames`.
        fps: Frames per second of the video.
        solid: Solid cells, bool ``grid.shape``.
        progress: Show a progress bar while rendering frames.
        up: Vertical axis of the side view (see :func:`view_axes`); None: the longest side.

    Returns:
        ``{"frames": [png paths], "video": mp4 path, "stats_plot": png path}``.
    """
    frames = render_frames(out_dir, grid, solid=solid, progress=progress, up=up)
    return {
        "frames": frames,
        "video": write_video(out_dir, fps=fps),
        "stats_plot": plot_stats(out_dir),
    }
