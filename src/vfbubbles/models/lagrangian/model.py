"""The Lagrangian bubble model (paper Sec. 4.1 and Algorithm 1) on particle (SPH) frame sequences.

Small bubbles (``alpha_g < theta1``, ``c_g < theta2``) are simulated as secondary particles. Each
secondary step, at time ``t`` with the particles interpolated in time (below):

1. each small bubble finds its nearest fluid particle ``i``; the bubble is deleted if that particle
   is not in the small region (``alpha_g >= theta1`` or ``c_g >= theta2``: it travelled too far
   into another region) or is no nearer than the kernel radius ``h`` (the bubble rose out of the
   liquid, above the free surface where no particle is: it pops, the paper's Sec. 4.3 "rapid
   drop of liquid fraction") [``deleted_region``]; ``n_i`` counts the bubbles whose nearest
   particle is ``i``;
2. Eq. 5, ``a_i = sum_b V_b W(x_i - x_b, h)``, the bubbles' estimate of the gas volume fraction at
   each small-region particle;
3. Eq. 6: each bubble's volume changes by ``(alphabar_i - a_i) V_i / n_i``, with ``alphabar_i``
   the particle's own gas fraction and ``V_i = m_i / rho0_i``; a bubble left with ``V_b <= 0`` is
   deleted [``deleted_volume``];
4. Eq. 5 is evaluated again; where ``alphabar_i - a_i > eps alphabar_i`` (Eq. 7) a bubble of volume
   ``(alphabar_i - a_i) V_i`` (Eq. 8) is spawned at ``x_i`` if that is at least ``min_volume``
   [``spawned``]. ``a_i`` is a volume fraction, so Eq. 8's ``(alphabar_i - a_i) V_i`` is the
   particle's missing gas volume. The Eq. 1 residual (``eq1_residual``) is measured here, with the
   spawned bubbles counted;
5. the bubbles move for ``dt`` with the velocity of their nearest particle, or its SPH
   interpolation at the bubble (``velocity``).

Medium bubbles (``alpha_g >= theta1``, ``c_g < theta2``) are not simulated: every stored frame has
one per medium particle, at the particle, moving with its velocity (``particle_v``), of volume
``alphabar_i V_i``, with id ``particle_id | MEDIUM_ID_BIT``. Particles with ``c_g >= theta2`` form
the large bubbles and the gas region, reconstructed as a surface later: every frame lists them
(``LagrangianFrameResult.large``).

Time: between stored frames A (``t_A``) and B (``t_B``) there are ``substeps`` steps of
``(t_B - t_A) / substeps``, step ``j`` at blend weight ``s = j / substeps``. Particles are matched
by id (their order may change between frames); a matched particle's position, velocities, gas
fractions and volume are ``(1 - s) A + s B``. A particle only in A (it left the simulation) stays,
with A's fractions and volume and moving on with A's velocity, while ``s < 1/2``; a particle only
in B (it entered) exists from ``s >= 1/2``, with B's state, on the straight line that reaches B's
position at ``s = 1`` with B's velocity. Bubbles are written where the last advection left them,
at ``t_B``, after the step-1 test against frame B itself (bubbles that the last advection carried
out of the small region are deleted, counted in ``deleted_region``), so no written small bubble
has its nearest particle outside the small region. At the first frame the bubbles are spawned by
steps 1-4 (no advection).

There is no domain: bubbles only leave by the rules above, and ``deleted_outflow`` is always 0.

Ids: small bubbles are numbered from 0 in spawn order and never reused; a medium bubble's id is its
particle's id with bit 31 set (``MEDIUM_ID_BIT``), so the two never collide while particle ids and
the small-bubble count stay below 2^31, and every id fits the PLY ``uint`` property.

Determinism: all sums run in a fixed order (the parallel kernels only write per bubble or per
fixed particle range), so the output depends on the inputs and the seed only, not on the number
of threads.

Implementation (no change to the model): the particles are bucketed once a frame at their
mid-frame positions, with the largest distance any particle of a z-row of cells moves from there
(``kernels``, ``segment.Segment``), so every substep's neighbour search is exact without rebuilding the
buckets; fast flows rebuild them more often. Each step scans every bubble once: its nearest
particle and the kernel weights of the particles within ``h``, which serve both evaluations of
Eq. 5 (bubbles do not move between them) and the ``"sph"`` velocity. The scan reads the buckets;
opt-in (``ScanWorkspace.use_lists``, off because its upkeep costs more than it saves on every
workload measured), it reads each bubble's candidate list instead (a Verlet list: the particles
within ``h (1 + LIST_SKIN)`` of it on reference positions, kept over steps and frames while the
particles keep their indices) where that still holds every particle within ``h`` (not with
``"sph"`` velocity, whose sums follow the pair order). A frame's first step reuses the scan and the Eq. 5 sums of the previous
frame's output test when that is bit-identical (same particle order in both frames; not with
``"sph"`` velocity). The scan's arrays and the candidate lists live in ``workspace``; the model
below is Algorithm 1 over them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np

from vfbubbles.core import sph
from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.frames import FrameError, ParticleFrame
from vfbubbles.core.phases import Phases
from vfbubbles.models.base import (
    STATS_COLUMNS,
    Correction,
    FrameResult,
    StepCounts,
    check_model_params,
    drive,
    median_age,
    parse_enum,
    stats_row,
)
from vfbubbles.models.bubbles import BubbleCore, Bubbles
from vfbubbles.models.lagrangian import kernels as k
from vfbubbles.models.lagrangian.medium import MEDIUM_ID_BIT, medium_and_large
from vfbubbles.models.lagrangian.segment import HYSTERESIS_BAND, FrameData, Segment, frame_data
from vfbubbles.models.lagrangian.workspace import ESTIMATE_PARTS, LIST_SKIN, ScanWorkspace
from vfbubbles.models.size_law import (
    DEFAULT_MEDIAN_DIAMETER,
    DEFAULT_SPREAD,
    SizeLaw,
    check_law,
)
from vfbubbles.models.time_steps import AUTO, particle_moves, steps_for

__all__ = [
    "ESTIMATE_PARTS",
    "HYSTERESIS_BAND",
    "LIST_MIN_BUBBLES",
    "LIST_SKIN",
    "MEDIUM_ID_BIT",
    "STATS_COLUMNS",
    "LagrangianBubbleModel",
    "LagrangianCorrection",
    "LagrangianFrameResult",
    "LagrangianParams",
    "LagrangianStep",
    "LagrangianVelocity",
    "SmallBubbles",
    "resolve_velocity",
    "run_lagrangian",
]


#: Scans of fewer bubbles than this read the buckets, not the candidate lists (read when a model
#: is made; ``ScanWorkspace.list_min_bubbles``).
LIST_MIN_BUBBLES = 256

#: Default ``min_volume`` as a fraction of the first frame's mean particle volume.
MIN_VOLUME_FRACTION = 1e-4

#: Persistent correction: a particle whose gas falls below this fraction of ``min_volume`` keeps
#: no bubble (they dissolve). Below 1 so that a particle whose gas hovers about ``min_volume``
#: (where it spawns) does not make its bubble blink; above 0 so that gas fractions down to
#: rounding noise do not keep bubbles scaled to nothing.
KEEP_FRACTION = 0.5

#: Smallest norm a jitter direction is divided by (a zero draw stays zero).
TINY_NORM = 1e-300


class LagrangianVelocity(StrEnum):
    """Which velocity advects the small bubbles (step 5)."""

    AUTO = "auto"  # the nearest particle's gas velocity where the data has one, else "nearest"
    NEAREST = "nearest"  # the nearest particle's (mixture) velocity, particle_v
    GAS = "gas"  # the nearest particle's gas velocity, particle_v_gas
    SPH = "sph"  # SPH interpolation of the velocity "auto" picks, at the bubble


#: The grid's and the particles' corrections are one choice (``models.base.Correction``).
LagrangianCorrection = Correction


@dataclass(frozen=True)
class LagrangianParams:
    """Parameters of the Lagrangian bubble model (SI units).

    Attributes:
        theta1: Gas volume fraction below which a particle's bubbles are small, above which medium
            (Sec. 3.1). 0.3 is the middle of the paper's range [0.1, 0.5].
        theta2: Gas mass fraction at and above which a particle belongs to a large bubble / the gas
            region. 0.1 (paper's range [0.05, 0.5]).
        eps: Control factor of Eq. 7 in [0, 1): a particle spawns a bubble when the bubbles'
            estimate falls short of its gas fraction by more than ``eps`` of it. 0.5 (paper).
        velocity: ``"auto"``, ``"nearest"``, ``"gas"`` or ``"sph"`` (see ``LagrangianVelocity``).
        substeps: Secondary steps per stored frame: a count (8, as the paper's Figs. 3 and 4),
            or ``"auto"``: per frame interval, enough that no bubble moves more than a particle
            spacing per step (``models.time_steps``).
        min_volume: Smallest bubble spawned, m^3. None means ``1e-4`` of the mean particle volume
            of the first frame (``resolved_min_volume``): a bubble about 1/20 of a particle
            across, below what a renderer shows at the particles' resolution. A smaller deficit is
            not lost: Eq. 7 is tested again every step.
        seed: Seed of the model's one random generator. Only ``spawn_jitter`` draws from it; the
            paper's algorithm (``spawn_jitter = 0``) makes no random choice.
        kernel: SPH kernel of Eq. 5, ``"cubic"`` (cubic spline) or ``"wendland2"`` (Wendland C2),
            with support radius ``ParticleFrame.smoothing_length``. Use the primary's kernel.
        spawn_jitter: Spawn bubbles up to this fraction of ``h`` from ``x_i``, uniformly in a ball
            (an extension: it keeps bubbles spawned at one particle from overlapping). 0, the
            paper's choice, spawns exactly at ``x_i``.
        correction: How each step makes the small bubbles follow the gas (``LagrangianCorrection``).
            ``"paper"`` (the default for now): Eqs. 5-8, each bubble changed by an equal share of
            its particle's Eq. 5 deficit and bubbles spawned where the estimate falls short by
            ``eps``; the bubbles carry about the small region's gas, not each particle's.
            ``"persistent"``: Eq. 1 on the paper's Lagrangian local volume: a small bubble belongs
            to its nearest particle, and after every correction the bubbles of each small-region
            particle ``i`` sum to exactly ``alphabar_i V_i``: they are scaled by
            ``alphabar_i V_i / sum_b V_b`` (grow or shrink, weighted by volume), dissolve where
            the particle has no gas, and one bubble of ``alphabar_i V_i`` is spawned at a particle
            with none (a deficit below ``min_volume`` is carried to the next step; a particle
            with less gas than half ``min_volume`` keeps no bubble: they dissolve). A bubble thus
            lives while its gas does and ends for a reason (popped, merged into a medium bubble,
            dissolved); Eq. 5 is then only the diagnostic ``eq5_l1`` and ``eps`` is not used. The
            written frame gets one more correction, so the written bubbles hold Eq. 1 too. A
            particle's category has hysteresis at ``theta1`` (``HYSTERESIS_BAND``, as the grid
            model's): a small particle turns medium only at ``alpha_g >= theta1 (1 + 0.1)``, a
            medium one small only below ``theta1 (1 - 0.1)``, in between it keeps its category
            of the previous correction (followed by particle id; a particle without history,
            at the first frame or entering, takes the plain threshold). The region split, the
            small region of the correction and of both residuals, and the written medium
            bubbles all read that category.
        size_law: ``"none"`` (a spawn is one bubble) or ``"lognormal"`` (persistent correction
            only): a particle's spawn is split into bubbles drawn from a log-normal law
            (``models.size_law``), the last one taking what is left, spread in a ball of
            ``spawn_jitter h`` (``SIZE_LAW_JITTER h`` where ``spawn_jitter`` is 0, so they do
            not stand at one point).
        bubble_diameter: The law's median diameter, m. 3 mm, as the grid model's.
        diameter_spread: The law's sigma of ``ln d``. 0.35, as the grid model's (a choice).
    """

    theta1: float = 0.3
    theta2: float = 0.1
    eps: float = 0.5
    velocity: LagrangianVelocity = LagrangianVelocity.AUTO
    substeps: int | str = 8
    min_volume: float | None = None
    seed: int = 0
    kernel: str = "cubic"
    spawn_jitter: float = 0.0
    correction: LagrangianCorrection = LagrangianCorrection.PAPER
    size_law: SizeLaw = SizeLaw.NONE
    bubble_diameter: float = DEFAULT_MEDIAN_DIAMETER
    diameter_spread: float = DEFAULT_SPREAD

    def __post_init__(self) -> None:
        velocity = parse_enum(LagrangianVelocity, self.velocity, "velocity")
        object.__setattr__(self, "velocity", velocity)
        correction = parse_enum(LagrangianCorrection, self.correction, "correction")
        object.__setattr__(self, "correction", correction)
        object.__setattr__(self, "size_law", parse_enum(SizeLaw, self.size_law, "size_law"))
        check_law(self.bubble_diameter, self.diameter_spread)
        if self.size_law is SizeLaw.LOGNORMAL and correction is LagrangianCorrection.PAPER:
            raise ValueError("size_law = 'lognormal' for particle data needs correction = "
                             "'persistent' (Eqs. 7-8 spawn one bubble of the estimate's deficit)")  # fmt: skip
        check_model_params(self.theta1, self.theta2, self.substeps, self.min_volume)
        if not 0.0 <= self.eps < 1.0:
            raise ValueError(f"eps = {self.eps}: expected a control factor in [0, 1)")
        sph.kernel_code(self.kernel)
        if not (0.0 <= self.spawn_jitter and math.isfinite(self.spawn_jitter)):
            raise ValueError(f"spawn_jitter = {self.spawn_jitter}: expected a fraction of h >= 0")

    def resolved_min_volume(self, frame: ParticleFrame) -> float:
        """``min_volume`` in m^3, with the default applied for ``frame`` (the first frame)."""
        if self.min_volume is not None:
            return float(self.min_volume)
        if frame.n_particles == 0:
            return 0.0
        return MIN_VOLUME_FRACTION * float(np.mean(frame.particle_volume()))

    def to_dict(self) -> dict:
        """Plain form for metadata."""
        d = asdict(self)
        d["velocity"] = str(self.velocity)
        d["correction"] = str(self.correction)
        d["size_law"] = str(self.size_law)
        return d


@dataclass
class SmallBubbles(BubbleCore):
    """The live small bubbles; the first ``n`` rows of each array are in use (the rows of
    ``BubbleCore`` and the birth times).

    Attributes:
        n: Number of live bubbles.
        bubble_id: Unique id, never reused within a run, (capacity,) int64.
        bubble_x: Position, (capacity, 3) float64, m.
        bubble_v: Velocity the bubble moved with over its last step, (capacity, 3) float64, m/s.
        bubble_volume: Volume, (capacity,) float64, m^3, > 0 for live bubbles.
        bubble_birth: Time the bubble was spawned, (capacity,) float64, s.
        next_id: Id the next spawned bubble gets.
    """

    bubble_birth: np.ndarray
    next_id: int = 0

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "bubble_id", "bubble_x", "bubble_v", "bubble_volume", "bubble_birth",
    )  # fmt: skip
    _LAYOUT: ClassVar[dict[str, tuple[tuple[int, ...], Any]]] = {
        name: Bubbles._LAYOUT[name] for name in _ARRAYS
    }

    def rows(self) -> k.BubbleRows:
        """The arrays as the kernels read them (all rows)."""
        return k.BubbleRows(self.bubble_id, self.bubble_x, self.bubble_v, self.bubble_volume,
                            self.bubble_birth)  # fmt: skip

    def view(self) -> dict[str, np.ndarray]:
        """Copies of the live rows: ``id, x, v, volume, kind, birth`` (kind 0, small)."""
        n = self.n
        return {
            "id": self.bubble_id[:n].copy(),
            "x": self.bubble_x[:n].copy(),
            "v": self.bubble_v[:n].copy(),
            "volume": self.bubble_volume[:n].copy(),
            "kind": np.full(n, BubbleKind.SMALL, np.int8),
            "birth": self.bubble_birth[:n].copy(),
        }

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The live rows of every array, for checkpoints."""
        return {name: getattr(self, name)[: self.n].copy() for name in self._ARRAYS}


@dataclass
class LagrangianFrameResult(FrameResult):
    """A ``FrameResult`` (bubbles of kind 0 small and 1 medium, stats) plus the large particles.

    Attributes:
        large: The particles with ``c_g >= theta2`` (large bubbles / gas region, for surface
            reconstruction): ``index`` (into the frame's particle arrays) (m,) int64, ``id`` (m,)
            int64, ``x`` (m, 3) m.
    """

    large: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class LagrangianStep:
    """What ``on_step`` sees after steps 1-4 of a secondary step, before the advection.

    Attributes:
        time: Time of the step, s.
        s: Blend weight between the two stored frames (0 at the earlier).
        frames: Indices of the two stored frames (equal at the first frame).
        bubbles: The live small bubbles: ``id, x, volume, birth`` copies.
        particles: The particles that exist at ``s``: ``id`` (n,) int64, ``x`` (n, 3) m,
            ``alpha_g``, ``c_g``, ``volume`` (m^3), ``kind`` (int8) and ``estimate`` (Eq. 5 with the
            spawned bubbles, 0 where no bubble reaches).
        eq1_residual: The Eq. 1 residual of the step.
    """

    time: float
    s: float
    frames: tuple[int, int]
    bubbles: dict[str, np.ndarray]
    particles: dict[str, np.ndarray]
    eq1_residual: float


class LagrangianBubbleModel:
    """The secondary simulation of Sec. 4.1 (Algorithm 1): a ``base.BubbleModel``.

    State: the small bubbles, the medium bubbles' ids and birth times (the ids of the last
    frame's medium bubbles are also the persistent correction's hysteresis state: which
    particles were medium), the random generator, the resolved ``min_volume`` and the frame the
    bubbles stand at. The scan's arrays and the candidate lists
    are in ``work`` (``workspace.ScanWorkspace``).

    Attributes:
        name: ``"lagrangian"``.
        params: Model parameters.
        small: The live small bubbles.
        rng: The one random generator (``spawn_jitter`` only).
        min_volume: Resolved smallest spawned volume, m^3; None until the first frame (or a
            checkpoint).
        reuse_scan: Let a frame's first step reuse the output test's scan where that is
            bit-identical.
        on_step: Called after steps 1-4 of every secondary step with ``(step, eq1_residual)``,
            or None.
        work: The scan workspace.

    Use :meth:`advance` frame by frame, or :func:`run_lagrangian` for a frame sequence.
    """

    name = "lagrangian"

    def __new__(cls, phases: Phases, params: LagrangianParams):
        # the persistent correction is its own class (``persistent``); either is built here
        if cls is LagrangianBubbleModel and params.correction == LagrangianCorrection.PERSISTENT:
            from vfbubbles.models.lagrangian.persistent import PersistentLagrangianModel

            cls = PersistentLagrangianModel
        return super().__new__(cls)

    def __init__(self, phases: Phases, params: LagrangianParams) -> None:
        self.phases = phases
        self.params = params
        self.small = SmallBubbles.empty()
        self.rng = np.random.default_rng(params.seed)
        self.min_volume: float | None = None
        self.reuse_scan = True
        self.on_step: Callable[[LagrangianStep, float], None] | None = None
        sph_velocity = params.velocity == LagrangianVelocity.SPH
        self.work = ScanWorkspace(sph.kernel_code(params.kernel), sph_velocity, LIST_MIN_BUBBLES)
        self._medium_id = np.zeros(0, np.int64)  # sorted ids of the last frame's medium bubbles
        self._medium_birth = np.zeros(0)
        self._use_gas: bool | None = None  # the gas velocity advects (resolved at a first frame)
        self._prev: FrameData | None = None  # the frame the bubbles stand at
        self._kind_out: np.ndarray | None = None  # persistent: the written frame's categories

    # -- the BubbleModel protocol --------------------------------------------------------------

    def advance(self, index: int, frame: ParticleFrame, copy: bool = True) -> LagrangianFrameResult:
        """Advance the bubbles to frame ``index`` (one iteration of :func:`run_lagrangian`).

        The first call (or the first after :meth:`start`) spawns the bubbles at ``frame`` by
        steps 1-4 without advection; each later call takes ``substeps`` steps from the previous
        frame, then the output test. The result's arrays are always copies (``copy`` is kept
        for the protocol).
        """
        if self._use_gas is None:
            self._use_gas = resolve_velocity(self.params, frame, f"frame {index}")
        cur = self.frame_data(index, frame, self._use_gas)
        self._resolve_min_volume(frame)
        counts = StepCounts()
        prev = self._prev
        if prev is None:
            seg = self.segment(cur, cur)
            self.step(seg, 0.0, 0.0, counts, advect=False, on_step=self.on_step)
            res_out, gas_out = self.settle(seg, 0.0, counts)
        else:
            if not frame.time > prev.frame.time:
                raise FrameError(
                    f"frame {index}: time {frame.time} s is not after frame {prev.index} "
                    f"({prev.frame.time} s); frames must be in increasing time"
                )
            n_sub = self.step_count(prev, cur)
            counts.substeps = n_sub
            seg = self.segment(prev, cur, n_sub)
            dt = (frame.time - prev.frame.time) / n_sub
            for j in range(n_sub):
                self.step(seg, j / n_sub, dt, counts, advect=True, on_step=self.on_step)
            res_out, gas_out = self.settle(seg, 1.0, counts)
        self._prev = cur
        return self._frame_result(cur, counts, res_out, gas_out)

    def begin_at(self, index: int, frame: ParticleFrame) -> None:
        """Resume: the (restored) bubbles stand at frame ``index``; the next :meth:`advance`
        takes the substeps from there."""
        self._use_gas = resolve_velocity(self.params, frame, f"frame {index}")
        self._prev = self.frame_data(index, frame, self._use_gas)
        self._resolve_min_volume(frame)

    def start(self) -> None:
        """The next :meth:`advance` is a first frame (spawn, no advection), its velocity choice
        resolved anew; the bubbles are kept."""
        self._use_gas = None
        self._prev = None

    def _resolve_min_volume(self, frame: ParticleFrame) -> None:
        if self.min_volume is None:
            self.min_volume = self.params.resolved_min_volume(frame)

    def _frame_result(
        self, cur: FrameData, counts: StepCounts, res_out: float, small_gas: float
    ) -> LagrangianFrameResult:
        """The bubbles (small, then medium) and the stats row of a written frame
        (``small_gas``: the small region's gas volume, m^3)."""
        kind, self._kind_out = self._kind_out, None
        medium, large = self.medium_and_large(cur, kind)
        small = self.small.view()
        bubbles = {name: np.concatenate([small[name], medium[name]]) for name in small}
        gas = float(k.frame_gas(cur.alpha_g, cur.volume, cur.kind))
        time = float(cur.frame.time)
        volume = float(small["volume"].sum() + medium["volume"].sum())
        stats = stats_row(cur.index, time, int(small["id"].size), int(medium["id"].size), volume,
                          gas, res_out, counts, float(small["volume"].sum()), small_gas,
                          median_age(time, bubbles["birth"], bubbles["kind"]))  # fmt: skip
        return LagrangianFrameResult(cur.index, cur.frame.time, bubbles, stats, large)

    # -- frames and segments -------------------------------------------------------------------

    def frame_data(self, index: int, frame: ParticleFrame, use_gas: bool) -> FrameData:
        """The per-particle quantities of a frame (``segment.frame_data``)."""
        return frame_data(self.phases, self.params, index, frame, use_gas)

    def step_count(self, a: FrameData, b: FrameData) -> int:
        """The secondary steps from frame ``a`` to the later frame ``b``: ``params.substeps``, or
        with ``"auto"`` enough that no bubble moves more than a particle spacing (the cube root
        of the median particle volume) per step (``models.time_steps``)."""
        if self.params.substeps != AUTO:
            return int(self.params.substeps)
        gas_a, gas_b = a.alpha_g > 0, b.alpha_g > 0
        if not (gas_a.any() or gas_b.any()):
            return 1  # no gas, no bubble to move (and no spacing to measure in an empty frame)
        spacing = float(np.median(np.concatenate([a.volume, b.volume]))) ** (1.0 / 3.0)
        moves = particle_moves(a.u, b.u, gas_a, gas_b, spacing, b.frame.time - a.frame.time)
        return steps_for(moves)

    def segment(self, a: FrameData, b: FrameData, steps: int | None = None) -> Segment:
        """The particles between two frames (``a is b`` at the first frame) for ``steps``
        secondary steps (None: ``params.substeps``, 1 where that is ``"auto"``); in the
        persistent correction A's particles start from the categories of the frame the bubbles
        stand at (the last frame's medium bubbles, by particle id), unless this is a first
        frame."""
        if steps is None:
            steps = 1 if self.params.substeps == AUTO else int(self.params.substeps)
        seg = Segment(a, b, self.params, self.work, steps)
        if seg.state is not None and self._prev is not None:
            na = a.ids.shape[0]
            seg.state[:na] = _member(a.ids, self._medium_id)
        carry = self.work.carry
        if not (
            seg.identity and carry is not None and carry[0] is seg.a and seg.n == self.work.n_u
        ):
            self.work.drop_held()  # the next step cannot take the held estimate
        self.work.reserve_particles(seg.n)
        return seg

    # -- one secondary step (Algorithm 1) ------------------------------------------------------

    def step(
        self, seg: Segment, s: float, dt: float, counts: StepCounts, advect: bool = True,
        on_step: Callable[[LagrangianStep, float], None] | None = None,
    ) -> float:  # fmt: skip
        """Steps 1-5 at weight ``s`` of ``seg`` (step 5 only with ``advect``), for ``dt`` s.

        Returns:
            The Eq. 1 residual right after step 4 (with the spawned bubbles).
        """
        w = self.work
        nb = self.small.n
        skin = w.begin(seg, s, nb)
        held = self._scan_or_reuse(seg, s, nb, skin)
        gone_region = self._region_test(seg, s, nb)  # step 1
        if held:  # step 2: Eq. 5
            w.held = False  # the estimate is this step's from here on
        else:
            w.estimate(0, nb, self.small.bubble_volume)
        gone_volume = self._volume_change(seg, s, nb)  # step 3: Eq. 6
        m, spawn_i, spawn_v = self._spawn_decisions(seg, s, nb)  # step 4: Eq. 5 again, Eqs. 7, 8
        counts.spawned += m
        counts.deleted_volume += int(gone_volume)
        # the paper's region rule deletes the bubble: popped, whichever region it reached (it
        # does not hold its particle's gas, so it does not merge)
        counts.deleted_region += int(gone_region)
        counts.deleted_popped += int(gone_region)
        time = (1.0 - s) * seg.t_a + s * seg.t_b
        if m:
            self._place_spawned(seg, s, nb, m, spawn_i, spawn_v, time, skin)
        n_all = nb + m
        view = None if on_step is None else self._step_view(seg, s, n_all, time)
        res, _ = self._residual(seg, s)
        w.reset(False)
        if advect:
            self._advect(seg, s, dt, n_all)  # step 5
        w.compact(self.small, n_all)
        counts.eq1_residual = max(counts.eq1_residual, res)
        counts.eq5_l1 = worst_of(counts.eq5_l1, res)  # the paper's residual is Eq. 5's distance
        if view is not None:
            view.eq1_residual = res
            on_step(view, res)
        return res

    def _scan_or_reuse(self, seg: Segment, s: float, nb: int, skin: float) -> bool:
        """Scan the live bubbles, or take the output test's scan of them where that is this one:
        the previous frame's output test scanned these bubbles at these particle positions
        (bit-identical blends at s = 1 and s = 0), with the same particle indices, and (held)
        summed their Eq. 5 from the same volumes in the same order. Returns whether the estimate
        is held."""
        w = self.work
        carry, w.carry = w.carry, None
        reused = carry is not None and carry[0] is seg.a and carry[1] is self.small
        reused = reused and carry[2] == nb and s == 0.0 and seg.identity
        held = reused and w.held
        if not held:
            w.drop_held()
        if not reused:
            w.scan(seg, s, 0, nb, skin, self.small)
        return held

    def _region_test(self, seg: Segment, s: float, nb: int) -> int:
        """Step 1: delete the bubbles whose nearest particle is outside the small region; ``n_i``."""
        p, w = self.params, self.work
        return int(k.region_check(nb, w.pairs(), seg.h(s), w.status, s, seg.union, p.theta1,
                                  p.theta2, w.cnt))  # fmt: skip

    def _volume_change(self, seg: Segment, s: float, nb: int) -> int:
        """Step 3, Eq. 6; then ``n_i`` back to zero."""
        w = self.work
        gone = k.volume_change(nb, w.near, w.status, self.small.bubble_volume, s, seg.union, w.a,
                               w.cnt)  # fmt: skip
        k.reset_counts(nb, w.near, w.cnt)
        return gone

    def _spawn_decisions(
        self, seg: Segment, s: float, nb: int
    ) -> tuple[int, np.ndarray, np.ndarray]:
        """Step 4: Eq. 5 again from the new volumes (same pairs: the marks kept), then Eqs. 7 and
        8. Returns ``(m, spawn_i, spawn_v)``: the number of spawns, and in the first ``m`` rows
        their particles (int64) and volumes (m^3)."""
        p, w = self.params, self.work
        w.reset(True)
        w.estimate(0, nb, self.small.bubble_volume)
        spawn_i = w.buf("spawn_i", max(seg.n_cand, 1), np.int64)
        spawn_v = w.buf("spawn_v", max(seg.n_cand, 1), np.float64)
        m = k.spawn_decisions(seg.cand, seg.n_cand, s, s < 0.5, s >= 0.5, seg.union, p.theta1,
                              p.theta2, p.eps, self.min_volume, w.a, spawn_i, spawn_v)  # fmt: skip
        return int(m), spawn_i, spawn_v

    def _place_spawned(self, seg: Segment, s: float, nb: int, m: int, spawn_i: np.ndarray,
                       spawn_v: np.ndarray, time: float, skin: float, estimate: bool = True,
                       jitter_h: float | None = None) -> None:  # fmt: skip
        """Step 4 (Eq. 8): the ``m`` spawned bubbles as rows ``nb..nb+m``, scanned and (with
        ``estimate``) added to the estimate; offset in a ball of ``jitter_h h`` (default
        ``spawn_jitter``)."""
        p, w, b = self.params, self.work, self.small
        b.reserve(nb + m)
        w.reserve_bubbles(nb + m, keep=nb)
        fraction = p.spawn_jitter if jitter_h is None else jitter_h
        jitter = fraction > 0.0
        offset = self._jitter(m, seg.h(s), fraction) if jitter else np.zeros((0, 3))
        k.place_spawned(nb, m, spawn_i, spawn_v, s, seg.xa, seg.xb, offset, jitter, b.next_id,
                        time, b.rows(), w.status)  # fmt: skip
        b.next_id += m
        if b.next_id >= MEDIUM_ID_BIT:
            raise OverflowError("more than 2^31 small bubbles: ids would meet medium ids")
        w.scan(seg, s, nb, nb + m, skin, b)
        if estimate:
            w.estimate(nb, nb + m, b.bubble_volume)

    def _jitter(self, m: int, h: float, fraction: float) -> np.ndarray:
        """Spawn offsets uniformly in a ball of radius ``fraction h``, (m, 3) m."""
        d = self.rng.standard_normal((m, 3))
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), TINY_NORM)
        return d * (fraction * h * np.cbrt(self.rng.random(m)))[:, None]

    def _advect(self, seg: Segment, s: float, dt: float, n_all: int) -> None:
        """Step 5: the live bubbles move for ``dt`` s with their particles' velocity."""
        w, b = self.work, self.small
        k.advect(n_all, w.status, s, float(dt), w.sph_velocity, w.pairs(), seg.union, b.bubble_x,
                 b.bubble_v)  # fmt: skip

    def _step_view(self, seg: Segment, s: float, n_all: int, time: float) -> LagrangianStep:
        """What ``on_step`` sees (its residual filled in after the step)."""
        b = self.small
        live = self.work.status[:n_all] == k.ALIVE
        return LagrangianStep(
            time=time,
            s=s,
            frames=(seg.a.index, seg.b.index),
            bubbles={
                "id": b.bubble_id[:n_all][live].copy(),
                "x": b.bubble_x[:n_all][live].copy(),
                "volume": b.bubble_volume[:n_all][live].copy(),
                "birth": b.bubble_birth[:n_all][live].copy(),
            },
            particles=seg.blend(s, self.work.a, seg.kind),
            eq1_residual=0.0,
        )

    def _residual(self, seg: Segment, s: float) -> tuple[float, float]:
        """The Eq. 1 residual at ``s`` and the small-region gas volume, m^3."""
        p, w = self.params, self.work
        res, gas = k.residual(seg.cand, seg.n_cand, w.mark, s, s < 0.5, s >= 0.5, seg.union,
                              p.theta1, p.theta2, w.a)  # fmt: skip
        return float(res), float(gas)

    def settle(self, seg: Segment, s: float, counts: StepCounts) -> tuple[float, float]:
        """Step 1's region test at ``s`` (the written frame) and the Eq. 1 residual there.

        Returns:
            ``(eq1_residual_output, small-region gas volume)``.
        """
        w = self.work
        nb = self.small.n
        skin = w.begin(seg, s, nb)
        w.scan(seg, s, 0, nb, skin, self.small)
        gone = self._region_test(seg, s, nb)
        k.reset_counts(nb, w.near, w.cnt)
        w.estimate(0, nb, self.small.bubble_volume)
        res, gas = self._residual(seg, s)
        # The next frame's first step (s = 0) may reuse this scan: same bubbles, same particle
        # positions and indices. Not with "sph" velocity, whose sums follow the pair order,
        # which depends on the buckets. It then also starts from this Eq. 5 (held), which it
        # would sum again from the same pairs and volumes in the same order.
        reuse = self.reuse_scan and seg.identity and (s == 1.0 or seg.a is seg.b)
        reuse = reuse and not w.sph_velocity
        if reuse:
            k.compact_pairs(nb, w.status, w.pairs())
        else:
            w.reset(False)
        w.compact(self.small, nb)
        w.carry = (seg.b, self.small, self.small.n) if reuse else None
        w.held = reuse
        counts.deleted_region += gone
        counts.deleted_popped += gone
        return res, gas

    # -- medium and large ----------------------------------------------------------------------

    def medium_and_large(
        self, f: FrameData, kind: np.ndarray | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The medium bubbles of a frame and its large particles (``medium.medium_and_large``);
        updates the medium bubbles' birth times (and so the hysteresis state)."""
        medium, large, self._medium_id, self._medium_birth = medium_and_large(
            f, f.kind if kind is None else kind, self._medium_id, self._medium_birth
        )
        return medium, large

    # -- checkpoints ---------------------------------------------------------------------------

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """``(arrays, meta)`` for a checkpoint: restoring them with :meth:`restore` and running on
        from the same frame gives the same bubbles as a run that never stopped."""
        arrays = self.small.state_arrays()
        arrays["medium_id"] = self._medium_id.copy()
        arrays["medium_birth"] = self._medium_birth.copy()
        meta = {
            "next_id": int(self.small.next_id),
            "rng": self.rng.bit_generator.state,
            "min_volume": self.min_volume,
        }
        return arrays, meta

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Inverse of :meth:`state`."""
        small = {n: arrays[n] for n in SmallBubbles._ARRAYS}
        self.small = SmallBubbles.from_state_arrays(small, meta["next_id"])
        self._medium_id = np.asarray(arrays["medium_id"], np.int64)
        self._medium_birth = np.asarray(arrays["medium_birth"], np.float64)
        self.rng.bit_generator.state = meta["rng"]
        self.min_volume = None if meta["min_volume"] is None else float(meta["min_volume"])
        self.work.drop_held()
        self.work.carry = None
        self.work.lists.forget()


def _member(ids: np.ndarray, sorted_ids: np.ndarray) -> np.ndarray:
    """Hysteresis state of particles ``ids``: 1 (medium) where the id is in ``sorted_ids``
    (sorted, unique), else 0 (small), (n,) int8."""
    if sorted_ids.size == 0:
        return np.zeros(ids.shape[0], np.int8)
    pos = np.minimum(np.searchsorted(sorted_ids, ids), sorted_ids.size - 1)
    return (sorted_ids[pos] == ids).astype(np.int8)


def worst_of(current: float, value: float) -> float:
    """The larger of a running worst (NaN before the first) and ``value``."""
    return value if math.isnan(current) else max(current, value)


def resolve_velocity(params: LagrangianParams, frame: ParticleFrame, where: str) -> bool:
    """Whether the gas velocity (``particle_v_gas``) advects the bubbles.

    ``gas`` needs it (raises otherwise); ``auto`` and ``sph`` use it when the frame has it;
    ``nearest`` never does.
    """
    has_gas = frame.particle_v_gas is not None
    v = params.velocity
    if v == LagrangianVelocity.GAS and not has_gas:
        raise FrameError(
            f"{where}: velocity 'gas' was asked for but the data has no gas velocity "
            "(field particle_v_gas); use velocity 'nearest', 'sph' or 'auto'"
        )
    return v == LagrangianVelocity.GAS or (v != LagrangianVelocity.NEAREST and has_gas)


def run_lagrangian(
    frames: Iterable[tuple[int, ParticleFrame]],
    phases: Phases,
    params: LagrangianParams,
    on_step: Callable[[LagrangianStep, float], None] | None = None,
    model: LagrangianBubbleModel | None = None,
    previous: tuple[int, ParticleFrame] | None = None,
) -> Iterator[LagrangianFrameResult]:
    """Run the model over a particle frame sequence, yielding the bubbles at every stored frame.

    See the module docstring for the steps, the time interpolation and the ids.

    Args:
        frames: ``(index, frame)`` pairs in increasing time; read lazily.
        phases: The phases (rest densities for ``c_g``, the gas index).
        params: Model parameters (those of ``model`` where one is given).
        on_step: Called after steps 1-4 of every secondary step with ``(step, eq1_residual)``.
        model: A model to continue (resume); a new one when None.
        previous: With ``model``: the frame the model's bubbles stand at (resume).

    Yields:
        A ``LagrangianFrameResult`` per frame (:meth:`LagrangianBubbleModel.advance`):
        ``bubbles`` (copies) hold the small (kind 0) then the medium (kind 1) bubbles, ``stats``
        one ``STATS_COLUMNS`` row, ``large`` the large particles.
    """
    yield from drive(model or LagrangianBubbleModel(phases, params), frames, on_step, previous)
