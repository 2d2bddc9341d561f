"""Particle (SPH) frame sequences from per-frame files: PLY, and VTK polydata through pyvista.

A sequence is one file per frame, given as a printf pattern (``out/frame_%04d.ply``) or a glob
(``out/*.vtp``); frames are ordered by the number in the name (printf) or by name (glob).
Field names are guessed, case-insensitively, or set with ``field_map``:

| name | guessed from | meaning |
| --- | --- | --- |
| positions | ``x, y, z`` properties (PLY) / the points (VTK) | m |
| ``velocity`` | ``vx vy vz``, ``u v w``, or a vector ``velocity`` / ``v`` / ``U`` | m/s |
| ``velocity_gas`` | ``vgx vgy vgz`` or a vector ``velocity_gas`` / ``U.air`` (optional) | m/s |
| ``alpha_g`` | ``alpha_g``, ``alpha.air``, ``alpha.gas``, ``gas_fraction`` | gas volume fraction |
| ``mass`` | ``mass``, ``m`` | kg |
| ``rest_density`` | ``rest_density``, ``rho0`` (else from ``alpha_g`` and the phase densities) | kg/m^3 |
| ``id`` | ``id``, ``ids``, ``particle_id`` (else the row, with a warning: ids must be stable) | |
| ``h`` | ``h``, ``smoothing_length`` (else the ``smoothing_length`` argument) | m |

Two phases (a liquid and a gas) with the densities given as ``densities`` (name -> kg/m^3).
The frame time is the ``time`` comment of a PLY file or field data ``TIME``/``time`` of a VTK
file, else ``index / fps``.
"""

from __future__ import annotations

import glob
import logging
import re
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FrameError, ParticleFrame
from vfbubbles.core.phases import Phases
from vfbubbles.io.readers.text import printable

log = logging.getLogger("vfbubbles")

PARTICLE_SUFFIXES = (".ply", ".vtp", ".vtk", ".vtu")
PARTICLE_MAP_KEYS = ("velocity", "velocity_gas", "alpha_g", "mass", "rest_density", "id", "h")
_GUESS = {
    "velocity": (("vx", "vy", "vz"), ("u", "v", "w"), "velocity", "v", "U", "vel"),
    "velocity_gas": (("vgx", "vgy", "vgz"), "velocity_gas", "U.air", "U.gas"),
    "alpha_g": ("alpha_g", "alpha.air", "alpha.gas", "gas_fraction"),
    "mass": ("mass", "m"),
    "rest_density": ("rest_density", "rho0"),
    "id": ("id", "ids", "particle_id"),
    "h": ("h", "smoothing_length"),
}


def is_particle_pattern(text: str) -> bool:
    """A printf pattern or glob naming per-frame particle files."""
    return Path(text).suffix.lower() in PARTICLE_SUFFIXES and (
        bool(re.search(r"%0?\d*d", text)) or any(c in text for c in "*?[")
    )


def _files(pattern: str) -> list[Path]:
    m = re.search(r"%0?(\d*)d", pattern)
    if m:
        rx = re.compile(
            "^" + re.escape(pattern[: m.start()]) + r"(\d+)" + re.escape(pattern[m.end():]) + "$"
        )  # fmt: skip
        found = glob.glob(pattern[: m.start()] + "*" + pattern[m.end() :])
        hits = sorted((int(rx.match(f).group(1)), f) for f in found if rx.match(f))
        return [Path(f) for _, f in hits]
    return [Path(f) for f in sorted(glob.glob(pattern))]


