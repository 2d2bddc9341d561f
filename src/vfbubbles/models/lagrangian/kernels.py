"""Numba kernels of the Lagrangian bubble model (paper Sec. 4.1, Eqs. 5-8, Algorithm 1).

Arrays (plain, or grouped in named tuples) in, arrays out; no I/O and no configuration inside. Each kernel has a plain-NumPy
reference in ``vfbubbles.models.lagrangian.reference`` that the tests compare it against.

Particles between two stored frames A and B (``segment.Segment`` builds these arrays) are the
union of both frames' particles, matched by id, each with its two end states: position ``xa, xb``,
advecting velocity ``ua, ub``, gas volume fraction ``alpha_a, alpha_b``, gas mass fraction
``cg_a, cg_b`` and volume ``vol_a, vol_b`` (``V_i = m_i / rho0_i``). At blend weight ``s`` in
[0, 1] every quantity is ``(1 - s) a + s b``, exact at both ends. ``flag`` says which frames hold
the particle: 0 both, 1 only A (present while ``s < 1/2``), 2 only B (present from ``s >= 1/2``);
kernels take the two presence tests as ``ok1 = s < 1/2`` and ``ok2 = s >= 1/2``.

Neighbour search over moving particles: the particles are bucketed once (``sph.CellGrid`` layout)
at their positions for a reference weight ``s0``; at another ``s`` no particle is farther than
``skin`` from where it was bucketed (and no particle of z-row ``r`` of cells farther than
``row_skin[r]``), so a search of radius ``h`` at ``s`` walks the cells of each row within
``h + row_skin`` of the query and tests the true distance at ``s``. The buckets thus serve every
substep of a frame unless particles move far (``lagrangian`` then rebuilds them more often), and
slow regions are searched with a small skin however fast the flow is elsewhere.

Arguments come in named tuples (:class:`Union`, :class:`Buckets`, :class:`Pairs`, ...). Inside a
parallel loop numba (0.68) loses writes into an array reached through a named tuple (by
unpacking it, by attribute inside the loop, or by an inlined helper), so the parallel kernels
take each array they write out of its tuple, one assignment a line, before the loop, or write in
a helper that is a call of its own (``_union_row``, ``_store_scan``); reading through the
tuples is safe.

Bubble status codes: 0 alive, 1 deleted because its volume reached zero (Eq. 6) or, in the
persistent correction, its particle's gas went away (dissolved), 2 deleted because its nearest
particle is not in the small-bubble region (``alpha_g >= theta1`` or ``c_g >= theta2``) or is at
least ``h`` away (the bubble left the liquid: popped), 3 (persistent correction only) merged: its
nearest particle turned medium (``alpha_g >= theta1``, ``c_g < theta2``), whose medium bubble
holds the particle's gas.

One secondary step (``model.LagrangianBubbleModel.step``):

1. :func:`scan` (parallel): for each bubble the nearest present particle and the kernel weights
   ``W(x_i - x_b, h)`` of every particle within ``h`` (the "pairs"); bubbles do not move until the
   advection, so the pairs serve both evaluations of Eq. 5. :func:`scan_lists` finds the same
   from per-bubble candidate lists kept between steps;
2. :func:`region_check` (step 1), :func:`estimate` (Eq. 5, parallel over particle ranges),
   :func:`volume_change` (Eq. 6), :func:`estimate` again and :func:`spawn_decisions` (Eqs. 7
   and 8), serial in a fixed order where they are not split by particle;
3. the spawned bubbles are scanned and added to the estimate, and :func:`residual` measures Eq. 1;
4. :func:`advect` (parallel).

The persistent correction (``LagrangianParams.correction = "persistent"``) replaces step 2's
Eq. 6-8 by :func:`hysteresis_kinds` (each particle's category with hysteresis at ``theta1``,
which every later kernel of the step reads), :func:`region_split` (step 1 with the deletion
reasons apart), :func:`rebalance_owners` (a surplus bubble handed to a particle with gas and none),
:func:`persistent_correction` (each particle's bubbles scaled to its gas, a bubble spawned where
a particle has none) and :func:`persistent_residual` (Eq. 1 per particle); Eq. 5 and
:func:`residual_by_kind` are then only the diagnostic ``eq5_l1``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.sph import (
    SLACK,
    axis_gap,
    axis_range,
    cell_coord,
    counting_sort,
    kernel_sigma,
    kernel_w_q,
    ring_bounds,
    ring_run,
)

#: Bubble status codes (see the module docstring).
ALIVE, DEL_VOLUME, DEL_REGION, DEL_MERGED = 0, 1, 2, 3

#: ``BubbleKind`` values as plain integers, the form numba kernels compare with.
SMALL, MEDIUM, LARGE = int(BubbleKind.SMALL), int(BubbleKind.MEDIUM), int(BubbleKind.LARGE)
#: Category of a particle that does not exist at the current weight (:func:`hysteresis_kinds`).
ABSENT = -1
#: Hysteresis state of a particle without history (:func:`hysteresis_kinds`): plain thresholds.
UNKNOWN = -1

#: Particle presence flags: in both frames, only in A, only in B.
BOTH, ONLY_A, ONLY_B = 0, 1, 2


# -- argument groups (numba-supported named tuples) ----------------------------------------------


class FrameArrays(NamedTuple):
    """One frame's per-particle arrays, as :func:`build_union` reads them (n particles)."""

    x: np.ndarray  #: Positions, (n, 3) float64, m.
    v: np.ndarray  #: Mixture velocities, (n, 3) float64, m/s.
    u: np.ndarray  #: Advecting velocities, (n, 3) float64, m/s.
    alpha_g: np.ndarray  #: Gas volume fractions, (n,) float64.
    c_g: np.ndarray  #: Gas mass fractions, (n,) float64.
    volume: np.ndarray  #: ``V_i = m_i / rho0_i``, (n,) float64, m^3.


class Union(NamedTuple):
    """The union of two frames' particles with both end states (see the module docstring).

    Every array has one row per union particle (n_u); ``(1 - s) a + s b`` is the state at ``s``.
    """

    xa: np.ndarray  #: Positions at A, (n_u, 3) float64, m.
    xb: np.ndarray  #: Positions at B, (n_u, 3) float64, m.
    ua: np.ndarray  #: Advecting velocities at A, (n_u, 3) float64, m/s.
    ub: np.ndarray  #: Advecting velocities at B, (n_u, 3) float64, m/s.
    alpha_a: np.ndarray  #: Gas volume fractions at A, (n_u,) float64.
    alpha_b: np.ndarray  #: Gas volume fractions at B, (n_u,) float64.
    cga: np.ndarray  #: Gas mass fractions at A, (n_u,) float64.
    cgb: np.ndarray  #: Gas mass fractions at B, (n_u,) float64.
    vol_a: np.ndarray  #: Volumes at A, (n_u,) float64, m^3.
    vol_b: np.ndarray  #: Volumes at B, (n_u,) float64, m^3.
    flag: np.ndarray  #: Presence flags (``BOTH``, ``ONLY_A``, ``ONLY_B``), (n_u,) int8.


class Buckets(NamedTuple):
    """Particles bucketed at a reference weight (:func:`bucket_moving`; ``sph.CellGrid`` layout).

    ``sxa``, ``sxb`` and ``sflag`` are in bucket order: row ``k`` is particle ``order[k]``.
    """

    origin: np.ndarray  #: Lower corner of cell (0, 0, 0), (3,) float64, m.
    cs: float  #: Cell edge, m.
    dims: np.ndarray  #: Cells along x, y, z, (3,) int64.
    cell_start: np.ndarray  #: Bucket ``c`` is ``order[cell_start[c]:cell_start[c+1]]``, int64.
    order: np.ndarray  #: Particle indices in bucket order, (n,) int64.
    sxa: np.ndarray  #: ``xa`` in bucket order, (n, 3) float64, m.
    sxb: np.ndarray  #: ``xb`` in bucket order, (n, 3) float64, m.
    sflag: np.ndarray  #: Presence flags in bucket order, (n,) int8 (with ``check_flags``).
    check_flags: bool  #: Whether any particle lacks a frame (else ``sflag`` is not read).
    row_skin: np.ndarray  #: Per z-row of cells, the farthest a particle moves, (nx * ny,) m.


class Pairs(NamedTuple):
    """What a scan finds per bubble ``b``: the nearest particle and the kernel weights of the
    particles within ``h``, in slots ``b * cap : b * cap + pair_n[b]``."""

    cap: int  #: Pair slots per bubble.
    pair_i: np.ndarray  #: Particle index of each pair, (>= nb * cap,) int32.
    pair_w: np.ndarray  #: ``W(x_i - x_b, h)`` of each pair, (>= nb * cap,) float64, 1/m^3.
    pair_n: np.ndarray  #: Pairs per bubble (``> cap``: the slots overflowed), (>= nb,) int64.
    near: np.ndarray  #: Nearest present particle (-1: none), (>= nb,) int64.
    near_d2: np.ndarray  #: Its squared distance, (>= nb,) float64, m^2.


