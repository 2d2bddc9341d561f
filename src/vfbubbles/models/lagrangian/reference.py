"""Plain-NumPy references for the SPH and Lagrangian kernels (written for clarity, not speed).

Everything here is brute force: every bubble against every particle, every query against every
point. The tests compare the numba kernels (``vfbubbles.core.sph``,
``vfbubbles.models.lagrangian.kernels``) and one secondary step of the model (paper Sec. 4.1,
Eqs. 5-8) against these functions. Arrays are float64 unless said otherwise; positions in m,
volumes in m^3, kernel values in 1/m^3.
"""

from __future__ import annotations

import numpy as np

from vfbubbles.core.frames import ParticleFrame
from vfbubbles.core.phases import Phases

#: Bubble status codes, as the kernels use them.
ALIVE, DEL_VOLUME, DEL_REGION, DEL_MERGED = 0, 1, 2, 3
#: Particle presence flags: in both frames, only in A, only in B.
BOTH, ONLY_A, ONLY_B = 0, 1, 2


def w_cubic(r, h):
    """Cubic spline with support radius h, 3D: 8/(pi h^3) {1 - 6q^2 + 6q^3; 2(1-q)^3}."""
    q = np.asarray(r, dtype=np.float64) / h
    w = np.where(q <= 0.5, 1 - 6 * q**2 + 6 * q**3, 2 * (1 - q) ** 3)
    return np.where(q < 1, 8 / (np.pi * h**3) * w, 0.0)


def w_wendland2(r, h):
    """Wendland C2, 3D: 21/(2 pi h^3) (1-q)^4 (1+4q)."""
    q = np.asarray(r, dtype=np.float64) / h
    return np.where(q < 1, 21 / (2 * np.pi * h**3) * (1 - q) ** 4 * (1 + 4 * q), 0.0)


W = {"cubic": w_cubic, "wendland2": w_wendland2}


def nearest(points, queries):
    """Index (ties to the lower index) and distance of the nearest point to each query.

    Args:
        points: (n, 3) m.
        queries: (nq, 3) m.

    Returns:
        ``(index, distance)``: (nq,) int (-1 without points) and (nq,) m (inf without points).
    """
    if points.shape[0] == 0:
        return np.full(queries.shape[0], -1), np.full(queries.shape[0], np.inf)
    d2 = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(-1)
    i = np.argmin(d2, axis=1)  # argmin returns the first of equal minima
    return i, np.sqrt(d2[np.arange(queries.shape[0]), i])


def radius(points, queries, r):
    """Sorted indices of the points ((n, 3) m) within ``r`` m (inclusive) of each query
    ((nq, 3) m): a list of nq int arrays."""
    d2 = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(-1)
    return [np.flatnonzero(row <= r * r) for row in d2]


def union(ids_a, ids_b):
    """The union of two frames' particles by id, (n_u,) int64 index in A and in B (-1: absent):
    A's particles in A's order, then B's particles missing from A in B's order."""
    pos_a = {int(i): j for j, i in enumerate(ids_a)}
    pos_b = {int(i): j for j, i in enumerate(ids_b)}
    a_idx = list(range(len(ids_a)))
    b_idx = [pos_b.get(int(i), -1) for i in ids_a]
    for j, i in enumerate(ids_b):
        if int(i) not in pos_a:
            a_idx.append(-1)
            b_idx.append(j)
    return np.array(a_idx, np.int64), np.array(b_idx, np.int64)


def present(flag, s):
    """Which particles (presence flags ``flag``, (n,) int8) exist at blend weight ``s``."""
    return (flag == BOTH) | ((flag == ONLY_A) & (s < 0.5)) | ((flag == ONLY_B) & (s >= 0.5))


def blend(a, b, s):
    """``(1 - s) a + s b``: a quantity between its two end states at blend weight ``s``."""
    return (1.0 - s) * a + s * b


