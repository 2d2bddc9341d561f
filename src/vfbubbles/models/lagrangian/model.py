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
(``lagrangian_kernels``), so every substep's neighbour search is exact without rebuilding the
buckets; fast flows rebuild them more often. Each step scans every bubble once: its nearest
particle and the kernel weights of the particles within ``h``, which serve both evaluations of
Eq. 5 (bubbles do not move between them) and the ``"sph"`` velocity. The scan reads each bubble's
candidate list (a Verlet list: the particles within ``h (1 + LIST_SKIN)`` of it on reference
positions, kept over steps and frames while the particles keep their indices) where that still
holds every particle within ``h``, else the buckets (not with ``"sph"`` velocity, whose sums
follow the pair order). A frame's first step reuses the scan and the Eq. 5 sums of the previous
frame's output test when that is bit-identical (same particle order in both frames; not with
``"sph"`` velocity).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from enum import StrEnum

import numba
import numpy as np

from vfbubbles.core import sph
from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.frames import FrameError, ParticleFrame
from vfbubbles.core.phases import Phases
from vfbubbles.models.base import (
    STATS_COLUMNS,
    FrameResult,
    StepCounts,
    check_model_params,
)
from vfbubbles.models.bubbles import GrowableRows
from vfbubbles.models.lagrangian import kernels as k

__all__ = [
    "MEDIUM_ID_BIT",
    "STATS_COLUMNS",
    "LagrangianBubbleModel",
    "LagrangianFrameResult",
    "LagrangianParams",
    "LagrangianStep",
    "LagrangianVelocity",
    "SmallBubbles",
    "resolve_velocity",
    "run_lagrangian",
]

#: Bit set in a medium bubble's id: ``id = particle_id | MEDIUM_ID_BIT``.
MEDIUM_ID_BIT = 1 << 31

#: Particles may move at most this fraction of h between bucket rebuilds (see ``_Segment``).
_SKIN_FRACTION = 0.25

#: Particle index ranges that Eq. 5 is summed over in parallel (``lagrangian_kernels.estimate``).
ESTIMATE_PARTS = 2

#: Skin of the bubbles' candidate lists (``lagrangian_kernels.scan_lists``) as a fraction of h:
#: a list serves until its bubble and the particles together moved this far.
LIST_SKIN = 0.15

#: Scans of fewer bubbles than this read the buckets, not the candidate lists.
LIST_MIN_BUBBLES = 256


class LagrangianVelocity(StrEnum):
    """Which velocity advects the small bubbles (step 5)."""

    AUTO = "auto"  # the nearest particle's gas velocity where the data has one, else "nearest"
    NEAREST = "nearest"  # the nearest particle's (mixture) velocity, particle_v
    GAS = "gas"  # the nearest particle's gas velocity, particle_v_gas
    SPH = "sph"  # SPH interpolation of the velocity "auto" picks, at the bubble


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
        substeps: Secondary steps per stored frame. 8, as the paper's Figs. 3 and 4.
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
    """

    theta1: float = 0.3
    theta2: float = 0.1
    eps: float = 0.5
    velocity: LagrangianVelocity = LagrangianVelocity.AUTO
    substeps: int = 8
    min_volume: float | None = None
    seed: int = 0
    kernel: str = "cubic"
    spawn_jitter: float = 0.0

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "velocity", LagrangianVelocity(self.velocity))
        except ValueError:
            raise ValueError(
                f"velocity = {self.velocity!r}: expected one of "
                f"{[v.value for v in LagrangianVelocity]}"
            ) from None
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
        return 1e-4 * float(np.mean(frame.particle_volume()))

    def to_dict(self) -> dict:
        """Plain form for metadata."""
        d = asdict(self)
        d["velocity"] = str(self.velocity)
        return d


@dataclass
class SmallBubbles(GrowableRows):
    """The live small bubbles; the first ``n`` rows of each array are in use.

    Attributes:
        n: Number of live bubbles.
        bubble_id: Unique id, never reused within a run, (capacity,) int64.
        bubble_x: Position, (capacity, 3) float64, m.
        bubble_v: Velocity the bubble moved with over its last step, (capacity, 3) float64, m/s.
        bubble_volume: Volume, (capacity,) float64, m^3, > 0 for live bubbles.
        bubble_birth: Time the bubble was spawned, (capacity,) float64, s.
        next_id: Id the next spawned bubble gets.
    """

    n: int
    bubble_id: np.ndarray
    bubble_x: np.ndarray
    bubble_v: np.ndarray
    bubble_volume: np.ndarray
    bubble_birth: np.ndarray
    next_id: int = 0

    _ARRAYS = ("bubble_id", "bubble_x", "bubble_v", "bubble_volume", "bubble_birth")

    @classmethod
    def empty(cls, capacity: int = 1024) -> SmallBubbles:
        """No bubbles, room for ``capacity``."""
        return cls(
            n=0,
            bubble_id=np.zeros(capacity, np.int64),
            bubble_x=np.zeros((capacity, 3)),
            bubble_v=np.zeros((capacity, 3)),
            bubble_volume=np.zeros(capacity),
            bubble_birth=np.zeros(capacity),
        )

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

    @classmethod
    def from_state_arrays(cls, arrays: dict[str, np.ndarray], next_id: int) -> SmallBubbles:
        """Inverse of :meth:`state_arrays`."""
        n = int(arrays["bubble_id"].shape[0])
        b = cls.empty(max(1024, n))
        b.n = n
        for name in cls._ARRAYS:
            getattr(b, name)[:n] = arrays[name]
        b.next_id = int(next_id)
        return b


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


@dataclass
class _FrameData:
    """One frame's per-particle quantities as the kernels read them."""

    index: int
    frame: ParticleFrame
    ids: np.ndarray  # (n,) int64
    x: np.ndarray  # (n, 3) m
    v: np.ndarray  # (n, 3) m/s, mixture
    u: np.ndarray  # (n, 3) m/s, the advecting velocity
    alpha_g: np.ndarray
    c_g: np.ndarray
    volume: np.ndarray
    kind: np.ndarray  # int8 BubbleKind


