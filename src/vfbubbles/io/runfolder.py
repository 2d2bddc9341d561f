"""The layout of a run folder (``OUT/``): every name spelled once, frame numbers parsed once.

::

    OUT/
      run.json                   what was run: source, model, parameters, frames
      stats.csv                  one row per frame (``models.base.STATS_COLUMNS``)
      bubbles/frame_NNNNNN.ply   the bubbles of each frame (``io.ply``)
      surfaces/frame_NNNNNN.ply  the liquid surface with the large bubbles
      foam/frame_NNNNNN.ply      the foam membranes
      scene.usdc                 one USD stage of the whole run
      frames/frame_NNNNNN.png    pictures; video.mp4 and stats.png beside them
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

BUBBLES = "bubbles"
SURFACES = "surfaces"
FOAM = "foam"
FRAMES = "frames"
RUN_JSON = "run.json"
STATS_CSV = "stats.csv"
STATS_PNG = "stats.png"
VIDEO = "video.mp4"
USD_STAGE = "scene.usdc"

_FRAME_RE = re.compile(r"frame_(\d+)\.([A-Za-z0-9]+)")


def frame_name(index: int, ext: str) -> str:
    """``frame_NNNNNN.<ext>``: the per-frame file name used in every output folder."""
    return f"frame_{index:06d}.{ext}"


def frame_index(name: str, ext: str) -> int | None:
    """The frame number of a file name ``frame_N.<ext>`` (any number of digits), else None."""
    m = _FRAME_RE.fullmatch(name)
    return int(m.group(1)) if m and m.group(2) == ext else None


def frame_files(folder: str | os.PathLike, ext: str) -> list[tuple[int, Path]]:
    """``(index, path)`` of every ``frame_N.<ext>`` in ``folder``, by index ([] if absent)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [(frame_index(p.name, ext), p) for p in folder.glob(f"frame_*.{ext}")]
    return sorted((i, p) for i, p in found if i is not None)


def remove_other_frames(folder: str | os.PathLike, ext: str, keep: Iterable[int]) -> None:
    """Delete the ``frame_N.<ext>`` files of ``folder`` whose frame is not in ``keep``: an earlier
    run's frames that this run does not write (a name with other zero padding counts as other)."""
    keep = set(keep)
    for index, path in frame_files(folder, ext):
        if index not in keep or path.name != frame_name(index, ext):
            path.unlink()