def scan(bx, xa, xb, flag, s, h, kernel="cubic"):
    """Pairs ``{particle: W}`` per bubble (distance < h) and the nearest present particle.

    Args:
        bx: Bubble positions, (nb, 3) m.
        xa, xb, flag: Particle end positions (n, 3) m and presence flags (n,) int8.
        s: Blend weight; h: kernel support radius, m; kernel: ``"cubic"`` or ``"wendland2"``.

    Returns:
        ``(pairs, near)``: a dict per bubble, and the nearest present particle's index (nb,)
        (-1 without particles).
    """
    x = blend(xa, xb, s)
    ok = present(flag, s)
    idx = np.flatnonzero(ok)
    pairs = []
    near = np.full(bx.shape[0], -1)
    for b in range(bx.shape[0]):
        d2 = ((x[idx] - bx[b]) ** 2).sum(-1)
        inside = d2 < h * h
        pairs.append(dict(zip(idx[inside].tolist(), W[kernel](np.sqrt(d2[inside]), h).tolist(),
                              strict=True)))  # fmt: skip
        if idx.size:
            near[b] = idx[np.argmin(d2)]
    return pairs, near


def estimate(pairs, volume, alive, n):
    """Eq. 5: ``a_i = sum_b V_b W_ib`` over live bubbles (``alive``, (nb,) bool; ``volume``
    (nb,) m^3, ``pairs`` as :func:`scan` gives them), (n,) float64."""
    a = np.zeros(n)
    for b, pb in enumerate(pairs):
        if alive[b]:
            for i, w in pb.items():
                a[i] += volume[b] * w
    return a


class Particles:
    """Union end states of the particles between two frames (the kernels' layout): positions
    ``xa, xb`` (n, 3) m, advecting velocities ``ua, ub`` (n, 3) m/s, gas volume fractions
    ``alpha_a, alpha_b``, gas mass fractions ``cga, cgb``, volumes ``vol_a, vol_b`` m^3 and
    presence flags ``flag`` (n,) int8."""

    def __init__(self, xa, xb, ua, ub, alpha_a, alpha_b, cga, cgb, vol_a, vol_b, flag):
        self.xa, self.xb, self.ua, self.ub = xa, xb, ua, ub
        self.alpha_a, self.alpha_b, self.cga, self.cgb = alpha_a, alpha_b, cga, cgb
        self.vol_a, self.vol_b, self.flag = vol_a, vol_b, flag

    def at(self, s):
        """The particles at blend weight ``s``: ``x, u, alpha, cg, vol, present``."""
        return dict(
            x=blend(self.xa, self.xb, s),
            u=blend(self.ua, self.ub, s),
            alpha=blend(self.alpha_a, self.alpha_b, s),
            cg=blend(self.cga, self.cgb, s),
            vol=blend(self.vol_a, self.vol_b, s),
            present=present(self.flag, s),
        )


def small(alpha, cg, theta1, theta2):
    """The small-bubble region: ``alpha_g < theta1`` and ``c_g < theta2`` (bool array)."""
    return (alpha < theta1) & (cg < theta2)


def residual(a, st, theta1, theta2, keep=None):
    """Eq. 1 residual ``sum |alphabar - a| V / sum alphabar V`` over the present small-region
    particles, and that gas volume, m^3 (``st`` as :meth:`Particles.at` gives it); ``keep``:
    the small region ((n,) bool, the persistent correction's categories), else the present
    particles below the thresholds."""
    if keep is None:
        keep = st["present"] & small(st["alpha"], st["cg"], theta1, theta2)
    gas = (st["alpha"] * st["vol"])[keep].sum()
    diff = (np.abs(st["alpha"] - a) * st["vol"])[keep].sum()
    return (diff / gas if gas > 0 else 0.0), gas


def advect_bubbles(bx, alive, new_x, near, new_near, pairs, new_pairs, st, sph, advect, dt):
    """Step 5 for the surviving old bubbles (``alive``) then the spawned ones (``new_x``): each
    moves with its nearest particle's velocity, or the SPH-interpolated one (``sph``, from its
    kernel ``pairs``), for ``dt`` s where ``advect``. Returns ``(positions, velocities)``."""
    xs = np.concatenate([bx[alive], new_x])
    near_all = np.concatenate([near[alive], new_near])
    pairs_all = [p for p, k in zip(pairs, alive, strict=True) if k] + new_pairs
    u = st["u"][near_all]
    if sph:
        for j, pb in enumerate(pairs_all):
            if pb:
                idx = np.fromiter(pb.keys(), int)
                w = np.fromiter(pb.values(), float) * st["vol"][idx]
                u[j] = (w[:, None] * st["u"][idx]).sum(0) / w.sum()
    if advect:
        xs = xs + dt * u
    return xs, u