def _c3(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 3)


class _Segment:
    """The union of two frames' particles (``lagrangian_kernels`` layout) and its buckets."""

    def __init__(self, a: _FrameData, b: _FrameData, model: LagrangianBubbleModel) -> None:
        self.a, self.b = a, b
        self.model = model
        self.t_a, self.t_b = a.frame.time, b.frame.time
        self.h_a, self.h_b = float(a.frame.smoothing_length), float(b.frame.smoothing_length)
        span = self.t_b - self.t_a
        if a is b or (a.ids.shape == b.ids.shape and np.array_equal(a.ids, b.ids)):
            n = a.ids.shape[0]
            self.ids = a.ids
            self.xa, self.xb, self.ua, self.ub = a.x, b.x, a.u, b.u
            self.alpha_a, self.alpha_b = a.alpha_g, b.alpha_g
            self.cga, self.cgb, self.vol_a, self.vol_b = a.c_g, b.c_g, a.volume, b.volume
            self.flag = model._zeros_flag(n)
            self.check_flags = False
            self.identity = True  # union index = index in A = index in B
        else:
            a_idx, b_idx = _match(a, b)
            n = a_idx.shape[0]
            na = a.ids.shape[0]
            self.ids = np.concatenate([a.ids, b.ids[b_idx[na:]]])  # the union: A, then only-B
            self.xa, self.xb, self.ua, self.ub = (np.empty((n, 3)) for _ in range(4))
            self.alpha_a, self.alpha_b, self.cga, self.cgb, self.vol_a, self.vol_b = (
                np.empty(n) for _ in range(6)
            )
            self.flag = np.empty(n, np.int8)
            k.build_union(a_idx, b_idx, span, a.x, a.v, a.u, a.alpha_g, a.c_g, a.volume, b.x, b.v,
                          b.u, b.alpha_g, b.c_g, b.volume, self.xa, self.xb, self.ua, self.ub,
                          self.alpha_a, self.alpha_b, self.cga, self.cgb, self.vol_a, self.vol_b,
                          self.flag)  # fmt: skip
            self.check_flags = bool(np.any(self.flag != k.BOTH))
            self.identity = False
        self.n = n
        p = model.params
        cand = np.empty(n, np.int64)
        self.n_cand = int(k.candidates(self.alpha_a, self.alpha_b, self.cga, self.cgb, p.theta1,
                                       p.theta2, cand))  # fmt: skip
        self.cand = cand
        self.h_max = max(self.h_a, self.h_b)
        lo, hi = np.empty(3), np.empty(3)
        self.dmax = float(k.reference_extent(self.xa, self.xb, 0.5, lo, hi))
        # Buckets are rebuilt every 1/n_blocks of the interval so that no particle moves more
        # than _SKIN_FRACTION h from where it was bucketed (one build a frame for slow flows).
        need = self.dmax / (2.0 * _SKIN_FRACTION * self.h_max) if self.h_max > 0 else 1.0
        self.n_blocks = int(min(p.substeps, max(1, math.ceil(need))))
        self._block = -1
        self._first_bounds = (lo, hi)
        self._keeps_order: bool | None = None

    def keeps_order(self) -> bool:
        """Whether B's particles are the union's in the union's order (no particle left): the
        next segment's indices are then this one's."""
        if self._keeps_order is None:
            b = self.b.ids
            self._keeps_order = self.identity or (
                b.shape[0] == self.n and bool(np.array_equal(self.ids, b))
            )
        return self._keeps_order

    def h(self, s: float) -> float:
        """Kernel support radius at ``s``, m (linear in time)."""
        return (1.0 - s) * self.h_a + s * self.h_b

    def buckets(self, s: float) -> float:
        """Make the buckets valid at ``s``; returns the skin, m."""
        blk = min(int(s * self.n_blocks), self.n_blocks - 1)
        width = 1.0 / self.n_blocks
        skin = 0.5 * width * self.dmax * (1.0 + 1e-9) + 1e-12 * self.h_max
        if blk == self._block:
            return skin
        s0 = (blk + 0.5) * width
        if self.n_blocks == 1:
            lo, hi = self._first_bounds
        else:
            lo, hi = np.empty(3), np.empty(3)
            k.reference_extent(self.xa, self.xb, s0, lo, hi)
        m = self.model
        reach = self.h_max + skin
        origin, cs, dims = sph.layout_from_bounds(lo, hi, self.n, reach * m.cell_factor)
        self.origin, self.cs, self.dims = origin, cs, dims
        n_cells = int(np.prod(dims))
        self.cell_start = m._buf("cell_start", n_cells + 1, np.int64)
        self.order = m._buf("order", self.n, np.int64)
        self.sxa = m._buf("sxa", (self.n, 3), np.float64)
        self.sxb = m._buf("sxb", (self.n, 3), np.float64)
        self.sflag = m._buf("sflag", self.n, np.int8)
        cell = m._buf("cell", self.n, np.int64)
        self.row_skin = m._buf("row_skin", int(dims[0] * dims[1]), np.float64)
        k.bucket_moving(self.xa, self.xb, self.flag, s0, blk * width, (blk + 1) * width, origin,
                        cs, dims, cell, self.cell_start, self.order, self.sxa, self.sxb,
                        self.sflag, self.check_flags, self.row_skin)  # fmt: skip
        self._block = blk
        return skin

    def present(self, s: float) -> np.ndarray:
        """Which union particles exist at ``s``, (n,) bool."""
        f = self.flag
        return (f == k.BOTH) | ((f == k.ONLY_A) & (s < 0.5)) | ((f == k.ONLY_B) & (s >= 0.5))

    def blend(self, s: float) -> dict[str, np.ndarray]:
        """The present particles at ``s`` (for ``on_step``; plain NumPy, not fast)."""
        keep = self.present(s)
        r = 1.0 - s
        ag = r * self.alpha_a + s * self.alpha_b
        cg = r * self.cga + s * self.cgb
        kind = np.where(ag < self.model.params.theta1, 0, 1).astype(np.int8)
        kind[cg >= self.model.params.theta2] = 2
        return {
            "id": self.ids[keep],
            "x": (r * self.xa + s * self.xb)[keep],
            "alpha_g": ag[keep],
            "c_g": cg[keep],
            "volume": (r * self.vol_a + s * self.vol_b)[keep],
            "kind": kind[keep],
            "estimate": self.model._a[: self.n][keep].copy(),
        }


