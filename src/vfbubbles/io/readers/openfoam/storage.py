"""Where a case's fields lie: time folders of the case, of its processors, or both.

- Reconstructed: ``CASE/<time>/<field>``.
- Decomposed (``decomposePar``, a parallel run): ``CASE/processorN/<time>/<field>``, each
  holding the cells ``CASE/processorN/constant/polyMesh/cellProcAddressing`` lists (processor
  cell i is case cell ``cellProcAddressing[i]``). A field is read from every processor and put
  into the case's cell order: nothing is reconstructed on disk.
- Both: a time written reconstructed is read from there (``reconstructPar`` wrote it from the
  processors), a time only the processors hold is read from them.

Any of these ASCII or binary (``writeFormat``), and compressed or not (``writeCompression on``
writes ``<field>.gz``): foamlib reads each file as its header says.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.openfoam.files import GZ, data, existing, internal_field, is_binary
from vfbubbles.io.readers.text import printable

log = logging.getLogger("vfbubbles")

#: A time folder's name: ``0``, ``0.05``, ``1e-05`` (not ``constant``, ``system``, ``inf``).
TIME_NAME = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
#: A processor folder of a decomposed case.
PROCESSOR_NAME = re.compile(r"^processor(\d+)$")
#: The collated form (``fileHandler collated``): one folder for all processors.
COLLATED_NAME = re.compile(r"^processors\d+")
RECONSTRUCTED = "reconstructed"
DECOMPOSED = "decomposed"


@dataclass(frozen=True)
class TimeFolder:
    """One stored time.

    Attributes:
        time: The time, s (its folder's name as a number).
        name: The folder's name (``0.05``).
        storage: ``RECONSTRUCTED`` (read from ``CASE/<name>``) or ``DECOMPOSED`` (from every
            ``processorN/<name>``).
    """

    time: float
    name: str
    storage: str


def time_folders(folder: Path) -> dict[float, str]:
    """The time folders directly in ``folder`` that hold a file: time -> folder name."""
    out: dict[float, str] = {}
    if not folder.is_dir():
        return out
    for d in folder.iterdir():
        if d.is_dir() and TIME_NAME.match(d.name) and any(f.is_file() for f in d.iterdir()):
            t = float(d.name)
            if t in out:
                raise FrameError(f"{folder}: time folders {out[t]} and {d.name} are the same time")
            out[t] = d.name
    return out


class Storage:
    """The time folders of a case and its processors, and its fields in the case's cell order.

    Attributes:
        case: The case folder.
        processors: ``processorN`` folders, by N.
        addressing: For each processor, its cells' case cell indices, (n_p,) int64.
        times: The stored times, increasing (``TimeFolder``).
        incomplete: Times some processors hold and others not (not read), s.
    """

    def __init__(self, case: Path) -> None:
        """Find the time folders (module doc: reconstructed ones first).

        Raises:
            FrameError: no time folder, a collated case.
        """
        self.case = case
        collated = sorted(d.name for d in case.iterdir() if COLLATED_NAME.match(d.name))
        procs = sorted(
            (int(m.group(1)), d)
            for d in case.iterdir()
            if d.is_dir() and (m := PROCESSOR_NAME.match(d.name))
        )
        self.processors = [d for _, d in procs]
        self.incomplete: list[float] = []
        if collated and not self.processors:
            raise FrameError(f"{case / collated[0]}: a collated decomposed case (fileHandler "
                             "collated) is not read; run reconstructPar, or decompose with "
                             "fileHandler uncollated")  # fmt: skip
        whole = time_folders(case)
        parts = self._processor_times()
        times = [TimeFolder(t, n, RECONSTRUCTED) for t, n in whole.items()]
        times += [TimeFolder(t, n, DECOMPOSED) for t, n in parts.items() if t not in whole]
        self.times = sorted(times, key=lambda f: f.time)
        if not self.times:
            raise FrameError(f"{case}: no time directories (neither {case}/<time>/ nor "
                             "processor*/<time>/)")  # fmt: skip
        self.addressing: list[np.ndarray] = []

    def _processor_times(self) -> dict[float, str]:
        """Times every processor holds. A time only some hold (a run stopped while writing) is
        left out, and ``incomplete`` names it."""
        if not self.processors:
            return {}
        each = [time_folders(p) for p in self.processors]
        common = set.intersection(*(set(t) for t in each))
        self.incomplete = sorted(set.union(*(set(t) for t in each)) - common)
        if self.incomplete:
            log.warning("%s: time(s) %s are not in every processor folder: not read", self.case,
                        ", ".join(f"{t:g}" for t in self.incomplete))  # fmt: skip
        return {t: each[0][t] for t in common}

    @property
    def decomposed(self) -> bool:
        """Whether some time is read from the processors."""
        return any(f.storage == DECOMPOSED for f in self.times)

    def read_addressing(self, n_cells: int | None) -> int:
        """Read every processor's ``cellProcAddressing``; check they cover the case's cells once.

        Args:
            n_cells: The case's cell count (constant/polyMesh); None: it is the processors' sum.

        Returns:
            The case's cell count.
        """
        self.addressing = []
        for p in self.processors:
            path = p / "constant" / "polyMesh" / "cellProcAddressing"
            found = existing(path)
            if found is None:
                raise FrameError(f"{path}: no such file (needed to read the decomposed fields)")
            a = np.asarray(data(found))
            if a.ndim != 1 or not np.issubdtype(a.dtype, np.integer):
                raise FrameError(f"{found}: expected a list of cell numbers")
            self.addressing.append(a.astype(np.int64))
        total = sum(a.size for a in self.addressing)
        n = total if n_cells is None else n_cells
        cover = np.bincount(np.concatenate(self.addressing), minlength=n) if total else np.zeros(n)
        if total != n or cover.size != n or np.any(cover != 1):
            raise FrameError(f"{self.case}/processor*/constant/polyMesh/cellProcAddressing: the "
                             f"processors hold {total} cells, expected each of the {n} cells of "
                             "the case once")  # fmt: skip
        return n

    def folder(self, index: int) -> Path:
        """The folder of time ``index``: the case's, or the first processor's."""
        f = self.times[index]
        base = self.case if f.storage == RECONSTRUCTED else self.processors[0]
        return base / f.name

    def files(self, index: int) -> list[str]:
        """The field names written at time ``index`` (``.gz`` dropped)."""
        folder = self.folder(index)
        return sorted(p.name.removesuffix(GZ) for p in folder.iterdir() if p.is_file())

    def field(self, index: int, name: str, n_cells: int, n_comp: int) -> np.ndarray | None:
        """Field ``name`` at time ``index`` in the case's cell order; None where not written.

        Args:
            index: Time index.
            name: Field file name (``alpha.water``).
            n_cells: The case's cell count.
            n_comp: 1 (scalar) or 3 (vector).

        Returns:
            (n_cells,) or (n_cells, 3) float64, uniform fields broadcast, checked finite.

        Raises:
            FrameError: naming the file for a wrong count, non-numbers or non-finite values,
                and a field some processors write and others do not.
        """
        f = self.times[index]
        if f.storage == RECONSTRUCTED:
            path = existing(self.case / f.name / name)
            return None if path is None else _values(path, name, f.name, n_cells, n_comp)
        paths = [existing(p / f.name / name) for p in self.processors]
        if all(p is None for p in paths):
            return None
        if any(p is None for p in paths):
            lacking = self.processors[[p is None for p in paths].index(True)]
            raise FrameError(f"{lacking / f.name / name}: field {name} is missing at time {f.name} "
                             "in this processor, and written in others")  # fmt: skip
        out = np.empty((n_cells,) if n_comp == 1 else (n_cells, n_comp))
        for path, cells in zip(paths, self.addressing, strict=True):
            out[cells] = _values(path, name, f.name, cells.size, n_comp)
        return out

    def is_binary(self, index: int, name: str) -> bool | None:
        """Whether field ``name`` at time ``index`` is written binary (its first file says);
        None where it is not written."""
        f = self.times[index]
        folders = [self.case] if f.storage == RECONSTRUCTED else self.processors
        for base in folders:
            path = existing(base / f.name / name)
            if path is not None:
                return is_binary(path)
        return None

    def form(self) -> str:
        """How the fields are written (``ascii``/``binary`` by their headers, ``.gz`` or not) at
        the last time, and at the first where it differs (``0/`` often holds the tutorial's own
        files), and which folders the times are read from: for ``vfbubbles info``."""
        last = self._folder_form(len(self.times) - 1)
        first = self._folder_form(0)
        said = last if first == last else f"{last} (time {self.times[0].name}: {first})"
        return f"{said}; {self.where()}"

    def _folder_form(self, index: int) -> str:
        formats, compressed = set(), set()
        for p in sorted(self.folder(index).iterdir()):
            if p.is_file():
                formats.add("binary" if is_binary(p) else "ascii")
                compressed.add(p.name.endswith(GZ))
        fmt = " and ".join(sorted(formats)) or "no fields"
        if compressed == {True}:
            return f"{fmt}, compressed (.gz)"
        return f"{fmt}, {'partly compressed (.gz)' if True in compressed else 'uncompressed'}"

    def where(self) -> str:
        """Which folders the times are read from, for info."""
        text = self._read_from()
        if self.incomplete:
            text += (f"; {len(self.incomplete)} times only in some processor folders, not read "
                     f"({', '.join(f'{t:g}' for t in self.incomplete)})")  # fmt: skip
        return text

    def _read_from(self) -> str:
        whole = [f for f in self.times if f.storage == RECONSTRUCTED]
        parts = [f for f in self.times if f.storage == DECOMPOSED]
        n = len(self.processors)
        procs = f"{n} processor folders (processor0..{n - 1}) through cellProcAddressing"
        if not parts:
            extra = f" (the {n} processor folders hold no other time)" if n else ""
            return f"reconstructed: {_span(whole)}{extra}"
        if not whole:
            return f"decomposed: {_span(parts)} from {procs}"
        return (f"reconstructed and decomposed: {_span(whole)} reconstructed (preferred), "
                f"{_span(parts)} only in the {procs}")  # fmt: skip


def _span(folders: list[TimeFolder]) -> str:
    if len(folders) == 1:
        return f"time {folders[0].name}"
    return f"{len(folders)} times {folders[0].name} .. {folders[-1].name}"


def _values(path: Path, name: str, time: str, n: int, n_comp: int) -> np.ndarray:
    """``internalField`` of one file as (n,) or (n, n_comp) float64, checked."""
    try:
        v = np.asarray(internal_field(path), dtype=np.float64)
    except (ValueError, TypeError) as e:  # a ragged or non-numeric list foamlib let through
        if isinstance(e, FrameError):
            raise
        raise FrameError(f"{path}: field {name} at time {time} is not a list of numbers "
                         f"({printable(e)})") from None  # fmt: skip
    want = (n,) if n_comp == 1 else (n, n_comp)
    if v.ndim == 0 or (v.shape == (n_comp,) and n_comp > 1):
        v = np.broadcast_to(v, want).copy()  # uniform field
    if v.shape != want:
        raise FrameError(
            f"{path}: field {name} has {v.shape} values, expected {want} (one per cell)"
        )
    bad = ~np.isfinite(v)
    if bad.any():
        raise FrameError(f"{path}: field {name} has {int(bad.sum())} non-finite values "
                         f"(first at cell {int(np.argwhere(bad)[0][0])})")  # fmt: skip
    return v