def step(bx, vol, parts: Particles, s, dt, h, theta1, theta2, eps, min_volume, kernel="cubic",
         sph=False, advect=True):  # fmt: skip
    """One secondary step (paper Sec. 4.1), steps 1-5, brute force.

    Returns:
        dict: ``x, v, volume`` of the surviving old bubbles then the spawned ones (in candidate
        order = particle index order), ``spawn_particle``, ``n_region``, ``n_volume``,
        ``residual``, ``a`` (final estimate).
    """
    st = parts.at(s)
    n = st["x"].shape[0]
    vol = vol.copy()
    pairs, near = scan(bx, parts.xa, parts.xb, parts.flag, s, h, kernel)
    # step 1
    in_liquid = np.array([len(p) > 0 for p in pairs], dtype=bool)  # a particle within h
    ok = (near >= 0) & in_liquid & small(st["alpha"][near], st["cg"][near], theta1, theta2)
    n_region = int((~ok).sum())
    alive = ok.copy()
    cnt = np.bincount(near[alive], minlength=n)
    # step 2, 3
    a = estimate(pairs, vol, alive, n)
    i = near
    vol[alive] += ((st["alpha"][i] - a[i]) * st["vol"][i] / np.maximum(cnt[i], 1))[alive]
    gone = alive & (vol <= 0)
    n_volume = int(gone.sum())
    alive &= ~gone
    # step 4
    a = estimate(pairs, vol, alive, n)
    deficit = st["alpha"] - a
    cand = st["present"] & small(st["alpha"], st["cg"], theta1, theta2)
    v_new = deficit * st["vol"]
    spawn = cand & (deficit > eps * st["alpha"]) & (v_new >= min_volume) & (v_new > 0)
    sp = np.flatnonzero(spawn)
    new_x = st["x"][sp]
    new_pairs, new_near = scan(new_x, parts.xa, parts.xb, parts.flag, s, h, kernel)
    a = a + estimate(new_pairs, v_new[sp], np.ones(sp.size, bool), n)
    res, _ = residual(a, st, theta1, theta2)
    # step 5
    xs, u = advect_bubbles(bx, alive, new_x, near, new_near, pairs, new_pairs, st, sph, advect,
                           dt)  # fmt: skip
    return dict(
        x=xs, v=u, volume=np.concatenate([vol[alive], v_new[sp]]), spawn_particle=sp,
        n_region=n_region, n_volume=n_volume, residual=res, a=a, alive=alive,
    )  # fmt: skip


#: Category of an absent particle and hysteresis state without history
#: (``kernels.hysteresis_kinds``).
ABSENT = UNKNOWN = -1


def hysteresis_kinds(st, state, theta1, theta2, band):
    """The particles' categories with hysteresis at ``theta1`` (``kernels.hysteresis_kinds``):
    large at ``c_g >= theta2``; else from state 0 (small) medium at ``alpha >= theta1 (1 +
    band)``, from 1 (medium) medium at ``alpha >= theta1 (1 - band)``, without history
    (``UNKNOWN``) medium at ``alpha >= theta1``; ``ABSENT`` where not present.

    Returns:
        ``(kind, new_state)``, (n,) int8 each (an absent particle keeps its state).
    """
    a = st["alpha"]
    thr = np.select([state == 1, state == 0], [theta1 * (1 - band), theta1 * (1 + band)], theta1)
    large = st["cg"] >= theta2
    medium = ~large & (a >= thr)
    kind = np.select([~st["present"], large, medium], [ABSENT, 2, 1], 0).astype(np.int8)
    new = np.where(st["present"], medium.astype(np.int8), state).astype(np.int8)
    return kind, new