class Query(NamedTuple):
    """The blend weight a scan runs at and what follows from it."""

    s: float  #: Blend weight.
    h: float  #: Kernel support radius at ``s``, m.
    skin: float  #: No particle is farther than this from its bucketed position, m.
    kind: int  #: ``sph`` kernel code.
    ok1: bool  #: ``s < 1/2``: particles only in A are present.
    ok2: bool  #: ``s >= 1/2``: particles only in B are present.


class RefGrid(NamedTuple):
    """The particles' reference positions of the candidate lists, bucketed (``sph`` layout)."""

    origin: np.ndarray  #: (3,) float64, m.
    cs: float  #: Cell edge, m.
    dims: np.ndarray  #: (3,) int64.
    cell_start: np.ndarray  #: (n_cells + 1,) int64.
    x: np.ndarray  #: Reference positions in bucket order, (n, 3) float64, m.
    order: np.ndarray  #: Particle indices in bucket order, (n,) int64.


class Lists(NamedTuple):
    """The bubbles' candidate lists (Verlet lists), by list slot."""

    slot: np.ndarray  #: List slot of each bubble, (>= nb,) int64.
    lcap: int  #: Particles per list.
    lst_i: np.ndarray  #: Particles of each list, (slots * lcap,) int32.
    lst_n: np.ndarray  #: Length of each list (-1: none), (slots,) int64.
    lst_x: np.ndarray  #: Bubble position the list was made at, (slots, 3) float64, m.
    lst_r: np.ndarray  #: Radius the list was made with, (slots,) float64, m.


class Estimate(NamedTuple):
    """Eq. 5's estimate and the particles it reached, summed over fixed particle ranges."""

    a: np.ndarray  #: ``a_i``, (n,) float64; 0 where no bubble reaches.
    mark: np.ndarray  #: Whether a bubble reached particle ``i``, (n,) bool.
    touched: np.ndarray  #: The reached particles of range ``p`` from ``part_lo[p]``, (n,) int64.
    part_lo: np.ndarray  #: Range ``p`` is ``part_lo[p] <= i < part_lo[p + 1]``, int64.
    n_touched: np.ndarray  #: Reached particles listed per range, (parts,) int64.


class BubbleRows(NamedTuple):
    """The small bubbles' arrays (``SmallBubbles``), (capacity,) or (capacity, 3)."""

    bubble_id: np.ndarray  #: int64.
    bubble_x: np.ndarray  #: float64, m.
    bubble_v: np.ndarray  #: float64, m/s.
    bubble_volume: np.ndarray  #: float64, m^3.
    bubble_birth: np.ndarray  #: float64, s.


@njit(cache=True, inline="always")
def _present(f, ok1, ok2):
    """Whether a particle with presence flag ``f`` exists at the current weight."""
    return f == BOTH or (f == ONLY_A and ok1) or (f == ONLY_B and ok2)


@njit(cache=True, inline="always")
def _is_small(ag, cg, theta1, theta2):
    """Small-bubble region (Sec. 3.1, ``categories.categorize``): ``alpha_g < theta1``, ``c_g < theta2``."""
    return ag < theta1 and cg < theta2


@njit(cache=True, inline="always")
def _blend(qa, qb, i, r, s):
    """``r qa[i] + s qb[i]``: particle ``i``'s quantity at blend weight ``s`` (``r = 1 - s``)."""
    return r * qa[i] + s * qb[i]


@njit(cache=True, inline="always")
def _fractions_at(un, i, r, s):
    """``(alpha_g, c_g)`` of union particle ``i`` (:class:`Union`) at blend weight ``s``."""
    return _blend(un.alpha_a, un.alpha_b, i, r, s), _blend(un.cga, un.cgb, i, r, s)


@njit(cache=True, inline="always")
def _candidate_at(i, un, ok1, ok2, r, s):
    """``(i, alpha_g, c_g)`` of union particle ``i`` at blend weight ``s``, or ``(-1, 0, 0)``
    where it does not exist at ``s`` (presence tests ``ok1``, ``ok2``)."""
    if not _present(un.flag[i], ok1, ok2):
        return -1, 0.0, 0.0
    ag, cg = _fractions_at(un, i, r, s)
    return i, ag, cg


@njit(cache=True, inline="always")
def _volume_at(un, i, r, s):
    """Volume of union particle ``i`` at blend weight ``s``, m^3."""
    return _blend(un.vol_a, un.vol_b, i, r, s)


@njit(cache=True, parallel=True)
def frame_fractions(alpha, rest_density, gas, mass, rho0, theta1, theta2, alpha_g, c_g, volume,
                    kind):  # fmt: skip
    """Per-particle quantities of one frame.

    ``alpha_g`` is the gas column of ``alpha``; ``c_g = alpha_g rho_g / sum_k alpha_k rho_k``
    (``phases.mass_fractions``); ``V_i = m_i / rho0_i`` (Sec. 4.1); ``kind`` the category
    (``categories.categorize``: large where ``c_g >= theta2``, else small where
    ``alpha_g < theta1``, else medium).

    Args:
        alpha: Volume fractions, (n, K) float64.
        rest_density: Phase rest densities, (K,) kg/m^3.
        gas: Gas phase index.
        mass: Particle mass, (n,) kg.
        rho0: Particle rest density, (n,) kg/m^3.
        theta1, theta2: Category thresholds.
        alpha_g, c_g, volume, kind: Outputs, (n,) float64, float64, float64 (m^3), int8.
    """
    n, n_phases = alpha.shape
    for i in prange(n):
        mix = 0.0
        for p in range(n_phases):
            mix += alpha[i, p] * rest_density[p]
        ag = alpha[i, gas]
        cg = ag * rest_density[gas] / mix if mix > 0.0 else 0.0
        alpha_g[i] = ag
        c_g[i] = cg
        volume[i] = mass[i] / rho0[i]
        k = SMALL if ag < theta1 else MEDIUM
        if cg >= theta2:
            k = LARGE
        kind[i] = k


@njit(cache=True)
def frame_gas(alpha_g, volume, kind):
    """``sum alpha_g V`` over the small and medium particles of a frame, m^3 (the law's right side)."""
    g = 0.0
    for i in range(alpha_g.shape[0]):
        if kind[i] != LARGE:
            g += alpha_g[i] * volume[i]
    return g


@njit(cache=True)
def match_ids(ids_a, ids_b, lo, size, b_of_a, a_of_b):
    """Match two frames' particles by id through a lookup table over ``[lo, lo + size)``.

    Args:
        ids_a, ids_b: Particle ids of frames A and B, (na,) and (nb,) int64, within the range.
        lo, size: The id range the table covers.
        b_of_a: Output: index in B of each particle of A, -1 when B lacks it, (na,) int64.
        a_of_b: Output: index in A of each particle of B, -1 when A lacks it, (nb,) int64.

    Returns:
        0, or 1 when an id repeats within A, 2 when within B.
    """
    table = np.full(size, -1, np.int64)
    for i in range(ids_a.shape[0]):
        k = ids_a[i] - lo
        if table[k] >= 0:
            return 1
        table[k] = i
        b_of_a[i] = -1
    for j in range(ids_b.shape[0]):
        k = ids_b[j] - lo
        i = table[k]
        a_of_b[j] = i
        if i >= 0:
            if b_of_a[i] >= 0:
                return 2
            b_of_a[i] = j
    return 0


@njit(cache=True, parallel=True)
def build_union(a_idx, b_idx, span, fa, fb, out):
    """The union of two frames' particles with both end states (see the module docstring).

    A particle only in A keeps its A state and moves on with its velocity ``v``:
    ``xb = xa + span v_A``; one only in B has ``xa = xb - span v_B``. ``v`` is the mixture
    velocity (for that extrapolation), ``u`` the advecting one.

    Args:
        a_idx, b_idx: Index of each union particle in A and in B (-1: absent), (n_u,) int64.
        span: ``t_B - t_A``, s.
        fa, fb: Frames A and B (:class:`FrameArrays`).
        out: Output, the union (:class:`Union`, n_u rows).
    """
    for u in prange(a_idx.shape[0]):
        _union_row(u, a_idx[u], b_idx[u], span, fa, fb, out)


