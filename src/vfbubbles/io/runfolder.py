"""The run folder (``OUT/``): its layout, the manifest of finished files, and its lock.

::

    OUT/
      run.json                   what was run: source, model, parameters, frames
      stats.csv                  one row per frame (``models.base.STATS_COLUMNS``)
      bubbles/frame_NNNNNN.ply   the bubbles of each frame (``io.ply``)
      surfaces/frame_NNNNNN.ply  the liquid surface with the large bubbles
      foam/frame_NNNNNN.ply      the foam membranes
      large/frame_NNNNNN.csv     the large bubbles (gas regions inside the liquid): id, volume,
                                 centroid (``geometry.large``)
      large/frame_NNNNNN.ply     their meshes, the liquid surface's cavities (per-vertex large_id)
      scene.usdc                 one USD stage of the whole run
      vtk/                       with the vtk output: the same for ParaView and CFD tools
        bubbles.pvd              a collection of the series' frames, each with its time
        bubbles/frame_NNNNNN.vtp the bubbles of each frame as VTK PolyData (``io.vtk_files``)
        surfaces.pvd, surfaces/  the liquid surface likewise
        foam.pvd, foam/          the foam membranes likewise
        large.pvd, large/        the large bubbles' meshes likewise
      frames/frame_NNNNNN.png    pictures; video.mp4 and stats.png beside them
      final/frame_NNNNNN.png     physically based pictures (render --final, Mitsuba); final.mp4
      flow.zarr                  scene runs: the primary simulation's frame cache
      .state/                    checkpoints and the manifest (``manifest.jsonl``)
      .lock                      held while a run writes here (pid and host inside)
      .previous/                 the run an ``--overwrite`` replaces, until the new one finishes

Every name is spelled here once. :class:`RunFolder` owns them, the manifest (:class:`Manifest`:
each finished file of each stage with its SHA-256, so a resumed run can tell a finished file
from a missing, truncated or altered one) and the exclusive lock (:class:`RunLock`). Paths in
the manifest are relative to the run folder, so a run folder can be moved or copied whole.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import re
import shutil
import socket
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, ClassVar

from vfbubbles.core.failures import CheckpointError, FolderBusy

log = logging.getLogger("vfbubbles")

BUBBLES = "bubbles"
SURFACES = "surfaces"
FOAM = "foam"
LARGE = "large"
#: Extension of the large bubbles' per-frame table (``large/frame_NNNNNN.csv``).
LARGE_TABLE = "csv"
FRAMES = "frames"
RUN_JSON = "run.json"
STATS_CSV = "stats.csv"
STATS_PNG = "stats.png"
VIDEO = "video.mp4"
FINAL = "final"
FINAL_VIDEO = "final.mp4"
USD_STAGE = "scene.usdc"
VTK = "vtk"
#: The file extensions of the VTK files: one PolyData file per frame, one collection per series.
VTP, PVD = "vtp", "pvd"
#: The stages that write one PLY file per frame, each into the folder of its name.
PLY_STAGES = (BUBBLES, SURFACES, FOAM, LARGE)
#: The per-frame series written as VTK files, each from the PLY files of the stage of its name.
VTK_SERIES = PLY_STAGES
FLOW = "flow.zarr"
RENDER_JSON = "render.json"
STATE = ".state"
MANIFEST = "manifest.jsonl"
LOCK = ".lock"
PREVIOUS = ".previous"

#: Every name a run writes at the top of its folder (anything else there is not ours).
OWN_NAMES = frozenset({BUBBLES, SURFACES, FOAM, LARGE, FRAMES, RUN_JSON, STATS_CSV, STATS_PNG, VIDEO,
                       FINAL, FINAL_VIDEO, USD_STAGE, VTK, FLOW, RENDER_JSON, STATE, LOCK,
                       PREVIOUS, "obstacles.npy"})  # fmt: skip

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


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _canonical(value: Any) -> Any:
    """``value`` as JSON reads it back (tuples as lists, numpy scalars as numbers), so that a
    recorded identity compares equal to a new one of the same run."""
    return json.loads(json.dumps(value, default=str))


class Manifest:
    """The finished files of a run folder, stage by stage, each with its SHA-256.

    Kept in ``OUT/.state/manifest.jsonl``, one JSON object a line, appended as files finish (a
    write of a line is one small append, so recording stays cheap over thousands of frames; a
    line cut short by a killed process is ignored when read). A line is either
    ``{"stage": S, "file": F, "sha256": H}`` (``F`` relative to the run folder) or
    ``{"stage": S, "identity": I}``: the parameters the stage's files were made with. A later
    line replaces an earlier one of the same stage and file.

    Args:
        folder: The run folder.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / STATE / MANIFEST
        self.files: dict[str, dict[str, str]] = {}
        self.inputs: dict[str, dict[str, str]] = {}
        self.identities: dict[str, Any] = {}
        self._load()

    def _load(self) -> None:
        try:
            text = self.path.read_bytes().decode("utf-8", "replace")
        except FileNotFoundError:
            return
        for line in text.split("\n"):
            try:
                entry = json.loads(line)
                stage = entry["stage"]
                if "identity" in entry:
                    self.identities[stage] = entry["identity"]
                else:
                    self.files.setdefault(stage, {})[entry["file"]] = str(entry["sha256"])
                    self.inputs.setdefault(stage, {})[entry["file"]] = entry.get("inputs")
            except (ValueError, KeyError, TypeError):
                continue  # a line cut short by a killed run, or not ours

    def _append(self, entry: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps(entry, sort_keys=True) + "\n"
        with open(self.path, "ab") as f:
            if f.tell() and not self._ends_with_newline():
                line = "\n" + line  # the last line was cut short: start a new one
            f.write(line.encode())

    def _ends_with_newline(self) -> bool:
        with open(self.path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            return f.read(1) == b"\n"

    def relative(self, path: str | os.PathLike) -> str:
        """``path`` relative to the run folder, as the manifest names it."""
        return Path(os.path.relpath(Path(path), self.folder)).as_posix()

    def record(
        self,
        stage: str,
        path: str | os.PathLike,
        digest: str | None = None,
        inputs: str | None = None,
    ) -> None:
        """Record a finished file of ``stage`` (its digest computed when not given), and
        ``inputs``: a digest of the files it was made from, where it was made from others."""
        digest = file_digest(path) if digest is None else digest
        name = self.relative(path)
        self.files.setdefault(stage, {})[name] = digest
        self.inputs.setdefault(stage, {})[name] = inputs
        entry = {"stage": stage, "file": name, "sha256": digest}
        self._append(entry if inputs is None else {**entry, "inputs": inputs})

    def set_identity(self, stage: str, identity: Any) -> None:
        """Record the parameters ``stage``'s files are made with."""
        identity = _canonical(identity)
        if stage not in self.identities or self.identities[stage] != identity:
            self.identities[stage] = identity
            self._append({"stage": stage, "identity": identity})

    def identity(self, stage: str) -> Any:
        """The recorded parameters of ``stage``, or None."""
        return self.identities.get(stage)

    def same_identity(self, stage: str, identity: Any) -> bool:
        """Whether ``stage`` has no recorded parameters or the same as ``identity``."""
        return stage not in self.identities or self.identities[stage] == _canonical(identity)

    def digest(self, stage: str, path: str | os.PathLike) -> str | None:
        """The recorded SHA-256 of a file of ``stage``, or None."""
        return self.files.get(stage, {}).get(self.relative(path))

    def verified(self, stage: str, path: str | os.PathLike, inputs: str | None = None) -> bool:
        """Whether ``path`` is a finished file of ``stage``: recorded, present and with the
        recorded bytes (a missing, truncated or altered file is not), and made from the same
        ``inputs`` (as :meth:`record` was given) where they are given."""
        want = self.digest(stage, path)
        if want is None:
            return False
        if inputs is not None and self.inputs.get(stage, {}).get(self.relative(path)) != inputs:
            return False
        try:
            return file_digest(path) == want
        except OSError:
            return False

    def inputs_digest(self, stages: Iterable[str]) -> str:
        """One SHA-256 over the recorded files of ``stages`` (names and digests): what a file
        made from all of them (the USD stage, the video) was made from."""
        h = hashlib.sha256()
        for stage in stages:
            for name, digest in sorted(self.files.get(stage, {}).items()):
                h.update(f"{stage}/{name}={digest}\n".encode())
        return h.hexdigest()

    def has_work(self) -> bool:
        """Whether any finished file is recorded."""
        return any(self.files.values())


class RunLock:
    """The exclusive lock of a run folder: ``OUT/.lock``, held with ``flock`` while a run writes.

    A second run on a locked folder is refused at once (:class:`FolderBusy`, naming the holder's
    pid, host and start time). The kernel drops a ``flock`` when its process ends, however it
    ends, so the lock of a killed run is stale at once and the next run takes it over (and says
    so). The file stays (emptied on release): removing it would let two runs lock two files.
    Re-entrant within a process: a run that calls another stage on the same folder holds it
    once.

    Args:
        folder: The run folder (created when missing).
    """

    #: Locks this process holds: real path of the folder -> [file descriptor, depth].
    _held: ClassVar[dict[str, list]] = {}

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK

    def _key(self) -> str:
        return os.path.realpath(self.folder)

    def acquire(self) -> None:
        """Take the lock, or raise :class:`FolderBusy`."""
        key = self._key()
        if key in RunLock._held:
            RunLock._held[key][1] += 1
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise FolderBusy(
                f"{self.folder} is in use by another run ({holder}); wait for it to finish, "
                "or write to another --out"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        stale = _read_holder(fd, default="")
        if stale:
            log.info("%s: taking over the lock of a run that is no longer running (%s)",
                     self.folder, stale)  # fmt: skip
        me = {"pid": os.getpid(), "host": socket.gethostname(),
              "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}  # fmt: skip
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
        RunLock._held[key] = [fd, 1]

    def release(self) -> None:
        """Give the lock back (the outermost release of this process empties the file)."""
        key = self._key()
        held = RunLock._held.get(key)
        if held is None:
            return
        held[1] -= 1
        if held[1] > 0:
            return
        del RunLock._held[key]
        fd = held[0]
        try:
            os.ftruncate(fd, 0)
        except OSError:
            pass  # a full or read-only disk: the flock still goes with the close
        os.close(fd)

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int, default: str = "pid and host unknown") -> str:
    """What the lock file says of its holder: ``pid 123 on host, since ...``."""
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode("utf-8", "replace"))
        return f"pid {int(info['pid'])} on {info['host']}, since {info['started']}"
    except (OSError, ValueError, KeyError, TypeError):
        return default


class RunFolder:
    """A run folder: where each output lives, what is finished there, and who writes there.

    Args:
        path: The folder (``OUT/``); created when the run takes its lock.

    Attributes:
        path: The folder.
        lock: Its :class:`RunLock`.
    """

    #: The folders of the runs this process has open (``workflow.run_modes.run_session``), by
    #: real path, so that every stage of one run shares one :class:`RunFolder` and manifest.
    open_runs: ClassVar[dict[str, RunFolder]] = {}

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.lock = RunLock(self.path)
        self._manifest: Manifest | None = None

    @classmethod
    def of(cls, out: str | os.PathLike | RunFolder) -> RunFolder:
        """The :class:`RunFolder` of ``out``: that of the open run where there is one, else a
        new one."""
        if isinstance(out, RunFolder):
            return out
        return cls.open_runs.get(os.path.realpath(out)) or cls(out)

    # -- layout -------------------------------------------------------------------------------

    def stage_dir(self, stage: str) -> Path:
        """The folder of a per-frame stage (``bubbles``, ``surfaces``, ``foam``, ``frames``)."""
        return self.path / stage

    def frame_path(self, stage: str, index: int, ext: str = "ply") -> Path:
        """``OUT/<stage>/frame_NNNNNN.<ext>``."""
        return self.path / stage / frame_name(index, ext)

    def vtk_frame_path(self, series: str, index: int) -> Path:
        """``OUT/vtk/<series>/frame_NNNNNN.vtp``: one frame of a VTK series (``VTK_SERIES``)."""
        return self.path / VTK / series / frame_name(index, VTP)

    def vtk_collection(self, series: str) -> Path:
        """``OUT/vtk/<series>.pvd``: the collection of a VTK series' frames, with their times."""
        return self.path / VTK / f"{series}.{PVD}"

    @property
    def run_json(self) -> Path:
        return self.path / RUN_JSON

    @property
    def stats_csv(self) -> Path:
        return self.path / STATS_CSV

    @property
    def state(self) -> Path:
        """``OUT/.state/``: checkpoints and the manifest (not outputs)."""
        return self.path / STATE

    @property
    def previous(self) -> Path:
        """``OUT/.previous/``: the run an ``--overwrite`` replaces, until the new one finishes."""
        return self.path / PREVIOUS

    @property
    def manifest(self) -> Manifest:
        """The folder's :class:`Manifest` (read on first use)."""
        if self._manifest is None:
            self._manifest = Manifest(self.path)
        return self._manifest

    def relative(self, path: str | os.PathLike) -> str:
        """``path`` as a run records it: relative to the run folder when inside it (so the
        folder can move), else absolute."""
        p, root = Path(path).resolve(), self.path.resolve()
        return p.relative_to(root).as_posix() if p.is_relative_to(root) else str(p)

    def resolve(self, recorded: str) -> Path:
        """A path recorded by :meth:`relative`, as a path to open."""
        p = Path(recorded)
        return p if p.is_absolute() else self.path / p

    # -- what is there ------------------------------------------------------------------------

    def earlier_run(self) -> dict | None:
        """The ``run.json`` of the run already in the folder, or None.

        Raises:
            CheckpointError: ``run.json`` is there but cannot be read as a run.
        """
        try:
            run = json.loads(self.run_json.read_text())
        except FileNotFoundError:
            return None
        except (ValueError, UnicodeDecodeError) as e:
            raise CheckpointError(
                f"{self.run_json}: unreadable ({e}); --overwrite replaces this run"
            ) from None
        if not isinstance(run, dict):
            raise CheckpointError(
                f"{self.run_json}: not a run description; --overwrite replaces it"
            )
        return run

    def foreign_entries(self) -> list[str]:
        """Names at the top of the folder that no run writes (a folder that is not a run's)."""
        if not self.path.is_dir():
            return []
        return sorted(p.name for p in self.path.iterdir()
                      if p.name not in OWN_NAMES and not _is_temporary(p.name))  # fmt: skip

    def has_work(self, stages: Iterable[str] | None = None) -> bool:
        """Whether the folder holds finished output of a run (of ``stages`` only, where given:
        the bubbles of a scene run start after its primary simulation has finished)."""
        recorded = self.manifest.files
        names = recorded if stages is None else stages
        if any(recorded.get(stage) for stage in names) or self.run_json.exists():
            return True
        return any(frame_files(self.path / d, "ply") for d in PLY_STAGES)

    # -- replacing a run ----------------------------------------------------------------------

    def move_aside(self) -> None:
        """Move every output of the earlier run into ``OUT/.previous/`` (``--overwrite``): it is
        deleted by :meth:`drop_previous` once the new run finishes. An unfinished replacement
        left by a killed ``--overwrite`` is dropped; the run it was replacing stays aside."""
        if not self.path.is_dir():
            return
        moving = [p for p in self.path.iterdir() if p.name not in (LOCK, PREVIOUS)]
        if not moving:
            return
        keep_previous = self.previous.exists()
        staging = self.path / f"{PREVIOUS}.{os.getpid()}"
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        for p in moving:
            if p != staging:
                os.replace(p, staging / p.name)
        if keep_previous:
            shutil.rmtree(staging)
        else:
            os.replace(staging, self.previous)
        self._manifest = None

    def remove_temporaries(self) -> list[Path]:
        """Delete the temporary files that killed runs left (an atomic write's ``.NAME.XXXX.tmp``,
        the USD stage's and the video's) in the folder, its stage folders and ``.state/``.
        Only called with the lock held: no live run is writing them. Returns what was removed."""
        removed = []
        stages = (*PLY_STAGES, FRAMES, FINAL, VTK, *(f"{VTK}/{s}" for s in VTK_SERIES))
        for folder in (self.path, self.state, *(self.path / d for d in stages)):
            if not folder.is_dir():
                continue
            for p in folder.iterdir():
                if _is_temporary(p.name) and p.is_file():
                    p.unlink(missing_ok=True)
                    removed.append(p)
        if removed:
            log.info("%s: removed %d temporary file(s) of an interrupted run", self.path,
                     len(removed))  # fmt: skip
        return removed

    def drop_previous(self) -> None:
        """Delete the run an ``--overwrite`` replaced, now that the new one is finished."""
        if self.previous.exists():
            shutil.rmtree(self.previous)
            log.info("%s: the replaced run is deleted", self.path)

    @contextlib.contextmanager
    def locked(self) -> Iterator[RunFolder]:
        """Hold the folder's lock for the ``with`` block."""
        with self.lock:
            yield self


def _is_temporary(name: str) -> bool:
    """An atomic write's temporary file (``.NAME.XXXX.tmp``, ``.scene.PID.HEX.tmp.usdc``)."""
    return name.startswith(".") and ".tmp" in name
