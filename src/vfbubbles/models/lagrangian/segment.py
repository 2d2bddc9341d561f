"""The particles between two stored frames, as the Lagrangian model's kernels read them.

A frame's per-particle quantities (:class:`FrameData`, from :func:`frame_data`); the union of two
frames' particles matched by id with both end states (:class:`Segment`, ``kernels.Union``
layout); and the buckets that serve every substep's neighbour search between them
(:meth:`Segment.buckets`, ``kernels.Buckets``). See ``model`` for the time interpolation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vfbubbles.core import sph
from vfbubbles.core.frames import FrameError, ParticleFrame
from vfbubbles.core.phases import Phases
from vfbubbles.models.base import HYSTERESIS_BAND, Correction
from vfbubbles.models.lagrangian import kernels as k

if TYPE_CHECKING:
    from vfbubbles.models.lagrangian.model import LagrangianParams
    from vfbubbles.models.lagrangian.workspace import ScanWorkspace

#: Particles may move at most this fraction of h between bucket rebuilds (``Segment.buckets``).
SKIN_FRACTION = 0.25

#: Id ranges up to this many times the particle count (plus ``ID_TABLE_SLACK``) are matched
#: through a lookup table; sparser ids are sorted instead.
ID_TABLE_FACTOR = 4
ID_TABLE_SLACK = 1024


@dataclass
class FrameData:
    """One frame's per-particle quantities as the kernels read them (n particles).

    Attributes:
        index: Frame index in the source sequence.
        frame: The frame.
        ids: Particle ids, (n,) int64.
        x: Positions, (n, 3) float64, m.
        v: Mixture velocities, (n, 3) float64, m/s.
        u: The advecting velocities (gas or mixture, ``resolve_velocity``), (n, 3) float64, m/s.
        alpha_g: Gas volume fractions, (n,) float64.
        c_g: Gas mass fractions, (n,) float64.
        volume: ``V_i = m_i / rho0_i``, (n,) float64, m^3.
        kind: ``BubbleKind`` of each particle, (n,) int8.
    """

    index: int
    frame: ParticleFrame
    ids: np.ndarray
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray
    alpha_g: np.ndarray
    c_g: np.ndarray
    volume: np.ndarray
    kind: np.ndarray

    def arrays(self) -> k.FrameArrays:
        """The arrays ``kernels.build_union`` reads."""
        return k.FrameArrays(self.x, self.v, self.u, self.alpha_g, self.c_g, self.volume)


def _c3(a) -> np.ndarray:
    """``a`` as a C-contiguous (n, 3) float64 array (no copy where it already is one)."""
    return np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 3)


def _check_frame(index: int, frame: ParticleFrame, phases: Phases) -> np.ndarray:
    """The frame's volume fractions ((n, K) float64), after checking the fields the model reads."""
    n = frame.n_particles
    alpha = np.ascontiguousarray(frame.particle_alpha, dtype=np.float64)
    if alpha.shape != (n, len(phases.names)):
        raise FrameError(
            f"frame {index}: field particle_alpha has shape {alpha.shape}, expected "
            f"({n}, {len(phases.names)}) for phases {list(phases.names)}"
        )
    ids = np.asarray(frame.particle_id)
    if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
        raise FrameError(f"frame {index}: field particle_id must be ({n},) integers")
    h = frame.smoothing_length
    if not (math.isfinite(h) and h > 0):
        raise FrameError(f"frame {index}: smoothing_length is {h}, expected > 0 m")
    return alpha


def frame_data(
    phases: Phases, params: LagrangianParams, index: int, frame: ParticleFrame, use_gas: bool
) -> FrameData:
    """The per-particle quantities of a frame (``kernels.frame_fractions``).

    Args:
        phases: The phases (rest densities, the gas index).
        params: Model parameters (the category thresholds).
        index: Frame index, for error messages.
        frame: The frame.
        use_gas: Whether the gas velocity advects the bubbles (``resolve_velocity``).
    """
    alpha = _check_frame(index, frame, phases)
    n = frame.n_particles
    ag, cg, vol = np.empty(n), np.empty(n), np.empty(n)
    kind = np.empty(n, np.int8)
    k.frame_fractions(alpha, phases.rest_density, phases.gas,
                      np.ascontiguousarray(frame.particle_mass, dtype=np.float64),
                      np.ascontiguousarray(frame.particle_rest_density, dtype=np.float64),
                      params.theta1, params.theta2, ag, cg, vol, kind)  # fmt: skip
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
    ids = np.asarray(frame.particle_id).astype(np.int64, copy=False)
    return FrameData(index, frame, ids, _c3(frame.particle_x), v, u, ag, cg, vol, kind)