def _read_table(path: Path) -> tuple[dict[str, np.ndarray], np.ndarray, float | None]:
    """Columns, positions (n, 3) and the time (None if the file has none)."""
    if path.suffix.lower() == ".ply":
        from plyfile import PlyData

        try:
            ply = PlyData.read(str(path))
            v = ply["vertex"].data
        except Exception as e:  # plyfile raises several kinds on a corrupt file
            raise FrameError(
                f"{path}: not a readable PLY file ({type(e).__name__}: {printable(e)})"
            ) from None
        cols = {name: np.asarray(v[name], dtype=np.float64) for name in v.dtype.names}
        for want in "xyz":
            if want not in cols:
                raise FrameError(f"{path}: PLY vertices have no '{want}' property")
        x = np.stack([cols.pop(a) for a in "xyz"], axis=1)
        time = None
        for c in ply.comments:
            if c.startswith("time "):
                time = _comment_time(path, c)
        return cols, x, time
    import pyvista as pv

    try:
        mesh = pv.read(str(path))
    except Exception as e:
        raise FrameError(
            f"{path}: not a readable VTK file ({type(e).__name__}: {printable(e)})"
        ) from None
    if mesh.n_points == 0 and path.stat().st_size > 0:
        raise FrameError(f"{path}: the VTK reader found no points (truncated or corrupt file?)")
    cols = {}
    for name in mesh.point_data:
        a = np.asarray(mesh.point_data[name], dtype=np.float64)
        cols[name] = a
    time = None
    for key in ("TIME", "time", "TimeValue"):
        if key in mesh.field_data:
            time = float(np.asarray(mesh.field_data[key]).ravel()[0])
    return cols, np.asarray(mesh.points, dtype=np.float64), time


def _comment_time(path: Path, comment: str) -> float:
    """The time (s) a PLY comment ``time 0.04`` gives."""
    try:
        return float(comment.split()[1])
    except (ValueError, IndexError):
        raise FrameError(
            f"{path}: PLY comment '{printable(comment)}' does not give a time; expected 'time SECONDS'"
        ) from None


