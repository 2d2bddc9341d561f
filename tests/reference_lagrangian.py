"""Plain-NumPy references for the SPH and Lagrangian kernels (written for clarity, not speed).

Everything here is brute force: every bubble against every particle.
"""

from __future__ import annotations

import numpy as np

ALIVE, DEL_VOLUME, DEL_REGION = 0, 1, 2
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
    """Index (ties to the lower index) and distance of the nearest point to each query."""
    if points.shape[0] == 0:
        return np.full(queries.shape[0], -1), np.full(queries.shape[0], np.inf)
    d2 = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(-1)
    i = np.argmin(d2, axis=1)  # argmin returns the first of equal minima
    return i, np.sqrt(d2[np.arange(queries.shape[0]), i])


def radius(points, queries, r):
    """Sorted indices of the points within r (inclusive) of each query."""
    d2 = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(-1)
    return [np.flatnonzero(row <= r * r) for row in d2]


def union(ids_a, ids_b):
    """A's particles in A's order, then B's particles missing from A in B's order."""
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
    return (flag == BOTH) | ((flag == ONLY_A) & (s < 0.5)) | ((flag == ONLY_B) & (s >= 0.5))


def blend(a, b, s):
    return (1.0 - s) * a + s * b


def scan(bx, xa, xb, flag, s, h, kernel="cubic"):
    """Pairs ``{particle: W}`` per bubble (distance < h) and the nearest present particle."""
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
    """Eq. 5: a_i = sum_b V_b W_ib over live bubbles."""
    a = np.zeros(n)
    for b, pb in enumerate(pairs):
        if alive[b]:
            for i, w in pb.items():
                a[i] += volume[b] * w
    return a


class Particles:
    """Union end states at blend weight s (the kernels' layout)."""

    def __init__(self, xa, xb, ua, ub, alpha_a, alpha_b, cga, cgb, vol_a, vol_b, flag):
        self.xa, self.xb, self.ua, self.ub = xa, xb, ua, ub
        self.alpha_a, self.alpha_b, self.cga, self.cgb = alpha_a, alpha_b, cga, cgb
        self.vol_a, self.vol_b, self.flag = vol_a, vol_b, flag

    def at(self, s):
        return dict(
            x=blend(self.xa, self.xb, s),
            u=blend(self.ua, self.ub, s),
            alpha=blend(self.alpha_a, self.alpha_b, s),
            cg=blend(self.cga, self.cgb, s),
            vol=blend(self.vol_a, self.vol_b, s),
            present=present(self.flag, s),
        )


def small(alpha, cg, theta1, theta2):
    return (alpha < theta1) & (cg < theta2)


def residual(a, st, theta1, theta2):
    """sum |alphabar - a| V / sum alphabar V over present small-region particles."""
    keep = st["present"] & small(st["alpha"], st["cg"], theta1, theta2)
    gas = (st["alpha"] * st["vol"])[keep].sum()
    diff = (np.abs(st["alpha"] - a) * st["vol"])[keep].sum()
    return (diff / gas if gas > 0 else 0.0), gas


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
    return dict(
        x=xs, v=u, volume=np.concatenate([vol[alive], v_new[sp]]), spawn_particle=sp,
        n_region=n_region, n_volume=n_volume, residual=res, a=a, alive=alive,
    )  # fmt: skip
