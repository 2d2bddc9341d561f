"""A frame-sequence cache on disk: one Zarr v3 group per run, one sub-group per frame.

Layout of a cache directory ``root``::

    root/zarr.json            group; attributes hold the run metadata (see ``CacheWriter``)
    root/frames/zarr.json     group holding the finished frames
    root/frames/000042/       one group per frame, named by its index as 6 digits
    root/_staging/            frames being written (and, briefly, frames being replaced)

A frame is written completely into ``root/_staging`` and then renamed into ``root/frames``. A
rename within one file system is atomic, so a killed writer leaves every finished frame readable
and no half-written frame visible: readers only ever list ``root/frames``.

Example:
    >>> with CacheWriter("run.zarr", kind="grid", phases=phases, grid=grid) as w:  # doctest: +SKIP
    ...     for i, frame in enumerate(frames):
    ...         w.write(i, frame)
    >>> cache = FrameCache.open("run.zarr")  # doctest: +SKIP
    >>> cache.indices, cache.times  # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
from collections.abc import Callable, Iterator
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import zarr
from zarr.codecs import ZstdCodec
from zarr.storage import LocalStore

from vfbubbles.core.frames import FrameError, GridFrame, ParticleFrame, UniformGrid
from vfbubbles.core.phases import Phases

_T = TypeVar("_T")

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "CacheWriter", "FrameCache", "is_cache"]

FORMAT_NAME = "vfbubbles-cache"
FORMAT_VERSION = 1
KINDS = ("grid", "particles")
MAX_INDEX = 999_999  # frame directories are named by exactly 6 digits

_FRAMES = "frames"
_STAGING = "_staging"
_FRAME_NAME = re.compile(r"\d{6}")
# Staging entries: "new-<index>-<pid>-<host>" (frame being written) and "old-<index>-<pid>-<host>"
# (the previous version of a frame being replaced). The pid and host let a later writer tell the
# leftovers of a dead process from the work of a live one.
_STAGING_NAME = re.compile(r"(new|old)-(\d{6})-(\d+)-(.+)")

#: About 2 MiB per chunk: big enough that per-chunk overhead (one file, one codec call) is small,
#: small enough that reading a sub-region or one component does not decompress the whole field.
CHUNK_BYTES = 2 * 1024 * 1024

# zstd with its content checksum: zarr's default zstd has the checksum off, and then a flipped
# byte inside a chunk may decode to wrong numbers silently instead of failing.
_COMPRESSORS = (ZstdCodec(level=3, checksum=True),)

GRID_FIELDS = ("cell_alpha_g", "cell_c_g", "cell_u_liquid", "cell_u_gas", "cell_solid")
GRID_OPTIONAL = ("cell_u_gas", "cell_solid")
PARTICLE_FIELDS = (
    "particle_id",
    "particle_x",
    "particle_v",
    "particle_alpha",
    "particle_mass",
    "particle_rest_density",
    "particle_v_gas",
)
PARTICLE_OPTIONAL = ("particle_v_gas",)
# How many leading axes of a stored array are split into chunks: grid fields along the three
# cell axes only (vector components stay whole), particle fields along the particle axis only.
_GRID_SPLIT_AXES = 3
_PARTICLE_SPLIT_AXES = 1

# SI unit of every stored quantity ("1" for dimensionless numbers and flags).
UNITS = {
    "grid": {
        "time": "s",
        "cell_alpha_g": "1",
        "cell_c_g": "1",
        "cell_u_liquid": "m/s",
        "cell_u_gas": "m/s",
        "cell_solid": "1",
        "grid.origin": "m",
        "grid.cell_size": "m",
        "phases.rest_density": "kg/m^3",
    },
    "particles": {
        "time": "s",
        "particle_id": "1",
        "particle_x": "m",
        "particle_v": "m/s",
        "particle_alpha": "1",
        "particle_mass": "kg",
        "particle_rest_density": "kg/m^3",
        "particle_v_gas": "m/s",
        "smoothing_length": "m",
        "grid.origin": "m",
        "grid.cell_size": "m",
        "phases.rest_density": "kg/m^3",
    },
}

_EXPECTED = (
    "a vfbubbles cache (a Zarr v3 group directory written by vfbubbles.io.cache.CacheWriter)"
)


def _frame_name(index: int) -> str:
    return f"{index:06d}"


def _check_index(index: Any) -> int:
    """``index`` as an int in ``0..MAX_INDEX``; bools and non-integers are refused."""
    if isinstance(index, bool) or not isinstance(index, int | np.integer):
        raise TypeError(f"frame index must be an integer, got {index!r}")
    index = int(index)
    if not 0 <= index <= MAX_INDEX:
        raise ValueError(f"frame index must be in 0..{MAX_INDEX}, got {index}")
    return index


def _jsonable(d: Any) -> Any:
    """``d`` after a JSON round trip, i.e. as it will read back from ``zarr.json``."""
    return json.loads(json.dumps(d))


def _read_zarr_json(directory: Path) -> dict:
    """The parsed ``zarr.json`` of a directory (raises OSError / ValueError)."""
    with open(directory / "zarr.json", encoding="utf-8") as f:
        meta = json.load(f)
    if not isinstance(meta, dict):
        raise ValueError("zarr.json does not hold a JSON object")
    return meta


def _root_attrs(path: Path) -> dict:
    """The attributes of a vfbubbles cache root, or raise FrameError saying what is wrong."""
    if not path.is_dir():
        what = "does not exist" if not path.exists() else "is not a directory"
        raise FrameError(f"{path}: {what}; expected {_EXPECTED}")
    try:
        meta = _read_zarr_json(path)
    except FileNotFoundError:
        raise FrameError(f"{path}: no zarr.json; expected {_EXPECTED}") from None
    except (OSError, ValueError) as exc:
        raise FrameError(f"{path}: unreadable zarr.json ({exc}); expected {_EXPECTED}") from exc
    if meta.get("zarr_format") != 3 or meta.get("node_type") != "group":
        raise FrameError(
            f"{path}: zarr.json is not a Zarr v3 group (zarr_format={meta.get('zarr_format')!r}, "
            f"node_type={meta.get('node_type')!r}); expected {_EXPECTED}"
        )
    attrs = meta.get("attributes")
    if not isinstance(attrs, dict) or attrs.get("format") != FORMAT_NAME:
        found = attrs.get("format") if isinstance(attrs, dict) else None
        raise FrameError(
            f"{path}: attribute format is {found!r}, expected {FORMAT_NAME!r}; expected {_EXPECTED}"
        )
    return attrs


def is_cache(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a directory holding a vfbubbles cache root.

    Only the root metadata is looked at; frames are not checked.
    """
    try:
        _root_attrs(Path(path))
    except FrameError:
        return False
    return True


