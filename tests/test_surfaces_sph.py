"""Tests of the anisotropic-kernel liquid surface of SPH particles (vfbubbles.surfaces_sph)."""

from __future__ import annotations

import numpy as np
import pytest

from vfbubbles.geometry.surfaces import face_components, is_closed_manifold, mesh_volume
from vfbubbles.geometry.surfaces_sph import (
    AnisotropicKernels,
    AnisotropicParams,
    anisotropic_kernels,
    colour_field,
    particle_surface,
)
from vfbubbles.geometry.surfaces_sph_kernels import splat_profile, sym_eigen3_many

S = 0.01  # particle spacing, m


def _lattice_ball(radius: float, jitter: float = 0.1, seed: int = 0) -> np.ndarray:
    """Lattice points (spacing S) whose unjittered centre is inside ``radius``, jittered by
    ``+-jitter * S`` (uniform)."""
    n = int(np.ceil(radius / S)) + 1
    g = np.arange(-n, n + 1) * S
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    p = p[np.linalg.norm(p, axis=1) < radius]
    rng = np.random.default_rng(seed)
    return p + rng.uniform(-jitter * S, jitter * S, p.shape)


def _lattice_box(n: int, jitter: float = 0.1, seed: int = 0) -> np.ndarray:
    """n^3 particles at ``(i + 0.5) S`` (their cells fill the box [0, n S]^3), jittered."""
    g = (np.arange(n) + 0.5) * S
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    return p + rng.uniform(-jitter * S, jitter * S, p.shape)


def _volumes(x: np.ndarray) -> np.ndarray:
    return np.full(x.shape[0], S**3)


@pytest.mark.parametrize("jitter", [0.1, 0.3])
def test_sphere_closed_oriented_volume(jitter):
    """Particles in a ball of radius 10 S: one closed outward component holding the ball's volume.

    The reference is the volume of the particles' cells, N S^3, i.e. the sphere of radius
    R_eff = (3 N / 4 pi)^(1/3) S (N = 4139 lattice points strictly inside 10 S: R_eff = 9.96 S).
    """
    x = _lattice_ball(10 * S, jitter)
    v_ref = x.shape[0] * S**3
    assert v_ref == pytest.approx(4 / 3 * np.pi * (10 * S) ** 3, rel=0.015)
    r_eff = (3 * v_ref / (4 * np.pi)) ** (1 / 3)
    v, f = particle_surface(x, _volumes(x), S)
    assert v.dtype == np.float64 and v.shape[1] == 3
    assert f.dtype == np.int64 and f.shape[1] == 3
    assert is_closed_manifold(f)
    assert face_components(f)[0] == 1
    vol = mesh_volume(v, f)
    assert vol > 0  # outward normals
    assert abs(vol / v_ref - 1) < 0.03  # measured: +0.2 % (jitter 0.1), +0.6 % (jitter 0.3)
    rad = np.linalg.norm(v, axis=1)
    assert np.all(np.abs(rad - r_eff) < 0.75 * S)  # measured: up to 0.48 S (0.56 S at jitter 0.3)


def test_plain_yu_turk_smoothing_shrinks():
    """Without the inflation pass, Eq. (6) alone loses over a fifth of the ball's volume (the
    reason for the pass, see vfbubbles.surfaces_sph); measured -25 %."""
    x = _lattice_ball(10 * S, 0.1)
    v, f = particle_surface(x, _volumes(x), S, AnisotropicParams(inflation=0.0, iso=0.5))
    assert is_closed_manifold(f)
    assert mesh_volume(v, f) / (x.shape[0] * S**3) - 1 < -0.2


def test_isotropic_switch():
    """The classic isotropic colour field (at iso 0.5) is closed and keeps the volume, too."""
    x = _lattice_ball(10 * S, 0.3)
    v_i, f_i = particle_surface(x, _volumes(x), S, AnisotropicParams(isotropic=True, iso=0.5))
    assert is_closed_manifold(f_i) and face_components(f_i)[0] == 1
    assert abs(mesh_volume(v_i, f_i) / (x.shape[0] * S**3) - 1) < 0.03
    k = anisotropic_kernels(x, S, AnisotropicParams(isotropic=True))
    assert np.array_equal(k.centres, x)
    assert np.allclose(k.det_g, (2 * S) ** -3)