@njit(cache=True)
def _union_row(u, ia, ib, span, fa, fb, out):
    """Row ``u`` of :func:`build_union` from row ``ia`` of A and ``ib`` of B (-1: absent).

    A call of its own, not inlined: numba (0.68) drops writes made inside a parallel loop into
    arrays of a named tuple (see the module docstring).
    """
    if ia >= 0 and ib >= 0:
        out.flag[u] = BOTH
    elif ia >= 0:
        out.flag[u] = ONLY_A
    else:
        out.flag[u] = ONLY_B
    for c in range(3):
        if ia >= 0 and ib >= 0:
            out.xa[u, c] = fa.x[ia, c]
            out.xb[u, c] = fb.x[ib, c]
            out.ua[u, c] = fa.u[ia, c]
            out.ub[u, c] = fb.u[ib, c]
        elif ia >= 0:
            out.xa[u, c] = fa.x[ia, c]
            out.xb[u, c] = fa.x[ia, c] + span * fa.v[ia, c]
            out.ua[u, c] = fa.u[ia, c]
            out.ub[u, c] = fa.u[ia, c]
        else:
            out.xa[u, c] = fb.x[ib, c] - span * fb.v[ib, c]
            out.xb[u, c] = fb.x[ib, c]
            out.ua[u, c] = fb.u[ib, c]
            out.ub[u, c] = fb.u[ib, c]
    # the fractions and volume at each end: the frame's own, or the other's where it lacks one
    ea, ja = (fa, ia) if ia >= 0 else (fb, ib)
    eb, jb = (fb, ib) if ib >= 0 else (fa, ia)
    out.alpha_a[u] = ea.alpha_g[ja]
    out.alpha_b[u] = eb.alpha_g[jb]
    out.cga[u] = ea.c_g[ja]
    out.cgb[u] = eb.c_g[jb]
    out.vol_a[u] = ea.volume[ja]
    out.vol_b[u] = eb.volume[jb]


@njit(cache=True)
def candidates(alpha_a, alpha_b, cga, cgb, theta1, theta2, out):
    """Particles that may be small with gas at some weight: the only ones Eq. 7 can spawn at.

    Linear blends make ``alpha_g > 0``, ``alpha_g < theta1`` and ``c_g < theta2`` possible
    within [0, 1] only where ``max(alpha_a, alpha_b) > 0``, ``min(alpha_a, alpha_b) < theta1`` and
    ``min(cg_a, cg_b) < theta2``; every such particle is listed, in index order.

    Returns:
        The number written to ``out``.
    """
    m = 0
    for i in range(alpha_a.shape[0]):
        a, b = alpha_a[i], alpha_b[i]
        if (a > 0.0 or b > 0.0) and min(a, b) < theta1 and min(cga[i], cgb[i]) < theta2:
            out[m] = i
            m += 1
    return m


EXTENT_CHUNKS = 16  # fixed chunks for the extent pass (exact min/max: any split gives the same)


@njit(cache=True, parallel=True)
def reference_extent(xa, xb, s0, lo, hi):
    """Bounding box of the positions at weight ``s0`` and the largest displacement over [0, 1].

    Args:
        xa, xb: End positions, (n, 3) m.
        s0: Reference weight.
        lo, hi: Outputs, (3,) m (0 when there are no particles).

    Returns:
        ``max_i |xb_i - xa_i|``, m: no particle moves farther over the whole interval.
    """
    n = xa.shape[0]
    r0 = 1.0 - s0
    n_ch = EXTENT_CHUNKS
    part = np.empty((n_ch, 7))
    for ch in prange(n_ch):
        a, b = (n * ch) // n_ch, (n * (ch + 1)) // n_ch
        l0 = l1 = l2 = np.inf
        h0 = h1 = h2 = -np.inf
        dmax2 = 0.0
        for i in range(a, b):
            p0 = r0 * xa[i, 0] + s0 * xb[i, 0]
            p1 = r0 * xa[i, 1] + s0 * xb[i, 1]
            p2 = r0 * xa[i, 2] + s0 * xb[i, 2]
            l0, h0 = min(l0, p0), max(h0, p0)
            l1, h1 = min(l1, p1), max(h1, p1)
            l2, h2 = min(l2, p2), max(h2, p2)
            d0 = xb[i, 0] - xa[i, 0]
            d1 = xb[i, 1] - xa[i, 1]
            d2 = xb[i, 2] - xa[i, 2]
            dmax2 = max(dmax2, d0 * d0 + d1 * d1 + d2 * d2)
        part[ch, 0], part[ch, 1], part[ch, 2] = l0, l1, l2
        part[ch, 3], part[ch, 4], part[ch, 5] = h0, h1, h2
        part[ch, 6] = dmax2
    dmax2 = 0.0
    for c in range(3):
        lo[c] = np.inf
        hi[c] = -np.inf
    for ch in range(n_ch):
        for c in range(3):
            lo[c] = min(lo[c], part[ch, c])
            hi[c] = max(hi[c], part[ch, 3 + c])
        dmax2 = max(dmax2, part[ch, 6])
    if n == 0:
        for c in range(3):
            lo[c] = 0.0
            hi[c] = 0.0
    return math.sqrt(dmax2)


@njit(cache=True, parallel=True)
def _assign_moving(xa, xb, s0, origin, inv, dims, cell):
    nx, ny, nz = dims[0], dims[1], dims[2]
    r0 = 1.0 - s0
    for i in prange(xa.shape[0]):
        ix = min(max(cell_coord(r0 * xa[i, 0] + s0 * xb[i, 0], origin[0], inv), 0), nx - 1)
        iy = min(max(cell_coord(r0 * xa[i, 1] + s0 * xb[i, 1], origin[1], inv), 0), ny - 1)
        iz = min(max(cell_coord(r0 * xa[i, 2] + s0 * xb[i, 2], origin[2], inv), 0), nz - 1)
        cell[i] = (ix * ny + iy) * nz + iz


@njit(cache=True, parallel=True)
def _gather_moving(order, xa, xb, flag, sxa, sxb, sflag, gather_flags):
    for k in prange(order.shape[0]):
        i = order[k]
        for c in range(3):
            sxa[k, c] = xa[i, c]
            sxb[k, c] = xb[i, c]
        if gather_flags:
            sflag[k] = flag[i]


@njit(cache=True, parallel=True)
def _row_skin(cell_start, sxa, sxb, s0, s_lo, s_hi, n_rows, nz, row_skin):
    """Per z-row of cells: no particle of the row is farther than this from where it was
    bucketed at any weight in ``[s_lo, s_hi]``."""
    reach = max(s0 - s_lo, s_hi - s0)
    for row in prange(n_rows):
        d2 = 0.0
        for k in range(cell_start[row * nz], cell_start[(row + 1) * nz]):
            d0 = sxb[k, 0] - sxa[k, 0]
            d1 = sxb[k, 1] - sxa[k, 1]
            d2_ = sxb[k, 2] - sxa[k, 2]
            d2 = max(d2, d0 * d0 + d1 * d1 + d2_ * d2_)
        # a hair more than exact, so that rounding in the blends never drops a particle
        row_skin[row] = reach * math.sqrt(d2) * (1.0 + 1e-9) + 1e-300


@njit(cache=True)
def bucket_moving(xa, xb, flag, s0, s_lo, s_hi, cell, bk):
    """Bucket particles by their cell at weight ``s0``: a stable counting sort (``sph``).

    Args:
        xa, xb, flag: Union end positions (n, 3) m and presence flags (n,) int8.
        s0: Reference weight; the buckets serve weights in ``[s_lo, s_hi]``.
        cell: Scratch, (n,) int64.
        bk: The buckets (:class:`Buckets`): ``origin``, ``cs``, ``dims`` given (the
            ``sph.layout_from_bounds`` of the positions at ``s0``), the rest written:
            ``cell_start`` and ``order`` as in ``sph.counting_sort``; ``sxa``, ``sxb`` and (with
            ``check_flags``) ``sflag`` in cell order; ``row_skin``, per z-row of cells
            (``ix * ny + iy``), the farthest any of its particles gets from its bucketed position
            within ``[s_lo, s_hi]``.
    """
    _assign_moving(xa, xb, s0, bk.origin, 1.0 / bk.cs, bk.dims, cell)
    counting_sort(cell, bk.dims[0] * bk.dims[1] * bk.dims[2], bk.cell_start, bk.order)
    _gather_moving(bk.order, xa, xb, flag, bk.sxa, bk.sxb, bk.sflag, bk.check_flags)
    _row_skin(
        bk.cell_start,
        bk.sxa,
        bk.sxb,
        s0,
        s_lo,
        s_hi,
        bk.dims[0] * bk.dims[1],
        bk.dims[2],
        bk.row_skin,
    )