def region_split(near, in_liquid, kind):
    """Step 1 of the persistent correction: the status of each bubble from its nearest particle
    ``near`` ((nb,) int, -1: none) and whether a particle is within h (``in_liquid``, (nb,)
    bool): popped (2) out of the liquid or at a large particle, merged (3) at a medium
    particle, else alive (0); ``kind`` as :func:`hysteresis_kinds` gives it. Returns (nb,)
    int8."""
    j = np.maximum(near, 0)
    popped = (near < 0) | ~in_liquid | (kind[j] == 2)
    merged = ~popped & (kind[j] == 1)
    return np.select([popped, merged], [DEL_REGION, DEL_MERGED], ALIVE).astype(np.int8)


def rebalance_owners(bx, near, status, st, kind, h, min_volume, keep_volume=0.0):
    """Ownership rebalanced (``kernels.rebalance_owners``), brute force: in bubble order, a live
    bubble (``status == 0``) whose owner (``near`` on entry) has 2 or more live bubbles, or gas
    ``<= 0`` or below ``keep_volume`` (m^3; the bubble would dissolve there), goes to
    the nearest present particle within ``h`` (m; ties to the lower index) that is small
    (``kind`` 0), has no bubble and has gas ``G_i = alphabar_i V_i > 0``, ``>= min_volume``
    (m^3); counts change as bubbles are handed. A merged bubble (status 3) is handed the same
    way and lives on (status 0) where a receiver is found. A bubble that would end (merged, or
    its owner's gas below ``keep_volume``) with no such particle joins the nearest small
    particle with gas within ``h`` that has bubbles. ``bx``: bubble positions (nb, 3) m;
    ``st`` as :meth:`Particles.at` gives it. Returns the owners, (nb,) int64, and the status."""
    owner = np.asarray(near, np.int64).copy()
    status = np.asarray(status, np.int8).copy()
    alive = status == ALIVE
    n = st["x"].shape[0]
    cnt = np.bincount(owner[alive], minlength=n)
    g = st["alpha"] * st["vol"]
    free_gas = st["present"] & (kind == 0) & (g > 0) & (g >= min_volume)
    for b in np.flatnonzero(alive | (status == DEL_MERGED)):
        merged = status[b] == DEL_MERGED
        o = owner[b]
        lost = merged or g[o] <= 0 or g[o] < keep_volume
        if cnt[o] < 2 and not lost:
            continue
        d2 = ((st["x"] - bx[b]) ** 2).sum(-1)
        near_gas = free_gas & (d2 < h * h) & (np.arange(n) != o)
        ok = near_gas & (cnt == 0)
        if not ok.any() and lost:
            ok = near_gas  # a bubble that would end joins the nearest particle with gas
        if not ok.any():
            continue
        i = int(np.argmin(np.where(ok, d2, np.inf)))  # the first of equal minima: lower index
        if merged:
            status[b] = ALIVE
        else:
            cnt[o] -= 1
        cnt[i] += 1
        owner[b] = i
    return owner, status


