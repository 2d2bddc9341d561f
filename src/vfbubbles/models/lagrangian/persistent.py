"""The Lagrangian model with the persistent correction (``LagrangianParams.correction``).

Each small bubble belongs to its nearest particle, the paper's Lagrangian local volume. Every
secondary step, after the region test (popped: gas or large region, or no particle within
``h``; merged: its particle is medium), ownership is rebalanced without moving a bubble: in
bubble order, a bubble whose particle has two or more, or that would merge, is handed to the
nearest small particle within ``h`` that has gas (at least ``min_volume``) and no bubble
(``kernels.rebalance_owners``;
else bubbles hop between nearest particles as the flow shuffles them, leaving one particle two
and another none, which spawns while the surplus shrinks). Then the bubbles of each small-region particle are scaled
together to ``alphabar_i V_i`` (Eq. 1 on the particle's local volume), a particle whose gas is
gone keeps no bubble (dissolved: below ``KEEP_FRACTION min_volume``), and a particle with gas
and no bubble spawns one of its gas (when at least ``min_volume``; smaller deficits are carried).
Eq. 5 is evaluated only as the diagnostic ``eq5_l1``. The written frame gets one more
correction, so the written bubbles hold Eq. 1. Categories have hysteresis at ``theta1``
(``models.base.HYSTERESIS_BAND``), by particle id.

``LagrangianBubbleModel(phases, params)`` builds this class when ``params.correction`` is
``"persistent"``; it overrides :meth:`step` and :meth:`settle` and shares everything else.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vfbubbles.core.categories import BubbleKind
from vfbubbles.models.base import HYSTERESIS_BAND, StepCounts
from vfbubbles.models.lagrangian import kernels as k
from vfbubbles.models.lagrangian.model import (
    KEEP_FRACTION,
    LagrangianBubbleModel,
    LagrangianStep,
    worst_of,
)
from vfbubbles.models.lagrangian.segment import FrameData, Segment
from vfbubbles.models.size_law import SIZE_LAW_JITTER, SizeLaw, split


class PersistentLagrangianModel(LagrangianBubbleModel):
    """:class:`~vfbubbles.models.lagrangian.model.LagrangianBubbleModel` with the persistent
    correction (see the module docstring).

    Attributes:
        owner_ids: After each written frame (:meth:`settle`), the id of the particle each small
            bubble belongs to, row by row, (n,) int64; in each ``on_step`` view as
            ``bubbles["owner"]``.
    """

    owner_ids: np.ndarray = np.zeros(0, np.int64)

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # particle id -> (bubble id, birth s) of its medium bubble: the id and age it carries
        # from small (the largest bubble merged as it turned medium) to small again
        self.identity: dict[int, tuple[int, float]] = {}

    def step(
        self, seg: Segment, s: float, dt: float, counts: StepCounts, advect: bool = True,
        on_step: Callable[[LagrangianStep, float], None] | None = None,
    ) -> float:  # fmt: skip
        """One secondary step at weight ``s`` of ``seg`` for ``dt`` s: the scan, :meth:`correct`,
        Eq. 5's distance (``eq5_l1``), the advection (with ``advect``).

        Returns:
            The Eq. 1 residual right after the correction (with the spawned bubbles).
        """
        w = self.work
        nb = self.small.n
        skin = w.begin(seg, s, nb)
        self._scan_or_reuse(seg, s, nb, skin)
        time = (1.0 - s) * seg.t_a + s * seg.t_b
        res, _, m = self.correct(seg, s, nb, counts, time, skin)
        n_all = nb + m
        w.estimate(0, n_all, self.small.bubble_volume)  # Eq. 5, the diagnostic only
        l1, _ = k.residual_by_kind(seg.cand, seg.n_cand, w.mark, s, seg.union, seg.kind, w.a)
        view = None
        if on_step is not None:
            view = self._step_view(seg, s, n_all, time)
            view.bubbles["owner"] = self._owner_ids(seg, nb, m)
        w.reset(False)
        if advect:
            self._advect(seg, s, dt, n_all)
        w.compact(self.small, n_all)
        counts.eq5_l1 = worst_of(counts.eq5_l1, l1)
        if view is not None:
            view.eq1_residual = res
            on_step(view, res)
        return res

    def correct(
        self, seg: Segment, s: float, nb: int, counts: StepCounts, time: float, skin: float
    ) -> tuple[float, float, int]:
        """The persistent correction at ``s`` of the ``nb`` scanned bubbles: the region test
        (popped, merged), each small-region particle's bubbles scaled to its gas (dissolved
        where it has none), a bubble spawned at each particle with gas and no bubble (rows
        ``nb..nb+m``, scanned); counted in ``counts``.

        Returns:
            ``(eq1_residual, small-region gas volume m^3, m spawned)``.
        """
        p, w, b = self.params, self.work, self.small
        k.hysteresis_kinds(s, seg.union, p.theta1, p.theta2, HYSTERESIS_BAND, seg.state,
                           seg.kind)  # fmt: skip
        pr = w.pairs()
        popped, merged = k.region_split(nb, pr, seg.h(s), w.status, seg.kind)
        keep = KEEP_FRACTION * self.min_volume
        owner = w.buf("owner", max(nb, 1), np.int64)
        owner[:nb] = w.near[:nb]
        _, revived = k.rebalance_owners(nb, w.status, b.bubble_x, pr, s, seg.union, seg.kind,
                                        self.min_volume, keep, w.cnt, owner)  # fmt: skip
        merged -= revived
        if merged:
            self._adopt_merged(seg, nb, owner)
        spawn_i = w.buf("spawn_i", max(seg.n_cand, 1), np.int64)
        spawn_v = w.buf("spawn_v", max(seg.n_cand, 1), np.float64)
        dissolved, m = k.persistent_correction(nb, owner, w.status, b.bubble_volume, s,
                                               seg.union, seg.cand, seg.n_cand, seg.kind,
                                               self.min_volume, keep, w.vsum, spawn_i,
                                               spawn_v)  # fmt: skip
        res, gas = k.persistent_residual(nb, owner, w.status, b.bubble_volume, m, spawn_i,
                                         spawn_v, s, seg.union, seg.cand, seg.n_cand, seg.kind,
                                         w.vsum)  # fmt: skip
        m = int(m)
        if m and p.size_law is SizeLaw.LOGNORMAL:
            spawn_i, spawn_v, m = self._split_spawns(spawn_i[:m], spawn_v[:m])
        if m:
            jitter = None
            if p.size_law is SizeLaw.LOGNORMAL and p.spawn_jitter == 0.0:
                jitter = SIZE_LAW_JITTER
            self._place_spawned(seg, s, nb, m, spawn_i, spawn_v, time, skin, estimate=False,
                                jitter_h=jitter)  # fmt: skip
        self._carry_identities(seg, s, nb, m, spawn_i)
        counts.spawned += m
        counts.deleted_volume += int(dissolved)
        counts.deleted_popped += int(popped)
        counts.deleted_region += int(popped)
        counts.deleted_merged += int(merged)
        counts.eq1_residual = max(counts.eq1_residual, float(res))
        return float(res), float(gas), m

    def _adopt_merged(self, seg: Segment, nb: int, owner: np.ndarray) -> None:
        """A medium particle without an identity takes that of the largest bubble merging into
        it (the first of equals, in bubble order): its medium bubble goes on with that id and
        birth."""
        b, w = self.small, self.work
        rows = np.flatnonzero(w.status[:nb] == k.DEL_MERGED)
        best: dict[int, int] = {}
        for r in rows.tolist():
            pid = int(seg.ids[owner[r]])
            if pid in self.identity:
                continue
            if pid not in best or b.bubble_volume[r] > b.bubble_volume[best[pid]]:
                best[pid] = r
        for pid, r in best.items():
            self.identity[pid] = (int(b.bubble_id[r]), float(b.bubble_birth[r]))

    def _carry_identities(
        self, seg: Segment, s: float, nb: int, m: int, spawn_i: np.ndarray
    ) -> None:
        """A particle that was medium and spawns now (it turned small) gives its first new bubble
        its medium bubble's id and birth; identities of particles that are no longer medium
        and did not spawn end (their medium bubble is gone)."""
        b = self.small
        if m and self.identity:
            pids = seg.ids[spawn_i[:m]]
            for j, pid in enumerate(pids.tolist()):
                got = self.identity.pop(int(pid), None)
                if got is not None:
                    b.bubble_id[nb + j], b.bubble_birth[nb + j] = got
        if self.identity:
            keys = np.fromiter(self.identity, np.int64, len(self.identity))
            medium = seg.ids[(seg.kind[: seg.n] == k.MEDIUM) & seg.present(s)]
            for pid in keys[~np.isin(keys, medium)].tolist():
                del self.identity[pid]

    def medium_and_large(
        self, f: FrameData, kind: np.ndarray | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The medium bubbles of a frame (as the paper model's) with the ids and births of
        their identities; a medium particle without one gets a new id (never reused: from the
        small bubbles' counter) and the frame's time as birth."""
        medium, large = super().medium_and_large(f, kind)
        kind = f.kind if kind is None else kind
        pids = f.ids[kind == BubbleKind.MEDIUM]
        ids = np.empty(pids.size, np.int64)
        birth = np.empty(pids.size)
        for j, pid in enumerate(pids.tolist()):
            got = self.identity.get(int(pid))
            if got is None:
                got = (int(self.small.next_id), float(f.frame.time))
                self.small.next_id += 1
                self.identity[int(pid)] = got
            ids[j], birth[j] = got
        medium["id"], medium["birth"] = ids, birth
        return medium, large

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """As the paper model's, with the medium bubbles' identities (sorted by particle id)."""
        arrays, meta = super().state()
        keys = sorted(self.identity)
        arrays["identity_pid"] = np.array(keys, np.int64)
        arrays["identity_bid"] = np.array([self.identity[p][0] for p in keys], np.int64)
        arrays["identity_birth"] = np.array([self.identity[p][1] for p in keys], np.float64)
        return arrays, meta

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Inverse of :meth:`state`."""
        super().restore(arrays, meta)
        self.identity = {
            int(p): (int(i), float(t))
            for p, i, t in zip(arrays["identity_pid"], arrays["identity_bid"],
                               arrays["identity_birth"], strict=True)
        }  # fmt: skip

    def _split_spawns(
        self, spawn_i: np.ndarray, spawn_v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """Each particle's spawn split by the size law (``models.size_law.split``): the
        spawning particle and volume of every new bubble, and their number. The work buffers
        ``spawn_i`` / ``spawn_v`` are replaced by the longer lists."""
        p, w = self.params, self.work
        median = np.full(spawn_v.shape[0], p.bubble_diameter)
        vol, owner = split(self.rng, spawn_v, median, p.diameter_spread, self.min_volume)
        m = vol.shape[0]
        out_i = w.buf("spawn_i", m, np.int64)
        out_i[:m] = spawn_i[owner]
        out_v = w.buf("spawn_v", m, np.float64)
        out_v[:m] = vol
        return out_i, out_v, m

    def _owner_ids(self, seg: Segment, nb: int, m: int) -> np.ndarray:
        """The ids of the particles the live bubbles ``0..nb + m`` belong to, in row order (the
        owners of :meth:`correct`, then the spawning particles)."""
        w = self.work
        owner = np.concatenate([w.buf("owner", max(nb, 1), np.int64)[:nb],
                                w.buf("spawn_i", max(seg.n_cand, m, 1), np.int64)[:m]])  # fmt: skip
        return seg.ids[owner[w.status[: nb + m] == k.ALIVE]]

    def settle(self, seg: Segment, s: float, counts: StepCounts) -> tuple[float, float]:
        """The written frame at ``s``: it gets one correction
        (no Eq. 5), so the written bubbles hold Eq. 1 on every particle; the next frame's first
        step may reuse the scan (never an estimate: none is held)."""
        w = self.work
        nb = self.small.n
        skin = w.begin(seg, s, nb)
        w.scan(seg, s, 0, nb, skin, self.small)
        time = (1.0 - s) * seg.t_a + s * seg.t_b
        res, gas, m = self.correct(seg, s, nb, counts, time, skin)
        n_all = nb + m
        reuse = self.reuse_scan and seg.identity and (s == 1.0 or seg.a is seg.b)
        reuse = reuse and not w.sph_velocity
        if reuse:
            k.compact_pairs(n_all, w.status, w.pairs())
        self.owner_ids = self._owner_ids(seg, nb, m)
        w.compact(self.small, n_all)
        w.carry = (seg.b, self.small, self.small.n) if reuse else None
        w.held = False
        self._kind_out = seg.kind_at_b(seg.b.kind)
        return res, gas
