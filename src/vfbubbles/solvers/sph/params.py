"""Typed parameters of the built-in mixture-model SPH solver, and their validation from a dict.

Every field is in absolute SI units (stated in each class's ``Attributes``). ``params_from_dict``
builds an :class:`SphParams` from a plain dict (a TOML table) through
:func:`vfbubbles.core.params.from_table` (types, bounds and choices from the fields), then
:func:`validate` (what ties fields together); either raises a ``ParamError`` (a ``ValueError``)
naming the source, the dotted key, the value given and what was expected.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any

from vfbubbles.core.failures import check_particles
from vfbubbles.core.params import ParamError, from_table, param

Vec3 = tuple[float, float, float]

#: Wall names of the domain box: the side of the box each one closes.
WALLS = ("x-", "x+", "y-", "y+", "z-", "z+")
KERNEL_NAMES = ("cubic", "wendland2")
#: Pressure solvers of ``SphParams.pressure``.
PRESSURE_SOLVERS = ("wcsph", "dfsph")
#: Reconstructions of the slip flux, ``DriftParams.slip_scheme``.
SLIP_SCHEMES = ("upwind", "muscl")
HINDERED_BY = ("particle", "kernel", "resolved")


@dataclass(frozen=True)
class PhaseParams:
    """The phases.

    Attributes:
        names: Phase names, unique, e.g. ``("soap", "air")``; 2 or more.
        rest_density: Rest density of each phase, kg/m^3, > 0, one per name.
        gas: Name of the gas phase (one of ``names``).
    """

    names: tuple[str, ...] = ("water", "air")
    rest_density: tuple[float, ...] = (1000.0, 1.2)
    gas: str = "air"


@dataclass(frozen=True)
class DomainParams:
    """The domain box: fluid particles never leave it; the listed sides are solid walls.

    Attributes:
        lo: Lower corner, (3,) m.
        hi: Upper corner, (3,) m, each coordinate > ``lo``'s.
        walls: Sides closed by boundary particles, from ``"x-", "x+", "y-", "y+", "z-", "z+"``.
            An open side still clamps particles into the box.
    """

    lo: Vec3 = (0.0, 0.0, 0.0)
    hi: Vec3 = (1.0, 1.0, 1.0)
    walls: tuple[str, ...] = WALLS


@dataclass(frozen=True)
class FluidBlock:
    """A box filled with fluid particles on a cubic lattice of spacing ``2 particle_radius``.

    Attributes:
        lo: Lower corner, (3,) m.
        hi: Upper corner, (3,) m.
        alpha: Volume fraction of each phase (one per phase name, in [0, 1], summing to 1).
    """

    lo: Vec3 = (0.0, 0.0, 0.0)
    hi: Vec3 = (1.0, 1.0, 1.0)
    alpha: tuple[float, ...] = (1.0, 0.0)


@dataclass(frozen=True)
class SolidBox:
    """A solid box obstacle (sampled with boundary particles near its surface).

    Attributes:
        lo: Lower corner, (3,) m.
        hi: Upper corner, (3,) m.
    """

    lo: Vec3 = (0.0, 0.0, 0.0)
    hi: Vec3 = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Nozzle:
    """A gas nozzle: emits pure-gas particles at a given volume rate.

    Attributes:
        position: Centre of the nozzle opening, (3,) m.
        direction: Emission direction (normalised on use), (3,) 1.
        radius: Radius of the opening (particles are emitted on this disk), m, > 0.
        gas_rate: Gas volume flow, m^3/s, >= 0.
        speed: Speed of emitted particles along ``direction``, m/s, >= 0.
        start: Time the nozzle opens, s.
        stop: Time the nozzle closes, s (default 1e9 s: never).
    """

    position: Vec3 = (0.0, 0.0, 0.0)
    direction: Vec3 = (0.0, 0.0, 1.0)
    radius: float = param(0.01, bounds="> 0")
    gas_rate: float = param(1e-5, bounds=">= 0")
    speed: float = param(0.1, bounds=">= 0")
    start: float = param(0.0, bounds=">= 0")
    stop: float = param(1e9, bounds=">= 0")


@dataclass(frozen=True)
class Reaction:
    """``a + b -> gas (+ product)`` where phases a and b share a particle.

    Per step the consumed volume fraction of each of a and b is
    ``r = min(rate alpha_a alpha_b dt, alpha_a, alpha_b)``; ``2 r gas_share`` becomes gas and
    ``2 r (1 - gas_share)`` becomes ``product`` (volume-preserving, so fractions keep summing to 1).

    Attributes:
        a: Name of the first reacting liquid.
        b: Name of the second reacting liquid.
        rate: Rate constant, 1/s, >= 0.
        product: Name of the product liquid, or ``""`` for none (then ``gas_share`` must be 1).
        gas_share: Share of the consumed volume that becomes gas, in [0, 1].
    """

    a: str = ""
    b: str = ""
    rate: float = param(1.0, bounds=">= 0")
    product: str = ""
    gas_share: float = param(1.0, bounds="[0, 1]")


@dataclass(frozen=True)
class DriftParams:
    """Drift (slip) of the phases relative to the mixture (Ren et al. 2014, Eq. 7 family).

    Attributes:
        tau: Slip relaxation coefficient of the body-force term ``tau (rho_k - rho_c) (g - a)``,
            m^3 s/kg, >= 0 (terminal drift speed of gas in water ~ ``tau * 1000 * 9.81`` m/s).
        tau_pressure: Coefficient of the pressure term ``-tau_p p grad alpha_k``, m^3 s/kg, >= 0.
        diffusion: Diffusion coefficient of the fractions, m^2/s, >= 0.
        max_speed: Cap on each phase's drift speed, m/s, > 0.
        accel_time: Time constant of the low-pass filter on the acceleration ``a = Du/Dt`` of
            the slip term, s, >= 0 (0: the velocity change over the last fraction step,
            unfiltered). The weakly compressible pressure makes ``Du/Dt`` ring at the acoustic
            period ``h / c`` with amplitudes near ``g``; unfiltered, ``g - a`` then points in
            random directions and the slip spreads the gas like a diffusion, sideways and down.
            A filter many acoustic periods long but short against the flow's own times
            (``soap``: 0.05 s, 70 acoustic periods) keeps the flow's accelerations.
        hindrance: Exponent ``n`` of the hindered slip ``w (1 - alpha_g)^n`` (Richardson and
            Zaki 1954; ``alpha_g`` the mean gas fraction of the two particles exchanging volume),
            1, >= 0 (0: unhindered). The slip model is for gas dispersed below the particle
            size; a particle rich in gas is a resolved bubble that rises by its own buoyancy, and
            unhindered slip would instead hand its gas to the liquid above it, spreading every
            bubble thin over its neighbours.
        slip_scheme: The fractions that the slip flux of a pair carries: ``"upwind"`` (each
            particle's own, first order: a numerical diffusion of about ``w h``, which at the
            soap scene's 0.2 m/s slip spreads the gas over most of the tank in a second) or
            ``"muscl"`` (each particle's fraction reconstructed linearly to the pair's midpoint
            from its SPH gradient, with the monotonized-central limiter against the pair's
            difference: second order where the fractions are smooth, never beyond the two
            particles' values). On ``soap`` (preview, 1.16 s) MUSCL leaves a quarter as many
            particles holding dispersed gas (``alpha_g`` 8e-4 to 0.1) as upwind, but the gas
            stays in the gas-rich particles, which rise by their own buoyancy far slower than
            the slip would carry it (2-3 cm/s), so half of it piles up on the floor (``soap``
            uses MUSCL with ``hindered_by = "kernel"`` and its nozzle off the floor).
        hindered_by: The gas fraction that hinders a pair's slip: ``"particle"`` (the two
            particles' own) or ``"kernel"`` (their kernel-smoothed ones,
            ``kernels.smoothed_gas_fraction``). A gas pocket narrower than the kernel (one or
            two spacings) cannot rise by its own buoyancy in SPH: in a 16 x 16 x 16 tank a
            2 x 2 x 2-particle pocket rises at 3 cm/s whatever the viscosity, a 4 x 4 x 4 one
            at 25 cm/s, as a real 2 cm bubble. With ``"kernel"`` such a pocket is hindered only
            as much as its smoothed fraction says (a gas particle among liquid: 0.32), so its
            gas slips up as dispersed gas, while a resolved pocket or foam layer keeps its gas.
            ``"resolved"``: the kernel-smoothed fractions as ``"kernel"``, and no slip at all
            where the larger of the pair's is 0.5 or more (a smoothstep from 0.36:
            ``kernels.resolved_share``): a pocket a kernel wide or more keeps all its gas and
            rises by its buoyancy alone, while gas particles alone among liquid slip as with
            ``"kernel"``. Opt-in, no scene uses it yet: in ``benchmarks/large_bubble_rise.py``
            (4 spacings across) the pocket with ``"kernel"`` dissolves into dispersed gas within
            0.1 s; with ``"resolved"`` it stays one region of pure gas (2026-12-22).
    """

    tau: float = param(2e-5, bounds=">= 0")
    tau_pressure: float = param(0.0, bounds=">= 0")
    diffusion: float = param(1e-4, bounds=">= 0")
    max_speed: float = param(1.0, bounds="> 0")
    accel_time: float = param(0.0, bounds=">= 0")
    hindrance: float = param(0.0, bounds=">= 0")
    slip_scheme: str = param("upwind", choices=SLIP_SCHEMES)
    hindered_by: str = param("particle", choices=HINDERED_BY)


@dataclass(frozen=True)
class EscapeParams:
    """Gas escaping at the free surface.

    A fluid particle escapes (is removed, its volume counted as escaped gas) when it is at the
    free surface (kernel-sum number density below ``surface_density`` of the rest value, its
    colour gradient pointing against gravity, and no fluid particle above it within the kernel
    support, in a cone of 45 degrees about the upward direction: the bottom of a gas pocket inside
    the liquid is not a surface) and its gas fraction is at least ``alpha``; its liquid is first
    swapped with gas of its neighbours so that no liquid is lost.

    Attributes:
        enabled: Whether gas escapes.
        alpha: Gas volume fraction from which a surface particle escapes, in (0, 1].
        surface_density: Relative number density below which a particle is at the surface, (0, 1].
    """

    enabled: bool = True
    alpha: float = param(0.9, bounds="(0, 1]")
    surface_density: float = param(0.8, bounds="(0, 1]")


@dataclass(frozen=True)
class SphParams:
    """Everything the mixture-model SPH solver needs (SI units).

    Attributes:
        phases: The phases.
        particle_radius: Particle radius r, m; lattice spacing is ``2 r`` and every fluid particle
            has the volume ``(2 r)^3`` m^3.
        support_factor: Kernel support radius ``h = support_factor * r`` (4 = two spacings), 1.
        kernel: ``"cubic"`` or ``"wendland2"``.
        domain: The domain box.
        fluid_blocks: Initial fluid, boxes with fractions.
        solids: Solid box obstacles.
        nozzles: Gas nozzles.
        reactions: Reactions.
        viscosity: Kinematic viscosity of the (artificial + physical) viscosity term, m^2/s.
        drift: Drift parameters.
        escape: Escape rule.
        gravity: Gravitational acceleration, (3,) m/s^2.
        sound_speed: Numerical sound speed of the densest phase, m/s (~10 x the largest speed).
        gas_stiffness: Volumetric stiffness of the gas relative to the liquids, in (0, 1] (1: gas
            as incompressible as the liquid; smaller: a compressible gas and larger time steps).
        gas_viscosity: Kinematic viscosity of the gas relative to ``viscosity``, in [0, 1]; a
            particle's is the fraction-weighted mixture ``nu_i = nu (1 - alpha_g,i (1 -
            gas_viscosity))`` and a pair's the harmonic mean (1: one viscosity for all).
        lattice_jitter: Standard deviation of a random displacement of every initial fluid
            particle, in spacings, in [0, 0.5] (0: the cubic lattice of the fluid blocks). A
            cubic lattice under pressure is a crystal whose particles cannot pass each other:
            in it a 2 x 2 x 2-particle gas pocket rises at 3 cm/s whatever the viscosity; in the
            same tank jittered by 0.3 and settled it rises at 10-13 cm/s. A jittered fluid is
            not at rest: give it a ``settle_time``.
        settle_time: Solver time the initial fluid settles for before t = 0
            (``SphSolver.settle``: no sources, escape or drift, velocities damped with a 0.02 s
            time constant, then the clock starts at rest), s, >= 0.
        cfl: Courant factor of the adaptive step, (0, 1].
        pressure: Pressure solver: ``"wcsph"`` (weakly compressible, Tait equation of state; the
            step is limited by the sound speed, ``dt <= cfl 2r / (c + v_max)``) or ``"dfsph"``
            (divergence-free SPH, Bender and Koschier 2015, as SPlisHSPlasH's ``TimeStepDFSPH``:
            Jacobi solves to ``density_error`` and ``divergence_error``;
            ``dt <= cfl 2r / v_max``, ``sound_speed`` and ``gas_stiffness`` unused).
        density_error: DFSPH only: mean relative density error the constant-density solve
            stops at, 1 (SPlisHSPlasH's ``maxError`` / 100; its default 0.01 %).
        divergence_error: DFSPH only: mean relative density change per step the divergence
            solve stops at, 1 (SPlisHSPlasH's ``maxErrorV`` / 100; its default 0.1 %).
        max_dt: Largest time step, s.
        min_dt: Smallest time step (a floor against stalls), s.
        seed: Seed of the solver's one random generator (nozzle emission positions).
    """

    phases: PhaseParams = PhaseParams()
    particle_radius: float = param(0.0125, bounds="> 0")
    support_factor: float = param(4.0, bounds="[2.5, 8]")
    kernel: str = param("cubic", choices=KERNEL_NAMES)
    domain: DomainParams = DomainParams()
    fluid_blocks: tuple[FluidBlock, ...] = ()
    solids: tuple[SolidBox, ...] = ()
    nozzles: tuple[Nozzle, ...] = ()
    reactions: tuple[Reaction, ...] = ()
    viscosity: float = param(0.01, bounds=">= 0")
    drift: DriftParams = DriftParams()
    escape: EscapeParams = EscapeParams()
    gravity: Vec3 = (0.0, 0.0, -9.81)
    sound_speed: float = param(40.0, bounds="> 0")
    gas_stiffness: float = param(1.0, bounds="(0, 1]")
    gas_viscosity: float = param(1.0, bounds="[0, 1]")
    lattice_jitter: float = param(0.0, bounds="[0, 0.5]")
    settle_time: float = param(0.0, bounds=">= 0")
    cfl: float = param(0.4, bounds="(0, 1]")
    pressure: str = param("wcsph", choices=PRESSURE_SOLVERS)
    density_error: float = param(1e-4, bounds="(0, 1]")
    divergence_error: float = param(1e-3, bounds="(0, 1]")
    max_dt: float = param(0.005, bounds="> 0")
    min_dt: float = param(1e-7, bounds="> 0")
    seed: int = 0

    # ------------------------------------------------------------------------------------------
    @property
    def spacing(self) -> float:
        """Lattice spacing ``2 r``, m."""
        return 2.0 * self.particle_radius

    @property
    def support(self) -> float:
        """Kernel support radius h, m."""
        return self.support_factor * self.particle_radius

    @property
    def particle_volume(self) -> float:
        """Volume of every fluid particle, m^3."""
        return self.spacing**3

    @property
    def gas_index(self) -> int:
        """Index of the gas phase."""
        return self.phases.names.index(self.phases.gas)

    def phase_index(self, name: str) -> int:
        """Index of phase ``name``."""
        return self.phases.names.index(name)

    def to_dict(self) -> dict:
        """Plain (JSON-able) form; ``params_from_dict(p.to_dict(), ...) == p``."""
        return _to_plain(self)

    def digest(self) -> str:
        """SHA-256 of the canonical JSON form (identifies a run for resuming)."""
        text = json.dumps(self.to_dict(), sort_keys=True, allow_nan=True)
        return hashlib.sha256(text.encode()).hexdigest()


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj


def params_from_dict(d: dict, where: str) -> SphParams:
    """An :class:`SphParams` from a plain dict (the ``[solver]`` table of a scene).

    Args:
        d: Keys as the fields of :class:`SphParams` (nested tables for nested parameters, lists
            of tables for ``fluid_blocks``, ``solids``, ``nozzles``, ``reactions``).
        where: Names the source in error messages (e.g. ``"soap.toml [solver]"``).

    Raises:
        ParamError: (a ``ValueError``) naming ``where``, the dotted key, the value given and
            what was expected.
    """
    p = from_table(SphParams, d, where)
    validate(p, where)
    return p


def _fail(where: str, key: str, given: Any, expected: str) -> ParamError:
    return ParamError(key, given, expected, where)


def validate(p: SphParams, where: str = "SphParams") -> None:
    """Cross-field checks (phases, boxes, fractions, reaction phases); raise ``ValueError``."""
    ph = p.phases
    k = len(ph.names)
    if k < 2 or len(set(ph.names)) != k:
        raise _fail(where, "phases.names", list(ph.names), "two or more unique names")
    if len(ph.rest_density) != k or any(not (r > 0 and math.isfinite(r)) for r in ph.rest_density):
        raise _fail(where, "phases.rest_density", list(ph.rest_density),
                    f"{k} finite densities > 0 kg/m^3, one per phase")  # fmt: skip
    if ph.gas not in ph.names:
        raise _fail(where, "phases.gas", ph.gas, f"one of {list(ph.names)}")
    dom = p.domain
    if any(h <= lo for lo, h in zip(dom.lo, dom.hi, strict=True)):
        raise _fail(where, "domain.hi", list(dom.hi), f"each coordinate > domain.lo {list(dom.lo)}")
    for w in dom.walls:
        if w not in WALLS:
            raise _fail(where, "domain.walls", list(dom.walls), f"names from {list(WALLS)}")
    for i, b in enumerate(p.fluid_blocks):
        key = f"fluid_blocks[{i}]"
        if any(h <= lo for lo, h in zip(b.lo, b.hi, strict=True)):
            raise _fail(where, f"{key}.hi", list(b.hi), f"each coordinate > lo {list(b.lo)}")
        if (
            len(b.alpha) != k
            or any(not 0 <= a <= 1 for a in b.alpha)
            or abs(sum(b.alpha) - 1) > 1e-9
        ):
            raise _fail(where, f"{key}.alpha", list(b.alpha),
                        f"{k} fractions in [0, 1] summing to 1 (phases {list(ph.names)})")  # fmt: skip
    for i, s in enumerate(p.solids):
        if any(h <= lo for lo, h in zip(s.lo, s.hi, strict=True)):
            raise _fail(where, f"solids[{i}].hi", list(s.hi), f"each coordinate > lo {list(s.lo)}")
    for i, n in enumerate(p.nozzles):
        if math.sqrt(sum(c * c for c in n.direction)) == 0:
            raise _fail(where, f"nozzles[{i}].direction", list(n.direction), "a non-zero vector")
        if n.stop < n.start:
            raise _fail(where, f"nozzles[{i}].stop", n.stop, f">= start ({n.start} s)")
    for i, r in enumerate(p.reactions):
        key = f"reactions[{i}]"
        liquids = [x for x in ph.names if x != ph.gas]
        for name in ("a", "b"):
            val = getattr(r, name)
            if val not in liquids:
                raise _fail(where, f"{key}.{name}", val, f"a liquid phase, one of {liquids}")
        if r.a == r.b:
            raise _fail(where, f"{key}.b", r.b, f"a phase other than a ({r.a!r})")
        if r.product == "":
            if r.gas_share != 1.0:
                raise _fail(where, f"{key}.gas_share", r.gas_share, "1 when there is no product")
        elif r.product not in liquids or r.product in (r.a, r.b):
            raise _fail(where, f"{key}.product", r.product,
                        f"a liquid phase other than a and b, one of {liquids}, or \"\"")  # fmt: skip
    if p.min_dt > p.max_dt:
        raise _fail(where, "min_dt", p.min_dt, f"<= max_dt ({p.max_dt} s)")
    # a typo in particle_radius is refused before the lattice is allocated (SizeError, exit 6):
    # the domain box padded by the boundary layers bounds fluid and boundary particles together
    pad = 2.0 * math.ceil(p.support / p.spacing) * p.spacing
    lattice = math.prod((h - lo + pad) / p.spacing for lo, h in zip(dom.lo, dom.hi, strict=True))
    check_particles(lattice, f"{where}: particle_radius {p.particle_radius:g} m")