def _scan_indices(frames_dir: Path) -> np.ndarray:
    """Sorted int64 indices of the finished frames: the 6-digit directories in ``frames_dir``."""
    try:
        entries = list(os.scandir(frames_dir))
    except FileNotFoundError:
        return np.zeros(0, dtype=np.int64)
    # Anything else (editor droppings, stray files, names of other lengths) is not a frame.
    found = [int(e.name) for e in entries if _FRAME_NAME.fullmatch(e.name) and e.is_dir()]
    return np.array(sorted(found), dtype=np.int64)


def chunk_shape(shape: tuple[int, ...], itemsize: int, n_split: int) -> tuple[int, ...]:
    """A chunk shape of at most about ``CHUNK_BYTES``, splitting only the first ``n_split`` axes.

    The trailing axes (vector components, phases) stay whole so that one chunk holds complete
    vectors. The longest splittable axis is halved until the chunk is small enough, which gives
    near-cubic chunks for grids and long runs of particles.

    Args:
        shape: The array's shape.
        itemsize: Bytes per element.
        n_split: How many leading axes may be split (3 for grid fields, 1 for particle fields).

    Returns:
        The chunk shape, every edge >= 1 (zarr needs that even for empty arrays).
    """
    chunks = [max(1, int(n)) for n in shape]
    while int(np.prod(chunks)) * itemsize > CHUNK_BYTES:
        axis = int(np.argmax(chunks[:n_split]))
        if chunks[axis] == 1:
            break  # the whole chunk is trailing axes; nothing left to split
        chunks[axis] = (chunks[axis] + 1) // 2
    return tuple(chunks)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    except OverflowError:
        return False
    return True


