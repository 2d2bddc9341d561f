"""The scan workspace of the Lagrangian model: scratch arrays and candidate-list bookkeeping.

None of this changes the model (``model``): it is where one secondary step keeps what it found
and what the next can reuse.

- :class:`ScanWorkspace`: reusable scratch arrays, Eq. 5's estimate and touched lists per
  particle, each bubble's scan (nearest particle and kernel weights, ``kernels.Pairs``), and the
  scan of bubbles (``kernels.scan`` or ``kernels.scan_lists``);
- :class:`CandidateLists`: each bubble's candidate list (a Verlet list: the particles within
  ``h (1 + LIST_SKIN)`` of it on reference positions), kept over steps and frames while the
  particles keep their indices, with the list slots that follow the bubbles through compaction.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from vfbubbles.core import sph
from vfbubbles.models.lagrangian import kernels as k
from vfbubbles.models.lagrangian.segment import Segment

#: Particle index ranges that Eq. 5 is summed over in parallel (``kernels.estimate``).
ESTIMATE_PARTS = 2

#: Skin of the bubbles' candidate lists (``kernels.scan_lists``) as a fraction of h: a list
#: serves until its bubble and the particles together moved this far.
LIST_SKIN = 0.15

#: Pair slots per bubble to start with (grown when a bubble has more).
PAIR_CAP = 64

#: Particles per candidate list to start with (grown when a list has more).
LIST_CAP = 96

#: Fewest rows a per-bubble scratch array or the list slots start with.
MIN_ROWS = 1024

#: Geometric growth of the per-bubble scratch and of the list slots.
GROWTH = 1.5

#: Slack on a grown pair or list capacity: ``int(longest * CAP_GROWTH) + CAP_EXTRA``.
CAP_GROWTH, CAP_EXTRA = 1.25, 8

#: Many lists expired in one scan (more than this, or a quarter of the scanned): take new
#: reference positions at the next scan.
EXPIRED_MIN = 64


class CandidateLists:
    """Each bubble's candidate list (``kernels.Lists``), by list slot.

    Attributes:
        lcap: Particles per list.
        lst_i: Particles of each list, (slots * lcap,) int32.
        lst_n: Length of each list, -1 for none, (slots,) int64.
        lst_x: Bubble position the list was made at, (slots, 3) float64, m.
        lst_r: Radius the list was made with, (slots,) float64, m.
        slot: List slot of each bubble, (>= n_slotted,) int64.
        free: Free slots (a stack, ``free[:n_free]``), int64.
        n_slotted: Bubbles ``0..n_slotted`` have slots.
        owner: The ``SmallBubbles`` the slots belong to (None: none yet).
        seg: The segment whose particle indices the lists use.
        ref: Reference particle positions of the lists, (n, 3) float64, m.
        grid: The reference positions bucketed (``kernels.RefGrid``).
        stale: Take new reference positions at the next scan.
    """

    def __init__(self) -> None:
        self.new_lists(0, LIST_CAP)
        self.slot = np.zeros(0, np.int64)
        self.free = np.zeros(0, np.int64)
        self.n_free = 0
        self.n_slotted = 0
        self.owner = None
        self.seg: Segment | None = None
        self.ref = np.zeros((0, 3))
        self.grid: k.RefGrid | None = None
        self.stale = False
        self._xs_key: tuple | None = None  # (segment, s) of _xs and _shift
        self._xs = np.zeros((0, 3))
        self._shift = np.zeros(0)

    def arrays(self) -> k.Lists:
        """The lists as ``kernels.scan_lists`` reads them."""
        return k.Lists(self.slot, self.lcap, self.lst_i, self.lst_n, self.lst_x, self.lst_r)

    def new_lists(self, n_slots: int, lcap: int) -> None:
        """Room for ``n_slots`` lists of ``lcap`` particles (slot numbers kept), all empty."""
        self.lcap = lcap
        self.lst_i = np.empty(n_slots * lcap, np.int32)
        self.lst_n = np.full(n_slots, -1, np.int64)
        self.lst_x = np.zeros((n_slots, 3))
        self.lst_r = np.zeros(n_slots)

    def forget(self) -> None:
        """The slots no longer follow the bubbles: the next scan starts over."""
        self.owner = None

    def slots_for(self, small, n: int) -> None:
        """A list slot for each of the first ``n`` bubbles of ``small``; new slots hold no list.

        Slots follow the bubbles through :meth:`compact`; a new set of bubbles (another
        ``SmallBubbles``) starts over.
        """
        if self.owner is not small:
            self.owner = small
            self.n_slotted = 0
            self.n_free = 0
            self.new_lists(0, self.lcap)
        have = self.n_slotted
        if n <= have:
            return
        need = n - have
        if self.n_free < need:
            self._more_slots(need)
        if self.slot.shape[0] < n:
            slot = np.empty(max(n, int(GROWTH * self.slot.shape[0]), MIN_ROWS), np.int64)
            slot[:have] = self.slot[:have]
            self.slot = slot
        top = self.n_free
        taken = self.free[top - need : top]
        self.slot[have:n] = taken
        self.lst_n[taken] = -1
        self.n_free = top - need
        self.n_slotted = n

    def _more_slots(self, need: int) -> None:
        """More list slots, the lists kept; the new slots go on the free stack."""
        old = self.lst_n.shape[0]
        size = max(old + need - self.n_free, int(GROWTH * old), MIN_ROWS)
        lst = (self.lst_i, self.lst_n, self.lst_x, self.lst_r)
        self.new_lists(size, self.lcap)
        self.lst_i[: old * self.lcap] = lst[0]
        for new, prev in zip((self.lst_n, self.lst_x, self.lst_r), lst[1:], strict=True):
            new[:old] = prev
        free = np.empty(size, np.int64)
        free[: self.n_free] = self.free[: self.n_free]
        free[self.n_free : self.n_free + size - old] = np.arange(size - 1, old - 1, -1)
        self.free, self.n_free = free, self.n_free + size - old

    def compact(self, small, n: int, status: np.ndarray) -> None:
        """Move the slots as ``kernels.compact`` moves the first ``n`` bubbles (call it first)."""
        if self.owner is small and self.n_slotted == n:
            self.n_free = int(k.compact_slots(n, status, self.slot, self.free, self.n_free))
        else:
            self.forget()

    def positions(
        self, seg: Segment, s: float, work: ScanWorkspace
    ) -> tuple[np.ndarray, np.ndarray]:
        """The particles at ``s`` and, per cell of the buckets, how far they (and those of the
        cells a scan from there walks) are from their reference positions
        (``kernels.cell_shift``, ``dilate_cells``).

        The lists index the particles of a segment; the next segment (starting at the frame the
        other ended at) keeps the indices, and the lists, where no particle left in between
        (``Segment.keeps_order``; those that entered come last). Else, or when many lists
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
            xs = work.buf("xs", (n, 3), np.float64)
            k.blend_positions(seg.xa, seg.xb, s, xs)
        old = self.seg
        same = old is seg or (old is not None and seg.a is old.b and old.keeps_order())
        shift = work.buf("shift", int(np.prod(seg.bk.dims)), np.float64)
        if same and not self.stale:
            self._shift_since_reference(seg, s, xs, shift, work)
        else:
            self._new_reference(seg, xs, shift, work.cell_factor)
        self.seg = seg
        self._xs_key, self._xs, self._shift = (seg, s), xs, shift
        return xs, shift

    def _shift_since_reference(
        self, seg: Segment, s: float, xs: np.ndarray, shift: np.ndarray, work: ScanWorkspace
    ) -> None:
        """``shift``: per cell, the farthest the particles a scan from it walks moved since the
        reference positions."""
        n = seg.n
        if self.ref.shape[0] < n:
            # particles that entered since the reference (only in B, at the end): on no list,
            # so infinitely far from a reference position; the scan takes the buckets wherever
            # they are near
            extra = np.full((n - self.ref.shape[0], 3), np.inf)
            self.ref = np.concatenate([self.ref, extra])
        bk = seg.bk
        cells = work.buf("cells", shift.shape[0], np.float64)
        k.cell_shift(bk.cell_start, bk.order, xs, self.ref, cells)
        # the cells a scan walks: its reach (h plus the buckets' skin, with slack) in cells
        reach = seg.h(s) + seg.buckets(s)
        w = math.ceil(reach * (1.0 + 1e-6) / bk.cs) + 1
        nx, ny, nz = (int(d) for d in bk.dims)
        k.dilate_cells(cells, nx, ny, nz, w, shift)

    def _new_reference(
        self, seg: Segment, xs: np.ndarray, shift: np.ndarray, cell_factor: float
    ) -> None:
        """The current positions become the reference, bucketed; every list is made again."""
        n = seg.n
        self.ref = ref = xs.copy()
        self.stale = False
        shift[:] = 0.0
        if self.lst_n.shape[0]:
            self.lst_n[:] = -1
        lo, hi = np.zeros(3), np.zeros(3)
        if n:  # NumPy's axis-0 min and max of (n, 3) took 13 % of a benchmark frame
            sph.bounds(ref, lo, hi)
        radius = seg.h_max * (1.0 + LIST_SKIN)
        origin, cs, dims = sph.layout_from_bounds(lo, hi, n, radius * cell_factor)
        n_cells = int(np.prod(dims))
        bk = k.Buckets(origin, cs, dims, np.empty(n_cells + 1, np.int64), np.empty(n, np.int64),
                       np.empty((n, 3)), np.empty((n, 3)), np.empty(n, np.int8), False,
                       np.empty(int(dims[0] * dims[1])))  # fmt: skip
        k.bucket_moving(ref, ref, seg.flag, 0.0, 0.0, 0.0, np.empty(n, np.int64), bk)
        self.grid = k.RefGrid(origin, cs, dims, bk.cell_start, bk.sxa, bk.order)