@njit(cache=True, inline="always")
def _scan_one(q0, q1, q2, reach, bk, qy, pair_i, pair_w, base, cap):
    """Walk the cells that may hold a particle within ``h`` of a query at ``s`` (see :func:`scan`).

    ``reach`` (``h`` plus the largest row skin) bounds the rows; a row is walked where it comes
    within ``h + row_skin[row]`` of the query, over the cells that do.

    Returns:
        ``(n_pairs, nearest, d2)``: the number of pairs (the first ``cap`` written from
        ``base``), the nearest present particle walked and its squared distance (``-1, inf`` when
        none).
    """
    row_skin = bk.row_skin
    origin = bk.origin
    cs = bk.cs
    dims = bk.dims
    cell_start = bk.cell_start
    sxa = bk.sxa
    sxb = bk.sxb
    sflag = bk.sflag
    check_flags = bk.check_flags
    order = bk.order
    s = qy.s
    h = qy.h
    kind = qy.kind
    ok1 = qy.ok1
    ok2 = qy.ok2
    inv = 1.0 / cs
    nx, ny, nz = dims[0], dims[1], dims[2]
    ox, oy, oz = origin[0], origin[1], origin[2]
    reach = reach * (1.0 + SLACK) + SLACK * cs  # pruning tests with slack (``sph.SLACK``)
    reach2 = reach * reach
    h2 = h * h
    inv_h = 1.0 / h
    sigma = kernel_sigma(kind, h)
    r = 1.0 - s
    x0, x1 = axis_range(q0, reach, ox, inv, nx)
    y0, y1 = axis_range(q1, reach, oy, inv, ny)
    m = 0
    best = np.inf
    bi = -1
    for ix in range(x0, x1 + 1):
        gx = axis_gap(q0, ox + ix * cs, ox + (ix + 1) * cs)
        for iy in range(y0, y1 + 1):
            gy = axis_gap(q1, oy + iy * cs, oy + (iy + 1) * cs)
            g2 = gx * gx + gy * gy
            if g2 > reach2:
                continue
            rr = (h + row_skin[ix * ny + iy]) * (1.0 + SLACK) + SLACK * cs
            if g2 > rr * rr:
                continue
            z0, z1 = axis_range(q2, rr, oz, inv, nz)
            if z0 > z1:
                continue
            row = (ix * ny + iy) * nz
            k0 = cell_start[row + z0]
            k1 = cell_start[row + z1 + 1]
            for k in range(k0, k1):
                if check_flags and not _present(sflag[k], ok1, ok2):
                    continue
                dx = r * sxa[k, 0] + s * sxb[k, 0] - q0
                dy = r * sxa[k, 1] + s * sxb[k, 1] - q1
                dz = r * sxa[k, 2] + s * sxb[k, 2] - q2
                d2 = dx * dx + dy * dy + dz * dz
                if d2 <= best:
                    # ties go to the lower particle index: look it up only on a tie
                    if d2 < best or order[k] < bi:
                        best = d2
                        bi = order[k]
                if d2 < h2:
                    if m < cap:
                        pair_i[base + m] = order[k]
                        pair_w[base + m] = kernel_w_q(kind, math.sqrt(d2) * inv_h, sigma)
                    m += 1
    return m, bi, best


@njit(cache=True)
def nearest_moving(q0, q1, q2, bk, qy):
    """Nearest present particle at weight ``qy.s`` to a point: ``(index, squared distance)``.

    The ring search of ``sph.nearest_one`` on bucketed positions (:class:`Buckets`) that are at
    most ``qy.skin`` from the particles' positions at ``s``: a particle in ring ``m >= 1`` is at
    least ``(m - 1) cs - skin`` away. Ties go to the lower particle index; ``(-1, inf)`` when no
    particle is present.
    """
    nx, ny, nz = bk.dims[0], bk.dims[1], bk.dims[2]
    ox, oy, oz = bk.origin[0], bk.origin[1], bk.origin[2]
    inv = 1.0 / bk.cs
    r = 1.0 - qy.s
    skin = qy.skin * (1.0 + SLACK) + SLACK * bk.cs  # pruning with slack (``sph.SLACK``)
    best = np.inf
    best_d = np.inf
    bi = -1
    if bk.cell_start[nx * ny * nz] == 0:
        return bi, best
    cx, cy, cz, m0, m_max = ring_bounds(q0, q1, q2, bk.origin, inv, bk.dims)
    for m in range(m0, m_max + 1):
        if m >= 1 and bi >= 0 and best_d < (m - 1) * bk.cs - skin:
            break
        for ix in range(max(cx - m, 0), min(cx + m, nx - 1) + 1):
            gx = axis_gap(q0, ox + ix * bk.cs, ox + (ix + 1) * bk.cs)
            ex = abs(ix - cx) == m
            for iy in range(max(cy - m, 0), min(cy + m, ny - 1) + 1):
                gy = axis_gap(q1, oy + iy * bk.cs, oy + (iy + 1) * bk.cs)
                if math.sqrt(gx * gx + gy * gy) - skin > best_d:
                    continue
                row = (ix * ny + iy) * nz
                full = ex or abs(iy - cy) == m
                for run in range(1 if full else 2):
                    za, zb = ring_run(cz, m, nz, full, run)
                    for iz in range(za, zb + 1):
                        gz = axis_gap(q2, oz + iz * bk.cs, oz + (iz + 1) * bk.cs)
                        if math.sqrt(gx * gx + gy * gy + gz * gz) - skin > best_d:
                            continue
                        for k in range(bk.cell_start[row + iz], bk.cell_start[row + iz + 1]):
                            if bk.check_flags and not _present(bk.sflag[k], qy.ok1, qy.ok2):
                                continue
                            dx = r * bk.sxa[k, 0] + qy.s * bk.sxb[k, 0] - q0
                            dy = r * bk.sxa[k, 1] + qy.s * bk.sxb[k, 1] - q1
                            dz = r * bk.sxa[k, 2] + qy.s * bk.sxb[k, 2] - q2
                            d2 = dx * dx + dy * dy + dz * dz
                            i = bk.order[k]
                            if d2 < best or (d2 == best and i < bi):
                                best = d2
                                best_d = math.sqrt(d2)
                                bi = i
    return bi, best


@njit(cache=True)
def _store_scan(pr, b, n_pairs, nearest, d2):
    """Bubble ``b``'s pair count, nearest particle and its squared distance into ``pr``
    (:class:`Pairs`). A call of its own, not inlined: numba (0.68) drops writes made inside a
    parallel loop into arrays of a named tuple (see the module docstring)."""
    pr.pair_n[b] = n_pairs
    pr.near[b] = nearest
    pr.near_d2[b] = d2


@njit(cache=True, parallel=True)
def scan(b0, b1, bx, qy, bk, pr):
    """Nearest particle and Eq. 5 kernel weights of each bubble ``b0 <= b < b1`` at weight ``s``.

    For bubble ``b`` the present particles ``i`` with ``|x_i(s) - x_b| < h`` and
    ``W(x_i - x_b, h)`` go to ``pair_i/pair_w[b * cap : b * cap + pair_n[b]]`` (in bucket order;
    ``pair_n[b] > cap`` means the slots overflowed: rescan with a larger ``cap``), and the nearest
    present particle to ``near[b]`` (ties to the lower index; -1 when there are no particles)
    with its squared distance to ``near_d2[b]``. The cells of a z-row within ``h + row_skin`` of
    the bubble hold every particle of the row within ``h``; when none of them holds a present
    particle within ``h`` the nearest comes from :func:`nearest_moving`.

    Args:
        b0, b1: The bubbles to scan.
        bx: Bubble positions, (>= b1, 3) m.
        qy: Blend weight, radius, skin, kernel and presence tests (:class:`Query`); the skin
            bounds every particle's distance from its bucketed position, ``row_skin`` that of a
            z-row's.
        bk: The buckets (:func:`bucket_moving`).
        pr: Outputs (:class:`Pairs`), for bubbles ``b0..b1``.
    """
    h = qy.h
    reach = h + qy.skin
    cap = pr.cap
    pair_i = pr.pair_i
    pair_w = pr.pair_w
    for b in prange(b0, b1):
        q0, q1, q2 = bx[b, 0], bx[b, 1], bx[b, 2]
        m, bi, best = _scan_one(q0, q1, q2, reach, bk, qy, pair_i, pair_w, b * cap, cap)
        if bi < 0 or best >= h * h:
            bi, best = nearest_moving(q0, q1, q2, bk, qy)
        _store_scan(pr, b, m, bi, best)


@njit(cache=True, parallel=True)
def blend_positions(xa, xb, s, out):
    """``out = (1 - s) xa + s xb``, (n, 3) m: the positions the scans compute, as they do."""
    r = 1.0 - s
    for i in prange(xa.shape[0]):
        for c in range(3):
            out[i, c] = r * xa[i, c] + s * xb[i, c]


@njit(cache=True, parallel=True)
def cell_shift(cell_start, order, x, ref, out):
    """Per cell of the buckets: the farthest any of its particles is from its reference position,
    ``max |x_i - ref_i|``, (n_cells,) m."""
    for c in prange(out.shape[0]):
        d2 = 0.0
        for k in range(cell_start[c], cell_start[c + 1]):
            i = order[k]
            d0 = x[i, 0] - ref[i, 0]
            d1 = x[i, 1] - ref[i, 1]
            d2_ = x[i, 2] - ref[i, 2]
            d2 = max(d2, d0 * d0 + d1 * d1 + d2_ * d2_)
        out[c] = math.sqrt(d2)


