"""The frame pictures of a run encoded to a video (imageio / ffmpeg).

``OUT/frames/frame_NNNNNN.png`` (drawn by :mod:`vfbubbles.viz.render`) become ``OUT/video.mp4``
(the names of :mod:`vfbubbles.io.runfolder`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vfbubbles.io.runfolder import FRAMES, VIDEO, frame_files
from vfbubbles.viz.run_inputs import PNG

__all__ = ["fit_image", "rgb_image", "write_video"]


def write_video(out_dir: str | os.PathLike, fps: float = 25.0) -> Path:
    """Encode ``out_dir/frames/frame_N.png`` (by frame number) to ``out_dir/video.mp4``.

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
    out_dir = Path(out_dir)
    if not fps > 0:
        raise ValueError(f"write_video: fps must be > 0, got {fps}")
    frames = [p for _, p in frame_files(out_dir / FRAMES, PNG)]
    if not frames:
        raise RuntimeError(
            f"write_video: no frames in {out_dir / FRAMES} (draw them first: vfbubbles render)"
        )
    return encode_video(frames, out_dir / VIDEO, fps)


def encode_video(frames: Sequence[Path], final: Path, fps: float) -> Path:
    """Encode the PNG ``frames`` (in order, at least one) to the MP4 ``final``, as
    :func:`write_video` describes (H.264, yuv420p, even sides; through a temporary file beside it,
    ``.NAME.PID.tmp.mp4``, renamed into place); returns ``final``."""
    import imageio.v2 as iio

    first = rgb_image(iio.imread(frames[0]))
    # yuv420p halves the chroma resolution: the sides must be even
    h, w = first.shape[0] + first.shape[0] % 2, first.shape[1] + first.shape[1] % 2
    tmp = final.parent / f".{final.stem}.{os.getpid()}.tmp.mp4"
    try:
        writer = iio.get_writer(
            tmp,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
            ffmpeg_log_level="quiet",  # its failures are found below and said in one line
        )
        try:
            for p in frames:
                writer.append_data(fit_image(rgb_image(iio.imread(p)), h, w))
        finally:
            writer.close()
        check_video(tmp, len(frames), final)
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return final


def check_video(path: Path, n_frames: int, final: Path) -> None:
    """Refuse a video that ffmpeg did not finish (it reports a full disk on closing the file
    only on its own stderr): ``path`` must decode to ``n_frames`` frames; else an ``OSError``
    naming ``final``, ``ENOSPC`` where the disk is full."""
    import errno
    import shutil

    import imageio.v2 as iio

    try:
        with iio.get_reader(path, format="FFMPEG") as r:
            count = r.count_frames()
    except (OSError, RuntimeError, ValueError, IndexError):
        count = -1
    if count == n_frames:
        return
    if shutil.disk_usage(path.parent).free < VIDEO_SPACE_MARGIN:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(final))
    raise OSError(errno.EIO, f"ffmpeg wrote an incomplete video ({count} of {n_frames} "
                  "frames)", str(final))  # fmt: skip


#: Free bytes below which an unfinished video is put down to a full disk.
VIDEO_SPACE_MARGIN = 1 << 20


def rgb_image(img: np.ndarray) -> np.ndarray:
    """uint8 RGB image ``(h, w, 3)`` from grey ``(h, w)``, RGB or RGBA (composited over white)."""
    img = np.asarray(img)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 4:
        a = img[:, :, 3:4].astype(np.float64) / 255.0
        img = img[:, :, :3] * a + 255.0 * (1.0 - a)
    return np.clip(np.rint(img[:, :, :3]), 0, 255).astype(np.uint8)


def fit_image(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """A uint8 RGB image cropped or padded (white, at the bottom and right) to ``h x w`` pixels."""
    img = img[:h, :w]
    if img.shape[:2] != (h, w):
        out = np.full((h, w, 3), 255, dtype=np.uint8)
        out[: img.shape[0], : img.shape[1]] = img
        img = out
    return np.ascontiguousarray(img)