class ScanWorkspace:
    """Scratch of the secondary steps: per-particle Eq. 5 state, per-bubble scans, buffers.

    Attributes:
        kernel: ``sph`` kernel code of Eq. 5.
        cell_factor: Bucket cell edge as a fraction of the search reach ``h + skin``.
        use_lists: Scan from the candidate lists (``lists``; default off); never with ``sph_velocity``,
            whose sums follow the pair order.
        list_min_bubbles: Scans of fewer bubbles read the buckets.
        lists: The candidate lists.
        n_u: Particles the per-particle arrays are set up for.
        a: Eq. 5's estimate, (>= n_u,) float64; 0 between steps but where ``held``.
        mark: Whether a bubble reached the particle, (>= n_u,) bool.
        cnt: ``n_i``, the bubbles whose nearest particle is ``i``, (>= n_u,) int32.
        vsum: Per-particle bubble volume of the persistent correction, (>= n_u,) float64, m^3;
            0 between kernel calls.
        touched, part_lo, n_touched: The reached particles per range (``kernels.Estimate``).
        cap: Pair slots per bubble.
        status: Bubble status codes, (>= nb,) int8.
        near, near_d2, pair_n, pair_i, pair_w: Each bubble's scan (``kernels.Pairs``).
        carry: ``(frame data, bubbles, n)`` the last output test's scan is valid for, or None.
        held: The estimate, marks and touched lists hold the output test's Eq. 5 of the carried
            bubbles (``LagrangianBubbleModel.settle``), for the next step.
    """

    def __init__(self, kernel: int, sph_velocity: bool, list_min_bubbles: int) -> None:
        self.kernel = kernel
        self.sph_velocity = sph_velocity
        self.cell_factor = 0.5
        # Off by default: on benchmarks/lagrangian_secondary.py (200,000 particles, 3,000 small
        # bubbles) the lists' upkeep (reference buckets, per-cell shifts and their dilation)
        # cost more than the scans they save: 49 against 115 ms a frame; on the soap demo's
        # flows (8,000 and 64,000 particles) 4.1 against 4.8 s and 3.8 against 4.5 s a run,
        # the same outputs (2026-12-22)
        self.use_lists = False
        self.list_min_bubbles = list_min_bubbles
        self.lists = CandidateLists()
        self._bufs: dict[str, np.ndarray] = {}
        self._flag0 = np.zeros(0, np.int8)
        self.n_u = 0
        self.a = np.zeros(0)
        self.mark = np.zeros(0, bool)
        self.cnt = np.zeros(0, np.int32)
        self.vsum = np.zeros(0)
        self.touched = np.zeros(0, np.int64)
        self.part_lo = np.zeros(ESTIMATE_PARTS + 1, np.int64)
        self.n_touched = np.zeros(ESTIMATE_PARTS, np.int64)
        self.cap = PAIR_CAP
        self.status = self.near = self.near_d2 = self.pair_n = None
        self.pair_i = self.pair_w = None
        self.carry: tuple | None = None
        self.held = False

    # -- buffers -------------------------------------------------------------------------------

    def buf(self, name: str, shape, dtype) -> np.ndarray:
        """A reusable scratch array of at least ``shape`` (first axis grown geometrically)."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        a = self._bufs.get(name)
        if a is None or a.dtype != dtype or a.shape[0] < shape[0] or a.shape[1:] != shape[1:]:
            rows = max(shape[0], int(1.25 * a.shape[0]) if a is not None else 0)
            a = np.empty((rows, *shape[1:]), dtype)
            self._bufs[name] = a
        return a[: shape[0]]

    def zeros_flag(self, n: int) -> np.ndarray:
        """``n`` presence flags, all ``BOTH`` (int8 zeros; not to be written)."""
        if self._flag0.shape[0] < n:
            self._flag0 = np.zeros(n, np.int8)
        return self._flag0[:n]

    def reserve_particles(self, n: int) -> None:
        """Estimate, marks, counts and touched lists for ``n`` particles, all zero (or, with a
        held estimate, as the output test left them: same particles)."""
        if self.held:
            return
        if self.a.shape[0] < n:
            self.a = np.zeros(n)
            self.mark = np.zeros(n, bool)
            self.cnt = np.zeros(n, np.int32)
            self.touched = np.zeros(n, np.int64)
        if self.vsum.shape[0] < n:
            self.vsum = np.zeros(n)
        self.n_u = n
        # Eq. 5 sums run over ESTIMATE_PARTS fixed particle ranges (deterministic lists).
        self.part_lo = (n * np.arange(ESTIMATE_PARTS + 1, dtype=np.int64)) // ESTIMATE_PARTS
        self.n_touched = np.zeros(ESTIMATE_PARTS, np.int64)

    def reserve_bubbles(self, n: int, keep: int = 0) -> None:
        """Per-bubble scratch with room for ``n`` bubbles, keeping the first ``keep`` rows."""
        for name, dtype in (("status", np.int8), ("near", np.int64), ("near_d2", np.float64),
                            ("pair_n", np.int64)):  # fmt: skip
            old = getattr(self, name)
            if old is None or old.shape[0] < n:
                size = max(n, int(GROWTH * (0 if old is None else old.shape[0])), MIN_ROWS)
                new = np.empty(size, dtype)
                if old is not None and keep:
                    new[:keep] = old[:keep]
                setattr(self, name, new)
        self.reserve_pairs(n, self.cap, keep)

    def reserve_pairs(self, n: int, cap: int, keep: int = 0) -> None:
        """Pair slots for ``n`` bubbles of ``cap`` each, keeping those of the first ``keep``."""
        old_i, old_w, old_cap = self.pair_i, self.pair_w, self.cap
        if old_i is not None and cap == old_cap and old_i.shape[0] >= n * cap:
            return
        size = max(n * cap, int(GROWTH * (0 if old_i is None else old_i.shape[0])), MIN_ROWS * cap)
        new_i = np.empty(size, np.int32)
        new_w = np.empty(size, np.float64)
        if old_i is not None and keep:
            if cap == old_cap:
                new_i[: keep * cap] = old_i[: keep * cap]
                new_w[: keep * cap] = old_w[: keep * cap]
            else:
                ni = new_i[: keep * cap].reshape(keep, cap)
                nw = new_w[: keep * cap].reshape(keep, cap)
                ni[:, :old_cap] = old_i[: keep * old_cap].reshape(keep, old_cap)
                nw[:, :old_cap] = old_w[: keep * old_cap].reshape(keep, old_cap)
        self.pair_i, self.pair_w, self.cap = new_i, new_w, cap

    # -- the kernels' argument groups ----------------------------------------------------------

    def pairs(self) -> k.Pairs:
        """The bubbles' scans as the kernels read them."""
        return k.Pairs(self.cap, self.pair_i, self.pair_w, self.pair_n, self.near, self.near_d2)

    def estimate_arrays(self) -> k.Estimate:
        """Eq. 5's estimate and touched lists as the kernels read them."""
        return k.Estimate(self.a, self.mark, self.touched, self.part_lo, self.n_touched)

    # -- Eq. 5 ---------------------------------------------------------------------------------

    def estimate(self, b0: int, b1: int, volume: np.ndarray) -> None:
        """Eq. 5 over bubbles ``b0..b1`` (volumes ``volume``, m^3) into the estimate."""
        # the one-pass kernel gives the same sums and lists; the split one pays off on threads
        fn = k.estimate_serial if numba.get_num_threads() == 1 else k.estimate
        fn(b0, b1, self.status, volume, self.pairs(), self.estimate_arrays())

    def reset(self, keep_marks: bool) -> None:
        """Zero the estimate of the touched particles (and their marks, unless ``keep_marks``)."""
        k.reset(self.estimate_arrays(), keep_marks)

    def drop_held(self) -> None:
        """Zero the estimate and marks that the output test left for the next step."""
        if self.held:
            self.reset(False)
            self.held = False

    # -- the scan ------------------------------------------------------------------------------

    def begin(self, seg: Segment, s: float, nb: int) -> float:
        """Buckets at ``s`` and scratch for ``nb`` bubbles, all alive; returns the skin, m."""
        skin = seg.buckets(s)
        self.reserve_bubbles(nb)
        self.status[:nb] = k.ALIVE
        return skin

    def scan(self, seg: Segment, s: float, b0: int, b1: int, skin: float, small) -> None:
        """Scan bubbles ``b0..b1`` of ``small`` at ``s`` (``kernels.scan``, or ``scan_lists``
        where the bubbles keep candidate lists), growing the pair slots and scanning again where
        a bubble has more pairs than slots."""
        lists = self.use_lists and not self.sph_velocity
        if lists:
            self.lists.slots_for(small, b1)
            # a few bubbles (those just spawned, which have no lists yet) are scanned from the
            # buckets: the particles' shifts cost more than the lists would save
            lists = b1 - b0 >= self.list_min_bubbles
        if lists:
            xs, shift = self.lists.positions(seg, s, self)
        qy = k.Query(s, seg.h(s), skin, self.kernel, s < 0.5, s >= 0.5)
        while True:
            if lists:
                self._scan_lists(seg, qy, b0, b1, small.bubble_x, xs, shift)
            else:
                k.scan(b0, b1, small.bubble_x, qy, seg.bk, self.pairs())
            most = int(self.pair_n[b0:b1].max()) if b1 > b0 else 0
            if most <= self.cap:
                return
            self.reserve_pairs(small.capacity, int(most * CAP_GROWTH) + CAP_EXTRA, b0)

    def _scan_lists(self, seg: Segment, qy: k.Query, b0: int, b1: int, bx: np.ndarray,
                    xs: np.ndarray, shift: np.ndarray) -> None:  # fmt: skip
        """One ``kernels.scan_lists`` pass, and the lists' upkeep after it."""
        ls = self.lists
        radius = qy.h + LIST_SKIN * seg.h_max
        expired = k.scan_lists(b0, b1, bx, qy, seg.bk, self.pairs(), xs, seg.flag, shift, radius,
                               ls.grid, ls.arrays())  # fmt: skip
        # many lists expired: the particles left their reference positions behind, so the next
        # scan takes new ones (and makes every list again)
        if expired > max(EXPIRED_MIN, (b1 - b0) // 4):
            ls.stale = True
        longest = int(ls.lst_n[ls.slot[b0:b1]].max()) if b1 > b0 else 0
        if longest > ls.lcap:  # room for every list, all made again
            ls.new_lists(ls.lst_n.shape[0], int(longest * CAP_GROWTH) + CAP_EXTRA)

    def compact(self, small, n: int) -> None:
        """Drop the first ``n`` bubbles of ``small`` whose status is not alive, list slots with
        them (``kernels.compact``)."""
        status = self.status
        self.lists.compact(small, n, status)
        small.n = int(k.compact(n, status, small.rows()))
        self.lists.n_slotted = small.n
