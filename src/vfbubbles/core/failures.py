"""What every failure means to the user: one line and an exit code, and the limits on sizes.

The ``vfbubbles`` command turns each exception into one line on stderr,
``vfbubbles COMMAND: error: WHAT (PATH)``, and one of these exit codes (``-v`` also prints the
traceback; no traceback is printed otherwise):

==== ====================== =========================================================
code name                   meaning
==== ====================== =========================================================
0    :data:`OK`             finished
1    :data:`INTERNAL`       an unexpected error (a bug: ``-v`` shows where)
2    :data:`BAD_INPUT`      bad input data, options or parameters (the line names which)
3    :data:`NO_SPACE`       no space left on the device (or over the disk quota)
4    :data:`NOT_PERMITTED`  a read-only file system, or permission denied
5    :data:`NOT_A_FOLDER`   a path is a file where a folder is needed, or the other way
6    :data:`NO_MEMORY`      out of memory, or a size refused before allocating it
7    :data:`CORRUPT`        a truncated or corrupt checkpoint or output file
8    :data:`BUSY`           another run holds the output folder (its pid and host named)
9    :data:`FINISHED_WORK`  the output folder holds a run of other frames or parameters
                            (``--resume``, ``--extend`` or ``--overwrite`` say what to do)
130  :data:`INTERRUPTED`    interrupted (Ctrl-C); finished frames are kept
==== ====================== =========================================================

Limits (each error that refuses a count names the bound): at most :data:`MAX_SUBSTEPS`
secondary steps per stored frame, at most :data:`MAX_CELLS` cells in a resampled grid, or
fewer where :data:`BYTES_PER_CELL` per cell exceeds the memory available
(:func:`available_memory`), and at most :data:`MAX_PARTICLES` particles in an SPH scene (at
:data:`BYTES_PER_PARTICLE` each, within the memory available).
"""

from __future__ import annotations

import errno
import math
import numbers
import os
from dataclasses import dataclass
from pathlib import Path

from vfbubbles.core.frames import FrameError

OK = 0
INTERNAL = 1
BAD_INPUT = 2
NO_SPACE = 3
NOT_PERMITTED = 4
NOT_A_FOLDER = 5
NO_MEMORY = 6
CORRUPT = 7
BUSY = 8
FINISHED_WORK = 9
INTERRUPTED = 130

#: Most secondary steps per stored frame: far above any useful value (the paper uses 5 to 8),
#: low enough that a typo (``1e21``) is refused at once instead of running for ever.
MAX_SUBSTEPS = 10_000

#: Most stored frames a scene run writes (an hour at 25 fps): a typo is refused at once.
MAX_FRAMES = 100_000

#: Most cells of a grid resampled from another simulator's mesh (about 2000 x 1000 x 100; a
#: frame of such a grid takes tens of GB with the bubble model's fields).
MAX_CELLS = 200_000_000

#: Bytes a grid cell takes at the least while the bubble model runs: eight float64 values (gas
#: fraction, mass fraction, a velocity, the model's deficit and volume fields). A lower bound,
#: so a size refused for memory could never have run.
BYTES_PER_CELL = 64

#: Most particles of a scene's SPH lattice (fluid and boundary): far above what the built-in
#: solver runs in a day on a workstation, low enough that a typo is refused at once.
MAX_PARTICLES = 50_000_000

#: Bytes a particle takes at the least in the SPH solver: position, velocity, mixture velocity
#: (3 float64 each), density, pressure, mass, volume and two phase fractions (float64 each),
#: id (int64). A lower bound, so a count refused for memory could never have run.
BYTES_PER_PARTICLE = 160

#: What each OS error number means, in words, and its exit code.
_ERRNO = {
    errno.ENOSPC: (NO_SPACE, "no space left on device"),
    errno.EDQUOT: (NO_SPACE, "disk quota exceeded"),
    errno.EROFS: (NOT_PERMITTED, "read-only file system"),
    errno.EACCES: (NOT_PERMITTED, "permission denied"),
    errno.EPERM: (NOT_PERMITTED, "operation not permitted"),
    errno.ENOTDIR: (NOT_A_FOLDER, "a part of the path is a file, not a folder"),
    errno.EEXIST: (NOT_A_FOLDER, "a file is in the way where a folder is needed"),
    errno.EISDIR: (NOT_A_FOLDER, "is a folder, not a file"),
    errno.ENOMEM: (NO_MEMORY, "out of memory"),
    errno.ENOENT: (BAD_INPUT, "no such file or folder"),
}


class CheckpointError(FrameError):
    """A checkpoint that cannot be read (truncated, corrupt): the message names the file. A
    ``FrameError``, so code that catches bad input catches it too; the command exits with
    :data:`CORRUPT`."""


class FolderBusy(RuntimeError):
    """The run folder is locked by another run that is still alive (exit :data:`BUSY`); the
    message names its pid and host."""


class FinishedWorkError(RuntimeError):
    """The run folder holds finished work of another run that this one would replace or mix
    with (exit :data:`FINISHED_WORK`); the message says what differs and names ``--resume``,
    ``--extend`` and ``--overwrite``."""


class SizeError(MemoryError):
    """A size refused before allocating it: the message names the size asked for and the bound
    (exit :data:`NO_MEMORY`)."""


@dataclass(frozen=True)
class Failure:
    """What the command says about an exception.

    Attributes:
        code: The exit code (this module's table).
        message: One line: what went wrong, and the path where there is one.
    """

    code: int
    message: str