@njit(cache=True, inline="always")
def _line_max(src, dst, start, stride, n, w):
    """``dst[start + i stride] = max src[start + j stride]`` over ``|j - i| <= w`` (clipped at
    the line's ends), for the ``n`` cells of one line of the grid."""
    for i in range(n):
        lo = max(i - w, 0)
        hi = min(i + w, n - 1)
        m = src[start + lo * stride]
        for j in range(lo + 1, hi + 1):
            m = max(m, src[start + j * stride])
        dst[start + i * stride] = m


@njit(cache=True, parallel=True)
def dilate_cells(shift, nx, ny, nz, w, out):
    """``out[c] = max shift[c']`` over the cells ``c'`` within ``w`` cells of ``c`` along every
    axis (``(ix * ny + iy) * nz + iz``): with ``w`` at least one more than a scan's reach in
    cells, a query in cell ``c`` walks no particle of a cell beyond ``out[c]``'s. A separable
    max filter (z, then y, then x lines, each line on its own thread; the window clipped at the
    grid's faces), the same as ``scipy.ndimage.maximum_filter(..., mode="nearest")``, which
    runs on one thread and took 8 % of a frame of ``benchmarks/lagrangian_secondary.py``."""
    tmp = np.empty_like(shift)
    for row in prange(nx * ny):  # z lines: shift -> out
        _line_max(shift, out, row * nz, 1, nz, w)
    for line in prange(nx * nz):  # y lines: out -> tmp
        ix, iz = line // nz, line % nz
        _line_max(out, tmp, ix * ny * nz + iz, nz, ny, w)
    for line in prange(ny * nz):  # x lines: tmp -> out
        _line_max(tmp, out, line, ny * nz, nx, w)


@njit(cache=True, inline="always")
def _collect_one(q0, q1, q2, radius, grid, lst_i, base, lcap):
    """Every particle (present or not) whose reference position (``grid``, :class:`RefGrid`) is
    nearer than ``radius`` to a query, in bucket order, to ``lst_i[base:]`` (the first ``lcap``).
    Returns how many there are."""
    inv = 1.0 / grid.cs
    nx, ny, nz = grid.dims[0], grid.dims[1], grid.dims[2]
    ox, oy, oz = grid.origin[0], grid.origin[1], grid.origin[2]
    reach = radius * (1.0 + SLACK) + SLACK * grid.cs
    reach2 = reach * reach
    rad2 = radius * radius
    x0, x1 = axis_range(q0, reach, ox, inv, nx)
    y0, y1 = axis_range(q1, reach, oy, inv, ny)
    m = 0
    for ix in range(x0, x1 + 1):
        gx = axis_gap(q0, ox + ix * grid.cs, ox + (ix + 1) * grid.cs)
        for iy in range(y0, y1 + 1):
            gy = axis_gap(q1, oy + iy * grid.cs, oy + (iy + 1) * grid.cs)
            if gx * gx + gy * gy > reach2:
                continue
            z0, z1 = axis_range(q2, reach, oz, inv, nz)
            row = (ix * ny + iy) * nz
            for k in range(grid.cell_start[row + z0], grid.cell_start[row + z1 + 1]):
                dx = grid.x[k, 0] - q0
                dy = grid.x[k, 1] - q1
                dz = grid.x[k, 2] - q2
                if dx * dx + dy * dy + dz * dz < rad2:
                    if m < lcap:
                        lst_i[base + m] = grid.order[k]
                    m += 1
    return m


@njit(cache=True, parallel=True)
def scan_lists(b0, b1, bx, qy, bk, pr, xs, flag, shift, radius, grid, ls):
    """:func:`scan` from per-bubble candidate lists (Verlet lists), kept between steps.

    The lists are made on fixed reference positions of the particles (a generation): bubble
    ``b``'s list (slot ``slot[b]``) holds every particle whose reference position was nearer
    than ``lst_r`` to the bubble's position ``lst_x`` when it was made. A particle within ``h``
    of the bubble now is at most ``h + |x_b - lst_x| + d`` from ``lst_x`` by reference, ``d``
    its distance from its reference position, which :func:`cell_shift` bounds by cell and
    :func:`dilate_cells` over the cells that :func:`scan` walks from the bubble's (``shift``).
    So while
    ``h + |x_b - lst_x| + d < lst_r`` (with a hair of slack for rounding) the list holds every
    particle within ``h``; else (or ``lst_n < 0``) it is made again, radius ``radius``, from the
    reference grid ``grid``, and where even a new list is too short (``d`` near the skin) or
    longer than ``lcap`` (``lst_n > lcap``; the caller grows ``lcap``) the bubble is scanned from
    the buckets as :func:`scan` does. The pairs and the nearest particle are those of
    :func:`scan`, bit for bit, the pairs in list order (not bucket order); where no present
    particle is within ``h`` the nearest comes from :func:`nearest_moving`.

    Args:
        b0, b1, bx, qy, bk, pr: As :func:`scan`.
        xs: Particle positions at ``s`` (:func:`blend_positions`), (n, 3) m.
        flag: Presence flags by particle, (n,) int8 (read with ``check_flags``).
        shift: Per cell of the buckets, the farthest a particle of the cells that a query in it
            walks is from its reference position (:func:`cell_shift`, :func:`dilate_cells`),
            (n_cells,) m.
        radius: Radius of the lists made now, m (``h`` plus a skin).
        grid: The reference positions bucketed (:class:`RefGrid`).
        ls: The lists by slot (:class:`Lists`), updated.

    Returns:
        How many lists that were kept had to be made again or could not serve.
    """
    h = qy.h
    kind = qy.kind
    ok1 = qy.ok1
    ok2 = qy.ok2
    origin = bk.origin
    cs = bk.cs
    dims = bk.dims
    check_flags = bk.check_flags
    cap = pr.cap
    pair_i = pr.pair_i
    pair_w = pr.pair_w
    slot = ls.slot
    lcap = ls.lcap
    lst_i = ls.lst_i
    lst_n = ls.lst_n
    lst_x = ls.lst_x
    lst_r = ls.lst_r
    reach = h + qy.skin
    h2 = h * h
    inv_h = 1.0 / h
    sigma = kernel_sigma(kind, h)
    inv_cs = 1.0 / cs
    nx, ny, nz = dims[0], dims[1], dims[2]
    expired = 0
    for b in prange(b0, b1):
        q0, q1, q2 = bx[b, 0], bx[b, 1], bx[b, 2]
        sl = slot[b]
        base = sl * lcap
        cx = min(max(cell_coord(q0, origin[0], inv_cs), 0), nx - 1)
        cy = min(max(cell_coord(q1, origin[1], inv_cs), 0), ny - 1)
        cz = min(max(cell_coord(q2, origin[2], inv_cs), 0), nz - 1)
        d = shift[(cx * ny + cy) * nz + cz]
        n_l = lst_n[sl]
        if n_l >= 0 and n_l <= lcap:
            e0 = q0 - lst_x[sl, 0]
            e1 = q1 - lst_x[sl, 1]
            e2 = q2 - lst_x[sl, 2]
            moved = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if not ((h + moved + d) * (1.0 + 1e-9) < lst_r[sl]):
                n_l = -1
                expired += 1
        else:
            n_l = -1
        if n_l < 0:
            n_l = _collect_one(q0, q1, q2, radius, grid, lst_i, base, lcap)
            lst_n[sl] = n_l
            lst_x[sl, 0], lst_x[sl, 1], lst_x[sl, 2] = q0, q1, q2
            lst_r[sl] = radius
            if not ((h + d) * (1.0 + 1e-9) < radius):
                n_l = lcap + 1  # the particles moved too far for any list: from the buckets
        if n_l > lcap:
            m, bi, best = _scan_one(q0, q1, q2, reach, bk, qy, pair_i, pair_w, b * cap, cap)
        else:
            m = 0
            best = np.inf
            bi = -1
            p0 = b * cap
            for t in range(base, base + n_l):
                i = lst_i[t]
                if check_flags and not _present(flag[i], ok1, ok2):
                    continue
                dx = xs[i, 0] - q0
                dy = xs[i, 1] - q1
                dz = xs[i, 2] - q2
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best or (d2 == best and i < bi):
                    best = d2
                    bi = i
                if d2 < h2:
                    if m < cap:
                        pair_i[p0 + m] = i
                        pair_w[p0 + m] = kernel_w_q(kind, math.sqrt(d2) * inv_h, sigma)
                    m += 1
        if bi < 0 or best >= h2:
            bi, best = nearest_moving(q0, q1, q2, bk, qy)
        _store_scan(pr, b, m, bi, best)
    return expired


@njit(cache=True)
def compact_slots(n, status, slot, free, n_free):
    """Move the list slots of the bubbles with status 0 down as :func:`compact` moves the
    bubbles and put the others' on the free stack (run it before :func:`compact`).

    Returns:
        The new size of the free stack.
    """
    m = 0
    for b in range(n):
        if status[b] != ALIVE:
            free[n_free] = slot[b]
            n_free += 1
        else:
            slot[m] = slot[b]
            m += 1
    return n_free