def _top_face(v: np.ndarray, n: int) -> np.ndarray:
    """Heights above z = n S of the vertices on the top face, away from its edges (> 5 S)."""
    top = n * S
    m = (np.abs(v[:, 2] - top) < 1.5 * S) & np.all(
        (v[:, :2] > 5 * S) & (v[:, :2] < top - 5 * S), axis=1
    )
    assert m.sum() > 100
    return v[m, 2] - top


def test_box_flat_faces():
    n = 20
    x = _lattice_box(n, 0.1)
    v, f = particle_surface(x, _volumes(x), S)
    assert is_closed_manifold(f) and face_components(f)[0] == 1
    assert mesh_volume(v, f) == pytest.approx((n * S) ** 3, rel=0.03)
    d = _top_face(v, n)
    assert np.all(np.abs(d) < 0.25 * S)  # measured: mean -0.09 S, max |d| ~0.14 S
    # Flatter than the isotropic field: RMS roughness about the mean plane 0.017 S vs 0.035 S.
    vi, _ = particle_surface(x, _volumes(x), S, AnisotropicParams(isotropic=True, iso=0.5))
    di = _top_face(vi, n)
    assert d.std() < 0.7 * di.std()
    assert d.std() < 0.05 * S


@pytest.mark.parametrize("jitter", [0.0, 0.25])
def test_gas_cavity_is_inner_component(jitter):
    n = 20
    x = _lattice_box(n, jitter, seed=1)
    centre = np.full(3, 0.5 * n * S)
    gas = np.linalg.norm(x - centre, axis=1) < 5 * S
    v, f = particle_surface(x, _volumes(x), S, gas_mask=gas)
    assert is_closed_manifold(f)
    nc, labels = face_components(f)
    assert nc == 2
    vols = np.array([mesh_volume(v, f[labels == i]) for i in range(2)])
    inner = int(np.argmin(vols))
    assert vols[inner] < 0 < vols[1 - inner]
    v_gas = gas.sum() * S**3
    assert -vols[inner] == pytest.approx(v_gas, rel=0.15)  # measured: 0.97 V_gas
    assert vols.sum() == pytest.approx((n * S) ** 3 - v_gas, rel=0.03)
    cav = v[np.unique(f[labels == inner])]
    assert np.allclose(cav.mean(axis=0), centre, atol=0.3 * S)
    # Normals of the cavity point into the gas, i.e. towards its centre.
    a, b, c = (v[f[labels == inner][:, k]] for k in range(3))
    nrm = np.cross(b - a, c - a)
    assert np.mean(np.einsum("ij,ij->i", nrm, centre - (a + b + c) / 3) > 0) > 0.99


def test_all_gas_or_no_particles_is_empty():
    x = _lattice_box(4)
    v, f = particle_surface(x, _volumes(x), S, gas_mask=np.ones(len(x), bool))
    assert v.shape == (0, 3) and f.shape == (0, 3)
    v, f = particle_surface(np.zeros((0, 3)), np.zeros(0), S)
    assert v.shape == (0, 3) and f.shape == (0, 3)


def test_sheet_kernel_flattened_along_normal():
    """A single-layer sheet: the middle particle's kernel is squashed along z by exactly k_r."""
    g = np.arange(-7, 8) * S
    p = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x = np.column_stack([p, np.zeros(len(p))])
    rot = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]  # any orientation
    x = x @ rot.T + 0.3
    params = AnisotropicParams()
    k = anisotropic_kernels(x, S, params)
    mid = int(np.argmin(np.linalg.norm(p, axis=1)))
    assert k.neighbours[mid] > params.n_eps
    w, vec = np.linalg.eigh(k.g[mid])  # ascending: the largest G eigenvalue is the shortest axis
    normal = rot[:, 2]
    assert abs(vec[:, 2] @ normal) == pytest.approx(1.0, abs=1e-9)
    assert w[2] / w[0] == pytest.approx(params.k_r, rel=1e-9)
    assert w[1] == pytest.approx(w[0], rel=1e-9)
    assert np.linalg.det(k.g[mid]) == pytest.approx(k.det_g[mid], rel=1e-9)
    # Volume normalisation: det G = k_s^-3 h^-3, the isotropic kernel's.
    h = params.kernel_radius * S
    assert k.det_g[mid] == pytest.approx((params.k_s * h) ** -3, rel=1e-9)
    # The middle particle is not moved out of the sheet.
    assert abs((k.centres[mid] - x[mid]) @ normal) < 1e-12