def _match(a: _FrameData, b: _FrameData) -> tuple[np.ndarray, np.ndarray]:
    """Union of two frames' particles by id: index in A and in B of each (-1: absent).

    The union lists A's particles in A's order, then those only in B in B's order.
    """
    na, nb = a.ids.shape[0], b.ids.shape[0]
    b_of_a = np.empty(na, np.int64)
    a_of_b = np.empty(nb, np.int64)
    both = np.concatenate([a.ids[:1], a.ids[-1:], b.ids[:1], b.ids[-1:]])
    if both.size:
        lo = int(min(a.ids.min() if na else both[0], b.ids.min() if nb else both[0]))
        size = int(max(a.ids.max() if na else both[0], b.ids.max() if nb else both[0])) - lo + 1
    else:
        lo, size = 0, 1
    if size <= 4 * (na + nb) + 1024:
        code = k.match_ids(a.ids, b.ids, lo, max(size, 1), b_of_a, a_of_b)
    else:  # sparse ids: sort instead of a table
        code = 0
        sa = np.argsort(a.ids, kind="stable")
        if na > 1 and np.any(np.diff(a.ids[sa]) == 0):
            code = 1
        elif nb > 1 and np.any(np.diff(np.sort(b.ids)) == 0):
            code = 2
        else:
            pos = np.minimum(np.searchsorted(a.ids[sa], b.ids), max(na - 1, 0))
            found = (a.ids[sa][pos] == b.ids) if na else np.zeros(nb, bool)
            a_of_b[:] = np.where(found, sa[pos] if na else 0, -1)
            b_of_a[:] = -1
            b_of_a[a_of_b[found]] = np.flatnonzero(found)
    if code:
        which = a if code == 1 else b
        raise FrameError(f"frame {which.index}: field particle_id has repeated ids")
    b_only = np.flatnonzero(a_of_b < 0)
    a_idx = np.concatenate([np.arange(na), np.full(b_only.size, -1, np.int64)])
    b_idx = np.concatenate([b_of_a, b_only])
    return a_idx, b_idx