@njit(cache=True)
def region_check(nb, pr, h, status, s, un, theta1, theta2, cnt):
    """Step 1: delete bubbles whose nearest particle is outside the small region; count ``n_i``.

    A live bubble whose nearest particle ``i`` has ``alpha_g >= theta1`` or ``c_g >= theta2`` at
    ``s``, or is no nearer than the kernel radius ``h`` (the bubble has left the liquid: it rose
    above the free surface, where no particle is), or does not exist, gets status 2; every other
    live bubble adds 1 to ``cnt[i]`` (``n_i``). ``pr`` is the scan (:class:`Pairs`), ``un`` the
    particles (:class:`Union`).

    Returns:
        The number deleted.
    """
    r = 1.0 - s
    h2 = h * h
    gone = 0
    for b in range(nb):
        if status[b] != ALIVE:
            continue
        i = pr.near[b]
        if i < 0 or pr.near_d2[b] >= h2:
            status[b] = DEL_REGION
            gone += 1
            continue
        ag, cg = _fractions_at(un, i, r, s)
        if _is_small(ag, cg, theta1, theta2):
            cnt[i] += 1
        else:
            status[b] = DEL_REGION
            gone += 1
    return gone


@njit(cache=True, parallel=True)
def estimate(b0, b1, status, volume, pr, est):
    """Eq. 5: ``a_i += sum_b V_b W(x_i - x_b, h)`` over the live bubbles ``b0 <= b < b1``.

    The particles are split into index ranges ``part_lo[p] <= i < part_lo[p + 1]``, summed in
    parallel, each over every bubble in order and then its pairs in order: every ``a_i`` adds its
    terms in bubble order whatever the split and the threads. Particles reached for the first time
    are marked and listed in ``touched[part_lo[p] : part_lo[p] + n_touched[p]]``.

    Args:
        b0, b1: The bubbles to add.
        status: Bubble status, (>= b1,) int8.
        volume: Bubble volumes, (>= b1,) m^3.
        pr: Pairs as :func:`scan` leaves them (``pair_n <= cap``).
        est: The estimate and the touched particles (:class:`Estimate`), updated.
    """
    a = est.a
    mark = est.mark
    touched = est.touched
    n_touched = est.n_touched
    n_parts = est.part_lo.shape[0] - 1
    for p in prange(n_parts):
        lo = est.part_lo[p]
        hi = est.part_lo[p + 1]
        t = lo + n_touched[p]
        for b in range(b0, b1):
            if status[b] != ALIVE:
                continue
            vb = volume[b]
            p0 = b * pr.cap
            for q in range(p0, p0 + pr.pair_n[b]):
                i = pr.pair_i[q]
                if i < lo or i >= hi:
                    continue
                a[i] += vb * pr.pair_w[q]
                if not mark[i]:
                    mark[i] = True
                    touched[t] = i
                    t += 1
        n_touched[p] = t - lo


@njit(cache=True)
def estimate_serial(b0, b1, status, volume, pr, est):
    """:func:`estimate` in one pass over the pairs, for one thread: the same sums in the same
    order and the same touched lists (each particle goes to the list of its range), bit for bit.

    :func:`estimate` reads every pair once per particle range; on one thread that is
    ``ESTIMATE_PARTS`` times the reading for nothing.
    """
    n_parts = est.part_lo.shape[0] - 1
    cap = pr.cap
    for b in range(b0, b1):
        if status[b] == ALIVE:
            vb = volume[b]
            for q in range(b * cap, b * cap + pr.pair_n[b]):
                i = pr.pair_i[q]
                est.a[i] += vb * pr.pair_w[q]
                if not est.mark[i]:
                    est.mark[i] = True
                    _touch(est, i, n_parts)


@njit(cache=True, inline="always")
def _touch(est, i, n_parts):
    """List particle ``i`` (:class:`Estimate`) as touched, in the list of its index range."""
    p = 0
    while p < n_parts - 1 and i >= est.part_lo[p + 1]:
        p += 1
    est.touched[est.part_lo[p] + est.n_touched[p]] = i
    est.n_touched[p] += 1


@njit(cache=True)
def volume_change(nb, near, status, volume, s, un, a, cnt):
    """Eq. 6: ``V_b += (alphabar_i - a_i) V_i / n_i`` for each live bubble with nearest particle i.

    ``alphabar_i`` is the particle's gas fraction and ``V_i`` its volume at ``s``, ``a_i`` the
    Eq. 5 estimate and ``n_i = cnt[i]`` (``un``: the particles, :class:`Union`). A bubble left
    with ``V_b <= 0`` gets status 1.

    Returns:
        The number deleted.
    """
    r = 1.0 - s
    gone = 0
    for b in range(nb):
        if status[b] != ALIVE:
            continue
        i = near[b]
        vi = _volume_at(un, i, r, s)
        ag = _blend(un.alpha_a, un.alpha_b, i, r, s)
        volume[b] += (ag - a[i]) * vi / cnt[i]
        if volume[b] <= 0.0:
            status[b] = DEL_VOLUME
            gone += 1
    return gone


@njit(cache=True)
def spawn_decisions(cand, n_cand, s, ok1, ok2, un, theta1, theta2, eps, min_volume, a, spawn_i,
                    spawn_v):  # fmt: skip
    """Eq. 7 and Eq. 8: the particles that spawn a bubble, in candidate order.

    A present small-region particle ``i`` with ``alphabar_i - a_i > eps alphabar_i`` (Eq. 7)
    spawns a bubble of volume ``(alphabar_i - a_i) V_i`` (Eq. 8) if that is at least
    ``min_volume`` (``un``: the particles, :class:`Union`; ``cand[:n_cand]``: the candidates).

    Returns:
        The number of spawns written to ``spawn_i`` (particle) and ``spawn_v`` (volume, m^3).
    """
    r = 1.0 - s
    m = 0
    for c in range(n_cand):
        i, ag, cg = _candidate_at(cand[c], un, ok1, ok2, r, s)
        if i < 0 or not _is_small(ag, cg, theta1, theta2):
            continue
        deficit = ag - a[i]
        if deficit > eps * ag:
            v = deficit * _volume_at(un, i, r, s)
            if v >= min_volume and v > 0.0:
                spawn_i[m] = i
                spawn_v[m] = v
                m += 1
    return m


@njit(cache=True)
def hysteresis_kinds(s, un, theta1, theta2, band, state, kind):
    """Each particle's category at ``s`` with hysteresis at ``theta1`` (persistent correction).

    A present particle with ``c_g >= theta2`` is large (and its state small). Else a particle
    whose state is small (0) turns medium only at ``alpha_g >= theta1 (1 + band)``, a medium one
    (1) turns small only below ``theta1 (1 - band)``; one without history (``UNKNOWN``) is
    medium at ``alpha_g >= theta1``. A particle absent at ``s`` is ``ABSENT`` and keeps its state.

    Args:
        s: Blend weight; ``un``: the particles (:class:`Union`).
        theta1, theta2: Category thresholds; ``band``: the hysteresis half-width, a fraction
            of ``theta1``.
        state: Per union particle, (n_u,) int8: ``UNKNOWN``, 0 small or 1 medium at the previous
            correction; updated.
        kind: Output, (n_u,) int8: ``SMALL``, ``MEDIUM``, ``LARGE`` or ``ABSENT``.
    """
    r = 1.0 - s
    ok1 = s < 0.5
    ok2 = s >= 0.5
    up = theta1 * (1.0 + band)
    down = theta1 * (1.0 - band)
    for i in range(state.shape[0]):
        if not _present(un.flag[i], ok1, ok2):
            kind[i] = ABSENT
            continue
        ag, cg = _fractions_at(un, i, r, s)
        if cg >= theta2:
            kind[i] = LARGE
            state[i] = 0
            continue
        st = state[i]
        if st == UNKNOWN:
            med = ag >= theta1
        elif st == 1:
            med = ag >= down
        else:
            med = ag >= up
        kind[i] = MEDIUM if med else SMALL
        state[i] = 1 if med else 0


@njit(cache=True)
def region_split(nb, pr, h, status, kind):
    """Step 1 of the persistent correction: :func:`region_check` with the reasons apart.

    A live bubble whose nearest particle is at least ``h`` away or absent (it left the liquid) or
    is large (``kind``, :func:`hysteresis_kinds`: the large-bubble / gas region) pops (status
    2); one whose nearest particle is medium merges into that particle's medium bubble
    (status 3). ``n_i`` is not counted (the persistent correction does not read it).

    Returns:
        ``(popped, merged)``: the numbers deleted for each reason.
    """
    h2 = h * h
    popped = 0
    merged = 0
    for b in range(nb):
        if status[b] != ALIVE:
            continue
        i = pr.near[b]
        if i < 0 or pr.near_d2[b] >= h2 or kind[i] == LARGE:
            status[b] = DEL_REGION
            popped += 1
        elif kind[i] == MEDIUM:
            status[b] = DEL_MERGED
            merged += 1
    return popped, merged