def test_interior_kernel_isotropic_and_isolated_kernel():
    x = _lattice_box(12, 0.0)
    k = anisotropic_kernels(x, S)
    centre = int(np.argmin(np.linalg.norm(x - 6 * S, axis=1)))
    h = 2 * S
    assert np.allclose(k.g[centre], np.eye(3) / h, rtol=1e-6, atol=1e-9 / S)
    lone = np.array([[0.0, 0.0, 0.0], [10 * S, 0.0, 0.0]])
    k = anisotropic_kernels(lone, S)
    assert np.array_equal(k.neighbours, [0, 0])
    assert np.allclose(k.g, np.eye(3) / (0.5 * h))
    assert np.array_equal(k.centres, lone)


def _kernels_of(centres, g) -> AnisotropicKernels:
    inv = np.linalg.inv(g)
    return AnisotropicKernels(
        centres=np.ascontiguousarray(centres, dtype=np.float64),
        g=np.ascontiguousarray(g, dtype=np.float64),
        det_g=np.linalg.det(g),
        extent=np.sqrt((inv**2).sum(axis=2)),
        neighbours=np.zeros(len(centres), np.int64),
    )


def test_splat_kernel_normalised():
    """sum over a fine grid of V det(G) P(|G x|) * cell^3 = V for a rotated, stretched G."""
    rot = np.linalg.qr(np.random.default_rng(5).normal(size=(3, 3)))[0]
    stretch = np.array([1.6, 0.9, 0.4]) * S
    g = rot @ np.diag(1 / stretch) @ rot.T
    k = _kernels_of(np.array([[0.013, -0.004, 0.007]]), g[None])
    cs = 0.04 * S
    lo = k.centres[0] - k.extent[0] - 2 * cs
    shape = tuple(np.ceil(2 * (k.extent[0] + 2 * cs) / cs).astype(int) + 1)
    phi = colour_field(k, np.array([2.5]), lo, cs, shape)
    assert phi.sum(dtype=np.float64) * cs**3 == pytest.approx(2.5, rel=2e-3)
    # The bounding box is tight: the field reaches (nearly) the box faces along each axis.
    nz = np.argwhere(phi > 0)
    span = (nz.max(axis=0) - nz.min(axis=0)) * cs
    assert np.allclose(span, 2 * k.extent[0], atol=2 * cs)
    # Profile: 315 / (64 pi) (1 - q^2)^3.
    assert splat_profile(0.0) == pytest.approx(315 / (64 * np.pi))
    assert splat_profile(1.0) == 0.0


def test_colour_field_matches_direct_sum():
    """The plane-parallel splat equals a direct NumPy sum over particles."""
    rng = np.random.default_rng(7)
    n = 40
    centres = rng.uniform(0, 5 * S, (n, 3))
    rots = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    stretch = rng.uniform(0.3, 2.0, (n, 3)) * S
    g = np.einsum("nij,nj,nkj->nik", rots, 1 / stretch, rots)
    k = _kernels_of(centres, g)
    vol = rng.uniform(0.5, 1.5, n) * S**3
    cs = 0.3 * S
    lo = np.array([-2.0, -2.5, -1.5]) * S
    shape = (30, 33, 28)
    phi = colour_field(k, vol, lo, cs, shape)
    nodes = lo + np.stack(np.meshgrid(*[np.arange(m) for m in shape], indexing="ij"), -1) * cs
    ref = np.zeros(shape)
    for j in range(n):
        y = np.einsum("ab,...b->...a", g[j], nodes - centres[j])
        q2 = (y**2).sum(-1)
        ref += np.where(q2 < 1, vol[j] * k.det_g[j] * 315 / (64 * np.pi) * (1 - q2) ** 3, 0.0)
    assert np.allclose(phi, ref, rtol=1e-5, atol=1e-6 * ref.max())


