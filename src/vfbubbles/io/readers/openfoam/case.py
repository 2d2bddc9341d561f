"""An OpenFOAM case as a sequence of grid frames (see the package doc for what is read)."""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import Boundary, FrameError, GridFrame, UniformGrid
from vfbubbles.core.phases import Phases
from vfbubbles.io.readers.mesh import (
    Mesh,
    Resampler,
    box_mesh_from_polymesh,
    resample_grid,
    uniform_mapping,
)
from vfbubbles.io.readers.openfoam import report
from vfbubbles.io.readers.openfoam.dictionaries import read_dictionary
from vfbubbles.io.readers.openfoam.families import Layout, read_layout
from vfbubbles.io.readers.openfoam.files import entry, existing
from vfbubbles.io.readers.openfoam.fractions import (
    FRACTION_TOLERANCE,
    WRITE_PRECISION,
    check_tolerance,
    repair_fractions,
    write_slack,
)
from vfbubbles.io.readers.openfoam.polymesh import PolyMesh, joined_polymesh, read_polymesh
from vfbubbles.io.readers.openfoam.report import DESCRIBE_SCAN_LIMIT
from vfbubbles.io.readers.openfoam.storage import RECONSTRUCTED, Storage
from vfbubbles.io.readers.openfoam.thermo import PhaseThermo
from vfbubbles.io.readers.text import printable

log = logging.getLogger("vfbubbles")

#: Density fields a solver may write for a phase, tried in this order (multi-component phases).
DENSITY_FIELDS = ("thermo:rho.{phase}", "rho.{phase}")
#: Mass-fraction fields of species ``s`` of ``phase``: OpenFOAM's ``s.phase``, then ``Y.s``.
SPECIES_FIELDS = ("{species}.{phase}", "Y.{species}")
#: Most density a phase taken for the gas by default may have, kg/m^3: air up to about 80 bar;
#: every liquid is denser (the lightest of the tutorials' liquids, oil, has 500).
MAX_GAS_DENSITY = 100.0


def is_openfoam_case(path: str | Path) -> bool:
    """A folder with ``system/controlDict`` and ``constant/``."""
    p = Path(path)
    return (p / "system" / "controlDict").is_file() and (p / "constant").is_dir()


