"""The one loop that writes a bubble model's frames into a run folder, offline or coupled.

Any ``models.base.BubbleModel`` (Eulerian or Lagrangian) gives a ``FrameResult`` per frame; a
:class:`BubbleFrameWriter` turns each into ``OUT/bubbles/frame_NNNNNN.ply`` and a ``stats.csv``
row and, offline, a checkpoint of the model (``OUT/.state/checkpoint.npz``) after every frame,
so that a resumed run continues after the last finished frame and gives the same files as an
uninterrupted one. Every file is written atomically, and each bubble file is recorded with its
checksum in the run folder's manifest (``io.runfolder.Manifest``) once written.

With a :class:`vfbubbles.geometry.large.LargeTracker`, each frame's large bubbles (the gas
regions inside the liquid, with ids tracked over the frames) are found from the same frame and
written beside its bubbles as ``OUT/large/frame_NNNNNN.csv``; the row gets their count and gas
volume (``n_large``, ``large_volume``), and the checkpoint the tracker's state.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from vfbubbles.core.failures import CheckpointError
from vfbubbles.core.frames import FrameError
from vfbubbles.geometry import large as lg
from vfbubbles.io import runfolder as rf
from vfbubbles.io.ply import (
    StatsCsv,
    atomic_write_bytes,
    atomic_write_npz,
    read_npz,
    write_bubbles_ply,
)
from vfbubbles.models.base import STATS_COLUMNS, BubbleModel, FrameResult

log = logging.getLogger("vfbubbles")

#: The bubble model's checkpoint, relative to the run folder.
CHECKPOINT = Path(".state") / "checkpoint.npz"


def write_run_json(out: Path, run: dict) -> None:
    """``OUT/run.json``: what was run (source, model, parameters, frames), atomically."""
    atomic_write_bytes(out / rf.RUN_JSON, (json.dumps(run, indent=2) + "\n").encode())


def same_run_but_frames(checkpointed: dict, run: dict) -> bool:
    """Whether a checkpoint of the run ``checkpointed`` can continue ``run``: the same source
    and parameters, and its frames the start of ``run``'s (an extended run goes on from the
    checkpoint of the shorter one)."""
    a, b = json.loads(json.dumps(checkpointed)), json.loads(json.dumps(run))
    fa, fb = a.pop("frames", []), b.pop("frames", [])
    return a == b and fb[: len(fa)] == fa


class BubbleFrameWriter:
    """Writes the frames of one bubble model into the run folder ``out``.

    Args:
        out: The run folder.
        run: The run's ``run.json`` content; a checkpoint records it, and resuming needs the same.
        checkpoint: Keep a model checkpoint after every frame (offline runs; a coupled run starts
            from the beginning and keeps none).
        large: Finds and tracks each frame's large bubbles (``OUT/large/*.csv``, the row's
            ``n_large`` and ``large_volume``); None: neither (the two columns left empty).

    Attributes:
        stats: The ``stats.csv`` rows so far (resumed rows included).
    """

    def __init__(
        self,
        out: Path | rf.RunFolder,
        run: dict,
        checkpoint: bool = True,
        large: lg.LargeTracker | None = None,
    ) -> None:
        self.folder = out if isinstance(out, rf.RunFolder) else rf.RunFolder(out)
        self.out = self.folder.path
        self.run = run
        self.checkpoint = self.out / CHECKPOINT if checkpoint else None
        self.stats = StatsCsv(self.out / rf.STATS_CSV, STATS_COLUMNS)
        self.large = large

    def clear(self, keep: Iterable[int] = ()) -> None:
        """A fresh run replaces an earlier run's bubble files: drop the frames it will not write
        (``keep``: the frame indices it will) and the earlier checkpoint."""
        keep = list(keep)
        rf.remove_other_frames(self.out / rf.BUBBLES, "ply", keep)
        rf.remove_other_frames(self.out / rf.LARGE, rf.LARGE_TABLE, keep)
        if self.checkpoint is not None:
            self.checkpoint.unlink(missing_ok=True)

    def write(
        self,
        result: FrameResult,
        model: BubbleModel | None = None,
        index: int | None = None,
        frame: Any = None,
    ):
        """Write one frame's bubbles, large bubbles and stats row, then (with ``model``) the
        checkpoint.

        Args:
            result: The model's frame.
            model: The model that made it, for the checkpoint; None for no checkpoint.
            index: The stored frame index to write it as (coupled runs count primary steps in
                ``result.index``); default ``result.index``.
            frame: The source frame the result stands at (``GridFrame`` / ``ParticleFrame``),
                for the large bubbles; None for none (the columns left empty).
        """
        index = result.index if index is None else index
        row = result.stats if index == result.index else dict(result.stats, frame=index)
        path = self.folder.frame_path(rf.BUBBLES, index)
        digest = write_bubbles_ply(path, result.bubbles, result.time)
        self.folder.manifest.record(rf.BUBBLES, path, digest)
        row = dict(row, **self._large(index, frame, result.time))
        self.stats.append(row)
        if model is not None and self.checkpoint is not None:
            arrays, state = model.state()
            meta = {"run": self.run, "frame": index, "state": state, "rows": self.stats.rows}
            if self.large is not None:
                large_arrays, meta["large"] = self.large.state()
                arrays = {**arrays, **large_arrays}
            atomic_write_npz(self.checkpoint, {"meta": np.array(json.dumps(meta)), **arrays})

    def _large(self, index: int, frame: Any, time: float) -> dict:
        """The large bubbles of a frame: ``OUT/large/frame_NNNNNN.csv`` written (and recorded)
        and the row's two columns; both columns empty without a tracker or a frame."""
        if self.large is None or frame is None:
            return {"n_large": "", "large_volume": ""}
        regions, ids = self.large.advance(frame, time)
        path = self.folder.frame_path(rf.LARGE, index, rf.LARGE_TABLE)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.folder.manifest.record(
            rf.LARGE, path, atomic_write_bytes(path, lg.csv_bytes(regions, ids))
        )
        return lg.stats_of(regions)

    def resume(self, model: BubbleModel) -> int | None:
        """Load the checkpoint of an earlier run of the same ``run`` (or of its first frames:
        :func:`same_run_but_frames`) into ``model`` and its rows into :attr:`stats`; returns the
        frame it stands at, or None where there is none.

        Raises:
            core.failures.CheckpointError: the checkpoint is truncated or corrupt.
            FrameError: it was written by a run of another source, frames or parameters.
        """
        path = self.checkpoint
        if path is None or not path.exists():
            return None
        try:
            arrays = read_npz(path, "checkpoint")  # OS errors keep their errno
            meta = json.loads(str(arrays.pop("meta")))
            same = same_run_but_frames(meta["run"], self.run)
            frame, state, rows = int(meta["frame"]), meta["state"], meta["rows"]
        except CheckpointError as e:  # truncated or corrupt
            raise CheckpointError(f"{e}; delete it to start afresh") from None
        except (ValueError, KeyError, TypeError) as e:
            # readable but not ours: one clean error (exit code CORRUPT), never a traceback
            raise CheckpointError(
                f"unreadable checkpoint ({e}); delete it to start afresh ({path})"
            ) from None
        if not same or frame not in self.run["frames"]:
            raise FrameError(
                f"{path}: the earlier run used other source, frames or parameters; "
                "use a new output folder or start afresh (resume off)"
            )
        large = {k: arrays.pop(k) for k in list(arrays) if k.startswith("large_")}
        model.restore(arrays, state)
        if self.large is not None:
            if "large" in meta and large:
                self.large.restore(large, meta["large"])
            else:
                log.warning(
                    "%s holds no large-bubble tracks (written before them): the large bubbles "
                    "after frame %d get new ids", path, frame,
                )  # fmt: skip
        # a column newer than the checkpoint (``substeps``) is left empty in its earlier rows
        self.stats.rows = [{c: r.get(c, "") for c in self.stats.columns} for r in rows]
        return frame


def write_frames(
    model: BubbleModel,
    frames: Iterable[tuple[int, Any]],
    writer: BubbleFrameWriter,
    copy: bool = False,
    progress: Callable[[FrameResult], None] | None = None,
) -> list[int]:
    """Advance ``model`` through ``frames`` (``(index, frame)`` pairs, read lazily) and write
    every result; returns the frame indices written. ``copy=False``: each frame is written
    before the next is asked for, so the model may hand out views of its arrays."""
    written = []
    for index, frame in frames:
        result = model.advance(index, frame, copy=copy)
        writer.write(result, model, frame=frame)
        written.append(result.index)
        if progress is not None:
            progress(result)
    return written
