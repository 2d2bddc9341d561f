"""Liquid surface of SPH particle data by anisotropic kernels (Yu and Turk 2013; paper Sec. 3.1/4.3).

The liquid of a particle frame is bounded by an iso-surface of a colour field splatted from the
particles with kernels that are stretched along the free surface and squashed across it, after
J. Yu and G. Turk, "Reconstructing surfaces of particle-based fluids using anisotropic kernels",
ACM TOG 32(1), 2013 (YT13). Steps (:func:`particle_surface`):

1. neighbour statistics within ``r = 2 h`` (``h = kernel_radius * spacing``): the weighted mean
   ``x_i^w`` and covariance ``C_i`` with ``w = 1 - (d / r)^3`` (YT13 Eqs. 10-11);
2. anisotropy ``G_i = (1 / h) R S~^{-1} R^T`` from the eigen-decomposition of ``C_i``, the
   eigenvalues clamped to a ratio ``k_r``; particles with at most ``N_eps`` neighbours get the
   isotropic ``S~ = k_n I`` (Eqs. 12-15);
3. Laplacian smoothing of the kernel centres ``xs_i = (1 - lambda) x_i + lambda x_i^w`` (Eq. 6),
   then an inflation pass (below);
4. the colour field ``phi(x) = sum_j V_j det(G_j) P(|G_j (x - xbar_j)|)`` (Eqs. 5, 7) on a uniform
   node grid padded by empty nodes, ``V_j = m_j / rho_j``, ``P`` the normalised
   ``315 / (64 pi) (1 - q^2)^3`` (so ``phi`` is about 1 inside the liquid);
5. marching cubes (scikit-image) at ``phi = iso``, oriented as
   :func:`vfbubbles.geometry.surfaces.liquid_surface`: closed, normals from the liquid into the gas, cavities
   (large bubbles, see ``gas_mask``) are inner components of negative signed volume.

Departures from YT13, each needed for a closed surface that keeps the liquid volume:

- Scale of ``S~``: YT13 multiply the clamped eigenvalues by ``k_s = 1400``, a value tied to the
  length units of their scenes (``S~ ~ I`` there for a full neighbourhood). Here ``S~ = k_s S /
  det(S)^(1/3)``: unit-free, and every non-isolated kernel keeps the volume of the isotropic one
  (``k_s = 1``); only its shape follows the neighbourhood. With YT13's absolute scale the kernels
  of particles at edges and corners of the liquid (whose truncated neighbourhoods have small
  eigenvalues in every direction) shrink in all directions and leave spurious voids.
- Shrinkage: the weighted mean of a particle on a flat free surface lies about ``0.32 r`` inside
  the liquid (the centroid of a half ball under ``w``), so Eq. (6) alone moves the surface inwards
  by ``~0.3 lambda r``, about 1.2 spacings with the defaults (-24 % of the volume of a sphere of
  radius 10 spacings). A Taubin inflation pass (G. Taubin, SIGGRAPH 1995) moves the boundary
  layer back out while keeping most of the damping of particle-scale noise:
  ``xbar_i = xs_i + mu (xs_i - xs_i^w)`` with ``mu = inflation`` and ``xs_i^w`` the weighted mean of
  the smoothed centres, minus any part of the net displacement ``xbar_i - x_i`` that points
  against the smoothing step (no overshoot, which would open gaps at corners).
- Iso value 0.4 rather than 0.5: with the flattened kernels the colour field between the outer
  particle layers dips towards 0.5, and a lower level keeps it from pinching off small voids.

With the defaults, jittered lattices (jitter up to +-0.35 spacing) filling spheres of radius 10
and 16 spacings reconstruct within 1 % of the lattice volume (radius 6: within 4 %), and flat
faces of a box lie about 0.1 spacing inside the lattice boundary with an RMS roughness half that
of the isotropic field. Unrelaxed random particle positions leave small voids (a few particle
volumes) that ``min_cavity`` fills.

Cost: two neighbour passes over ``r = 4`` spacings (about 270 neighbours each), one splat of
about 500 nodes per particle, marching cubes. 100k particles: about 1.3 s of CPU time (2.3 s wall
on 2 shared, oversubscribed cores); the isotropic field alone 0.3 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vfbubbles.core.sph import CellGrid, counting_sort
from vfbubbles.geometry.surfaces import component_volumes, contour_outward, used_vertices_only
from vfbubbles.geometry.surfaces_sph_kernels import (
    anisotropy_matrices,
    first_planes,
    inflate_centres,
    neighbour_moments,
    smooth_centres,
    splat_colour,
)

#: Largest colour grid (nodes) :func:`particle_surface` allocates (float32: 1 GiB).
MAX_NODES = 1 << 28


@dataclass(frozen=True)
class AnisotropicParams:
    """Parameters of the anisotropic-kernel reconstruction (YT13 names in brackets).

    Attributes:
        kernel_radius: Support radius of the isotropic splat kernel ``h`` in particle spacings;
            the neighbourhood of the statistics is ``r = 2 h`` (YT13 Sec. 4).
        k_r: Largest ratio of the largest to the other covariance eigenvalues [k_r], >= 1.
        k_s: Cube root of the kernel volume of non-isolated particles relative to the isotropic
            kernel of radius ``h`` [k_s; YT13's 1400 is in scene units, see the module docstring].
        k_n: Isotropic stretch of the kernel of isolated particles (``S~ = k_n I``: support
            radius ``k_n h``) [k_n].
        n_eps: A particle with at most this many neighbours within ``r`` is isolated [N_eps].
        smoothing: Laplacian smoothing weight of the kernel centres, in [0, 1] [lambda].
        inflation: Weight ``mu`` of the inflation pass that undoes the shrinkage of the smoothing,
            in [0, 2]; 0 for YT13's smoothing alone.
        cell_factor: Colour-grid node spacing in particle spacings.
        iso: Colour-field value on the surface (the field is about 1 inside the liquid), in
            (0, 1).
        min_cavity: Cavities (inner components of negative signed volume) smaller than this many
            ``spacing^3`` are filled (their faces dropped), 0 keeps all. Irregular particle sets
            (e.g. unrelaxed random positions) hold small voids of a few particle volumes that are
            no resolved bubbles.
        isotropic: Skip steps 1-3: every particle gets ``G = I / h`` at its own position (the
            classic isotropic colour field, for comparison; use it with ``iso = 0.5``, the level
            that keeps its volume).
    """

    kernel_radius: float = 2.0
    k_r: float = 4.0
    k_s: float = 1.0
    k_n: float = 0.5
    n_eps: int = 25
    smoothing: float = 0.9
    inflation: float = 0.85
    cell_factor: float = 0.5
    iso: float = 0.4
    min_cavity: float = 0.0
    isotropic: bool = False

    def validate(self) -> None:
        """Raise ``ValueError`` on a parameter out of range."""
        if not (self.kernel_radius > 0 and math.isfinite(self.kernel_radius)):
            raise ValueError(f"kernel_radius = {self.kernel_radius}: expected > 0")
        if not self.k_r >= 1.0:
            raise ValueError(f"k_r = {self.k_r}: expected >= 1")
        if not (self.k_s > 0 and self.k_n > 0):
            raise ValueError(f"k_s = {self.k_s}, k_n = {self.k_n}: expected > 0")
        if not 0.0 <= self.smoothing <= 1.0:
            raise ValueError(f"smoothing = {self.smoothing}: expected in [0, 1]")
        if not 0.0 <= self.inflation <= 2.0:
            raise ValueError(f"inflation = {self.inflation}: expected in [0, 2]")
        if not (self.cell_factor > 0 and math.isfinite(self.cell_factor)):
            raise ValueError(f"cell_factor = {self.cell_factor}: expected > 0")
        if not 0.0 < self.iso < 1.0:
            raise ValueError(f"iso = {self.iso}: expected in (0, 1)")
        if not (self.min_cavity >= 0 and math.isfinite(self.min_cavity)):
            raise ValueError(f"min_cavity = {self.min_cavity}: expected >= 0")
        if self.n_eps < 0:
            raise ValueError(f"n_eps = {self.n_eps}: expected >= 0")


@dataclass
class AnisotropicKernels:
    """The kernels of a particle set (steps 1-3 of the module docstring).

    Attributes:
        centres: Kernel centres ``xbar_i``, (n, 3) float64, m.
        g: Anisotropy matrices ``G_i``, (n, 3, 3) float64, 1/m, symmetric.
        det_g: ``det G_i``, (n,) float64, 1/m^3.
        extent: Half-extents of each kernel's bounding box along x, y, z, (n, 3) float64, m.
        neighbours: Neighbours within ``r`` (the particle excluded), (n,) int64 (-1 when
            isotropic).
    """

    centres: np.ndarray
    g: np.ndarray
    det_g: np.ndarray
    extent: np.ndarray
    neighbours: np.ndarray


def _positions(x: np.ndarray) -> np.ndarray:
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (n, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions have non-finite values")
    return x


def _moments(x: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted neighbour means (n, 3) m, covariances (n, 3, 3) m^2 and counts (n,) within ``r``."""
    n = x.shape[0]
    grid = CellGrid.build(x, 0.5 * r)
    mean = np.empty((n, 3))
    cov = np.empty((n, 3, 3))
    count = np.empty(n, np.int64)
    neighbour_moments(r, grid.origin, grid.cell_size, grid.dims, grid.cell_start, grid.order,
                      grid.points, mean, cov, count)  # fmt: skip
    # Back from cell order to input order.
    out_mean = np.empty_like(mean)
    out_cov = np.empty_like(cov)
    out_count = np.empty_like(count)
    out_mean[grid.order] = mean
    out_cov[grid.order] = cov
    out_count[grid.order] = count
    return out_mean, out_cov, out_count


def anisotropic_kernels(
    x: np.ndarray, spacing: float, params: AnisotropicParams | None = None
) -> AnisotropicKernels:
    """Kernel centres and anisotropy matrices of particles (YT13 Eqs. 6, 10-15, plus inflation).

    Args:
        x: Particle positions, (n, 3), m.
        spacing: Particle spacing, m.
        params: Reconstruction parameters (default :class:`AnisotropicParams`).

    Returns:
        The kernels; with ``params.isotropic`` every particle gets ``G = I / h`` at ``x_i``.
    """
    p = AnisotropicParams() if params is None else params
    p.validate()
    x = _positions(x)
    spacing = float(spacing)
    if not (spacing > 0 and math.isfinite(spacing)):
        raise ValueError(f"spacing = {spacing}: expected > 0")
    n = x.shape[0]
    h = p.kernel_radius * spacing
    if p.isotropic or n == 0:
        g = np.zeros((n, 3, 3))
        g[:, 0, 0] = g[:, 1, 1] = g[:, 2, 2] = 1.0 / h
        return AnisotropicKernels(
            x.copy(), g, np.full(n, h**-3), np.full((n, 3), h), np.full(n, -1, np.int64)
        )
    r = 2.0 * h
    mean, cov, count = _moments(x, r)
    g = np.empty((n, 3, 3))
    det_g = np.empty(n)
    extent = np.empty((n, 3))
    anisotropy_matrices(cov, count, h, float(p.k_r), float(p.k_s),
                        float(p.k_n), int(p.n_eps), g, det_g, extent)  # fmt: skip
    centres = np.empty_like(x)
    smooth_centres(x, mean, float(p.smoothing), centres)
    if p.inflation > 0.0 and p.smoothing > 0.0:
        mean2, _, _ = _moments(centres, r)
        inflated = np.empty_like(x)
        inflate_centres(x, centres, mean2, float(p.inflation), inflated)
        centres = inflated
    return AnisotropicKernels(centres, g, det_g, extent, count)


def colour_field(
    kernels: AnisotropicKernels,
    volume: np.ndarray,
    origin: np.ndarray,
    cell_size: float,
    shape: tuple[int, int, int],
) -> np.ndarray:
    """The colour field ``phi = sum_j V_j det(G_j) P(|G_j (x - xbar_j)|)`` at grid nodes (YT13 Eq. 5).

    Args:
        kernels: The particles' kernels (:func:`anisotropic_kernels`).
        volume: Particle volumes ``V_j = m_j / rho_j``, (n,), m^3.
        origin: Position of node (0, 0, 0), (3,), m.
        cell_size: Node spacing, m.
        shape: Number of nodes along x, y, z.

    Returns:
        ``phi`` at node ``origin + (a, b, c) * cell_size``, ``shape``, float32, dimensionless
        (about 1 inside the liquid).
    """
    nx, ny, nz = (int(s) for s in shape)
    field = np.zeros((nx, ny, nz), np.float32)
    n = kernels.centres.shape[0]
    if n == 0 or nx == 0:
        return field
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    cs = float(cell_size)
    first = np.empty(n, np.int64)
    last = np.empty(n, np.int64)
    first_planes(kernels.centres, kernels.extent, origin[0], cs, nx, first, last)
    width = int(max(int(np.max(last - first)) + 1, 1))
    plane_start = np.empty(nx + 2, np.int64)
    order = np.empty(n, np.int64)
    counting_sort(first, nx + 1, plane_start, order)
    vol = np.ascontiguousarray(volume, dtype=np.float64).reshape(n)
    splat_colour(kernels.centres, kernels.g, kernels.det_g, vol, kernels.extent, origin, cs,
                 field, plane_start, order, width)  # fmt: skip
    return field


def particle_surface(
    x: np.ndarray,
    volume: np.ndarray,
    spacing: float,
    params: AnisotropicParams | None = None,
    gas_mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The liquid surface of SPH particles as a closed, oriented triangle mesh (YT13).

    The colour grid has nodes every ``cell_factor * spacing`` over the bounding boxes of all
    kernels plus two empty nodes on every side, so the iso-surface closes inside the grid.

    Args:
        x: Particle positions, (n, 3), m.
        volume: Particle volumes ``m / rho``, (n,), m^3.
        spacing: Particle spacing (the rest distance of the simulation), m.
        params: Reconstruction parameters (default :class:`AnisotropicParams`).
        gas_mask: Optional (n,) bool: particles that are gas of large bubbles (``c_g >= theta2``);
            they are left out of the liquid, so the gas pockets they fill become cavities.

    Returns:
        ``(vertices, faces)``: (m, 3) float64 m, (k, 3) int64, wound counter-clockwise seen from
        the gas (normals from the liquid into the gas), the conventions of
        :func:`vfbubbles.geometry.surfaces.liquid_surface`; both empty without liquid particles.

    Raises:
        ValueError: on wrong shapes, non-finite values, bad parameters or a colour grid beyond
            :data:`MAX_NODES` nodes.
    """
    p = AnisotropicParams() if params is None else params
    p.validate()
    x = _positions(x)
    n = x.shape[0]
    vol = np.asarray(volume, dtype=np.float64)
    if vol.shape != (n,):
        raise ValueError(f"volume must have shape ({n},), got {vol.shape}")
    if not np.all(np.isfinite(vol)):
        raise ValueError("volume has non-finite values")
    if gas_mask is not None:
        gm = np.asarray(gas_mask, dtype=bool)
        if gm.shape != (n,):
            raise ValueError(f"gas_mask must have shape ({n},), got {gm.shape}")
        x = np.ascontiguousarray(x[~gm])
        vol = vol[~gm]
    empty = (np.zeros((0, 3), dtype=np.float64), np.zeros((0, 3), dtype=np.int64))
    if x.shape[0] == 0:
        return empty
    k = anisotropic_kernels(x, spacing, p)
    cs = p.cell_factor * float(spacing)
    lo = np.min(k.centres - k.extent, axis=0) - 2.0 * cs
    hi = np.max(k.centres + k.extent, axis=0) + 2.0 * cs
    shape = np.ceil((hi - lo) / cs).astype(np.int64) + 1
    if float(np.prod(shape.astype(np.float64))) > MAX_NODES:
        raise ValueError(f"particle_surface: colour grid of {tuple(shape)} nodes is too large")
    phi = colour_field(k, vol, lo, cs, tuple(shape))
    v, f = contour_outward(phi, p.iso, lo, cs)
    if p.min_cavity > 0.0 and f.shape[0]:
        v, f = fill_small_cavities(v, f, p.min_cavity * float(spacing) ** 3)
    return v, f


def fill_small_cavities(
    v: np.ndarray, f: np.ndarray, min_volume: float
) -> tuple[np.ndarray, np.ndarray]:
    """Drop the components of a closed mesh whose signed volume is in ``(-min_volume, 0]``.

    Args:
        v: Vertices, (m, 3), m.
        f: Triangles, (k, 3), of a closed, consistently oriented mesh (normals outward).
        min_volume: Smallest cavity volume kept, m^3.

    Returns:
        ``(vertices, faces)`` without the small cavities (unused vertices removed, faces
        re-indexed); still closed.
    """
    _, labels, vols = component_volumes(v, f)
    drop = (vols <= 0.0) & (vols > -float(min_volume))
    if not np.any(drop):
        return v, f
    return used_vertices_only(v, f[~drop[labels]])