def _stored_arrays(
    frame: GridFrame | ParticleFrame, names: tuple[str, ...], split_axes: int
) -> dict[str, tuple[np.ndarray, int]]:
    """The arrays of ``frame`` to store, by field name, each with its number of split axes.

    Args:
        frame: A validated frame.
        names: The frame's fields to store, in storage order (``GRID_FIELDS`` or
            ``PARTICLE_FIELDS``); fields that are None (optional and absent) are left out.
        split_axes: How many leading axes of each array the chunking splits.

    Returns:
        ``{name: (C-contiguous array, split_axes)}``.
    """
    arrays = ((k, getattr(frame, k)) for k in names)
    return {k: (np.ascontiguousarray(v), split_axes) for k, v in arrays if v is not None}


class CacheWriter:
    """Writes frames of one run into a cache directory, each frame atomically.

    The root group's attributes hold ``format`` and ``format_version``, ``kind``,
    ``phases`` (``Phases.to_dict``), ``grid`` (``UniformGrid.to_dict`` or None), ``units``
    (field name to SI unit string) and ``attrs`` (the user's attributes).

    Writing the same index from two processes at once is not supported; different indices from
    different processes are fine.

    Args:
        path: Cache directory. Created (with parents) when missing; an empty directory is used.
        kind: ``"grid"`` (frames are ``GridFrame``) or ``"particles"`` (``ParticleFrame``).
        phases: The phases of the run.
        grid: The grid; required for ``kind="grid"``, optional for particles (e.g. the domain).
        attrs: JSON-serialisable user attributes (solver, parameters, ...).
        overwrite: Delete an existing cache at ``path`` and start afresh. A directory that is
            not a vfbubbles cache is never deleted.

    Attributes:
        path: The cache directory.
        resumed: True when an existing cache was opened for appending.

    Raises:
        FileExistsError: ``path`` exists and is not an empty directory or a cache with the same
            kind, phases and grid (with ``overwrite=False``), or is not a cache at all.
        ValueError: Bad ``kind``, missing ``grid`` for a grid cache, or non-JSON ``attrs``.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        kind: str,
        phases: Phases,
        grid: UniformGrid | None = None,
        attrs: dict | None = None,
        overwrite: bool = False,
    ) -> None:
        if kind not in KINDS:
            raise ValueError(f"cache kind must be one of {list(KINDS)}, got {kind!r}")
        if kind == "grid" and grid is None:
            raise ValueError("a grid cache needs the grid (grid=UniformGrid(...))")
        self.path = Path(path)
        self.kind = kind
        self.phases = phases
        self.grid = grid
        try:
            user_attrs = _jsonable(dict(attrs or {}))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{self.path}: attrs must be JSON-serialisable ({exc})") from exc
        self._closed = False
        self._host = socket.gethostname()
        meta = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "kind": kind,
            "phases": phases.to_dict(),
            "grid": None if grid is None else grid.to_dict(),
            "units": UNITS[kind],
            "attrs": user_attrs,
        }
        meta = _jsonable(meta)
        if self.path.exists() and not _is_empty_dir(self.path):
            if not is_cache(self.path):
                raise FileExistsError(
                    f"{self.path}: exists and is not a vfbubbles cache; refusing to "
                    f"{'delete' if overwrite else 'write into'} it (choose another path)"
                )
            if overwrite:
                shutil.rmtree(self.path)
                self._create(meta)
                self.resumed = False
            else:
                self._resume(meta, attrs is not None)
                self.resumed = True
        else:
            self._create(meta)
            self.resumed = False
        self.attrs = _root_attrs(self.path)["attrs"]

    # -- setup ---------------------------------------------------------------------------------

    def _create(self, meta: dict) -> None:
        """Create the root in a temporary sibling and rename it into place.

        A run killed during creation then leaves no root that looks like a cache but lacks its
        ``frames`` group.
        """
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.parent / f".{self.path.name}.creating-{os.getpid()}-{self._host}"
        if tmp.exists():
            shutil.rmtree(tmp)
        try:
            root = zarr.create_group(LocalStore(tmp), zarr_format=3, attributes=meta)
            root.create_group(_FRAMES)
            # A group (not a bare directory) so that zarr tools browsing the hierarchy do not
            # warn about an unknown object; its members are never read by vfbubbles.
            root.create_group(_STAGING)
            os.replace(tmp, self.path)  # works onto an empty directory too
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)

    def _resume(self, meta: dict, attrs_given: bool) -> None:
        """Check that the existing cache matches ``meta`` and recover what a crash left."""
        stored = _root_attrs(self.path)
        diffs = [
            key
            for key in ("format_version", "kind", "phases", "grid")
            if stored.get(key) != meta[key]
        ]
        if diffs:
            detail = "; ".join(
                f"{k}: cache has {stored.get(k)!r}, given {meta[k]!r}" for k in diffs
            )
            raise FileExistsError(
                f"{self.path}: exists as a cache of a different run ({detail}); "
                "use overwrite=True or another path"
            )
        merged = {**(stored.get("attrs") or {}), **meta["attrs"]}
        if attrs_given and stored.get("attrs") != merged:
            # Same run, new or changed user attributes: merge them in (given values win).
            root = zarr.open_group(LocalStore(self.path), mode="r+", zarr_format=3)
            root.attrs.update({"attrs": merged})
        (self.path / _FRAMES).mkdir(exist_ok=True)
        (self.path / _STAGING).mkdir(exist_ok=True)
        self._recover_staging()

    def _recover_staging(self) -> None:
        """Restore or delete what dead writers on this host left in the staging area.

        ``old-*`` entries whose frame is missing are frames that were being replaced when the
        writer died between moving the old version out and the new one in: put them back.
        Everything else from a dead writer is unfinished and is deleted to free the disk.
        Entries of live processes or other hosts (shared file systems) are left alone.
        """
        staging = self.path / _STAGING
        for entry in sorted(os.scandir(staging), key=lambda e: e.name):
            m = _STAGING_NAME.fullmatch(entry.name)
            if m is None or not entry.is_dir():
                continue
            what, name, pid, host = m.group(1), m.group(2), int(m.group(3)), m.group(4)
            if host != self._host or pid == os.getpid() or _pid_alive(pid):
                continue
            final = self.path / _FRAMES / name
            if what == "old" and not final.exists():
                os.replace(entry.path, final)
            else:
                shutil.rmtree(entry.path, ignore_errors=True)

    # -- writing -------------------------------------------------------------------------------

    @property
    def indices(self) -> np.ndarray:
        """Sorted int64 indices of the frames on disk (e.g. to skip them when resuming)."""
        return _scan_indices(self.path / _FRAMES)

    def write(self, index: int, frame: GridFrame | ParticleFrame) -> None:
        """Write frame ``index`` atomically, replacing any frame already stored at that index.

        The frame is validated first (``frame.validated``), so a bad frame raises before
        anything is written and every stored frame reads back valid.

        Args:
            index: Frame index, 0..999999.
            frame: A ``GridFrame`` for a grid cache, a ``ParticleFrame`` for a particle cache.

        Raises:
            FrameError: The frame fails validation.
            TypeError: Wrong frame type for this cache, or a non-integer index.
            ValueError: Index out of range, or the writer is closed.
        """
        if self._closed:
            raise ValueError(f"{self.path}: write to a closed CacheWriter")
        index = _check_index(index)
        where = f"{self.path} frame {index}"
        if self.kind == "grid":
            if not isinstance(frame, GridFrame):
                raise TypeError(
                    f"{where}: a grid cache stores GridFrame, got {type(frame).__name__}"
                )
            assert self.grid is not None
            frame = frame.validated(self.grid, where=where)
            arrays = _stored_arrays(frame, GRID_FIELDS, _GRID_SPLIT_AXES)
            frame_attrs = {"index": index, "time": frame.time}
        else:
            if not isinstance(frame, ParticleFrame):
                raise TypeError(
                    f"{where}: a particle cache stores ParticleFrame, got {type(frame).__name__}"
                )
            frame = frame.validated(self.phases, where=where)
            arrays = _stored_arrays(frame, PARTICLE_FIELDS, _PARTICLE_SPLIT_AXES)
            frame_attrs = {
                "index": index,
                "time": frame.time,
                "smoothing_length": frame.smoothing_length,
                "n_particles": frame.n_particles,
            }

        name = _frame_name(index)
        tag = f"{name}-{os.getpid()}-{self._host}"
        stage = self.path / _STAGING / f"new-{tag}"
        if stage.exists():
            shutil.rmtree(stage)  # left by an earlier crashed process that had our pid
        try:
            group = zarr.create_group(LocalStore(stage), zarr_format=3, attributes=frame_attrs)
            units = UNITS[self.kind]
            for field, (data, n_split) in arrays.items():
                arr = group.create_array(
                    field,
                    shape=data.shape,
                    dtype=data.dtype,
                    chunks=chunk_shape(data.shape, data.dtype.itemsize, n_split),
                    compressors=_COMPRESSORS,
                    fill_value=_fill_value(data.dtype),
                    attributes={"units": units[field]},
                    # Store every chunk, even one equal to the fill value (all-False flags),
                    # so that a chunk file missing on disk is detectable on read: zarr would
                    # silently return the fill value for it.
                    config={"write_empty_chunks": True},
                )
                arr[...] = data
            self._publish(stage, name, tag)
        finally:
            if stage.exists():
                shutil.rmtree(stage, ignore_errors=True)

    def _publish(self, stage: Path, name: str, tag: str) -> None:
        """Rename a finished staging group to ``frames/<name>``, replacing an existing frame.

        POSIX rename cannot replace a non-empty directory, so an existing frame is first moved
        aside into the staging area. If the process dies between the two renames the frame is
        briefly missing; the next writer opening the cache moves the old version back.
        """
        final = self.path / _FRAMES / name
        try:
            os.rename(stage, final)
            return
        except OSError:
            if not final.exists():
                raise
        old = self.path / _STAGING / f"old-{tag}"
        if old.exists():
            shutil.rmtree(old)
        os.rename(final, old)
        try:
            os.rename(stage, final)
        except BaseException:
            os.rename(old, final)  # put the previous version back rather than lose the frame
            raise
        shutil.rmtree(old, ignore_errors=True)

    def close(self) -> None:
        """Mark the writer closed (every frame is already on disk after ``write`` returns)."""
        self._closed = True

    def __enter__(self) -> CacheWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _from_meta(meta: dict, key: str, parse: Callable[[Any], _T], path: Path, expected: str) -> _T:
    """``parse(meta[key])``; a missing or broken entry is a ``FrameError`` saying what was expected."""
    try:
        return parse(meta[key])
    except (KeyError, TypeError, ValueError) as exc:
        raise FrameError(
            f"{path}: metadata {key} is broken ({type(exc).__name__}: {exc}), expected {expected}"
        ) from exc


def _fill_value(dtype: np.dtype) -> Any:
    # NaN for floats: valid frames hold no NaN, so a region that reads as fill value is caught
    # by validation as non-finite instead of passing as zeros.
    if np.issubdtype(dtype, np.floating):
        return float("nan")
    return False if dtype == np.bool_ else 0


def _is_empty_dir(path: Path) -> bool:
    return path.is_dir() and not any(path.iterdir())


class FrameCache:
    """Read access to a cache written by ``CacheWriter``. Frames are read one at a time on demand.

    The set of frames is a snapshot taken by ``open``; open again to see frames written since.

    Attributes:
        path: The cache directory.
        kind: ``"grid"`` or ``"particles"``.
        phases: The phases of the run.
        grid: The grid (always set for grid caches, optional for particle caches).
        attrs: The user attributes given to the writer.
        units: SI unit string of every stored quantity.
        indices: Sorted int64 indices of the frames on disk.
    """

    def __init__(
        self,
        path: Path,
        kind: str,
        phases: Phases,
        grid: UniformGrid | None,
        attrs: dict,
        units: dict,
        indices: np.ndarray,
    ) -> None:
        self.path = path
        self.kind = kind
        self.phases = phases
        self.grid = grid
        self.attrs = attrs
        self.units = units
        self.indices = indices

    @classmethod
    def open(cls, path: str | os.PathLike) -> FrameCache:
        """Open a cache for reading.

        Raises:
            FrameError: ``path`` is not a vfbubbles cache or its metadata is broken; the
                message names the path and what was expected.
        """
        path = Path(path)
        meta = _root_attrs(path)
        version = meta.get("format_version")
        if not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
            raise FrameError(
                f"{path}: format_version is {version!r}, expected an integer in "
                f"1..{FORMAT_VERSION} (a newer vfbubbles may have written it)"
            )
        kind = meta.get("kind")
        if kind not in KINDS:
            raise FrameError(f"{path}: metadata kind is {kind!r}, expected one of {list(KINDS)}")
        phases = _from_meta(meta, "phases", Phases.from_dict, path,
                            "{'names': [...], 'rest_density': [...], 'gas': name}")  # fmt: skip
        grid = None
        if meta.get("grid") is not None:
            grid = _from_meta(meta, "grid", UniformGrid.from_dict, path,
                              "{'origin': [3], 'cell_size': [3], 'shape': [3], 'boundary': {...}}")  # fmt: skip
        elif kind == "grid":
            raise FrameError(f"{path}: metadata grid is missing, expected it for a grid cache")
        attrs = meta.get("attrs") or {}
        units = meta.get("units") or {}
        if not isinstance(attrs, dict) or not isinstance(units, dict):
            raise FrameError(f"{path}: metadata attrs and units must be JSON objects")
        frames_dir = path / _FRAMES
        if not frames_dir.is_dir():
            raise FrameError(f"{path}: no {_FRAMES}/ directory, expected {_EXPECTED}")
        return cls(path, kind, phases, grid, attrs, units, _scan_indices(frames_dir))

    @cached_property
    def times(self) -> np.ndarray:
        """Time of each frame in ``indices`` order, float64, s (read from the frames' metadata).

        Raises:
            FrameError: A frame's metadata is missing or has no valid time.
        """
        times = np.empty(len(self.indices), dtype=np.float64)
        for k, index in enumerate(self.indices):
            times[k] = self._frame_attrs(int(index))["time"]
        return times

    def __len__(self) -> int:
        return len(self.indices)

    def __contains__(self, index: object) -> bool:
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            return False
        k = int(np.searchsorted(self.indices, index))
        return k < len(self.indices) and int(self.indices[k]) == int(index)

    def __iter__(self) -> Iterator[GridFrame | ParticleFrame]:
        """The frames in index order, each read when reached."""
        for index in self.indices:
            yield self.frame(int(index))

    def __repr__(self) -> str:
        return f"FrameCache({str(self.path)!r}, kind={self.kind!r}, frames={len(self)})"

    def _frame_dir(self, index: int) -> Path:
        return self.path / _FRAMES / _frame_name(index)

    def _frame_attrs(self, index: int) -> dict:
        """Checked attributes of frame ``index`` (read straight from its ``zarr.json``: cheap)."""
        where = f"{self.path} frame {index}"
        try:
            meta = _read_zarr_json(self._frame_dir(index))
        except (OSError, ValueError) as exc:
            raise FrameError(f"{where}: unreadable frame metadata zarr.json ({exc})") from exc
        attrs = meta.get("attributes")
        if not isinstance(attrs, dict):
            raise FrameError(f"{where}: frame zarr.json has no attributes, expected time etc.")
        if attrs.get("index", index) != index:
            raise FrameError(f"{where}: frame metadata says index {attrs.get('index')!r}")
        time = attrs.get("time")
        if isinstance(time, bool) or not isinstance(time, int | float):
            raise FrameError(f"{where}: field time is {time!r}, expected a number of seconds")
        return attrs

    def frame(self, index: int) -> GridFrame | ParticleFrame:
        """Read frame ``index`` from disk and validate it.

        Raises:
            KeyError: No frame ``index`` in this cache.
            FrameError: A field is missing or corrupt; the message names path, frame and field.
        """
        index = _check_index(index)
        if index not in self:
            raise KeyError(f"{self.path}: no frame {index} (frames: {_describe(self.indices)})")
        where = f"{self.path} frame {index}"
        attrs = self._frame_attrs(index)
        fdir = self._frame_dir(index)
        try:
            group = zarr.open_group(LocalStore(fdir, read_only=True), mode="r", zarr_format=3)
        except Exception as exc:  # zarr raises many kinds; all mean the same here
            msg = f"{where}: cannot open frame group ({type(exc).__name__}: {exc})"
            raise FrameError(msg) from exc
        if self.kind == "grid":
            f = {k: _read_field(fdir, group, k, where, k in GRID_OPTIONAL) for k in GRID_FIELDS}
            assert self.grid is not None
            return GridFrame(time=attrs["time"], **f).validated(self.grid, where=where)
        f = {k: _read_field(fdir, group, k, where, k in PARTICLE_OPTIONAL) for k in PARTICLE_FIELDS}
        h = attrs.get("smoothing_length")
        if isinstance(h, bool) or not isinstance(h, int | float):
            raise FrameError(f"{where}: field smoothing_length is {h!r}, expected a number of m")
        return ParticleFrame(time=attrs["time"], smoothing_length=h, **f).validated(
            self.phases, where=where
        )


def _read_field(
    frame_dir: Path, group: zarr.Group, name: str, where: str, optional: bool
) -> np.ndarray | None:
    """Read one array of a frame group, turning any zarr or codec failure into FrameError."""
    # Absent means "no directory at all"; a directory without valid metadata is corruption.
    if not (frame_dir / name).exists():
        if optional:
            return None
        raise FrameError(f"{where}: field {name} is missing")
    try:
        arr = group[name]
        if not isinstance(arr, zarr.Array):
            raise TypeError("not an array")
        # Every chunk was written (write_empty_chunks=True); a missing chunk file would
        # otherwise read back silently as the fill value.
        have, want = arr.nchunks_initialized, arr.nchunks
        if have != want:
            raise FrameError(f"{where}: field {name} has {have} of {want} chunk files on disk")
        return arr[...]
    except FrameError:
        raise
    except Exception as exc:  # codec errors are RuntimeError, metadata errors vary
        raise FrameError(f"{where}: field {name} is corrupt ({type(exc).__name__}: {exc})") from exc


def _describe(indices: np.ndarray) -> str:
    if len(indices) == 0:
        return "none"
    if len(indices) <= 6:
        return ", ".join(str(i) for i in indices)
    return f"{len(indices)} in {indices[0]}..{indices[-1]}"