@njit(cache=True)
def rebalance_owners(nb, status, bx, pr, s, un, kind, min_volume, keep, cnt, owner):
    """Step 1b of the persistent correction: hand surplus bubbles to particles with none.

    ``owner[:nb]`` holds each bubble's nearest particle on entry (``near``). In bubble order, a
    live bubble whose owner has 2 or more live bubbles (counted as they change), or whose owner's
    gas is below ``keep`` (it would dissolve there), goes to the nearest of its scanned particles (``pr``: present, within ``h``; ties to the lower index)
    that is small (``kind``), has no bubble and has gas ``G_i = alphabar_i V_i > 0``,
    ``>= min_volume``: such a particle would spawn while another shared its gas, so one bubble
    and one particle each last instead. No bubble moves; the advection still follows ``near``.

    Args:
        nb: Bubbles ``0..nb``; ``status``: their status, (>= nb,) int8 (after
            :func:`region_split`).
        bx: Bubble positions, (>= nb, 3) m.
        pr: The scan at ``s`` (:class:`Pairs`, ``pair_n <= cap``).
        s: Blend weight; ``un``: the particles (:class:`Union`).
        kind: The particles' categories at ``s`` (:func:`hysteresis_kinds`), (n_u,) int8.
        min_volume: Smallest gas a receiving particle holds, m^3 (a spawn's smallest).
        keep: Gas below which an owner keeps no bubble, m^3 (``KEEP_FRACTION min_volume``).
        cnt: Per-particle scratch, (n_u,) integer, zero on entry and on return.
        owner: (>= nb,) int64, updated.

    A bubble that :func:`region_split` merged into a medium particle's bubble (status 3) is
    handed over the same way, and lives on (status 0) where a receiver is found. A bubble that
    would end (merged, or its owner's gas below ``keep``) and finds no particle without a bubble
    joins the nearest small particle with gas (``>= min_volume``) that has some: bubbles go
    where the gas is rather than end.

    Returns:
        ``(handed, revived)``: the bubbles handed over, and of them the merged ones that live on.
    """
    r = 1.0 - s
    for b in range(nb):
        if status[b] == ALIVE:
            cnt[owner[b]] += 1
    handed = 0
    revived = 0
    for b in range(nb):
        merged = status[b] == DEL_MERGED
        if status[b] != ALIVE and not merged:
            continue
        o = owner[b]
        g_o = _blend(un.alpha_a, un.alpha_b, o, r, s) * _volume_at(un, o, r, s)
        lost = merged or g_o <= 0.0 or g_o < keep  # it would end where it is
        if cnt[o] < 2 and not lost:
            continue  # its owner's only bubble, and the owner has gas to hold it
        base = b * pr.cap
        best = np.inf
        bi = -1
        best_any = np.inf
        bj = -1  # for a bubble that would end: the nearest small particle with gas, bubbles or not
        for j in range(min(pr.pair_n[b], pr.cap)):
            i = pr.pair_i[base + j]
            if kind[i] != SMALL or i == o:
                continue
            g = _blend(un.alpha_a, un.alpha_b, i, r, s) * _volume_at(un, i, r, s)
            if not (g > 0.0 and g >= min_volume):
                continue
            d2 = 0.0
            for c in range(3):
                d = r * un.xa[i, c] + s * un.xb[i, c] - bx[b, c]
                d2 += d * d
            if cnt[i] == 0 and (d2 < best or (d2 == best and i < bi)):
                best = d2
                bi = i
            if d2 < best_any or (d2 == best_any and i < bj):
                best_any = d2
                bj = i
        if bi < 0 and lost:
            bi = bj
        if bi >= 0:
            if merged:
                status[b] = ALIVE  # it lives on at the small particle instead of merging
                revived += 1
            else:
                cnt[owner[b]] -= 1
            cnt[bi] += 1
            owner[b] = bi
            handed += 1
    for b in range(nb):
        if status[b] == ALIVE:
            cnt[owner[b]] = 0
    return handed, revived


@njit(cache=True, inline="always")
def _sum_by_owner(nb, near, status, volume, vsum):
    """``vsum[i] +=`` the volume of each live bubble ``0..nb`` that belongs to particle
    ``near[b]`` (in bubble order: the sums do not depend on threads)."""
    for b in range(nb):
        if status[b] == ALIVE:
            vsum[near[b]] += volume[b]


@njit(cache=True)
def persistent_correction(nb, near, status, volume, s, un, cand, n_cand, kind, min_volume,
                          keep_volume, vsum, spawn_i, spawn_v):  # fmt: skip
    """The persistent correction: Eq. 1 on each small-region particle's local volume.

    After :func:`region_split` (and :func:`rebalance_owners`) every live bubble's particle
    ``i = near[b]`` (its owner) is a present small-region particle. With ``G_i = alphabar_i V_i`` (gas fraction and volume at ``s``) and
    ``S_i`` the sum of the volumes of the live bubbles whose nearest particle is ``i`` (summed in
    bubble order): where ``G_i > 0`` and ``G_i >= keep_volume`` those bubbles are scaled by
    ``G_i / S_i`` (they keep their shares of the particle's gas); elsewhere they dissolve
    (status 1), as does a bubble whose scaled volume underflows to 0. A present small-region
    candidate particle (``cand[:n_cand]``, in order) with ``S_i = 0`` and ``G_i >= min_volume``
    (and ``> 0``) spawns one bubble of ``G_i``; a smaller deficit is left for a later step.

    Args:
        nb: Bubbles ``0..nb`` (status, volume, owner particle).
        near: Owner particle per bubble (:func:`rebalance_owners`), (>= nb,) int64.
        status: Bubble status, (>= nb,) int8, updated.
        volume: Bubble volumes, (>= nb,) m^3, updated.
        s: Blend weight; ``un``: the particles (:class:`Union`).
        cand, n_cand: The particles that may spawn (``candidates``).
        kind: The particles' categories at ``s`` (:func:`hysteresis_kinds`), (n_u,) int8.
        min_volume: Smallest spawned bubble, m^3.
        keep_volume: A particle with less gas than this (m^3, at most ``min_volume``) keeps no
            bubble.
        vsum: Per-particle scratch, (n_u,) float64, zero on entry and on return.
        spawn_i, spawn_v: Outputs: particle and volume (m^3) of each spawn, (>= n_cand,).

    Returns:
        ``(dissolved, m)``: bubbles deleted because their particle has no gas, and spawns.
    """
    r = 1.0 - s
    ok1 = s < 0.5
    ok2 = s >= 0.5
    _sum_by_owner(nb, near, status, volume, vsum)
    dissolved = 0
    for b in range(nb):
        if status[b] != ALIVE:
            continue
        i = near[b]
        g = _blend(un.alpha_a, un.alpha_b, i, r, s) * _volume_at(un, i, r, s)
        v = volume[b] * (g / vsum[i]) if g > 0.0 and g >= keep_volume else 0.0
        if v > 0.0:
            volume[b] = v
        else:
            status[b] = DEL_VOLUME
            dissolved += 1
    m = 0
    for c in range(n_cand):
        i, ag, _cg = _candidate_at(cand[c], un, ok1, ok2, r, s)
        if i < 0 or vsum[i] != 0.0 or kind[i] != SMALL:
            continue
        g = ag * _volume_at(un, i, r, s)
        if g > 0.0 and g >= min_volume:
            spawn_i[m] = i
            spawn_v[m] = g
            m += 1
    for b in range(nb):
        if near[b] >= 0:
            vsum[near[b]] = 0.0
    return dissolved, m


@njit(cache=True)
def persistent_residual(nb, near, status, volume, m, spawn_i, spawn_v, s, un, cand, n_cand,
                        kind, vsum):  # fmt: skip
    """Eq. 1 per particle, ``sum_i |S_i - G_i| / sum_i G_i`` over the present small-region
    particles (``kind``, :func:`hysteresis_kinds`; ``G_i = alphabar_i V_i``, ``S_i`` the
    volume of the bubbles that belong to ``i``), right after :func:`persistent_correction`: the
    live bubbles ``0..nb`` belong to their owner ``near`` (:func:`rebalance_owners`), the ``m``
    spawned ones to the particle that spawned them.

    Live bubbles only belong to small-region particles with gas, all candidates
    (``cand[:n_cand]``), so the sums run over the candidates in index order (the normalisation
    of the grid's ``eulerian.kernels.eq1_residual``). ``vsum``: per-particle scratch, zero on
    entry and on return.

    Returns:
        ``(residual, gas)``: the residual (0 where there is no gas) and ``sum G_i``, m^3.
    """
    r = 1.0 - s
    ok1 = s < 0.5
    ok2 = s >= 0.5
    _sum_by_owner(nb, near, status, volume, vsum)
    for j in range(m):
        vsum[spawn_i[j]] += spawn_v[j]
    num = 0.0
    den = 0.0
    for c in range(n_cand):
        i, ag, _cg = _candidate_at(cand[c], un, ok1, ok2, r, s)
        if i >= 0 and kind[i] == SMALL:
            g = ag * _volume_at(un, i, r, s)
            num += abs(vsum[i] - g)
            den += g
    for b in range(nb):
        if near[b] >= 0:
            vsum[near[b]] = 0.0
    for j in range(m):
        vsum[spawn_i[j]] = 0.0
    return (num / den if den > 0.0 else 0.0), den