def match_particles(a: FrameData, b: FrameData) -> tuple[np.ndarray, np.ndarray]:
    """Union of two frames' particles by id: index in A and in B of each (-1: absent), (n_u,)
    int64 each.

    The union lists A's particles in A's order, then those only in B in B's order. Raises
    ``FrameError`` where a frame repeats an id.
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
    if size <= ID_TABLE_FACTOR * (na + nb) + ID_TABLE_SLACK:
        code = k.match_ids(a.ids, b.ids, lo, max(size, 1), b_of_a, a_of_b)
    else:
        code = _match_sorted(a.ids, b.ids, b_of_a, a_of_b)
    if code:
        which = a if code == 1 else b
        raise FrameError(f"frame {which.index}: field particle_id has repeated ids")
    b_only = np.flatnonzero(a_of_b < 0)
    a_idx = np.concatenate([np.arange(na), np.full(b_only.size, -1, np.int64)])
    b_idx = np.concatenate([b_of_a, b_only])
    return a_idx, b_idx


def _match_sorted(ids_a, ids_b, b_of_a, a_of_b) -> int:
    """``kernels.match_ids`` for sparse ids, by sorting instead of a table (same outputs)."""
    na, nb = ids_a.shape[0], ids_b.shape[0]
    sa = np.argsort(ids_a, kind="stable")
    if na > 1 and np.any(np.diff(ids_a[sa]) == 0):
        return 1
    if nb > 1 and np.any(np.diff(np.sort(ids_b)) == 0):
        return 2
    pos = np.minimum(np.searchsorted(ids_a[sa], ids_b), max(na - 1, 0))
    found = (ids_a[sa][pos] == ids_b) if na else np.zeros(nb, bool)
    a_of_b[:] = np.where(found, sa[pos] if na else 0, -1)
    b_of_a[:] = -1
    b_of_a[a_of_b[found]] = np.flatnonzero(found)
    return 0


class Segment:
    """The union of two frames' particles (``kernels.Union``) and its buckets.

    Attributes:
        a, b: The two frames (``a is b`` at the first frame).
        t_a, t_b: Their times, s.
        h_a, h_b: Their kernel support radii, m.
        n: Union particles.
        ids: Their ids, (n,) int64: A's particles, then those only in B.
        union: Both end states (``kernels.Union``); also as attributes ``xa``, ``xb``, ``ua``,
            ``ub``, ``alpha_a``, ``alpha_b``, ``cga``, ``cgb``, ``vol_a``, ``vol_b``, ``flag``.
        check_flags: Whether any particle lacks one of the frames.
        identity: Whether union index = index in A = index in B (same ids in the same order).
        b_index: Each union particle's index in B (-1: not in B), (n,) int64; None where
            ``identity``.
        cand, n_cand: The particles Eq. 7 (or the persistent correction) may spawn at,
            ``cand[:n_cand]`` (``kernels.candidates``; in the persistent correction every
            particle that may be small under the hysteresis, below ``theta1 (1 +
            HYSTERESIS_BAND)``).
        state, kind: Persistent correction only (else None): each union particle's hysteresis
            state and its category at the last correction (``kernels.hysteresis_kinds``),
            (n,) int8; ``state`` starts ``kernels.UNKNOWN``, the model sets it from the
            categories at A (``LagrangianBubbleModel.segment``).
        h_max: ``max(h_a, h_b)``, m.
        dmax: The farthest any particle moves between the frames, m.
        n_blocks: Bucket builds over the interval.
        bk: The buckets of the current block (``kernels.Buckets``), after :meth:`buckets`.
    """

    def __init__(
        self, a: FrameData, b: FrameData, params: LagrangianParams, work: ScanWorkspace,
        steps: int,
    ) -> None:  # fmt: skip
        self.a, self.b = a, b
        self.work = work
        self.theta1, self.theta2 = params.theta1, params.theta2
        self.t_a, self.t_b = a.frame.time, b.frame.time
        self.h_a, self.h_b = float(a.frame.smoothing_length), float(b.frame.smoothing_length)
        if a is b or (a.ids.shape == b.ids.shape and np.array_equal(a.ids, b.ids)):
            self.ids = a.ids
            n = a.ids.shape[0]
            union = k.Union(a.x, b.x, a.u, b.u, a.alpha_g, b.alpha_g, a.c_g, b.c_g, a.volume,
                            b.volume, work.zeros_flag(n))  # fmt: skip
            self.check_flags = False
            self.identity = True  # union index = index in A = index in B
            self.b_index = None
        else:
            union = self._build_union(a, b)
            self.check_flags = bool(np.any(union.flag != k.BOTH))
            self.identity = False
        self.union = union
        self.xa, self.xb, self.ua, self.ub, self.alpha_a, self.alpha_b = union[:6]
        self.cga, self.cgb, self.vol_a, self.vol_b, self.flag = union[6:]
        self.n = n = union.flag.shape[0]
        cand = np.empty(n, np.int64)
        persistent = params.correction == Correction.PERSISTENT
        # with the hysteresis a particle may be small up to theta1 (1 + band)
        t1 = params.theta1 * (1.0 + HYSTERESIS_BAND) if persistent else params.theta1
        self.n_cand = int(k.candidates(self.alpha_a, self.alpha_b, self.cga, self.cgb, t1,
                                       params.theta2, cand))  # fmt: skip
        self.state = np.full(n, k.UNKNOWN, np.int8) if persistent else None
        self.kind = np.full(n, k.ABSENT, np.int8) if persistent else None
        self.cand = cand
        self.h_max = max(self.h_a, self.h_b)
        lo, hi = np.empty(3), np.empty(3)
        self.dmax = float(k.reference_extent(self.xa, self.xb, 0.5, lo, hi))
        # Buckets are rebuilt every 1/n_blocks of the interval so that no particle moves more
        # than SKIN_FRACTION h from where it was bucketed (one build a frame for slow flows).
        need = self.dmax / (2.0 * SKIN_FRACTION * self.h_max) if self.h_max > 0 else 1.0
        self.n_blocks = int(min(steps, max(1, math.ceil(need))))
        self._block = -1
        self._first_bounds = (lo, hi)
        self._keeps_order: bool | None = None

    def _build_union(self, a: FrameData, b: FrameData) -> k.Union:
        """The union of frames that differ in their particles (``kernels.build_union``)."""
        a_idx, b_idx = match_particles(a, b)
        n = a_idx.shape[0]
        na = a.ids.shape[0]
        self.ids = np.concatenate([a.ids, b.ids[b_idx[na:]]])  # the union: A, then only-B
        self.b_index = b_idx
        xa, xb, ua, ub = (np.empty((n, 3)) for _ in range(4))
        alpha_a, alpha_b, cga, cgb, vol_a, vol_b = (np.empty(n) for _ in range(6))
        union = k.Union(xa, xb, ua, ub, alpha_a, alpha_b, cga, cgb, vol_a, vol_b,
                        np.empty(n, np.int8))  # fmt: skip
        k.build_union(a_idx, b_idx, self.t_b - self.t_a, a.arrays(), b.arrays(), union)
        return union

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
        """Make the buckets (``bk``) valid at ``s``; returns the skin, m."""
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
        w = self.work
        reach = self.h_max + skin
        origin, cs, dims = sph.layout_from_bounds(lo, hi, self.n, reach * w.cell_factor)
        n, n_cells = self.n, int(np.prod(dims))
        self.bk = k.Buckets(
            origin, cs, dims, w.buf("cell_start", n_cells + 1, np.int64),
            w.buf("order", n, np.int64), w.buf("sxa", (n, 3), np.float64),
            w.buf("sxb", (n, 3), np.float64), w.buf("sflag", n, np.int8), self.check_flags,
            w.buf("row_skin", int(dims[0] * dims[1]), np.float64),
        )  # fmt: skip
        cell = w.buf("cell", n, np.int64)
        k.bucket_moving(self.xa, self.xb, self.flag, s0, blk * width, (blk + 1) * width, cell,
                        self.bk)  # fmt: skip
        self._block = blk
        return skin

    def present(self, s: float) -> np.ndarray:
        """Which union particles exist at ``s``, (n,) bool."""
        f = self.flag
        return (f == k.BOTH) | ((f == k.ONLY_A) & (s < 0.5)) | ((f == k.ONLY_B) & (s >= 0.5))

    def kind_at_b(self, kind_b: np.ndarray) -> np.ndarray:
        """B's particles' categories from the last correction's (``kind``, at ``s = 1``, or at
        the first frame at ``s = 0``), (n_B,) int8; ``kind_b``: B's plain categories (every B
        particle is in the union, so none of them is kept)."""
        if self.identity:
            return self.kind[: kind_b.shape[0]].copy()
        out = kind_b.copy()
        inb = self.b_index >= 0
        out[self.b_index[inb]] = self.kind[inb]
        return out

    def blend(
        self, s: float, estimate: np.ndarray, kind: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """The present particles at ``s`` with the Eq. 5 ``estimate`` ((>= n,) float64), for
        ``on_step`` (plain NumPy, not fast); ``kind``: the categories to report ((n,) int8,
        the persistent correction's), else the plain thresholds'."""
        keep = self.present(s)
        r = 1.0 - s
        ag = r * self.alpha_a + s * self.alpha_b
        cg = r * self.cga + s * self.cgb
        if kind is None:
            kind = np.where(ag < self.theta1, 0, 1).astype(np.int8)
            kind[cg >= self.theta2] = 2
        return {
            "id": self.ids[keep],
            "x": (r * self.xa + s * self.xb)[keep],
            "alpha_g": ag[keep],
            "c_g": cg[keep],
            "volume": (r * self.vol_a + s * self.vol_b)[keep],
            "kind": kind[keep],
            "estimate": estimate[: self.n][keep].copy(),
        }