def persistent_correction(near, volume, status, st, kind, min_volume, keep_volume):
    """The persistent correction (``kernels.persistent_correction`` and ``persistent_residual``).

    Each live bubble (``status == 0``) belongs to its particle ``near`` (the nearest, or the
    owner :func:`rebalance_owners` gives); with
    ``G_i = alphabar_i V_i`` and ``S_i`` its bubbles' volume, they are scaled by ``G_i / S_i``
    where ``G_i > 0`` and ``G_i >= keep_volume`` (m^3) and dissolve elsewhere (or where the
    scaled volume underflows to 0); a present small particle (``kind`` 0) with
    ``S_i = 0`` and ``G_i > 0``, ``G_i >= min_volume`` spawns one bubble of ``G_i``.

    Returns:
        dict: ``volume`` (nb,) m^3 and ``status`` (nb,) int8 after the correction, ``dissolved``
        (count), ``spawn_particle`` (in index order) and ``spawn_volume`` m^3, ``residual``
        ``sum |S_i - G_i| / sum G_i`` over the present small-region particles afterwards (the
        spawned bubbles counted at their particles) and ``gas`` ``sum G_i`` m^3.
    """
    n = st["x"].shape[0]
    volume = np.asarray(volume, np.float64).copy()
    status = np.asarray(status, np.int8).copy()
    alive = status == ALIVE
    g = st["alpha"] * st["vol"]
    s_i = np.bincount(near[alive], weights=volume[alive], minlength=n).astype(np.float64)
    idx = np.flatnonzero(alive)
    gb = g[near[idx]]
    ok = (gb > 0) & (gb >= keep_volume)
    scaled = np.where(ok, volume[idx] * (gb / np.where(ok, s_i[near[idx]], 1.0)), 0.0)
    has_gas = scaled > 0
    volume[idx[has_gas]] = scaled[has_gas]
    status[idx[~has_gas]] = DEL_VOLUME
    keep = kind == 0
    sp = np.flatnonzero(keep & (s_i == 0) & (g > 0) & (g >= min_volume))
    alive = status == ALIVE
    after = np.bincount(near[alive], weights=volume[alive], minlength=n).astype(np.float64)
    after[sp] += g[sp]
    gas = g[keep].sum()
    res = np.abs(after - g)[keep].sum() / gas if gas > 0 else 0.0
    return dict(volume=volume, status=status, dissolved=int((~has_gas).sum()), spawn_particle=sp,
                spawn_volume=g[sp], residual=res, gas=gas)  # fmt: skip


def persistent_step(bx, vol, parts: Particles, s, dt, h, theta1, theta2, min_volume, keep_volume,
                    kernel="cubic", sph=False, advect=True, state=None, band=0.1):  # fmt: skip
    """One secondary step with the persistent correction, brute force (``model``'s
    ``correction = "persistent"``): the categories (:func:`hysteresis_kinds` from ``state``,
    None: no history), the region test, :func:`rebalance_owners`, :func:`persistent_correction`
    (``min_volume`` and
    ``keep_volume`` m^3), Eq. 5's distance as a diagnostic and the advection.

    Returns:
        dict: ``x, v, volume`` of the surviving old bubbles then the spawned ones,
        ``spawn_particle``, ``n_popped``, ``n_merged``, ``n_dissolved``, ``residual`` (Eq. 1
        per particle), ``eq5_l1``, ``alive`` (old bubbles kept).
    """
    st = parts.at(s)
    n = st["x"].shape[0]
    pairs, near = scan(bx, parts.xa, parts.xb, parts.flag, s, h, kernel)
    in_liquid = np.array([len(p) > 0 for p in pairs], dtype=bool)
    if state is None:
        state = np.full(n, UNKNOWN, np.int8)
    kind, _ = hysteresis_kinds(st, state, theta1, theta2, band)
    status = region_split(near, in_liquid, kind)
    owner, status = rebalance_owners(bx, near, status, st, kind, h, min_volume, keep_volume)
    cor = persistent_correction(owner, vol, status, st, kind, min_volume, keep_volume)
    alive = cor["status"] == ALIVE
    sp = cor["spawn_particle"]
    new_x = st["x"][sp]
    new_pairs, new_near = scan(new_x, parts.xa, parts.xb, parts.flag, s, h, kernel)
    a = estimate(pairs, cor["volume"], alive, n)
    a = a + estimate(new_pairs, cor["spawn_volume"], np.ones(sp.size, bool), n)
    l1, _ = residual(a, st, theta1, theta2, kind == 0)
    xs, u = advect_bubbles(bx, alive, new_x, near, new_near, pairs, new_pairs, st, sph, advect,
                           dt)  # fmt: skip
    return dict(
        x=xs, v=u, volume=np.concatenate([cor["volume"][alive], cor["spawn_volume"]]),
        spawn_particle=sp, n_popped=int((status == DEL_REGION).sum()),
        n_merged=int((status == DEL_MERGED).sum()), n_dissolved=cor["dissolved"],
        residual=cor["residual"], eq5_l1=l1, alive=alive,
    )  # fmt: skip


# -- test scenes ---------------------------------------------------------------------------------

