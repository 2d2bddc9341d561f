"""Tests of the run-folder helpers beside the renderer: bubble files and their box
(viz.run_inputs), view axes (viz.camera), the video (viz.video), the stats plot (viz.stats_plot)."""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest

from vfbubbles.io.ply import StatsCsv, frame_name, write_bubbles_ply
from vfbubbles.models.base import STATS_COLUMNS
from vfbubbles.viz import camera, run_inputs, stats_plot, video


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


def test_bubble_files_by_index(tmp_path: Path) -> None:
    one = bubbles([0.1, 0.1, 0.1], 0.01, 0)
    write_frames(tmp_path, {12: one, 3: one, 1000: one})
    (tmp_path / "bubbles" / "frame_x.ply").write_text("not a frame")
    (tmp_path / "bubbles" / "notes.txt").write_text("")
    found = run_inputs.bubble_files(tmp_path)
    assert found == [(i, tmp_path / "bubbles" / frame_name(i, "ply")) for i in (3, 12, 1000)]
    assert run_inputs.bubble_files(str(tmp_path)) == found
    with pytest.raises(FileNotFoundError, match="bubbles"):
        run_inputs.bubble_files(tmp_path / "nowhere")


def test_bubble_extent(tmp_path: Path) -> None:
    write_frames(
        tmp_path,
        {
            0: bubbles([[0.1, 0.2, 0.3], [0.5, 0.2, 0.9]], [0.01, 0.05], [0, 1]),
            1: bubbles([0.0, 0.6, 0.3], 0.02, 0),
            2: bubbles([], 0, 0),
        },
    )
    plys = [p for _, p in run_inputs.bubble_files(tmp_path)]
    lo, hi = run_inputs.bubble_extent(plys)
    box_lo, box_hi = np.array([-0.02, 0.15, 0.28]), np.array([0.55, 0.62, 0.95])
    pad = 0.02 * (box_hi - box_lo)
    np.testing.assert_allclose(lo, box_lo - pad, atol=1e-6)
    np.testing.assert_allclose(hi, box_hi + pad, atol=1e-6)
    # no bubble at all: the unit box
    lo, hi = run_inputs.bubble_extent(plys[2:])
    assert lo.tolist() == [0, 0, 0] and hi.tolist() == [1, 1, 1]


def test_view_axes_follow_the_longest_side_or_the_option() -> None:
    assert camera.view_axes(None, np.zeros(3), np.array([0.2, 0.2, 1.0])) == (0, 1, 2)
    # an OpenFOAM column: y is the longest side
    assert camera.view_axes(None, np.zeros(3), np.array([0.15, 1.0, 0.1])) == (0, 2, 1)
    assert camera.view_axes(None, np.array([-1.0, 0, 0]), np.array([1.0, 0.5, 0.5])) == (1, 2, 0)
    assert camera.view_axes("x", np.zeros(3), np.ones(3)) == (1, 2, 0)
    assert camera.view_axes("z", np.zeros(3), np.array([0.15, 1.0, 0.1])) == (0, 1, 2)
    with pytest.raises(ValueError, match="up"):
        camera.view_axes("w", np.zeros(3), np.ones(3))


def test_video(tmp_path: Path) -> None:
    (tmp_path / "frames").mkdir()
    rng = np.random.default_rng(1)
    for i in range(5):
        img = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
        iio.imwrite(tmp_path / "frames" / frame_name(i, "png"), img)
    (tmp_path / "frames" / "other.png").write_bytes(b"")  # not a frame: not read
    out = video.write_video(tmp_path, fps=10)
    assert out == tmp_path / "video.mp4"
    assert out.stat().st_size > 0
    frames = iio.mimread(out, memtest=False)
    assert len(frames) == 5
    assert frames[0].shape == (120, 160, 3)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary
    with pytest.raises(ValueError, match="fps"):
        video.write_video(tmp_path, fps=0)


def test_video_composites_transparent_frames_over_white(tmp_path: Path) -> None:
    (tmp_path / "frames").mkdir()
    img = np.zeros((64, 64, 4), dtype=np.uint8)  # black, fully transparent...
    img[:32, :, 3] = 255  # ...except the top half
    for i in range(2):
        iio.imwrite(tmp_path / "frames" / frame_name(i, "png"), img)
    (frame, _) = iio.mimread(video.write_video(tmp_path), memtest=False)
    assert frame[4:28].mean() < 20  # opaque black
    assert frame[36:60].mean() > 235  # transparent: white


def test_video_pads_odd_frames(tmp_path: Path) -> None:
    (tmp_path / "frames").mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):
        img = rng.integers(0, 255, (75, 101, 3), dtype=np.uint8)
        iio.imwrite(tmp_path / "frames" / frame_name(i, "png"), img)
    frames = iio.mimread(video.write_video(tmp_path), memtest=False)
    assert len(frames) == 4
    assert frames[0].shape[:2] == (76, 102)


def test_video_without_frames(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="no frames"):
        video.write_video(tmp_path)


def test_plot_stats(tmp_path: Path) -> None:
    write_stats(tmp_path, 3)
    path = stats_plot.plot_stats(tmp_path)
    assert path == tmp_path / "stats.png"
    img = pixels(path)
    assert img.shape[:2] == (1100, 800)  # 8 x 11 inches at dpi 100
    assert img.std() > 10.0
    assert (img < 128).any(axis=-1).mean() > 0.005  # lines and text, not an empty canvas
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary
    with pytest.raises(FileNotFoundError):
        stats_plot.plot_stats(tmp_path / "nowhere")