class OpenFOAMCase:
    """An OpenFOAM case as a sequence of ``GridFrame``.

    Besides the face every grid source has (``kind``, ``grid``, ``mesh_kind``, ``phases``,
    ``indices``, ``times``: see ``vfbubbles.io.readers``), it holds:

    Attributes:
        path: Case folder.
        solver: ``application`` of ``system/controlDict``.
        layout: Its family, phases and density laws (``families.Layout``).
        phase_names: The phases of the case, in its order.
        storage: Its time folders, reconstructed or decomposed (``storage.Storage``).
        mesh: The case's cells (``BoxMesh`` where all are boxes, else ``PolyhedralMesh``), in
            OpenFOAM's cell order.
        cell_order: For each grid cell (C order ``[ix, iy, iz]``) the case cell it is, (n,)
            int64; None when the mesh is resampled.
        fraction_tolerance: How far fractions may stray from [0, 1] and their sum from 1 as
            round-off (``fractions``).
        gas_named: Whether the gas was named (``gas=``) rather than taken as the lightest.
        mesh_where: Where the mesh was read from (``constant/polyMesh`` or the processors').
    """

    kind = "grid"

    def __init__(
        self,
        path: str | os.PathLike,
        gas: str | None = None,
        cell_size: float | None = None,
        fraction_tolerance: float = FRACTION_TOLERANCE,
    ) -> None:
        """Open a case and read its mesh, phases and time directories.

        Args:
            path: The case folder.
            gas: The gas phase's name; default the lightest phase at the first time.
            cell_size: Resample onto a uniform grid of this cell size (m) even when the mesh is
                uniform; default: map a uniform mesh exactly, resample others.
            fraction_tolerance: Fractions outside [0, 1] by at most this, and sums off 1 by at
                most this, are solver round-off: clipped or renormalised and counted in
                ``GridFrame.clipped_cells``; beyond it a frame is refused.

        Raises:
            FrameError: not a case, or its mesh, phases or fields cannot be read.
            ValueError: a tolerance outside [0, 0.5].
        """
        self.path = Path(path)
        self.fraction_tolerance = check_tolerance(fraction_tolerance)
        if not is_openfoam_case(self.path):
            raise FrameError(
                f"{self.path}: not an OpenFOAM case (no system/controlDict and constant/)"
            )
        control = read_dictionary(self.path / "system" / "controlDict", self.path)
        self.solver = str(control.get("application", "unknown"))
        self._slack_digits = _write_precision(control)
        self.layout: Layout = read_layout(self.path, self.solver)
        self.phase_names = self.layout.phases
        self.storage = Storage(self.path)
        self._memo: tuple[int, dict] | None = None
        self.indices = np.arange(len(self.storage.times), dtype=np.int64)
        self.times = np.array([f.time for f in self.storage.times])
        self.mesh, self.grid, self.cell_order, self._resampler = self._read_mesh(cell_size)
        self.mesh_kind = "uniform" if self._resampler is None else "resampled"
        self.phases = self._reference_phases(gas)
        self.gas_named = gas is not None
        self._check_dispersed_gas()
        self._check_gas_density()

    # -- case structure -------------------------------------------------------------------------

    @property
    def family(self) -> str:
        """The solver family (``families``)."""
        return self.layout.family

    def _read_mesh(self, cell_size):
        mesh_dir = self.path / "constant" / "polyMesh"
        if existing(mesh_dir / "points") is not None:
            poly = read_polymesh(mesh_dir)
            n_cells = int(max(poly.owner.max(initial=-1), poly.neighbour.max(initial=-1))) + 1
            if self.storage.decomposed:
                self.storage.read_addressing(n_cells)
        elif self.storage.processors:
            self.storage.read_addressing(None)
            poly = joined_polymesh(self.storage.processors, self.storage.addressing)
        else:
            raise FrameError(f"{mesh_dir / 'points'}: no such file (the mesh)")
        self.mesh_where = poly.where
        mesh = box_mesh_from_polymesh(poly.points, poly.faces, poly.owner, poly.neighbour,
                                      poly.where)  # fmt: skip
        self._check_centres(mesh)
        mapped = None if cell_size is not None else uniform_mapping(mesh)
        if mapped is not None:
            grid, perm = mapped
            resampler = None
        else:
            grid = resample_grid(mesh, cell_size)
            perm = None
            resampler = Resampler(mesh, grid)
        grid = UniformGrid(grid.origin, grid.cell_size, grid.shape, _open_faces(mesh, poly))
        if resampler is not None:
            resampler.grid = grid
        return mesh, grid, perm, resampler

    def _check_centres(self, mesh: Mesh) -> None:
        """Where the case has ``C`` (cell centres) at its first time, they must be ours."""
        if self.storage.times[0].storage != RECONSTRUCTED:
            return
        c_file = existing(self.storage.folder(0) / "C")
        if c_file is not None:
            c = np.asarray(entry(c_file, "internalField"), dtype=np.float64)
            # C is often written with 6 digits; a wrong cell order is off by a whole cell
            tol = 1e-3 * (mesh.cell_hi - mesh.cell_lo).min()
            if c.shape != (mesh.n_cells, 3) or np.abs(c - mesh.centres).max() > tol:
                raise FrameError(f"{c_file}: cell centres disagree with constant/polyMesh")

    def _reference_phases(self, gas: str | None) -> Phases:
        with self._reading(0):
            rho = np.array([float(np.mean(self.phase_density(0, n))) for n in self.phase_names])
        if gas is None:
            g = int(np.argmin(rho))
        elif gas in self.phase_names:
            g = self.phase_names.index(gas)
        else:
            raise FrameError(
                f"{self.path}: gas={gas!r} is not a phase of this case {list(self.phase_names)}"
            )
        return Phases(self.phase_names, rho, g)

    def _check_dispersed_gas(self) -> None:
        """A drift-flux case is read where its dispersed phase is the gas (families doc)."""
        dispersed = self.layout.dispersed
        if dispersed is None or dispersed == self.phases.gas_name:
            return
        rho = dict(zip(self.phase_names, self.phases.rest_density, strict=True))
        how = "named" if self.gas_named else "the lighter phase"
        raise FrameError(f"{self.layout.listed_in}: a driftFluxFoam case whose dispersed phase "
                         f"{dispersed} ({rho[dispersed]:.4g} kg/m3) is not its gas "
                         f"({self.phases.gas_name}, {how}, {rho[self.phases.gas_name]:.4g} kg/m3): "
                         "vfbubbles reads drift-flux cases of gas bubbles in a liquid")  # fmt: skip

    def _check_gas_density(self) -> None:
        """The lightest phase is taken as the gas only where it is one (a case of two liquids,
        sludge in water, has none); a gas named by the caller is taken as it is."""
        rho = self.phases.gas_density
        if self.gas_named or rho <= MAX_GAS_DENSITY:
            return
        raise FrameError(f"{self.layout.listed_in}: no phase is a gas: the lightest, "
                         f"{self.phases.gas_name}, has {rho:.4g} kg/m3 at the first frame (a gas "
                         f"here has at most {MAX_GAS_DENSITY:g}); name the phase to read as the "
                         "gas (--gas) to read it anyway")  # fmt: skip

    # -- fields ---------------------------------------------------------------------------------

    def time_dir(self, index: int) -> Path:
        """The time directory of frame ``index`` (the first processor's for a decomposed time)."""
        return self.storage.folder(index)

    def _where(self, index: int, name: str) -> Path:
        """The file of field ``name`` at time ``index``, as messages name it."""
        f = self.storage.times[index]
        if f.storage == RECONSTRUCTED:
            return self.path / f.name / name
        return self.path / "processor*" / f.name / name

    def cell_field(self, index: int, name: str, n_comp: int, required: bool = True):
        """A stored field of frame ``index`` as the frames are made from it.

        Args:
            index: Frame index.
            name: The field file (``alpha.air``, ``U.water``, ...; ``.gz`` is found too).
            n_comp: 1 (scalar) or 3 (vector).
            required: Raise when the field is not written at that time (else return None).

        Returns:
            (n_cells,) or (n_cells, 3) float64 in OpenFOAM's cell order (uniform fields
            broadcast), or None.
        """
        v = self._field(index, name, n_comp, required)
        return None if v is None else v.copy()

    def _field(self, index: int, name: str, n_comp: int, required: bool = True):
        """``cell_field`` without the copy; while one frame is made (``_reading``) its fields are
        kept, as each phase's density reads the same ``p`` and ``T``. Not to be written to."""
        memo = self._memo[1] if self._memo is not None and self._memo[0] == index else None
        if memo is not None and name in memo:
            v = memo[name]
        else:
            v = self.storage.field(index, name, self.mesh.n_cells, n_comp)
            if memo is not None:
                memo[name] = v
        if v is None and required:
            f = self.storage.times[index]
            raise FrameError(
                f"{self._where(index, name)}: field {name} is missing at time {f.name}"
            )
        return v

    @contextmanager
    def _reading(self, index: int):
        """Keep the fields of time ``index`` while a frame is made from them (and no longer:
        the files are read again next time)."""
        self._memo = (index, {})
        try:
            yield
        finally:
            self._memo = None

    def _temperature(self, index: int, phase: str) -> np.ndarray:
        t = self._field(index, f"T.{phase}", 1, required=False)
        return self._field(index, "T", 1) if t is None else t

    def _mass_fractions(self, index: int, th: PhaseThermo) -> np.ndarray:
        """(n_cells, S) mass fractions of a multi-component phase's species."""
        cols: list[np.ndarray | None] = []
        for s in th.species:
            for pattern in SPECIES_FIELDS:
                y = self._field(index, pattern.format(species=s, phase=th.phase), 1, False)
                if y is not None:
                    break
            if y is None:
                y = self._field(index, f"Ydefault.{th.phase}", 1, required=False)
            cols.append(y)
        missing = [s for s, y in zip(th.species, cols, strict=True) if y is None]
        if missing == [th.inert]:  # OpenFOAM: the inert species is one minus the others
            i = th.species.index(th.inert)
            cols[i] = 1.0 - sum(y for y in cols if y is not None)
        elif missing:
            name = SPECIES_FIELDS[0].format(species=missing[0], phase=th.phase)
            raise FrameError(f"{self._where(index, name)}: field {name} is missing at time "
                             f"{self.storage.times[index].name} (the mass fraction of species "
                             f"{missing[0]} of phase {th.phase}, {th.source})")  # fmt: skip
        return np.clip(np.stack(cols, axis=1), 0.0, 1.0)

    def phase_density(self, index: int, phase: str) -> np.ndarray | float:
        """The density of ``phase`` at frame ``index``, kg/m^3: per cell, or one constant."""
        th = self.layout.thermo[phase]
        y = None
        if th.species:
            for pattern in DENSITY_FIELDS:
                rho = self._field(index, pattern.format(phase=phase), 1, required=False)
                if rho is not None:
                    return rho.copy()
            y = self._mass_fractions(index, th)
        p = self._field(index, "p", 1) if th.needs_p else None
        temp = self._temperature(index, phase) if th.needs_T else None
        rho = th.density(p, temp, y)
        bad = ~(np.asarray(rho) > 0)
        if bad.any():
            raise FrameError(f"{th.source}: the density of phase {phase} is not > 0 in "
                             f"{int(bad.sum())} cells at time {self.storage.times[index].name} "
                             f"(from {th.kind} with p and T of that time)")  # fmt: skip
        return rho

    def fractions(self, index: int) -> tuple[np.ndarray, int]:
        """Volume fractions (n_cells, K) after the round-off rules, and the cells they changed.

        A missing fraction is one minus the others (at most one may be missing).
        """
        k = len(self.phase_names)
        names = [f"alpha.{n}" for n in self.phase_names]
        cols = [self._field(index, name, 1, required=False) for name in names]
        missing = [i for i in range(k) if cols[i] is None]
        stored = [name for name, c in zip(names, cols, strict=True) if c is not None]
        tname = self.storage.times[index].name
        if len(missing) > 1:
            files = ", ".join(names[i] for i in missing)
            raise FrameError(f"{self._where(index, '')}: fields {files} are missing at time "
                             f"{tname}; only one can be derived")  # fmt: skip
        files = [str(self._where(index, name)) for name in names]
        if missing:
            (m,) = missing
            cols[m] = 1.0 - sum(c for i, c in enumerate(cols) if i != m)
            files[m] += " (derived: 1 - the others)"
        binary = self.storage.is_binary(index, stored[0])
        slack = write_slack(k, None if binary else self._slack_digits)
        r = repair_fractions(np.stack(cols, axis=1), files, tname, self.fraction_tolerance, slack)
        return r.alpha, r.changed

    def _velocities(self, index: int, alpha: np.ndarray):
        """(liquid or mixture velocity, gas velocity or None), (n_cells, 3) each."""
        g = self.phases.gas
        if not self.layout.phase_velocities:
            return self._field(index, "U", 3), None
        us = [self._field(index, f"U.{n}", 3) for n in self.phase_names]
        liquids = [i for i in range(len(self.phase_names)) if i != g]
        if len(liquids) == 1:
            return us[liquids[0]], us[g]
        a_l = alpha[:, liquids].sum(axis=1)
        u_liq = sum(alpha[:, [i]] * us[i] for i in liquids) / np.where(a_l > 0, a_l, 1)[:, None]
        return u_liq, us[g]

    def _diameter(self, index: int) -> np.ndarray | None:
        """``d.<gas>`` at frame ``index`` (m, per cell), or None where it is not written."""
        name = f"d.{self.phases.gas_name}"
        d = self._field(index, name, 1, required=False)
        if d is not None and not np.all(d > 0):
            bad = ~(d > 0)
            raise FrameError(f"{self._where(index, name)}: {int(bad.sum())} bubble diameters are not "
                             f"> 0 at time {self.storage.times[index].name} (min {d.min():.6g} m, "
                             f"first at cell {int(np.argmax(bad))})")  # fmt: skip
        return d

    def frame(self, index: int) -> GridFrame:
        """Read frame ``index`` (the index-th time directory)."""
        if not 0 <= index < len(self.storage.times):
            raise FrameError(
                f"{self.path}: no frame {index}; frames are 0..{len(self.storage.times) - 1}"
            )
        with self._reading(index):
            return self._frame(index)

    def _frame(self, index: int) -> GridFrame:
        t = self.storage.times[index].time
        self._check_fixed_mesh(index)
        alpha, changed = self.fractions(index)
        g = self.phases.gas
        rho = np.empty_like(alpha)
        for i, name in enumerate(self.phase_names):
            rho[:, i] = self.phase_density(index, name)
        mass = alpha * rho
        u_liq, u_gas = self._velocities(index, alpha)
        diameter = self._diameter(index)
        where = f"{self.path} time {self.storage.times[index].name} (frame {index})"
        if self._resampler is None:
            perm = self.cell_order
            s = self.grid.shape
            frame = GridFrame(
                t,
                alpha[perm, g].reshape(s),
                (mass[perm, g] / mass[perm].sum(axis=1)).reshape(s),
                u_liq[perm].reshape(*s, 3),
                None if u_gas is None else u_gas[perm].reshape(*s, 3),
                None,
                None if diameter is None else diameter[perm].reshape(s),
                changed,
            )
        else:
            r = self._resampler
            frame = GridFrame(
                t,
                np.clip(r.volume_fraction(alpha[:, g]), 0.0, 1.0),
                r.ratio(mass[:, g], mass.sum(axis=1)),
                r.mean(u_liq),
                None if u_gas is None else r.mean(u_gas),
                r.solid if r.solid.any() else None,
                None if diameter is None else r.mean(diameter),
                changed,
            )
        return frame.validated(self.grid, where)

    def _check_fixed_mesh(self, index: int) -> None:
        """A mesh written at a time (``<time>/polyMesh/points``: a moving or refining mesh)
        is not the one read: refuse rather than read fields onto the wrong cells."""
        points = existing(self.storage.folder(index) / "polyMesh" / "points")
        if points is not None:
            raise FrameError(f"{points}: the mesh changes at time {self.storage.times[index].name} "
                             "(a moving or refining mesh); vfbubbles reads cases on one fixed "
                             "mesh, constant/polyMesh")  # fmt: skip

    def __len__(self) -> int:
        return len(self.storage.times)

    # -- vfbubbles info -------------------------------------------------------------------------

    def fraction_report(self, limit: int = DESCRIBE_SCAN_LIMIT) -> str:
        """How the round-off rules treat the stored times (``report.fraction_report``)."""
        return report.fraction_report(self, limit)

    def describe(self) -> list[tuple[str, str]]:
        """What ``vfbubbles info`` prints: (label, value) pairs (``report.describe_case``)."""
        return report.describe_case(self)