class ParticleFiles:
    """A particle frame sequence from per-frame files (see the module docstring).

    Attributes:
        kind: ``"particles"``.
        phases: Liquid and gas.
        indices: Frame indices (0, 1, ...), (n,) int64.
        times: Frame times, (n,) float64, s.
        grid: None (particle data has no grid).
    """

    kind = "particles"
    grid = None

    def __init__(
        self,
        pattern: str,
        densities: dict[str, float] | None = None,
        gas: str | None = None,
        field_map: dict[str, str] | None = None,
        smoothing_length: float | None = None,
        fps: float = 25.0,
    ) -> None:
        self.pattern = pattern
        self.path = Path(pattern)
        self.files = _files(pattern)
        if not self.files:
            raise FrameError(f"{pattern}: no particle files match")
        unknown = sorted(set(field_map or {}) - set(PARTICLE_MAP_KEYS))
        if unknown:
            raise FrameError(
                f"{pattern}: field_map: {unknown} are not particle fields; expected "
                f"{list(PARTICLE_MAP_KEYS)}"
            )
        self.field_map = dict(field_map or {})
        if not densities or len(densities) != 2:
            raise FrameError(
                f"{pattern}: particle data needs the two phase densities, e.g. "
                "densities={'water': 1000, 'air': 1.2}"
            )
        names = tuple(densities)
        rho = np.array([float(densities[n]) for n in names])
        g = int(np.argmin(rho)) if gas is None else (names.index(gas) if gas in names else -1)
        if g < 0:
            raise FrameError(f"{pattern}: gas={gas!r} is not one of the phases {list(names)}")
        self.phases = Phases(names, rho, g)
        self.smoothing_length = smoothing_length
        self.fps = fps
        self.indices = np.arange(len(self.files), dtype=np.int64)
        self._times: np.ndarray | None = None

    @property
    def times(self) -> np.ndarray:
        if self._times is None:
            self._times = np.array([self.frame(int(i)).time for i in self.indices])
        return self._times

    def __len__(self) -> int:
        return len(self.files)

    def _column(self, cols: dict, key: str, path: Path, n: int, vector: bool, required: bool):
        lower = {k.lower(): k for k in cols}
        if key in self.field_map:
            name = self.field_map[key]
            names = name.split("+") if "+" in name else [name]
            if any(nm not in cols for nm in names):
                raise FrameError(
                    f"{path}: field_map {key}={name}: no such field; fields: {sorted(cols)}"
                )
            a = np.stack([cols[nm] for nm in names], axis=1) if len(names) > 1 else cols[name]
        else:
            a = None
            for cand in _GUESS[key]:
                if isinstance(cand, tuple):
                    if all(c.lower() in lower for c in cand):
                        a = np.stack([cols[lower[c.lower()]] for c in cand], axis=1)
                        break
                elif cand.lower() in lower:
                    a = cols[lower[cand.lower()]]
                    break
            if a is None:
                if required:
                    raise FrameError(
                        f"{path}: no field for {key} (tried {list(_GUESS[key])}); name it with "
                        f"field_map {key}=FIELD; fields: {sorted(cols)}"
                    )
                return None
        want = (n, 3) if vector else (n,)
        if a.shape != want:
            raise FrameError(f"{path}: field for {key} has shape {a.shape}, expected {want}")
        return a

    def frame(self, index: int) -> ParticleFrame:
        """Read frame ``index``."""
        if not 0 <= index < len(self.files):
            raise FrameError(
                f"{self.pattern}: no frame {index}; frames are 0..{len(self.files) - 1}"
            )
        path = self.files[index]
        cols, x, time = _read_table(path)
        n = x.shape[0]
        v = self._column(cols, "velocity", path, n, True, True)
        vg = self._column(cols, "velocity_gas", path, n, True, False)
        a = self._column(cols, "alpha_g", path, n, False, True)
        mass = self._column(cols, "mass", path, n, False, True)
        out = ~((a >= -1e-9) & (a <= 1 + 1e-9))
        if out.any():
            raise FrameError(
                f"{path} (frame {index}): gas fraction field has {int(out.sum())} values outside "
                f"[0, 1] (range {np.nanmin(a):.6g} .. {np.nanmax(a):.6g}, first at particle {int(np.argmax(out))})"
            )
        a = np.clip(a, 0.0, 1.0)
        g = self.phases.gas
        alpha = np.empty((n, 2))
        alpha[:, g] = a
        alpha[:, 1 - g] = 1.0 - a
        rho0 = self._column(cols, "rest_density", path, n, False, False)
        if rho0 is None:
            rho0 = alpha @ self.phases.rest_density
        ids = self._column(cols, "id", path, n, False, False)
        if ids is None:
            log.warning(
                "%s: no id field; using the row as id (medium bubbles need stable ids)", path
            )
            ids = np.arange(n)
        h = self._column(cols, "h", path, n, False, False)
        if h is not None:
            h = float(np.mean(h))
        elif self.smoothing_length is not None:
            h = self.smoothing_length
        else:
            raise FrameError(
                f"{path}: no smoothing length: add a field 'h' or give smoothing_length"
            )
        if np.any(ids != np.rint(ids)):
            raise FrameError(f"{path}: field for id holds non-integer values")
        frame = ParticleFrame(
            time=index / self.fps if time is None else time,
            particle_id=np.rint(ids).astype(np.int64),
            particle_x=x,
            particle_v=v,
            particle_alpha=alpha,
            particle_mass=mass,
            particle_rest_density=rho0,
            smoothing_length=h,
            particle_v_gas=vg,
        )
        return frame.validated(self.phases, f"{path} (frame {index})")

    def describe(self) -> list[tuple[str, str]]:
        """What ``vfbubbles info`` prints."""
        first = self.frame(0)
        cols, _, _ = _read_table(self.files[0])
        rho = ", ".join(
            f"{n} {r:.4g} kg/m3"
            for n, r in zip(self.phases.names, self.phases.rest_density, strict=True)
        )
        return [
            ("source", f"particle files {self.pattern}"),
            ("frames", f"{len(self.files)} files, {self.files[0].name} .. {self.files[-1].name}"),
            ("phases", f"{', '.join(self.phases.names)}; gas: {self.phases.gas_name}"),
            ("densities", rho),
            (
                "particles",
                f"{first.n_particles} in the first frame, smoothing length {first.smoothing_length:g} m",
            ),
            ("fields", " ".join(sorted(cols))),
            (
                "bubble model",
                "Lagrangian (paper Sec. 4.1): small bubbles simulated, medium bubbles on particles",
            ),
        ]