@njit(cache=True)
def reset(est, keep_marks):
    """Zero the estimate (:class:`Estimate`) of the touched particles and, unless
    ``keep_marks``, their marks and the touched lists."""
    for p in range(est.part_lo.shape[0] - 1):
        lo = est.part_lo[p]
        for t in range(lo, lo + est.n_touched[p]):
            i = est.touched[t]
            est.a[i] = 0.0
            if not keep_marks:
                est.mark[i] = False
        if not keep_marks:
            est.n_touched[p] = 0


@njit(cache=True)
def reset_counts(nb, near, cnt):
    """Zero ``n_i`` of every bubble's nearest particle."""
    for b in range(nb):
        i = near[b]
        if i >= 0:
            cnt[i] = 0


@njit(cache=True)
def place_spawned(n0, m, spawn_i, spawn_v, s, xa, xb, offset, use_offset, next_id, birth_time,
                  rows, status):  # fmt: skip
    """Append the ``m`` spawned bubbles at rows ``n0..n0+m`` of ``rows`` (:class:`BubbleRows`):
    at ``x_i(s)`` (+ ``offset`` rows), ids from ``next_id``, born at ``birth_time``, velocity 0
    until advected."""
    r = 1.0 - s
    for j in range(m):
        i = spawn_i[j]
        b = n0 + j
        for c in range(3):
            p = r * xa[i, c] + s * xb[i, c]
            if use_offset:
                p += offset[j, c]
            rows.bubble_x[b, c] = p
            rows.bubble_v[b, c] = 0.0
        rows.bubble_volume[b] = spawn_v[j]
        rows.bubble_id[b] = next_id + j
        rows.bubble_birth[b] = birth_time
        status[b] = ALIVE


@njit(cache=True)
def residual(cand, n_cand, mark, s, ok1, ok2, un, theta1, theta2, a):
    """Eq. 1 residual ``sum_i |alphabar_i - a_i| V_i / sum_i alphabar_i V_i`` over the present
    small-region particles.

    Every particle with gas is a candidate and every particle with ``a_i > 0`` is touched
    (marked), so the sums run over the candidates (gas present) and then the marked particles
    without gas, both in index order (not the touched lists' order, which follows the pairs').

    Returns:
        ``(residual, gas)``: the residual (0 where there is no gas) and ``sum alphabar_i V_i``
        over those particles, m^3.
    """
    r = 1.0 - s
    num = 0.0
    den = 0.0
    for c in range(n_cand):
        i, ag, cg = _candidate_at(cand[c], un, ok1, ok2, r, s)
        if i >= 0 and ag > 0.0 and _is_small(ag, cg, theta1, theta2):
            vi = _volume_at(un, i, r, s)
            num += abs(ag - a[i]) * vi
            den += ag * vi
    for i in range(un.alpha_a.shape[0]):
        if not mark[i]:
            continue
        ag, cg = _fractions_at(un, i, r, s)
        if ag == 0.0 and _is_small(ag, cg, theta1, theta2):
            num += a[i] * _volume_at(un, i, r, s)
    return (num / den if den > 0.0 else 0.0), den


@njit(cache=True)
def residual_by_kind(cand, n_cand, mark, s, un, kind, a):
    """:func:`residual` with the small region given by ``kind`` (:func:`hysteresis_kinds`, the
    persistent correction's categories) instead of the plain thresholds; same sums, same order.

    Returns:
        ``(residual, gas)`` as :func:`residual`.
    """
    r = 1.0 - s
    num = 0.0
    den = 0.0
    for c in range(n_cand):
        i = cand[c]
        if kind[i] != SMALL:
            continue
        ag = _blend(un.alpha_a, un.alpha_b, i, r, s)
        if ag > 0.0:
            vi = _volume_at(un, i, r, s)
            num += abs(ag - a[i]) * vi
            den += ag * vi
    for i in range(un.alpha_a.shape[0]):
        if mark[i] and kind[i] == SMALL and _blend(un.alpha_a, un.alpha_b, i, r, s) == 0.0:
            num += a[i] * _volume_at(un, i, r, s)
    return (num / den if den > 0.0 else 0.0), den


@njit(cache=True, parallel=True)
def advect(nb, status, s, dt, sph_mode, pr, un, bubble_x, bubble_v):
    """Step 5: ``x_b += dt u_b`` (forward Euler), ``bubble_v = u_b``.

    ``u_b`` is the advecting velocity of the bubble's nearest particle at ``s`` or, with
    ``sph_mode``, the Shepard-normalised SPH interpolation
    ``sum_j V_j u_j W_bj / sum_j V_j W_bj`` over the bubble's pairs (the nearest particle's where
    it has none). ``pr``: the scan (:class:`Pairs`); ``un``: the particles (:class:`Union`).
    """
    r = 1.0 - s
    for b in prange(nb):
        if status[b] != ALIVE:
            continue
        i = pr.near[b]
        u0 = r * un.ua[i, 0] + s * un.ub[i, 0]
        u1 = r * un.ua[i, 1] + s * un.ub[i, 1]
        u2 = r * un.ua[i, 2] + s * un.ub[i, 2]
        if sph_mode:
            wsum = 0.0
            v0 = 0.0
            v1 = 0.0
            v2 = 0.0
            p0 = b * pr.cap
            for p in range(p0, p0 + pr.pair_n[b]):
                j = pr.pair_i[p]
                w = _volume_at(un, j, r, s) * pr.pair_w[p]
                wsum += w
                v0 += w * (r * un.ua[j, 0] + s * un.ub[j, 0])
                v1 += w * (r * un.ua[j, 1] + s * un.ub[j, 1])
                v2 += w * (r * un.ua[j, 2] + s * un.ub[j, 2])
            if wsum > 0.0:
                u0, u1, u2 = v0 / wsum, v1 / wsum, v2 / wsum
        bubble_x[b, 0] += dt * u0
        bubble_x[b, 1] += dt * u1
        bubble_x[b, 2] += dt * u2
        bubble_v[b, 0] = u0
        bubble_v[b, 1] = u1
        bubble_v[b, 2] = u2


@njit(cache=True)
def compact(n, status, rows):
    """Drop the bubbles (:class:`BubbleRows`) with a status other than 0, keeping the order of the
    rest.

    Returns:
        The number kept (now rows ``0..kept``).
    """
    m = 0
    for b in range(n):
        if status[b] != ALIVE:
            continue
        if m != b:
            rows.bubble_id[m] = rows.bubble_id[b]
            for c in range(3):
                rows.bubble_x[m, c] = rows.bubble_x[b, c]
                rows.bubble_v[m, c] = rows.bubble_v[b, c]
            rows.bubble_volume[m] = rows.bubble_volume[b]
            rows.bubble_birth[m] = rows.bubble_birth[b]
        status[m] = ALIVE
        m += 1
    return m


@njit(cache=True)
def compact_pairs(n, status, pr):
    """Move the scan results (:class:`Pairs`) of the bubbles with status 0 down as
    :func:`compact` moves the bubbles (run it before :func:`compact`, which resets the
    statuses)."""
    m = 0
    for b in range(n):
        if status[b] != ALIVE:
            continue
        if m != b:
            q0 = b * pr.cap
            t0 = m * pr.cap
            for q in range(pr.pair_n[b]):
                pr.pair_i[t0 + q] = pr.pair_i[q0 + q]
                pr.pair_w[t0 + q] = pr.pair_w[q0 + q]
            pr.pair_n[m] = pr.pair_n[b]
            pr.near[m] = pr.near[b]
            pr.near_d2[m] = pr.near_d2[b]
        m += 1


@njit(cache=True)
def medium_births(prev_id, prev_birth, pid_sorted, time, birth):
    """Birth times of medium bubbles: a particle that was medium at the previous written frame
    keeps its bubble's birth, a new one is born at ``time``.

    Args:
        prev_id: Previous frame's medium particle ids, ascending, (m0,) int64.
        prev_birth: Their bubbles' birth times, (m0,) s.
        pid_sorted: This frame's medium particle ids, ascending, (m,) int64.
        time: This frame's time, s.
        birth: Output, (m,) s.
    """
    j = 0
    n0 = prev_id.shape[0]
    for q in range(pid_sorted.shape[0]):
        p = pid_sorted[q]
        while j < n0 and prev_id[j] < p:
            j += 1
        birth[q] = prev_birth[j] if j < n0 and prev_id[j] == p else time