#: Water and air, the phases of the test scenes.
PHASES = Phases.two_phase("water", "air", 1000.0, 1.2)
#: Particle spacing of the test scenes, m.
DX = 0.01
#: Kernel support radius of the test scenes, m.
H = 2.0 * DX


def frame_from(t, ids, x, v, alpha_g, vg=None, h=H, mass_scale=None):
    """A two-phase (``PHASES``) particle frame at time ``t`` s: ids (n,), positions ``x`` and
    velocities ``v`` (n, 3) m and m/s, gas fractions ``alpha_g`` (n,), gas velocities ``vg``
    (n, 3) m/s or None, support radius ``h`` m; volumes DX^3 (times ``mass_scale``, (n,))."""
    n = x.shape[0]
    alpha = np.stack([1.0 - alpha_g, alpha_g], axis=1)
    rho0 = alpha @ PHASES.rest_density
    vol = np.full(n, DX**3) if mass_scale is None else DX**3 * mass_scale
    return ParticleFrame(t, np.asarray(ids, np.int64), x, v, alpha, rho0 * vol, rho0, h, vg)


def lattice(n):
    """Cell centres of an ``n`` x ``n`` x ``n`` lattice of spacing DX, (n^3, 3) m."""
    g = (np.arange(n) + 0.5) * DX
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def random_sequence(seed, n_frames=3, churn=True, shuffle=True, side=7):
    """Jittered lattice particles in a smooth random flow, with small, medium and large regions;
    between frames some particles leave, some enter and the order is shuffled.

    Args:
        seed: Seed of the scene's random generator.
        n_frames: Frames, 0.04 s apart.
        churn: Whether particles leave and enter between frames.
        shuffle: Whether each frame lists its particles in a new random order.
        side: Lattice cells along each axis.

    Returns:
        ``[(index, ParticleFrame), ...]``.
    """
    rng = np.random.default_rng(seed)
    x0 = lattice(side) + rng.uniform(-0.2, 0.2, (side**3, 3)) * DX
    n = x0.shape[0]
    ids = rng.permutation(10 * n)[:n]
    centre = rng.uniform(0, side * DX, 3)
    width = rng.uniform(1.5, 3.0) * DX
    a_k = rng.normal(size=(3, 3)) * 2.0
    frames = []
    alive = np.ones(n, bool)
    next_id = 10 * n
    extra_x, extra_ids = np.zeros((0, 3)), np.zeros(0, np.int64)
    for f in range(n_frames):
        t = 0.04 * f
        x = x0 + t * (x0 - centre) @ a_k.T * 0.5  # a smooth linear flow
        v = (x0 - centre) @ a_k.T * 0.5
        d = np.linalg.norm(x - centre, axis=1)
        alpha = np.clip(0.5 * np.exp(-((d / width) ** 2)) + rng.uniform(0, 0.03, n), 0, 1)
        alpha[rng.uniform(size=n) < 0.3] = 0.0
        alpha[x[:, 2] > (side - 1.2) * DX] = 1.0  # large on top
        vg = v + np.array([0, 0, 0.1])
        keep = alive.copy()
        all_x, all_ids = np.concatenate([x[keep], extra_x]), np.concatenate([ids[keep], extra_ids])
        all_v = np.concatenate([v[keep], np.zeros_like(extra_x)])
        all_vg = np.concatenate([vg[keep], np.zeros_like(extra_x) + np.array([0, 0, 0.1])])
        all_a = np.concatenate([alpha[keep], np.full(extra_x.shape[0], 0.05)])
        order = rng.permutation(all_ids.size) if shuffle else np.arange(all_ids.size)
        frames.append((f, frame_from(t, all_ids[order], all_x[order], all_v[order],
                                     all_a[order], all_vg[order])))  # fmt: skip
        if churn:  # some particles leave, some enter at random places
            alive &= rng.uniform(size=n) > 0.05
            m = int(rng.integers(0, 10))
            extra_x = np.concatenate([extra_x, rng.uniform(0, side * DX, (m, 3))])
            extra_ids = np.concatenate([extra_ids, next_id + np.arange(m)])
            next_id += m
    return frames
