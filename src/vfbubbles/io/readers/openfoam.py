"""OpenFOAM cases as grid frame sequences, read with foamlib.

Solvers: the Euler-Euler family (twoPhaseEulerFoam, reactingTwoPhaseEulerFoam,
multiphaseEulerFoam: one ``alpha.<phase>`` and ``U.<phase>`` per phase, phases listed in
``constant/phaseProperties``) and interFoam (phases in ``constant/transportProperties``, one
``alpha.<first phase>``, the other phase is ``1 - alpha``, one mixture velocity ``U``).

Phase densities come from the case: ``rhoConst`` (``rho``), ``perfectFluid``
(``rho0 + p / (R T)``) and ``perfectGas`` (``p M / (R_u T)``, ``R_u = 8314.47 J/(kmol K)``) in
``constant/thermophysicalProperties.<phase>``, or ``rho`` in ``transportProperties`` (interFoam).
The gas is the lighter phase (at the first frame's mean pressure and temperature) unless named.

Time index ``i`` is the i-th time directory in increasing time (``0`` is index 0). Fields are read
one frame at a time. A field missing at a time is derived where that is exact (the last phase
fraction as one minus the others) and an error otherwise; uniform fields are broadcast.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import Boundary, FrameError, GridFrame, UniformGrid
from vfbubbles.core.phases import Phases
from vfbubbles.io.readers.mesh import (
    BoxMesh,
    Resampler,
    box_mesh_from_polymesh,
    resample_grid,
    uniform_mapping,
)
from vfbubbles.io.readers.text import printable, printable_names

log = logging.getLogger("vfbubbles")

R_UNIVERSAL = 8314.47  # J/(kmol K), OpenFOAM's RR
EULER_SOLVERS = ("twoPhaseEulerFoam", "reactingTwoPhaseEulerFoam", "multiphaseEulerFoam")
VOF_SOLVERS = ("interFoam", "interIsoFoam", "compressibleInterFoam", "multiphaseInterFoam")


def is_openfoam_case(path: str | Path) -> bool:
    """A folder with ``system/controlDict`` and ``constant/``."""
    p = Path(path)
    return (p / "system" / "controlDict").is_file() and (p / "constant").is_dir()


def _foam():
    try:
        import foamlib
    except ImportError:  # pragma: no cover - foamlib is a dependency
        raise ImportError("reading OpenFOAM cases needs foamlib: pip install foamlib") from None
    return foamlib


def _read(path: Path, key=None):
    """One entry of an OpenFOAM file (whole file content for ``key=None``), errors named."""
    foamlib = _foam()
    if not path.is_file():
        raise FrameError(f"{path}: no such file")
    _check_complete(path)
    try:
        f = foamlib.FoamFile(path)
        if key is None:
            d = f.as_dict()
            return d[None] if None in d else d
        return f[key]
    except KeyError:
        raise FrameError(f"{path}: has no entry {key!r}") from None
    except Exception as e:  # foamlib raises its parser's exceptions on a corrupt file
        raise FrameError(f"{path}: cannot be parsed ({type(e).__name__}: {printable(e)})") from None


def _check_complete(path: Path) -> None:
    """Refuse a truncated ASCII file before parsing it: foamlib's parser can take minutes on one.

    A complete file has balanced brackets; binary files are not checked (their data may hold
    any byte).
    """
    data = path.read_bytes()
    head = data[:2000]
    if re.search(rb"format\s+binary", head):
        return
    body = re.sub(rb"//[^\n]*|/\*.*?\*/", b"", data, flags=re.S)  # comments may hold brackets
    if body.count(b"(") != body.count(b")") or body.count(b"{") != body.count(b"}"):
        raise FrameError(f"{path}: truncated or corrupt (unbalanced brackets); expected a complete "
                         "OpenFOAM file")  # fmt: skip
    _check_list_counts(path, body)


#: A field's list, ``nonuniform List<scalar> 1875 (``: type, count. (Searched from the literal
#: word: a pattern that starts with the keyword's ``\w+`` is tried at every digit of the data.)
_NONUNIFORM_LIST = re.compile(rb"nonuniform\s+List<(\w+)>\s*(\d+)\s*\(")
#: The keyword before a list (``internalField``, ``value``), at the end of the text before it.
_KEYWORD = re.compile(rb"(\w+)\s*$")
#: How far before ``nonuniform`` its keyword is looked for, bytes.
_KEYWORD_REACH = 200
#: The end of a list of vectors (or tensors): the last value's ``)`` and the list's.
_GROUPS_END = re.compile(rb"\)\s*\)")


def _check_list_counts(path: Path, body: bytes) -> None:
    """Each ``nonuniform List<...> N (...)`` of an ASCII field file must hold N values.

    foamlib does not check the count: a short list comes back as a ragged tuple (numpy then
    fails with "inhomogeneous shape") or takes its parser minutes. ``body`` is the file without
    comments; scalar lists hold numbers, others hold one ``( ... )`` group per value.
    """
    for m in _NONUNIFORM_LIST.finditer(body):
        start = m.end()
        if m.group(1) == b"scalar":
            end = body.find(b")", start)
            held = len(body[start:end].split())
        else:
            close = _GROUPS_END.search(body, start)
            end = close.end() if close else len(body)
            held = body.count(b"(", start, end)
        count = int(m.group(2))
        if held != count:
            key = _KEYWORD.search(body, max(m.start() - _KEYWORD_REACH, 0), m.start())
            entry = printable(key.group(1)) if key else "a list"
            raise FrameError(f"{path}: the list holds {held} values, its count says {count} "
                             f"({entry} of field {path.name} at time "
                             f"{path.parent.name})")  # fmt: skip


class OpenFOAMCase:
    """An OpenFOAM case as a sequence of ``GridFrame``.

    Besides the face every grid source has (``kind``, ``grid``, ``mesh_kind``, ``phases``,
    ``indices``, ``times``: see ``vfbubbles.io.readers``), it holds:

    Attributes:
        path: Case folder.
        solver: ``application`` of ``system/controlDict``.
        phase_names: The phases of the case, in its order.
        mesh: The case's cells as boxes (``BoxMesh``), in OpenFOAM's cell order.
        cell_order: For each grid cell (C order ``[ix, iy, iz]``) the case cell it is, (n,)
            int64; None when the mesh is resampled.
    """

    kind = "grid"

    def __init__(
        self,
        path: str | os.PathLike,
        gas: str | None = None,
        cell_size: float | None = None,
    ) -> None:
        """Open a case and read its mesh, phases and time directories.

        Args:
            path: The case folder.
            gas: The gas phase's name; default the lighter phase at the first time.
            cell_size: Resample onto a uniform grid of this cell size (m) even when the mesh is
                uniform; default: map a uniform mesh exactly, resample others.

        Raises:
            FrameError: not a case, or its mesh, phases or fields cannot be read.
        """
        self.path = Path(path)
        if not is_openfoam_case(self.path):
            raise FrameError(
                f"{self.path}: not an OpenFOAM case (no system/controlDict and constant/)"
            )
        control = _read(self.path / "system" / "controlDict", None)
        self.solver = (
            str(control.get("application", "unknown")) if isinstance(control, dict) else "unknown"
        )
        self._vof = self.solver in VOF_SOLVERS or (
            (self.path / "constant" / "transportProperties").is_file()
            and not (self.path / "constant" / "phaseProperties").is_file()
        )
        self.phase_names = self._phase_names()
        self._time_dirs = self._scan_times()
        if not self._time_dirs:
            raise FrameError(f"{self.path}: no time directories")
        self.indices = np.arange(len(self._time_dirs), dtype=np.int64)
        self.times = np.array([t for t, _ in self._time_dirs])
        self.mesh, self.grid, self.cell_order, self._resampler = self._read_mesh(cell_size)
        self.mesh_kind = "uniform" if self._resampler is None else "resampled"
        self._eos = {name: self._equation_of_state(name) for name in self.phase_names}
        self.phases = self._reference_phases(gas)

    # -- case structure -------------------------------------------------------------------------

    def _phase_names(self) -> tuple[str, ...]:
        const = self.path / "constant"
        f = const / ("transportProperties" if self._vof else "phaseProperties")
        names = _read(f, "phases")
        if isinstance(names, dict):  # multiphaseInterFoam: phases ( water {...} air {...} )
            names = list(names)
        names = tuple(str(n) for n in names)
        if len(names) < 2:
            raise FrameError(f"{f}: 'phases' lists [{printable_names(names)}], expected at least "
                             "two phases")  # fmt: skip
        return names

    def _scan_times(self) -> list[tuple[float, Path]]:
        out = []
        for d in self.path.iterdir():
            if not d.is_dir():
                continue
            try:
                t = float(d.name)
            except ValueError:
                continue
            out.append((t, d))
        return sorted(out)

    def _read_mesh(self, cell_size):
        mesh_dir = self.path / "constant" / "polyMesh"
        where = str(mesh_dir)
        points = _read(mesh_dir / "points")
        faces = _read(mesh_dir / "faces")
        owner = _read(mesh_dir / "owner")
        neighbour = _read(mesh_dir / "neighbour")
        mesh = box_mesh_from_polymesh(points, faces, owner, neighbour, where)
        self._check_centres(mesh)
        mapped = None if cell_size is not None else uniform_mapping(mesh)
        if mapped is not None:
            grid, perm = mapped
            resampler = None
        else:
            grid = resample_grid(mesh, cell_size)
            perm = None
            resampler = Resampler(mesh, grid)
        grid = UniformGrid(grid.origin, grid.cell_size, grid.shape,
                           self._boundaries(mesh, faces, np.asarray(points), mesh_dir))  # fmt: skip
        if resampler is not None:
            resampler.grid = grid
        return mesh, grid, perm, resampler

    def _check_centres(self, mesh: BoxMesh) -> None:
        """Where the case has ``C`` (cell centres) at its first time, they must be ours."""
        for _, d in self._time_dirs[:1]:
            c_file = d / "C"
            if c_file.is_file():
                c = np.asarray(_read(c_file, "internalField"), dtype=np.float64)
                # C is often written with 6 digits; a wrong cell order is off by a whole cell
                tol = 1e-3 * (mesh.cell_hi - mesh.cell_lo).min()
                if c.shape != (mesh.n_cells, 3) or np.abs(c - mesh.centres).max() > tol:
                    raise FrameError(f"{c_file}: cell centres disagree with constant/polyMesh")

    def _boundaries(self, mesh, faces, points, mesh_dir) -> dict[str, Boundary]:
        """A domain face is open where a boundary patch of type ``patch`` (inlet, outlet) lies on it."""
        patches = _read(mesh_dir / "boundary")
        lo = mesh.cell_lo.min(axis=0)
        hi = mesh.cell_hi.max(axis=0)
        tol = 1e-6 * (hi - lo).max()
        out = {}
        for name, p in patches:
            if p.get("type") != "patch":
                continue
            start, n = int(p["startFace"]), int(p["nFaces"])
            centres = np.array(
                [points[np.asarray(faces[i])].mean(axis=0) for i in range(start, start + n)]
            )
            if centres.size == 0:
                continue
            for a, ax in enumerate("xyz"):
                if np.all(np.abs(centres[:, a] - lo[a]) < tol):
                    out[f"{ax}-"] = Boundary.OPEN
                elif np.all(np.abs(centres[:, a] - hi[a]) < tol):
                    out[f"{ax}+"] = Boundary.OPEN
            log.debug("patch %s (type patch) -> open faces %s", name, sorted(out))
        return out

    def _equation_of_state(self, phase: str) -> dict:
        const = self.path / "constant"
        if self._vof:
            f = const / "transportProperties"
            entry = _read(f, phase)
            entry = entry.as_dict() if hasattr(entry, "as_dict") else entry
            if not isinstance(entry, dict) or "rho" not in entry:
                raise FrameError(f"{f}: phase {phase} has no 'rho'")
            return {"type": "rhoConst", "rho": float(_scalar(entry["rho"]))}
        f = const / f"thermophysicalProperties.{phase}"
        thermo = _read(f, None)
        try:
            eos = thermo["thermoType"]["equationOfState"]
            mix = thermo["mixture"]
            coeffs = mix.get("equationOfState", {})
            if eos == "rhoConst":
                return {"type": eos, "rho": float(coeffs["rho"])}
            if eos == "perfectFluid":
                return {"type": eos, "rho0": float(coeffs["rho0"]), "R": float(coeffs["R"])}
            if eos == "perfectGas":
                return {"type": eos, "M": float(mix["specie"]["molWeight"])}
        except (KeyError, TypeError) as e:
            raise FrameError(f"{f}: incomplete thermophysical properties (missing {e})") from None
        raise FrameError(
            f"{f}: equation of state '{printable(eos)}' is not supported (rhoConst, perfectFluid, "
            "perfectGas)"
        )

    def _density(self, phase: str, p, T) -> np.ndarray | float:
        e = self._eos[phase]
        if e["type"] == "rhoConst":
            return e["rho"]
        if e["type"] == "perfectFluid":
            return e["rho0"] + p / (e["R"] * T)
        return p * e["M"] / (R_UNIVERSAL * T)

    def _reference_phases(self, gas: str | None) -> Phases:
        t0 = self._time_dirs[0][1]
        rho = []
        for name in self.phase_names:
            p, T = self._p_T(t0, name, required=self._eos[name]["type"] != "rhoConst", n=1)
            rho.append(float(np.mean(self._density(name, p, T))))
        rho = np.array(rho)
        if gas is None:
            g = int(np.argmin(rho))
        elif gas in self.phase_names:
            g = self.phase_names.index(gas)
        else:
            raise FrameError(
                f"{self.path}: gas={gas!r} is not a phase of this case {list(self.phase_names)}"
            )
        return Phases(self.phase_names, rho, g)

    # -- fields ---------------------------------------------------------------------------------

    def _field(self, d: Path, name: str, n_comp: int, required: bool = True):
        f = d / name
        if not f.is_file():
            if required:
                raise FrameError(f"{f}: field {name} is missing at time {d.name}")
            return None
        try:
            v = np.asarray(_read(f, "internalField"), dtype=np.float64)
        except (ValueError, TypeError) as e:  # a ragged or non-numeric list foamlib let through
            if isinstance(e, FrameError):
                raise
            raise FrameError(f"{f}: field {name} at time {d.name} is not a list of numbers "
                             f"({printable(e)})") from None  # fmt: skip
        n = self.mesh.n_cells
        want = (n,) if n_comp == 1 else (n, n_comp)
        if v.ndim == 0 or (v.shape == (n_comp,) and n_comp > 1):
            v = np.broadcast_to(v, want).copy()  # uniform field
        if v.shape != want:
            raise FrameError(
                f"{f}: field {name} has {v.shape} values, expected {want} (one per cell)"
            )
        bad = ~np.isfinite(v)
        if bad.any():
            raise FrameError(f"{f}: field {name} has {int(bad.sum())} non-finite values "
                             f"(first at cell {int(np.argwhere(bad)[0][0])})")  # fmt: skip
        return v

    def _p_T(self, d: Path, phase: str, required: bool, n: int | None = None):
        if not required:
            return None, None
        p = self._field(d, "p", 1)
        T = self._field(d, f"T.{phase}", 1, required=False)
        if T is None:
            T = self._field(d, "T", 1)
        return p, T

    def _alphas(self, d: Path) -> np.ndarray:
        """Volume fractions (n_cells, K); a missing last one is one minus the others."""
        k = len(self.phase_names)
        cols = [None] * k
        files = [f"alpha.{n}" for n in self.phase_names]
        for i, fname in enumerate(files):
            cols[i] = self._field(d, fname, 1, required=False)
        missing = [i for i in range(k) if cols[i] is None]
        if len(missing) > 1:
            names = ", ".join(files[i] for i in missing)
            raise FrameError(
                f"{d}: fields {names} are missing at time {d.name}; only one can be derived"
            )
        if missing:
            (m,) = missing
            cols[m] = 1.0 - sum(c for i, c in enumerate(cols) if i != m)
        a = np.stack(cols, axis=1)
        tol = 1e-6
        for i, fname in enumerate(files):
            out = (a[:, i] < -tol) | (a[:, i] > 1 + tol)
            if out.any():
                src = d / fname if i not in missing else d / "(derived) " + fname
                raise FrameError(f"{src}: {int(out.sum())} values outside [0, 1] at time {d.name} "
                                 f"(range {a[:, i].min():.6g} .. {a[:, i].max():.6g}, first at cell "
                                 f"{int(np.argmax(out))})")  # fmt: skip
        return np.clip(a, 0.0, 1.0)

    def time_dir(self, index: int) -> Path:
        """The time directory of frame ``index``."""
        return self._time_dirs[index][1]

    def cell_field(self, index: int, name: str, n_comp: int, required: bool = True):
        """A stored field of frame ``index`` as the frames are made from it.

        Args:
            index: Frame index.
            name: The field file (``alpha.air``, ``U.water``, ...).
            n_comp: 1 (scalar) or 3 (vector).
            required: Raise when the field is not written at that time (else return None).

        Returns:
            (n_cells,) or (n_cells, 3) float64 in OpenFOAM's cell order (uniform fields
            broadcast), or None.
        """
        return self._field(self.time_dir(index), name, n_comp, required)

    def phase_density(self, index: int, phase: str) -> np.ndarray | float:
        """The density of ``phase`` at frame ``index``, kg/m^3: per cell, or one constant."""
        d = self.time_dir(index)
        p, T = self._p_T(d, phase, required=self._eos[phase]["type"] != "rhoConst")
        return self._density(phase, p, T)

    def frame(self, index: int) -> GridFrame:
        """Read frame ``index`` (the index-th time directory)."""
        if not 0 <= index < len(self._time_dirs):
            raise FrameError(
                f"{self.path}: no frame {index}; frames are 0..{len(self._time_dirs) - 1}"
            )
        t, d = self._time_dirs[index]
        alpha = self._alphas(d)
        g = self.phases.gas
        rho = np.empty_like(alpha)
        for i, name in enumerate(self.phase_names):
            p, T = self._p_T(d, name, required=self._eos[name]["type"] != "rhoConst")
            rho[:, i] = self._density(name, p, T)
        mass = alpha * rho
        liquids = [i for i in range(len(self.phase_names)) if i != g]
        if self._vof:
            u_liq = self._field(d, "U", 3)
            u_gas = None
        else:
            us = {
                i: self._field(d, f"U.{self.phase_names[i]}", 3)
                for i in range(len(self.phase_names))
            }
            a_l = alpha[:, liquids].sum(axis=1)
            u_liq = sum(alpha[:, [i]] * us[i] for i in liquids) / np.where(a_l > 0, a_l, 1)[:, None]
            if len(liquids) == 1:
                u_liq = us[liquids[0]]
            u_gas = us[g]
        where = f"{self.path} time {d.name} (frame {index})"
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
            )
        return frame.validated(self.grid, where)

    def __len__(self) -> int:
        return len(self._time_dirs)

    def describe(self) -> list[tuple[str, str]]:
        """What ``vfbubbles info`` prints: (label, value) pairs."""
        eos = ", ".join(f"{n} {e['type']}" for n, e in self._eos.items())
        rho = ", ".join(
            f"{n} {r:.4g} kg/m3"
            for n, r in zip(self.phases.names, self.phases.rest_density, strict=True)
        )
        t0 = self._time_dirs[0][1]
        fields = sorted(f.name for f in t0.iterdir() if f.is_file())
        last = sorted(f.name for f in self._time_dirs[-1][1].iterdir() if f.is_file())
        velocity = "U (mixture)" if self._vof else f"U.<liquid> and U.{self.phases.gas_name}"
        return [
            ("source", f"OpenFOAM case {self.path}"),
            ("solver", self.solver + (" (one mixture velocity)" if self._vof else "")),
            ("phases", f"{', '.join(self.phase_names)}; gas: {self.phases.gas_name}"),
            ("densities", f"{rho} (at the first frame; {eos})"),
            (
                "mesh",
                f"{self.mesh.n_cells} box cells, {self.mesh_kind} -> grid {self.grid.shape}, "
                f"cells {np.round(self.grid.cell_size, 6).tolist()} m",
            ),
            (
                "open faces",
                ", ".join(f for f, b in self.grid.boundary.items() if b == Boundary.OPEN) or "none",
            ),
            ("times", f"{len(self.times)}: {self.times[0]:g} .. {self.times[-1]:g} s"),
            ("fields", f"first time: {' '.join(fields)}; last time: {' '.join(last)}"),
            (
                "bubble model uses",
                f"alpha.{self.phases.gas_name}, mass fraction from the densities, " + (velocity),
            ),
        ]


def _scalar(v) -> float:
    """A dimensioned scalar of foamlib (``rho [1 -3 0 0 0] 1000``) or a plain number."""
    if hasattr(v, "value"):
        return float(v.value)
    if isinstance(v, list | tuple):
        return float(v[-1])
    return float(v)