def test_sym_eigen3_matches_numpy():
    rng = np.random.default_rng(11)
    a = rng.normal(size=(200, 3, 3))
    a = a + a.transpose(0, 2, 1)
    a[0] = np.diag([3.0, 1.0, 2.0])  # already diagonal
    a[1] = np.eye(3)  # repeated eigenvalues
    a[2] = np.outer([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])  # rank one
    w = np.empty((200, 3))
    v = np.empty((200, 3, 3))
    sym_eigen3_many(a, w, v)
    assert np.allclose(w, np.linalg.eigvalsh(a)[:, ::-1], atol=1e-12)
    assert np.all(np.diff(w, axis=1) <= 0)
    assert np.allclose(np.einsum("nij,nj,nkj->nik", v, w, v), a, atol=1e-12)
    assert np.allclose(np.einsum("nji,njk->nik", v, v), np.eye(3), atol=1e-12)


def test_validation():
    x = _lattice_box(3)
    with pytest.raises(ValueError):
        particle_surface(x, _volumes(x)[:-1], S)
    with pytest.raises(ValueError):
        particle_surface(x[:, :2], _volumes(x), S)
    with pytest.raises(ValueError):
        particle_surface(x, _volumes(x), S, gas_mask=np.ones(2, bool))
    with pytest.raises(ValueError):
        particle_surface(x, _volumes(x), S, AnisotropicParams(iso=1.0))
    with pytest.raises(ValueError):
        particle_surface(x, _volumes(x), S, AnisotropicParams(smoothing=1.5))
    with pytest.raises(ValueError):
        particle_surface(x, _volumes(x), -S)


def test_isolated_particles_are_small_closed_droplets():
    """Particles with at most N_eps neighbours get the small isotropic kernel k_n h: a droplet of
    about one particle volume each (phi = iso at 0.6 S from the centre with the defaults)."""
    x = np.array([[0.0, 0.0, 0.0], [10 * S, 0.0, 0.0], [0.0, 0.0, 7 * S]])
    v, f = particle_surface(x, _volumes(x), S)
    assert is_closed_manifold(f)
    n, labels = face_components(f)
    assert n == 3
    # The exact iso-surface is a ball of radius 0.6 S (0.92 S^3); nodes every S / 2 resolve it
    # coarsely (measured 0.61 S^3).
    for i in range(3):
        assert 0.4 * S**3 < mesh_volume(v, f[labels == i]) < 1.1 * S**3


def test_min_cavity_fills_small_voids_only():
    """Unrelaxed random particles hold small voids; ``min_cavity`` fills them, keeps a bubble."""
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (12000, 3))
    x = u[np.linalg.norm(u, axis=1) < 1][:4189] * 10 * S
    v, f = particle_surface(x, _volumes(x), S)
    n, labels = face_components(f)
    vols = np.array([mesh_volume(v, f[labels == i]) for i in range(n)])
    assert np.sum(vols < 0) > 5  # voids of a few particle volumes
    assert np.all(vols[vols < 0] > -20 * S**3)  # measured: 36 voids, the largest 12.8 S^3
    v2, f2 = particle_surface(x, _volumes(x), S, AnisotropicParams(min_cavity=20))
    assert is_closed_manifold(f2) and face_components(f2)[0] == 1
    assert f2.max() == v2.shape[0] - 1
    assert mesh_volume(v2, f2) == pytest.approx(vols[vols > 0].sum(), rel=1e-9)
    # A resolved bubble (a gas ball of radius 5 S, ~520 S^3) stays a cavity.
    xb = _lattice_box(20, 0.1)
    gas = np.linalg.norm(xb - 10 * S, axis=1) < 5 * S
    _, f3 = particle_surface(xb, _volumes(xb), S, AnisotropicParams(min_cavity=20), gas_mask=gas)
    assert face_components(f3)[0] == 2 and is_closed_manifold(f3)
