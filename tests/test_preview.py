"""Tests of the headless preview renderer (vfbubbles.preview)."""

from __future__ import annotations

import os
from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest

from vfbubbles import preview
from vfbubbles.categories import BubbleKind
from vfbubbles.eulerian import STATS_COLUMNS
from vfbubbles.frames import UniformGrid
from vfbubbles.writers import StatsCsv, frame_name, write_bubbles_ply

# the column of our scenes: 0.2 x 0.2 x 1.0 m
GRID = UniformGrid(origin=np.zeros(3), cell_size=np.full(3, 0.02), shape=(10, 10, 50))


def bubbles(x, radius, kind) -> dict[str, np.ndarray]:
    """A bubble dict for write_bubbles_ply from centres, radii and kinds."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    n = x.shape[0]
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    return {
        "id": np.arange(n, dtype=np.int64),
        "x": x,
        "v": np.zeros((n, 3)),
        "volume": 4.0 / 3.0 * np.pi * radius**3,
        "kind": np.broadcast_to(np.asarray(kind, dtype=np.int8), (n,)).copy(),
        "birth": np.zeros(n),
    }


def random_bubbles(seed: int, n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform([0.02, 0.02, 0.02], [0.18, 0.18, 0.9], (n, 3))
    kind = (rng.random(n) < 0.3).astype(np.int8)
    r = np.where(kind == BubbleKind.SMALL, 0.004, 0.008)
    return bubbles(x, r, kind)


def write_frames(out: Path, frames: dict[int, dict[str, np.ndarray]], dt: float = 0.04) -> None:
    for i, b in frames.items():
        write_bubbles_ply(out / "bubbles" / frame_name(i, "ply"), b, i * dt)


def write_stats(out: Path, n: int) -> None:
    stats = StatsCsv(out / "stats.csv", STATS_COLUMNS)
    for i in range(n):
        row = dict.fromkeys(STATS_COLUMNS, 0)
        row.update(
            frame=i,
            time=0.04 * i,
            n_small=100 + 10 * i,
            n_medium=5 + i,
            bubble_volume=1e-5 * (i + 1),
            gas_volume=1.1e-5 * (i + 1),
            eq1_residual=0.0 if i == 0 else 1e-3 / i,  # a zero: the log axis needs a floor
            eq1_residual_output=1e-4 * (i + 1),
        )
        stats.append(row)


def pixels(path: Path) -> np.ndarray:
    """RGB pixels of a PNG as float in [0, 255]."""
    return iio.imread(path)[:, :, :3].astype(np.float64)


def blended(rgb, alpha: float) -> np.ndarray:
    """A colour drawn with ``alpha`` over the white background, in [0, 255]."""
    return 255.0 * (alpha * np.asarray(rgb) + (1.0 - alpha))


def count_near(img: np.ndarray, rgb: np.ndarray, tol: float = 12.0) -> int:
    """Pixels within ``tol`` of ``rgb`` in every channel."""
    return int(np.count_nonzero(np.all(np.abs(img - rgb) <= tol, axis=-1)))


SMALL_RGB = blended(preview.KIND_COLOURS[BubbleKind.SMALL], preview.BUBBLE_ALPHA)
MEDIUM_RGB = blended(preview.KIND_COLOURS[BubbleKind.MEDIUM], preview.BUBBLE_ALPHA)
SOLID_RGB = blended(preview.SOLID_COLOUR, preview.SOLID_ALPHA)


@pytest.fixture
def run(tmp_path: Path) -> Path:
    """A run folder with frames 0, 1, 2 (2 is empty) and a stats file."""
    write_frames(
        tmp_path, {0: random_bubbles(0, 40), 1: random_bubbles(1, 60), 2: bubbles([], 0, 0)}
    )
    write_stats(tmp_path, 3)
    return tmp_path


def test_render_frames_names_and_content(run: Path) -> None:
    pngs = preview.render_frames(run, GRID, progress=False)
    assert pngs == [run / "frames" / frame_name(i, "png") for i in range(3)]
    assert all(p.is_file() for p in pngs)
    assert not list((run / "frames").glob(".*"))  # no temporary files left
    empty = pixels(pngs[2])  # the empty frame still renders: axes, title, legend
    assert empty.shape[:2] == (600, 1000)  # 10 x 6 inches at dpi 100
    assert empty.std() > 5.0
    base_small, base_medium = count_near(empty, SMALL_RGB), count_near(empty, MEDIUM_RGB)
    for p in pngs[:2]:
        img = pixels(p)
        assert img.std() > 20.0
        # bubbles of r = 4 mm in a 0.2 m wide top view of ~470 px: ~90 px each, many of them
        assert count_near(img, SMALL_RGB) > base_small + 1000
        assert count_near(img, MEDIUM_RGB) > base_medium + 500


def test_true_radius(tmp_path: Path) -> None:
    """The drawn disc area grows with the square of the radius (data units, not points)."""
    centre = [0.1, 0.1, 0.5]
    write_frames(
        tmp_path, {0: bubbles(centre, 0.01, 0), 1: bubbles(centre, 0.02, 0), 2: bubbles([], 0, 0)}
    )
    pngs = preview.render_frames(tmp_path, GRID, progress=False, min_radius_px=0)
    base = count_near(pixels(pngs[2]), SMALL_RGB)
    a1 = count_near(pixels(pngs[0]), SMALL_RGB) - base
    a2 = count_near(pixels(pngs[1]), SMALL_RGB) - base
    assert a1 > 500
    assert a2 / a1 == pytest.approx(4.0, rel=0.15)


def test_without_grid_and_subsampling(tmp_path: Path) -> None:
    write_frames(tmp_path, {3: random_bubbles(3, 500)})
    (png,) = preview.render_frames(tmp_path, progress=False, max_bubbles=100)
    assert png.name == "frame_000003.png"
    img = pixels(png)
    assert count_near(img, SMALL_RGB) > 1000
    assert img.std() > 20.0


def test_subsample_every_kth_by_id(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """With more bubbles than max_bubbles, every k-th in id order is drawn and the title says so."""
    titles, drawn = [], []
    orig_suptitle = preview.Figure.suptitle

    def suptitle(self, t, **kw):
        titles.append(t)
        return orig_suptitle(self, t, **kw)

    orig_panel = preview._panel

    def panel(ax, xy, depth, radius, *args):
        drawn.append(xy.shape[0])
        return orig_panel(ax, xy, depth, radius, *args)

    monkeypatch.setattr(preview.Figure, "suptitle", suptitle)
    monkeypatch.setattr(preview, "_panel", panel)
    write_frames(tmp_path, {0: random_bubbles(4, 250)})
    preview.render_frames(tmp_path, GRID, progress=False, max_bubbles=100)
    assert drawn == [84, 84]  # ceil(250 / 100) = 3: ids 0, 3, ..., 249
    assert "showing 1 in 3" in titles[0]
    assert "t = 0.0000 s" in titles[0]


def test_solid_cells(tmp_path: Path) -> None:
    solid = np.zeros(GRID.shape, dtype=bool)
    solid[0:3, :, 10:15] = True  # a shelf along one wall
    write_frames(tmp_path, {0: random_bubbles(5, 30)})
    with_solid = tmp_path / "a.png"
    without = tmp_path / "b.png"
    ply = tmp_path / "bubbles" / frame_name(0, "ply")
    preview.render_frame(ply, with_solid, GRID, solid=solid)
    preview.render_frame(ply, without, GRID)
    # the shelf is 0.06 x 0.1 m in the side view, 0.06 x 0.2 m in the top view
    assert count_near(pixels(with_solid), SOLID_RGB) > count_near(pixels(without), SOLID_RGB) + 2000
    with pytest.raises(ValueError, match="grid"):
        preview.render_frame(ply, without, None, solid=solid)
    with pytest.raises(ValueError, match="shape"):
        preview.render_frame(ply, without, GRID, solid=solid[:, :, :10])


def test_solid_hides_the_bubbles_behind_it() -> None:
    solid = np.zeros(GRID.shape, dtype=bool)
    solid[5, 4, 20] = True  # x 0.10-0.12, y 0.08-0.10, z 0.40-0.42
    scene = preview._scene(GRID, solid, [])
    xz = np.array([[0.11, 0.41], [0.11, 0.41], [0.05, 0.41]])
    y = np.array([0.15, 0.05, 0.15])  # behind, in front, beside
    assert scene.side.behind(xz, y).tolist() == [True, False, False]
    xy = np.array([[0.11, 0.09], [0.11, 0.09], [0.11, 0.15]])
    z = np.array([0.2, 0.6, 0.2])  # below (hidden from above), above, beside
    assert scene.top.behind(xy, -z).tolist() == [True, False, False]


def test_resume_skips_up_to_date_frames(run: Path) -> None:
    pngs = preview.render_frames(run, GRID, progress=False)
    before = [p.stat().st_mtime_ns for p in pngs]
    again = preview.render_frames(run, GRID, progress=False)
    assert again == pngs
    assert [p.stat().st_mtime_ns for p in pngs] == before
    # a newer PLY is rendered again, the others are kept
    ply = run / "bubbles" / frame_name(1, "ply")
    future = pngs[1].stat().st_mtime_ns + 10**10
    os.utime(ply, ns=(future, future))
    preview.render_frames(run, GRID, progress=False)
    after = [p.stat().st_mtime_ns for p in pngs]
    assert after[0] == before[0] and after[2] == before[2]
    assert after[1] != before[1]


def test_every_and_workers(run: Path) -> None:
    pngs = preview.render_frames(run, GRID, every=2, progress=False, workers=2)
    assert [p.name for p in pngs] == [frame_name(0, "png"), frame_name(2, "png")]
    assert sorted(p.name for p in (run / "frames").iterdir()) == [p.name for p in pngs]
    with pytest.raises(ValueError, match="every"):
        preview.render_frames(run, GRID, every=0)


def test_missing_bubble_folder(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="bubbles"):
        preview.render_frames(tmp_path, GRID, progress=False)


def test_video(run: Path) -> None:
    preview.render_frames(run, GRID, progress=False)
    video = preview.write_video(run, fps=10)
    assert video == run / "video.mp4"
    assert video.stat().st_size > 0
    frames = iio.mimread(video, memtest=False)
    assert len(frames) == 3
    assert frames[0].shape[:2] == (600, 1000)
    assert [p.name for p in run.iterdir() if p.name.startswith(".")] == []


def test_video_pads_odd_frames(tmp_path: Path) -> None:
    (tmp_path / "frames").mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):
        img = rng.integers(0, 255, (75, 101, 3), dtype=np.uint8)
        iio.imwrite(tmp_path / "frames" / frame_name(i, "png"), img)
    frames = iio.mimread(preview.write_video(tmp_path), memtest=False)
    assert len(frames) == 4
    assert frames[0].shape[:2] == (76, 102)


def test_video_without_frames(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="no frames"):
        preview.write_video(tmp_path)


def test_plot_stats(run: Path) -> None:
    path = preview.plot_stats(run)
    assert path == run / "stats.png"
    img = pixels(path)
    assert img.std() > 10.0
    assert (img < 128).any(axis=-1).mean() > 0.005  # lines and text, not an empty canvas
    with pytest.raises(FileNotFoundError):
        preview.plot_stats(run / "nowhere")


def test_render_preview(run: Path) -> None:
    out = preview.render_preview(run, GRID, fps=5, progress=False)
    assert out["frames"] == [run / "frames" / frame_name(i, "png") for i in range(3)]
    assert out["video"] == run / "video.mp4" and out["video"].is_file()
    assert out["stats_plot"] == run / "stats.png" and out["stats_plot"].is_file()


def test_up_axis_follows_the_longest_side_or_the_option(tmp_path):
    from vfbubbles.preview import render_frame, view_axes

    assert view_axes(None, np.zeros(3), np.array([0.2, 0.2, 1.0])) == (0, 1, 2)
    assert view_axes(None, np.zeros(3), np.array([0.15, 1.0, 0.1])) == (0, 2, 1)  # OpenFOAM column
    assert view_axes("x", np.zeros(3), np.ones(3)) == (1, 2, 0)
    with pytest.raises(ValueError, match="up"):
        view_axes("w", np.zeros(3), np.ones(3))
    # a y-up column: with the default the side view is tall and narrow (y vertical)
    rng = np.random.default_rng(0)
    n = 400
    x = np.column_stack([rng.uniform(0, 0.15, n), rng.uniform(0, 1.0, n), rng.uniform(0, 0.1, n)])
    ply = tmp_path / "frame_000000.ply"
    write_bubbles_ply(ply, {"id": np.arange(n), "x": x, "v": np.zeros((n, 3)),
                            "volume": np.full(n, 1e-8), "kind": np.zeros(n, np.int8),
                            "birth": np.zeros(n)}, 0.0)  # fmt: skip
    grid = UniformGrid(np.zeros(3), [0.006, 1 / 75, 0.1], (25, 75, 1))
    png = render_frame(ply, tmp_path / "a.png", grid)
    img = iio.imread(png)
    assert img.std() > 5
    png_z = render_frame(ply, tmp_path / "b.png", grid, up="z")
    assert not np.array_equal(iio.imread(png_z), img)
