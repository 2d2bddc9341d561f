"""Scene helpers: the validation dam break and the paths of the packaged scene files."""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

from vfbubbles.solvers.sph.params import (
    DomainParams,
    EscapeParams,
    FluidBlock,
    PhaseParams,
    SphParams,
)

#: Scenes of the built-in SPH solver shipped in ``vfbubbles/scenes``.
SCENES = ("soap", "reaction", "dambreak")


def scene_path(name: str) -> Path:
    """Path of a packaged scene file (``"soap"``, ``"reaction"``, ``"dambreak"``)."""
    if name not in SCENES:
        raise ValueError(f"scene {name!r}: expected one of {list(SCENES)}")
    return Path(str(resources.files("vfbubbles.workflow") / "scenes" / f"{name}.toml"))


def _round3(*v: float) -> tuple[float, float, float]:
    return tuple(round(x, 10) for x in v)  # type: ignore[return-value]


def dambreak_params(particle_radius: float = 0.0125) -> SphParams:
    """The dam break of SPlisHSPlasH's ``data/Scenes/DamBreakModel.json`` (pysplishsplash 2.19).

    Geometry from that file: the wall box is ``UnitBox.obj`` scaled by (4, 3, 1.5) and translated
    by (0, 1.5, 0), i.e. ``[-2, 2] x [0, 3] x [-0.75, 0.75]`` m, closed on all sides; the fluid
    block is ``[-0.5, 0.5]^3`` translated by (-1.45, 0.05, 0), i.e. ``[-1.95, -0.95] x
    [0.05, 1.05] x [-0.5, 0.5]`` m (a 1 m water cube); gravity (0, -9.81, 0) m/s^2, density
    1000 kg/m^3, "standard" viscosity 0.01, max time step 0.005 s, DFSPH (``simulationMethod`` 4)
    with tolerances 0.05 % (density) and 0.1 % (divergence). SPlisHSPlasH fills the block
    with particle centres at least one radius inside it (39^3 = 59,319 particles at radius
    0.0125 m, its spacing 2r); the block here is shrunk by one radius on each side to give the
    same count. The air phase is present only so that the cache has a gas phase; it holds no
    volume; no gas escapes. Sound speed ``10 sqrt(2 g H)`` (44.3 m/s) with the column height H.
    """
    r = float(particle_radius)
    height = 1.0
    return SphParams(
        phases=PhaseParams(names=("water", "air"), rest_density=(1000.0, 1.2), gas="air"),
        particle_radius=r,
        support_factor=4.0,
        kernel="cubic",
        domain=DomainParams(lo=(-2.0, 0.0, -0.75), hi=(2.0, 3.0, 0.75)),
        fluid_blocks=(
            FluidBlock(
                lo=_round3(-1.95 + r, 0.05 + r, -0.5 + r),
                hi=_round3(-0.95 - r, 1.05 - r, 0.5 - r),
                alpha=(1.0, 0.0),
            ),
        ),
        viscosity=0.01,
        gravity=(0.0, -9.81, 0.0),
        sound_speed=round(10.0 * math.sqrt(2 * 9.81 * height), 1),
        escape=EscapeParams(enabled=False),
        cfl=0.4,
        pressure="dfsph",
        max_dt=0.005,
        density_error=5e-4,  # the scene's "maxError": 0.05 (per cent)
        divergence_error=1e-3,  # "maxErrorV": 0.1
    )