def available_memory() -> int | None:
    """Bytes of memory a new allocation can get: ``MemAvailable`` of ``/proc/meminfo`` (which
    counts the page cache the kernel gives back), else free pages times the page size, else
    None where the system says neither."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None


def human_bytes(n: float) -> str:
    """``n`` bytes as ``"120 TB"`` (decimal units, two significant digits)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.2g} {unit}" if n < 100 else f"{n:.0f} {unit}"
        n /= 1000
    return f"{n:.0f} PB"  # unreachable; for the type checker


def check_cells(n_cells: float, what: str, available: int | None = None) -> None:
    """Refuse a grid of ``n_cells`` cells before allocating it.

    Args:
        n_cells: The cell count asked for (a float: it may be far beyond any integer type).
        what: What asked for it, e.g. ``"cell_size 1e-05 m"``; starts the message.
        available: Bytes of memory available; default :func:`available_memory`.

    Raises:
        SizeError: more than :data:`MAX_CELLS` cells, or more than ``available`` bytes at
            :data:`BYTES_PER_CELL` each; the message names the count and its size.
    """
    _check_size(n_cells, "cells", f"{what} gives", MAX_CELLS, BYTES_PER_CELL, available)


def check_particles(n_particles: float, what: str, available: int | None = None) -> None:
    """Refuse an SPH lattice of ``n_particles`` particles before allocating it.

    Args:
        n_particles: The particle count asked for (a float: it may be far beyond any integer).
        what: What asked for it, e.g. ``"soap.toml: particle_radius 1e-06 m"``.
        available: Bytes of memory available; default :func:`available_memory`.

    Raises:
        SizeError: more than :data:`MAX_PARTICLES`, or more than ``available`` bytes at
            :data:`BYTES_PER_PARTICLE` each; the message names the count and its size.
    """
    _check_size(n_particles, "particles", f"{what} gives up to", MAX_PARTICLES,
                BYTES_PER_PARTICLE, available)  # fmt: skip


def _check_size(
    n: float, unit: str, asked: str, most: int, each: int, available: int | None
) -> None:
    """Refuse ``n`` items (``unit``) of ``each`` bytes: more than ``most``, or more bytes than
    ``available`` (default :func:`available_memory`); ``asked`` starts the message."""
    size = n * each
    asked = f"{asked} {n:.2g} {unit} ({human_bytes(size)})"
    if not math.isfinite(n) or n > most:
        raise SizeError(f"{asked}: more than the {most:,} {unit} allowed")
    available = available_memory() if available is None else available
    if available is not None and size > available:
        raise SizeError(f"{asked}: more than the {human_bytes(available)} of memory available")


def check_count(value, name: str, lo: int, hi: int) -> int:
    """``value`` as an int in ``[lo, hi]``, else a ``ValueError`` that names ``name`` and the
    bounds (``substeps = 1e+21: expected an integer in [1, 10000]``)."""
    number = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if not (number and math.isfinite(value) and int(value) == value and lo <= value <= hi):
        shown = f"{value:g}" if number and abs(value) >= 1e6 else value
        raise ValueError(f"{name} = {shown}: expected an integer in [{lo}, {hi}]")
    return int(value)


def _shown_path(name) -> str:
    """The path an OS error names, as the user knows it: a temporary file of an atomic write
    (``.NAME.XXXX.tmp``) is shown as its folder."""
    p = Path(os.fsdecode(name))
    if p.name.startswith(".") and p.name.endswith(".tmp"):
        return str(p.parent)
    return str(p)


def os_failure(e: OSError, where: Path | None = None) -> Failure:
    """The exit code and line of an OS error, by its ``errno``; ``where`` is the path to name
    when the error names none (a full disk fails a write, not an open). An ``OSError`` raised
    with a message of ours (no ``errno``) is bad input."""
    if e.errno is None:
        return Failure(BAD_INPUT, str(e))
    code, what = _ERRNO.get(e.errno, (INTERNAL, e.strerror or str(e)))
    paths = [_shown_path(n) for n in (e.filename, e.filename2) if n is not None]
    if not paths and where is not None:
        paths = [str(where)]
    return Failure(code, f"{what} ({' -> '.join(paths)})" if paths else what)


def failure(e: BaseException, where: Path | None = None) -> Failure:
    """The exit code and one line for any exception (``where``: the command's output folder,
    for OS errors that name no path)."""
    import zipfile

    if isinstance(e, KeyboardInterrupt):
        return Failure(INTERRUPTED, "interrupted; finished frames are kept (--resume continues)")
    if isinstance(e, CheckpointError):
        return Failure(CORRUPT, str(e))
    if isinstance(e, FolderBusy):
        return Failure(BUSY, str(e))
    if isinstance(e, FinishedWorkError):
        return Failure(FINISHED_WORK, str(e))
    if isinstance(e, MemoryError):
        return Failure(NO_MEMORY, str(e) or "out of memory")
    if isinstance(e, (ValueError, OverflowError)):
        return Failure(BAD_INPUT, str(e))
    if isinstance(e, OSError):
        return os_failure(e, where)
    if isinstance(e, (zipfile.BadZipFile, EOFError)):
        return Failure(CORRUPT, f"truncated or corrupt file ({e})")
    text = str(e).splitlines()[0] if str(e) else ""
    return Failure(INTERNAL, f"{type(e).__name__}: {text} (run with -v for the traceback)")