def _write_precision(control) -> int:
    """``writePrecision`` of the controlDict (OpenFOAM's default where it is not given)."""
    value = control.get("writePrecision", WRITE_PRECISION)
    try:
        digits = int(value)
    except (TypeError, ValueError):
        raise FrameError(f"{control.where('writePrecision')} is {printable(value)!r}, expected a "
                         "number of digits") from None  # fmt: skip
    return max(digits, 1)


def _open_faces(mesh: Mesh, poly: PolyMesh) -> dict[str, Boundary]:
    """A domain face is open where a boundary patch of type ``patch`` (inlet, outlet) lies on it."""
    lo = mesh.cell_lo.min(axis=0)
    hi = mesh.cell_hi.max(axis=0)
    tol = 1e-6 * (hi - lo).max()
    out = {}
    for name, kind, start, n in poly.patches:
        if kind != "patch" or n == 0:
            continue
        centres = np.array(
            [poly.points[np.asarray(poly.faces[i])].mean(axis=0) for i in range(start, start + n)]
        )
        for a, ax in enumerate("xyz"):
            if np.all(np.abs(centres[:, a] - lo[a]) < tol):
                out[f"{ax}-"] = Boundary.OPEN
            elif np.all(np.abs(centres[:, a] - hi[a]) < tol):
                out[f"{ax}+"] = Boundary.OPEN
        log.debug("patch %s (type patch) -> open faces %s", name, sorted(out))
    return out