class LagrangianBubbleModel:
    """The secondary simulation of Sec. 4.1. State: the small bubbles, the medium bubbles' birth
    times, the random generator and the resolved ``min_volume``.

    Use :func:`run_lagrangian` for a frame sequence.
    """

    def __init__(self, phases: Phases, params: LagrangianParams) -> None:
        self.phases = phases
        self.params = params
        self.kernel = sph.kernel_code(params.kernel)
        self.small = SmallBubbles.empty()
        self.rng = np.random.default_rng(params.seed)
        #: Resolved smallest spawned volume, m^3; None until the first frame (or a checkpoint).
        self.min_volume: float | None = None
        #: Bucket cell edge as a fraction of the search reach ``h + skin``.
        self.cell_factor = 0.5
        self._medium_id = np.zeros(0, np.int64)  # sorted ids of the last frame's medium bubbles
        self._medium_birth = np.zeros(0)
        self._bufs: dict[str, np.ndarray] = {}
        self._n_u = 0
        self._a = np.zeros(0)
        self._mark = np.zeros(0, bool)
        self._cnt = np.zeros(0, np.int32)
        self._touched = np.zeros(0, np.int64)
        self._part_lo = np.zeros(ESTIMATE_PARTS + 1, np.int64)
        self._n_touched = np.zeros(ESTIMATE_PARTS, np.int64)
        self._cap = 64  # pair slots per bubble, grown when a bubble has more
        self._carry: tuple | None = None  # (frame data, bubbles, n) the last scan is valid for
        #: Let a frame's first step reuse the output test's scan where that is bit-identical.
        self.reuse_scan = True
        #: The estimate, marks and touched lists hold the output test's Eq. 5 of the carried
        #: bubbles (see ``settle``), for the next step; else they are zero.
        self._held = False
        #: Scan from per-bubble candidate lists kept between steps (``_scan``); not with "sph"
        #: velocity, whose sums follow the pair order.
        self.use_lists = True
        #: Scans of fewer bubbles read the buckets (``LIST_MIN_BUBBLES``).
        self.list_min_bubbles = LIST_MIN_BUBBLES
        self._lcap = 96  # particles per list, grown when a list has more
        self._new_lists(0, self._lcap)
        self._slot = np.zeros(0, np.int64)  # list slot of each bubble
        self._free = np.zeros(0, np.int64)  # free slots (a stack)
        self._n_free = 0
        self._n_slotted = 0  # bubbles 0..n_slotted have slots
        self._lst_small: SmallBubbles | None = None  # the bubbles the slots belong to
        self._lst_seg: _Segment | None = None  # the segment whose particle indices they use
        self._lst_ref = np.zeros((0, 3))  # reference particle positions, m
        self._lst_grid: tuple = ()  # the reference positions bucketed (see _positions)
        self._lst_stale = False  # take new reference positions at the next scan
        self._xs_key: tuple | None = None  # (segment, s) of _xs
        self._xs = np.zeros((0, 3))
        self._shift = np.zeros(0)  # per cell of the buckets (lagrangian_kernels.cell_shift)
        self._flag0 = np.zeros(0, np.int8)

    # -- scratch -------------------------------------------------------------------------------

    def _buf(self, name: str, shape, dtype) -> np.ndarray:
        """A reusable scratch array of at least ``shape`` (first axis grown geometrically)."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        a = self._bufs.get(name)
        if a is None or a.dtype != dtype or a.shape[0] < shape[0] or a.shape[1:] != shape[1:]:
            rows = max(shape[0], int(1.25 * a.shape[0]) if a is not None else 0)
            a = np.empty((rows, *shape[1:]), dtype)
            self._bufs[name] = a
        return a[: shape[0]]

    def _zeros_flag(self, n: int) -> np.ndarray:
        if self._flag0.shape[0] < n:
            self._flag0 = np.zeros(n, np.int8)
        return self._flag0[:n]

    def _drop_held(self) -> None:
        """Zero the estimate and marks that the output test left for the next step."""
        if self._held:
            k.reset(self._touched, self._part_lo, self._n_touched, self._a, self._mark, False)
            self._held = False

    def _particle_scratch(self, n: int) -> None:
        """Estimate, marks, counts and touched lists for ``n`` particles, all zero (or, with a
        held estimate, as the output test left them: same particles)."""
        if self._held:
            return
        if self._a.shape[0] < n:
            self._a = np.zeros(n)
            self._mark = np.zeros(n, bool)
            self._cnt = np.zeros(n, np.int32)
            self._touched = np.zeros(n, np.int64)
        self._n_u = n
        # Eq. 5 sums run over ESTIMATE_PARTS fixed particle ranges (deterministic lists).
        self._part_lo = (n * np.arange(ESTIMATE_PARTS + 1, dtype=np.int64)) // ESTIMATE_PARTS
        self._n_touched = np.zeros(ESTIMATE_PARTS, np.int64)

    def _bubble_scratch(self, n: int, keep: int = 0) -> None:
        """Per-bubble scratch with room for ``n`` bubbles, keeping the first ``keep`` rows."""
        for name, dtype in (("_status", np.int8), ("_near", np.int64), ("_near_d2", np.float64),
                            ("_pair_n", np.int64)):  # fmt: skip
            old = getattr(self, name, None)
            if old is None or old.shape[0] < n:
                size = max(n, int(1.5 * (0 if old is None else old.shape[0])), 1024)
                new = np.empty(size, dtype)
                if old is not None and keep:
                    new[:keep] = old[:keep]
                setattr(self, name, new)
        self._ensure_pairs(n, self._cap, keep)

    def _ensure_pairs(self, n: int, cap: int, keep: int) -> None:
        """Pair slots for ``n`` bubbles of ``cap`` each, keeping those of the first ``keep``."""
        old_i = getattr(self, "_pair_i", None)
        if old_i is not None and cap == self._cap and old_i.shape[0] >= n * cap:
            return
        size = max(n * cap, int(1.5 * (0 if old_i is None else old_i.shape[0])), 1024 * cap)
        new_i = np.empty(size, np.int32)
        new_w = np.empty(size, np.float64)
        if old_i is not None and keep:
            if cap == self._cap:
                new_i[: keep * cap] = old_i[: keep * cap]
                new_w[: keep * cap] = self._pair_w[: keep * cap]
            else:
                old_cap = self._cap
                ni = new_i[: keep * cap].reshape(keep, cap)
                nw = new_w[: keep * cap].reshape(keep, cap)
                ni[:, :old_cap] = old_i[: keep * old_cap].reshape(keep, old_cap)
                nw[:, :old_cap] = self._pair_w[: keep * old_cap].reshape(keep, old_cap)
        self._pair_i, self._pair_w, self._cap = new_i, new_w, cap

    # -- frames --------------------------------------------------------------------------------

    def frame_data(self, index: int, frame: ParticleFrame, use_gas: bool) -> _FrameData:
        """The per-particle quantities of a frame (``lagrangian_kernels.frame_fractions``)."""
        n = frame.n_particles
        alpha = np.ascontiguousarray(frame.particle_alpha, dtype=np.float64)
        if alpha.shape != (n, len(self.phases.names)):
            raise FrameError(
                f"frame {index}: field particle_alpha has shape {alpha.shape}, expected "
                f"({n}, {len(self.phases.names)}) for phases {list(self.phases.names)}"
            )
        ids = np.asarray(frame.particle_id)
        if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
            raise FrameError(f"frame {index}: field particle_id must be ({n},) integers")
        h = frame.smoothing_length
        if not (math.isfinite(h) and h > 0):
            raise FrameError(f"frame {index}: smoothing_length is {h}, expected > 0 m")
        ag, cg, vol = np.empty(n), np.empty(n), np.empty(n)
        kind = np.empty(n, np.int8)
        p = self.params
        k.frame_fractions(alpha, self.phases.rest_density, self.phases.gas,
                          np.ascontiguousarray(frame.particle_mass, dtype=np.float64),
                          np.ascontiguousarray(frame.particle_rest_density, dtype=np.float64),
                          p.theta1, p.theta2, ag, cg, vol, kind)  # fmt: skip
        v = _c3(frame.particle_v)
        if use_gas:
            if frame.particle_v_gas is None:
                raise FrameError(
                    f"frame {index}: field particle_v_gas is missing (the gas velocity advects "
                    "the bubbles; earlier frames had it or velocity 'gas' was asked for)"
                )
            u = _c3(frame.particle_v_gas)
        else:
            u = v
        return _FrameData(index, frame, ids.astype(np.int64, copy=False), _c3(frame.particle_x),
                          v, u, ag, cg, vol, kind)  # fmt: skip

    # -- one secondary step --------------------------------------------------------------------

    def _scan(self, seg: _Segment, s: float, b0: int, b1: int, skin: float) -> None:
        """Scan bubbles ``b0..b1`` at ``s`` (``lagrangian_kernels.scan``, or ``scan_lists``
        where the bubbles keep candidate lists), growing the pair slots and scanning again where
        a bubble has more pairs than slots."""
        b = self.small
        h = seg.h(s)
        lists = self.use_lists and self.params.velocity != LagrangianVelocity.SPH
        if lists:
            self._slots_for(b1)
            # a few bubbles (those just spawned, which have no lists yet) are scanned from the
            # buckets: the particles' shifts cost more than the lists would save
            lists = b1 - b0 >= self.list_min_bubbles
        if lists:
            xs, shift = self._positions(seg, s)
        while True:
            if lists:
                radius = h + LIST_SKIN * seg.h_max
                g = self._lst_grid
                expired = k.scan_lists(b0, b1, b.bubble_x, s, h, skin, seg.row_skin, self.kernel,
                                       seg.origin, seg.cs, seg.dims, seg.cell_start, seg.sxa,
                                       seg.sxb, seg.sflag, seg.check_flags, seg.order, s < 0.5,
                                       s >= 0.5, self._cap, self._pair_i, self._pair_w,
                                       self._pair_n, self._near, self._near_d2, xs, seg.flag,
                                       shift, radius, *g, self._slot, self._lcap, self._lst_i,
                                       self._lst_n, self._lst_x, self._lst_r)  # fmt: skip
                # many lists expired: the particles left their reference positions behind, so
                # the next scan takes new ones (and makes every list again)
                if expired > max(64, (b1 - b0) // 4):
                    self._lst_stale = True
                longest = int(self._lst_n[self._slot[b0:b1]].max()) if b1 > b0 else 0
                if longest > self._lcap:  # room for every list, all made again
                    self._new_lists(self._lst_n.shape[0], int(longest * 1.25) + 8)
            else:
                k.scan(b0, b1, b.bubble_x, s, h, skin, seg.row_skin, self.kernel, seg.origin,
                       seg.cs, seg.dims, seg.cell_start, seg.sxa, seg.sxb, seg.sflag,
                       seg.check_flags, seg.order, s < 0.5, s >= 0.5, self._cap, self._pair_i,
                       self._pair_w, self._pair_n, self._near, self._near_d2)  # fmt: skip
            most = int(self._pair_n[b0:b1].max()) if b1 > b0 else 0
            if most <= self._cap:
                return
            self._ensure_pairs(b.capacity, int(most * 1.25) + 8, b0)

    # -- candidate lists -----------------------------------------------------------------------

    def _positions(self, seg: _Segment, s: float) -> tuple[np.ndarray, np.ndarray]:
        """The particles at ``s`` and, per cell of the buckets, how far they (and those of the
        cells a scan from there walks) are from their reference positions
        (``lagrangian_kernels.cell_shift``, ``dilate_cells``).

        The lists index the particles of a segment; the next segment (starting at the frame the
        other ended at) keeps the indices, and the lists, where no particle left in between
        (``_Segment.keeps_order``; those that entered come last). Else, or when many lists
        expired, the reference becomes the current positions, bucketed, and every list is made
        again.
        """
        if self._xs_key == (seg, s):
            return self._xs, self._shift
        n = seg.n
        if s == 0.0 or s == 1.0:
            # (1 - s) xa + s xb is xa or xb but for the sign of a zero: the same distances
            xs = seg.xa if s == 0.0 else seg.xb
        else:
            xs = self._buf("xs", (n, 3), np.float64)
            k.blend_positions(seg.xa, seg.xb, s, xs)
        old = self._lst_seg
        same = old is seg or (old is not None and seg.a is old.b and old.keeps_order())
        n_cells = int(np.prod(seg.dims))
        shift = self._buf("shift", n_cells, np.float64)
        if same and not self._lst_stale:
            if self._lst_ref.shape[0] < n:
                # particles that entered since the reference (only in B, at the end): on no
                # list, so infinitely far from a reference position; the scan takes the
                # buckets wherever they are near
                extra = np.full((n - self._lst_ref.shape[0], 3), np.inf)
                self._lst_ref = np.concatenate([self._lst_ref, extra])
            cells = self._buf("cells", n_cells, np.float64)
            k.cell_shift(seg.cell_start, seg.order, xs, self._lst_ref, cells)
            # the cells a scan walks: its reach (h plus the buckets' skin, with slack) in cells
            reach = seg.h(s) + seg.buckets(s)
            w = math.ceil(reach * (1.0 + 1e-6) / seg.cs) + 1
            nx, ny, nz = (int(d) for d in seg.dims)
            k.dilate_cells(cells, nx, ny, nz, w, shift)
        else:
            self._lst_ref = ref = xs.copy()
            self._lst_stale = False
            shift[:] = 0.0
            if self._lst_n.shape[0]:
                self._lst_n[:] = -1
            lo, hi = (ref.min(axis=0), ref.max(axis=0)) if n else (np.zeros(3), np.zeros(3))
            radius = seg.h_max * (1.0 + LIST_SKIN)
            origin, cs, dims = sph.layout_from_bounds(lo, hi, n, radius * self.cell_factor)
            cell_start = np.empty(int(np.prod(dims)) + 1, np.int64)
            order = np.empty(n, np.int64)
            gx = np.empty((n, 3))
            k.bucket_moving(ref, ref, seg.flag, 0.0, 0.0, 0.0, origin, cs, dims,
                            np.empty(n, np.int64), cell_start, order, gx, np.empty((n, 3)),
                            np.empty(n, np.int8), False,
                            np.empty(int(dims[0] * dims[1])))  # fmt: skip
            self._lst_grid = (origin, cs, dims, cell_start, gx, order)
        self._lst_seg = seg
        self._xs_key, self._xs, self._shift = (seg, s), xs, shift
        return xs, shift

    def _new_lists(self, n_slots: int, lcap: int) -> None:
        """Room for ``n_slots`` lists of ``lcap`` particles (slot numbers kept), all empty."""
        self._lcap = lcap
        self._lst_i = np.empty(n_slots * lcap, np.int32)
        self._lst_n = np.full(n_slots, -1, np.int64)
        self._lst_x = np.zeros((n_slots, 3))
        self._lst_r = np.zeros(n_slots)

    def _slots_for(self, n: int) -> None:
        """A list slot for each of the first ``n`` bubbles; new slots hold no list.

        Slots follow the bubbles through ``compact`` (``_compact``); a new set of bubbles
        (another ``SmallBubbles``) starts over.
        """
        if self._lst_small is not self.small:
            self._lst_small = self.small
            self._n_slotted = 0
            self._n_free = 0
            self._new_lists(0, self._lcap)
        have = self._n_slotted
        if n <= have:
            return
        need = n - have
        if self._n_free < need:  # more slots: the new ones go on the free stack
            old = self._lst_n.shape[0]
            size = max(old + need - self._n_free, int(1.5 * old), 1024)
            lst = (self._lst_i, self._lst_n, self._lst_x, self._lst_r)
            self._new_lists(size, self._lcap)
            self._lst_i[: old * self._lcap] = lst[0]
            for new, prev in zip((self._lst_n, self._lst_x, self._lst_r), lst[1:], strict=True):
                new[:old] = prev
            free = np.empty(size, np.int64)
            free[: self._n_free] = self._free[: self._n_free]
            free[self._n_free : self._n_free + size - old] = np.arange(size - 1, old - 1, -1)
            self._free, self._n_free = free, self._n_free + size - old
        if self._slot.shape[0] < n:
            slot = np.empty(max(n, int(1.5 * self._slot.shape[0]), 1024), np.int64)
            slot[:have] = self._slot[:have]
            self._slot = slot
        top = self._n_free
        taken = self._free[top - need : top]
        self._slot[have:n] = taken
        self._lst_n[taken] = -1
        self._n_free = top - need
        self._n_slotted = n

    def _compact(self, n: int, status: np.ndarray) -> None:
        """``compact`` the first ``n`` bubbles, their list slots with them."""
        b = self.small
        if self._lst_small is b and self._n_slotted == n:
            self._n_free = int(k.compact_slots(n, status, self._slot, self._free, self._n_free))
        else:
            self._lst_small = None  # the slots no longer follow the bubbles: start over
        b.n = int(k.compact(n, status, b.bubble_id, b.bubble_x, b.bubble_v, b.bubble_volume,
                            b.bubble_birth))  # fmt: skip
        self._n_slotted = b.n

    def _estimate(self, b0: int, b1: int) -> None:
        """Eq. 5 over bubbles ``b0..b1`` into the estimate (``lagrangian_kernels.estimate``)."""
        # the one-pass kernel gives the same sums and lists; the split one pays off on threads
        fn = k.estimate_serial if numba.get_num_threads() == 1 else k.estimate
        fn(b0, b1, self._status, self.small.bubble_volume, self._cap, self._pair_n,
                   self._pair_i, self._pair_w, self._a, self._mark, self._touched,
                   self._part_lo, self._n_touched)  # fmt: skip

    def _residual(self, seg: _Segment, s: float) -> tuple[float, float]:
        p = self.params
        res, gas = k.residual(seg.cand, seg.n_cand, self._mark, s, s < 0.5, s >= 0.5, seg.flag,
                              seg.alpha_a, seg.alpha_b, seg.cga, seg.cgb, seg.vol_a, seg.vol_b,
                              p.theta1, p.theta2, self._a)  # fmt: skip
        return float(res), float(gas)

    def step(
        self, seg: _Segment, s: float, dt: float, counts: StepCounts, advect: bool = True,
        on_step: Callable[[LagrangianStep, float], None] | None = None,
    ) -> float:  # fmt: skip
        """Steps 1-5 at weight ``s`` of ``seg`` (step 5 only with ``advect``), for ``dt`` s.

        Returns:
            The Eq. 1 residual right after step 4 (with the spawned bubbles).
        """
        p = self.params
        b = self.small
        nb, skin, status = self._begin_scan(seg, s)
        carry, self._carry = self._carry, None
        reused = carry is not None and carry[0] is seg.a and carry[1] is b and carry[2] == nb
        reused = reused and s == 0.0 and seg.identity
        held = reused and self._held
        if not held:
            self._drop_held()
        if not reused:
            self._scan(seg, s, 0, nb, skin)
        # else: the output test of the previous frame scanned these bubbles at these particle
        # positions (bit-identical blends at s = 1 and s = 0), with the same particle indices,
        # and (held) summed their Eq. 5 from the same volumes in the same order
        ok1, ok2 = s < 0.5, s >= 0.5
        a, mark, cnt = self._a, self._mark, self._cnt
        # step 1: region test and n_i
        gone_region = k.region_check(nb, self._near, self._near_d2, seg.h(s), status, s,
                                     seg.alpha_a, seg.alpha_b, seg.cga, seg.cgb, p.theta1,
                                     p.theta2, cnt)  # fmt: skip
        # step 2: Eq. 5
        if held:
            self._held = False  # the estimate is this step's from here on
        else:
            self._estimate(0, nb)
        # step 3: Eq. 6
        gone_volume = k.volume_change(nb, self._near, status, b.bubble_volume, s, seg.alpha_a,
                                      seg.alpha_b, seg.vol_a, seg.vol_b, a, cnt)  # fmt: skip
        k.reset_counts(nb, self._near, cnt)
        # step 4: Eq. 5 again from the new volumes (same pairs: keep the marks), Eqs. 7 and 8
        k.reset(self._touched, self._part_lo, self._n_touched, a, mark, True)
        self._estimate(0, nb)
        spawn_i = self._buf("spawn_i", max(seg.n_cand, 1), np.int64)
        spawn_v = self._buf("spawn_v", max(seg.n_cand, 1), np.float64)
        m = int(k.spawn_decisions(seg.cand, seg.n_cand, s, ok1, ok2, seg.flag, seg.alpha_a,
                                  seg.alpha_b, seg.cga, seg.cgb, seg.vol_a, seg.vol_b, p.theta1,
                                  p.theta2, p.eps, self.min_volume, a, spawn_i, spawn_v))  # fmt: skip
        counts.spawned += m
        counts.deleted_volume += int(gone_volume)
        counts.deleted_region += int(gone_region)
        time = (1.0 - s) * seg.t_a + s * seg.t_b
        if m:
            b.reserve(nb + m)
            self._bubble_scratch(nb + m, keep=nb)
            status = self._status
            jitter = p.spawn_jitter > 0.0
            offset = np.zeros((m if jitter else 0, 3))
            if jitter:
                d = self.rng.standard_normal((m, 3))
                d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
                offset = d * (p.spawn_jitter * seg.h(s) * np.cbrt(self.rng.random(m)))[:, None]
            k.place_spawned(nb, m, spawn_i, spawn_v, s, seg.xa, seg.xb, offset, jitter,
                            b.next_id, time, b.bubble_id, b.bubble_x, b.bubble_v,
                            b.bubble_volume, b.bubble_birth, status)  # fmt: skip
            b.next_id += m
            if b.next_id >= MEDIUM_ID_BIT:
                raise OverflowError("more than 2^31 small bubbles: ids would meet medium ids")
            self._scan(seg, s, nb, nb + m, skin)
            self._estimate(nb, nb + m)
        n_all = nb + m
        view = None
        if on_step is not None:
            live = status[:n_all] == k.ALIVE
            view = LagrangianStep(
                time=time,
                s=s,
                frames=(seg.a.index, seg.b.index),
                bubbles={
                    "id": b.bubble_id[:n_all][live].copy(),
                    "x": b.bubble_x[:n_all][live].copy(),
                    "volume": b.bubble_volume[:n_all][live].copy(),
                    "birth": b.bubble_birth[:n_all][live].copy(),
                },
                particles=seg.blend(s),
                eq1_residual=0.0,
            )
        res, _ = self._residual(seg, s)
        k.reset(self._touched, self._part_lo, self._n_touched, a, mark, False)
        if advect:
            sph_mode = p.velocity == LagrangianVelocity.SPH
            k.advect(n_all, self._near, status, s, seg.ua, seg.ub, float(dt), sph_mode, self._cap,
                     self._pair_n, self._pair_i, self._pair_w, seg.vol_a, seg.vol_b, b.bubble_x,
                     b.bubble_v)  # fmt: skip
        self._compact(n_all, status)
        counts.eq1_residual = max(counts.eq1_residual, res)
        if view is not None:
            view.eq1_residual = res
            on_step(view, res)
        return res

    def _begin_scan(self, seg: _Segment, s: float) -> tuple[int, float, np.ndarray]:
        """Buckets at ``s``, scratch for the live bubbles, all marked alive: ``(n, skin, status)``."""
        nb = self.small.n
        skin = seg.buckets(s)
        self._bubble_scratch(nb)
        status = self._status
        status[:nb] = k.ALIVE
        return nb, skin, status

    def settle(self, seg: _Segment, s: float, counts: StepCounts) -> tuple[float, float]:
        """Step 1's region test at ``s`` (the written frame) and the Eq. 1 residual there.

        Returns:
            ``(eq1_residual_output, small-region gas volume)``.
        """
        p = self.params
        b = self.small
        nb, skin, status = self._begin_scan(seg, s)
        self._scan(seg, s, 0, nb, skin)
        cnt, a, mark = self._cnt, self._a, self._mark
        gone = int(k.region_check(nb, self._near, self._near_d2, seg.h(s), status, s,
                                  seg.alpha_a, seg.alpha_b, seg.cga, seg.cgb, p.theta1, p.theta2,
                                  cnt))  # fmt: skip
        k.reset_counts(nb, self._near, cnt)
        self._estimate(0, nb)
        res, gas = self._residual(seg, s)
        # The next frame's first step (s = 0) may reuse this scan: same bubbles, same particle
        # positions and indices. Not with "sph" velocity, whose sums follow the pair order,
        # which depends on the buckets. It then also starts from this Eq. 5 (held), which it
        # would sum again from the same pairs and volumes in the same order.
        reuse = self.reuse_scan and seg.identity and (s == 1.0 or seg.a is seg.b)
        reuse = reuse and p.velocity != LagrangianVelocity.SPH
        if reuse:
            k.compact_pairs(nb, status, self._cap, self._pair_n, self._pair_i, self._pair_w,
                            self._near, self._near_d2)  # fmt: skip
        else:
            k.reset(self._touched, self._part_lo, self._n_touched, a, mark, False)
        self._compact(nb, status)
        self._carry = (seg.b, b, b.n) if reuse else None
        self._held = reuse
        counts.deleted_region += gone
        return res, gas

    def segment(self, a: _FrameData, b: _FrameData) -> _Segment:
        """The particles between two frames (``a is b`` at the first frame)."""
        seg = _Segment(a, b, self)
        carry = self._carry
        if not (seg.identity and carry is not None and carry[0] is seg.a and seg.n == self._n_u):
            self._drop_held()  # the next step cannot take the held estimate
        self._particle_scratch(seg.n)
        return seg

    # -- medium and large ----------------------------------------------------------------------

    def medium_and_large(
        self, f: _FrameData
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The medium bubbles of a frame and its large particles; updates the birth times."""
        med = np.flatnonzero(f.kind == BubbleKind.MEDIUM)
        pid = f.ids[med]
        if pid.size and (pid.min() < 0 or pid.max() >= MEDIUM_ID_BIT):
            raise FrameError(
                f"frame {f.index}: medium-bubble particles need ids in [0, 2^31) (bubble id = "
                f"particle id | 2^31); got {int(pid.min())} .. {int(pid.max())}"
            )
        srt = np.argsort(pid)  # ids are unique within a frame
        pid_sorted = pid[srt]
        birth_sorted = np.empty(pid.size)
        k.medium_births(self._medium_id, self._medium_birth, pid_sorted, float(f.frame.time),
                        birth_sorted)  # fmt: skip
        birth = np.empty(pid.size)
        birth[srt] = birth_sorted
        self._medium_id, self._medium_birth = pid_sorted, birth_sorted
        medium = {
            "id": pid | MEDIUM_ID_BIT,
            "x": f.x[med].copy(),
            "v": f.v[med].copy(),
            "volume": f.alpha_g[med] * f.volume[med],
            "kind": np.full(med.size, BubbleKind.MEDIUM, np.int8),
            "birth": birth,
        }
        big = np.flatnonzero(f.kind == BubbleKind.LARGE)
        large = {"index": big, "id": f.ids[big].copy(), "x": f.x[big].copy()}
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
        self._drop_held()
        self._carry = None
        self._lst_small = None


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
        params: Model parameters.
        on_step: Called after steps 1-4 of every secondary step with ``(step, eq1_residual)``.
        model: A model to continue (resume); a new one when None.
        previous: With ``model``: the frame the model's bubbles stand at (resume).

    Yields:
        A ``LagrangianFrameResult`` per frame: ``bubbles`` (copies) hold the small (kind 0) then
        the medium (kind 1) bubbles, ``stats`` one ``STATS_COLUMNS`` row, ``large`` the large
        particles.
    """
    model = model or LagrangianBubbleModel(phases, params)
    use_gas: bool | None = None
    prev: _FrameData | None = None
    if previous is not None:
        use_gas = resolve_velocity(params, previous[1], f"frame {previous[0]}")
        prev = model.frame_data(previous[0], previous[1], use_gas)
        if model.min_volume is None:
            model.min_volume = params.resolved_min_volume(previous[1])
    for index, frame in frames:
        if use_gas is None:
            use_gas = resolve_velocity(params, frame, f"frame {index}")
        cur = model.frame_data(index, frame, use_gas)
        if model.min_volume is None:
            model.min_volume = params.resolved_min_volume(frame)
        counts = StepCounts()
        if prev is None:
            seg = model.segment(cur, cur)
            model.step(seg, 0.0, 0.0, counts, advect=False, on_step=on_step)
            res_out, _ = model.settle(seg, 0.0, counts)
        else:
            if not frame.time > prev.frame.time:
                raise FrameError(
                    f"frame {index}: time {frame.time} s is not after frame {prev.index} "
                    f"({prev.frame.time} s); frames must be in increasing time"
                )
            seg = model.segment(prev, cur)
            n_sub = params.substeps
            dt = (frame.time - prev.frame.time) / n_sub
            for j in range(n_sub):
                model.step(seg, j / n_sub, dt, counts, advect=True, on_step=on_step)
            res_out, _ = model.settle(seg, 1.0, counts)
        medium, large = model.medium_and_large(cur)
        small = model.small.view()
        bubbles = {name: np.concatenate([small[name], medium[name]]) for name in small}
        gas = float(k.frame_gas(cur.alpha_g, cur.volume, cur.kind))
        stats = {
            "frame": index,
            "time": float(frame.time),
            "n_small": int(small["id"].size),
            "n_medium": int(medium["id"].size),
            "bubble_volume": float(small["volume"].sum() + medium["volume"].sum()),
            "gas_volume": gas,
            "eq1_residual": counts.eq1_residual,
            "eq1_residual_output": res_out,
            "spawned": counts.spawned,
            "deleted_volume": counts.deleted_volume,
            "deleted_region": counts.deleted_region,
            "deleted_outflow": counts.deleted_outflow,
        }
        yield LagrangianFrameResult(index, frame.time, bubbles, stats, large)
        prev = cur
