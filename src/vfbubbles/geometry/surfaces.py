"""Liquid surfaces of grid data as triangle meshes (paper Sec. 3.1 / 4.2).

Large (resolved) bubbles of a grid simulation are not turned into particles: they are part of the
liquid surface, the iso-surface of the volume fraction. :func:`liquid_surface` extracts it with
marching cubes as a closed, consistently oriented triangle mesh around the liquid, so a resolved
bubble inside the liquid shows up as a cavity (an inner closed component whose normals point into
the gas). The rest of the module measures such meshes and writes them as PLY.

Two surfaces:

- :func:`category_surface` (what ``vfbubbles`` writes by default): the boundary of the large
  category (``c_g >= theta2``, ``core.categories``), so that every cell that may hold small or
  medium bubbles lies inside the liquid mesh, whole, and every large bubble inside the liquid
  (``geometry.large``) is one cavity. See its docstring for the field it contours.
- :func:`liquid_surface`: the set where the cell-centred gas fraction ``alpha_g`` equals
  ``threshold``; the liquid side is ``alpha_g < threshold``. Internally the liquid fraction
  ``1 - alpha_g`` is contoured at ``1 - threshold``, which is the same surface.
"""

from __future__ import annotations

import os

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from skimage.measure import marching_cubes

from vfbubbles.core.frames import FrameError, UniformGrid
from vfbubbles.io import ply


def liquid_surface(
    grid: UniformGrid,
    alpha_g: np.ndarray,
    threshold: float = 0.5,
    solid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The liquid surface ``alpha_g == threshold`` of a grid field, as a closed triangle mesh.

    The cell-centred liquid fraction ``1 - alpha_g`` is padded with one layer of gas
    (``alpha_g = 1``) on every side of the domain before marching cubes. Without the padding, liquid
    touching the domain boundary would leave the mesh open there (marching cubes only sees the
    field between cell centres); with it, the surface closes half a cell outside the last liquid
    cell centre, i.e. on the domain boundary itself, and the mesh is a watertight surface around
    the liquid. Gas bubbles inside the liquid become cavities: inner closed components whose normals
    point into the gas, so they have negative signed volume.

    Args:
        grid: The grid the field lives on (cell centres ``origin + (i + 0.5) * cell_size``).
        alpha_g: Gas volume fraction per cell, shape ``grid.shape``, in [0, 1].
        threshold: Gas fraction on the surface, strictly between 0 and 1.
        solid: Optional solid (obstacle) flag per cell, shape ``grid.shape``, bool. Solid cells hold
            no liquid and are treated as gas, so the mesh bounds the liquid only, including where it
            wets an obstacle.

    Returns:
        ``(vertices, faces)``: vertices in world coordinates, shape (m, 3), float64, m; triangles as
        vertex indices, shape (k, 3), int64, wound counter-clockwise seen from the gas, so the
        right-hand normal points from the liquid into the gas. Both are empty when the field has no
        surface (no cell on the liquid side of the threshold).

    Raises:
        FrameError: on a wrong shape, non-finite values or a threshold outside (0, 1).
    """
    threshold = float(threshold)
    if not 0.0 < threshold < 1.0:
        raise FrameError(f"liquid_surface: threshold must be in (0, 1), got {threshold}")
    a = np.asarray(alpha_g, dtype=np.float64)
    if a.shape != grid.shape:
        raise FrameError(f"liquid_surface: alpha_g has shape {a.shape}, expected {grid.shape}")
    if not np.all(np.isfinite(a)):
        raise FrameError("liquid_surface: alpha_g has non-finite values")
    liquid = 1.0 - np.clip(a, 0.0, 1.0)
    if solid is not None:
        s = np.asarray(solid, dtype=bool)
        if s.shape != grid.shape:
            raise FrameError(f"liquid_surface: solid has shape {s.shape}, expected {grid.shape}")
        liquid = np.where(s, 0.0, liquid)
    level = 1.0 - threshold
    empty = (np.zeros((0, 3), dtype=np.float64), np.zeros((0, 3), dtype=np.int64))
    if not np.any(liquid > level):
        return empty
    padded = np.pad(liquid, 1, mode="constant", constant_values=0.0)  # a layer of gas outside
    # Padded index p is grid cell p - 1, whose centre is origin + (p - 1 + 0.5) * cell_size.
    return contour_outward(padded, level, grid.origin, grid.cell_size, index_offset=-0.5)


#: Smallest magnitude of a sample of :func:`category_field`, so that no sample is on the
#: iso-level itself (the surface keeps a positive distance from every liquid cell).
CATEGORY_EPS = 1e-3
#: Weight of a liquid cell's fill ``1 - alpha_g`` in :func:`category_field`: the surface lies
#: ``w / (w + depth)`` of a half cell beyond a liquid cell's face (up to 0.1 cells with 0.25), so
#: that it stays near the faces between the categories, where the large bubbles' gas begins
#: (their cavities keep most of their cells' volume), and still moves with how full the last
#: liquid cell is.
FILL_WEIGHT = 0.25
#: Where :func:`category_surface` crosses beyond a domain face that liquid touches, in half
#: cells: just outside, so that bubbles on the face (the models keep them in the domain, and
#: float32 files round them) are inside the liquid, and near enough to be the face, as
#: :func:`liquid_surface`'s is.
WALL_OFFSET = 1e-3
#: Value of the samples outside the domain beside a gas sample.
OUTSIDE = -1.0


def _half_cell_sums(a: np.ndarray) -> np.ndarray:
    """Per-cell values summed onto the samples of the half-cell lattice.

    Sample ``k`` along an axis of ``n`` cells (``k = 0 .. 2 n``) lies at ``k / 2`` cells from the
    domain's lower face: an odd ``k`` is the centre of cell ``(k - 1) / 2``, an even ``k`` the
    face between cells ``k / 2 - 1`` and ``k / 2`` (one of them outside at the domain's faces).
    Each sample gets the sum of ``a`` over the cells that touch it (1 to 8).

    Args:
        a: Values per cell, (nx, ny, nz).

    Returns:
        (2 nx + 1, 2 ny + 1, 2 nz + 1) float64.
    """
    out = np.asarray(a, dtype=np.float64)
    for axis in range(3):
        n = out.shape[axis]
        moved = np.moveaxis(out, axis, 0)
        s = np.zeros((2 * n + 1, *moved.shape[1:]))
        s[1::2] = moved
        s[2:-1:2] = moved[:-1] + moved[1:]
        s[0] = moved[0]
        s[-1] = moved[-1]
        out = np.moveaxis(s, 0, axis)
    return out


def category_field(
    grid: UniformGrid,
    alpha_g: np.ndarray,
    c_g: np.ndarray,
    theta2: float,
    solid: np.ndarray | None = None,
    filled: np.ndarray | None = None,
    inside: np.ndarray | None = None,
) -> np.ndarray:
    """The field :func:`category_surface` contours at 0, on the half-cell lattice.

    Samples lie at the cell centres, face centres, edge midpoints and corners of the cells
    (:func:`_half_cell_sums`). A cell is *liquid* when it is neither large (``c_g < theta2``) nor
    solid, or is ``filled``. A sample that touches a liquid cell is positive: the mean over its
    liquid cells of ``max(FILL_WEIGHT (1 - alpha_g), CATEGORY_EPS)``; any other is negative: minus the mean
    over its cells of ``max((c_g - theta2) / (1 - theta2), CATEGORY_EPS)`` (1 for solid cells).
    So every sample of a liquid cell's box is positive and the surface never enters it (marching
    cubes puts no triangle in a cube of one sign); it lies between a liquid cell's face and the
    centre of the large cell beyond, nearer the centre the fuller the liquid cell and the less
    deep the gas. Along an axis of one cell (2D data), the samples on the domain's faces that
    touch only ``inside`` cells are ``+CATEGORY_EPS``: a thin film that closes the bubble there,
    so that a bubble of 2D data is a cavity too, not a hole through the slab.

    Args:
        grid: The grid.
        alpha_g: Gas volume fraction per cell, ``grid.shape``.
        c_g: Gas mass fraction per cell, ``grid.shape``.
        theta2: Gas mass fraction at and above which a cell is large, in (0, 1].
        solid: Solid cells (bool, ``grid.shape``) or None.
        filled: Large cells counted as liquid (the inside gas regions too small to be large
            bubbles, ``geometry.large``), bool, or None.
        inside: Cells of the large bubbles (closed by films on one-cell axes), bool, or None.

    Returns:
        ``(2 nx + 1, 2 ny + 1, 2 nz + 1)`` float64, positive in the liquid; no sample is 0.
    """
    a = np.clip(np.asarray(alpha_g, dtype=np.float64), 0.0, 1.0)
    c = np.asarray(c_g, dtype=np.float64)
    liquid = c < theta2
    if filled is not None:
        liquid |= np.asarray(filled, dtype=bool)
    depth = np.maximum((c - theta2) / max(1.0 - theta2, CATEGORY_EPS), CATEGORY_EPS)
    if solid is not None:
        s = np.asarray(solid, dtype=bool)
        liquid &= ~s
        depth = np.where(s, 1.0, depth)
    fill = np.maximum(FILL_WEIGHT * (1.0 - a), CATEGORY_EPS)
    n_liquid = _half_cell_sums(liquid)
    n_cells = _half_cell_sums(np.ones(grid.shape))
    wet = _half_cell_sums(np.where(liquid, fill, 0.0))
    dry = _half_cell_sums(np.where(liquid, 0.0, depth))
    with np.errstate(invalid="ignore", divide="ignore"):
        field = np.where(n_liquid > 0, wet / n_liquid, -dry / (n_cells - n_liquid))
    if inside is not None:
        cavity = _half_cell_sums(np.asarray(inside, dtype=bool) & ~liquid)
        for axis, n in enumerate(grid.shape):
            if n != 1:
                continue
            faces, touching = np.moveaxis(field, axis, 0), np.moveaxis(cavity, axis, 0)
            for k in (0, 2):  # the two faces of the axis (views: written into field)
                faces[k][(touching[k] > 0) & (faces[k] < 0)] = CATEGORY_EPS
    return field


def category_surface(
    grid: UniformGrid,
    alpha_g: np.ndarray,
    c_g: np.ndarray,
    theta2: float,
    solid: np.ndarray | None = None,
    filled: np.ndarray | None = None,
    inside: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The liquid surface of a grid frame at the large-category boundary, a closed mesh.

    Marching cubes of :func:`category_field` at 0 on the half-cell lattice, padded by one layer
    of negative samples that put the surface :data:`WALL_OFFSET` half cells outside the domain's
    faces where liquid touches them (on them, as :func:`liquid_surface`'s, to a thousandth). Every cell with ``c_g < theta2`` (and every ``filled``
    cell) lies inside the mesh, its whole box, so no small or medium bubble lies outside the
    liquid; each large bubble (``inside``: ``geometry.large.grid_regions``) is one cavity.

    Args:
        grid: The grid.
        alpha_g: Gas volume fraction per cell, ``grid.shape``, in [0, 1].
        c_g: Gas mass fraction per cell, ``grid.shape``, in [0, 1].
        theta2: Gas mass fraction at and above which a cell is large, in (0, 1].
        solid: Solid cells (bool) or None: neither liquid nor bubble, as gas in the mesh.
        filled: Large cells the liquid takes in (too small inside regions), bool, or None.
        inside: The large bubbles' cells, bool, or None (see :func:`category_field`).

    Returns:
        ``(vertices, faces)`` as :func:`liquid_surface`'s: (m, 3) float64 m, (k, 3) int64,
        normals from the liquid into the gas; both empty without a liquid cell.

    Raises:
        FrameError: on a wrong shape, non-finite values or ``theta2`` outside (0, 1].
    """
    theta2 = float(theta2)
    if not 0.0 < theta2 <= 1.0:
        raise FrameError(f"category_surface: theta2 must be in (0, 1], got {theta2}")
    for name, arr in (("alpha_g", alpha_g), ("c_g", c_g), ("solid", solid), ("filled", filled),
                      ("inside", inside)):  # fmt: skip
        if arr is not None and np.shape(arr) != grid.shape:
            raise FrameError(
                f"category_surface: {name} has shape {np.shape(arr)}, expected {grid.shape}"
            )
    for name, arr in (("alpha_g", alpha_g), ("c_g", c_g)):
        if not np.all(np.isfinite(arr)):
            raise FrameError(f"category_surface: {name} has non-finite values")
    field = category_field(grid, alpha_g, c_g, theta2, solid, filled, inside)
    edge = np.pad(field, 1, mode="edge")
    # outside a positive sample w: -w (1 - t) / t puts the crossing at t = WALL_OFFSET from it,
    # the same everywhere, so a wall of the domain is a plane
    outside = np.where(edge > 0.0, -edge * (1.0 - WALL_OFFSET) / WALL_OFFSET, OUTSIDE)
    padded = outside.copy()
    padded[1:-1, 1:-1, 1:-1] = field
    # padded sample p lies at origin + (p - 1) half cells
    return contour_outward(padded, 0.0, grid.origin, 0.5 * grid.cell_size, index_offset=-1.0)


def contour_outward(
    field: np.ndarray,
    level: float,
    origin: np.ndarray,
    cell_size: np.ndarray | float,
    index_offset: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes (scikit-image) of a field that is high inside the liquid, normals outward.

    The caller pads ``field`` so that its border samples are on the low (gas) side of ``level``;
    the mesh is then closed. Sample ``p`` (index triple) lies at
    ``origin + (p + index_offset) * cell_size``.

    Args:
        field: Samples, shape (nx, ny, nz), float32 or float64, high inside the liquid.
        level: Iso value, within the range of ``field``.
        origin: Reference position, (3,) m: sample (0, 0, 0) lies at
            ``origin + index_offset * cell_size``.
        cell_size: Sample spacing, scalar or (3,), m.
        index_offset: Added to the sample indices before scaling (e.g. -0.5 for cell centres of a
            grid padded by one layer).

    Returns:
        ``(vertices, faces)``: (m, 3) float64 m and (k, 3) int64, wound counter-clockwise seen
        from the low side, so the right-hand normal points from the liquid into the gas; both empty
        when nothing crosses ``level``.
    """
    empty = (np.zeros((0, 3), dtype=np.float64), np.zeros((0, 3), dtype=np.int64))
    if not (np.max(field) > level > np.min(field)):
        return empty
    verts, faces, _, _ = marching_cubes(
        field, level=level, spacing=(1.0, 1.0, 1.0), gradient_direction="descent"
    )
    if faces.shape[0] == 0:
        return empty
    vertices = origin + (verts.astype(np.float64) + index_offset) * cell_size
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    # skimage's winding with "descent" on a field that is high inside gives normals pointing into
    # the high side; reverse it so normals point from the liquid (high) into the gas (low).
    faces = faces[:, ::-1].copy()
    return vertices, faces


def _triangles(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64)
    return v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]


def mesh_area(v: np.ndarray, f: np.ndarray) -> float:
    """Total area of a triangle mesh.

    Args:
        v: Vertices, shape (m, 3), m.
        f: Triangles as vertex indices, shape (k, 3).

    Returns:
        The sum of the triangle areas, m^2.
    """
    if len(f) == 0:
        return 0.0
    a, b, c = _triangles(v, f)
    return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


def mesh_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Signed volume enclosed by a closed triangle mesh (divergence theorem).

    ``V = sum over triangles of a . (b x c) / 6``: positive when the normals (right-hand rule on the
    winding) point outward, negative for an inward-oriented component such as a cavity. For a mesh
    of several closed components it is the sum of their signed volumes.

    Args:
        v: Vertices, shape (m, 3), m.
        f: Triangles as vertex indices, shape (k, 3).

    Returns:
        The signed volume, m^3.
    """
    if len(f) == 0:
        return 0.0
    a, b, c = _triangles(v, f)
    # Centre on the first vertex to reduce round-off far from the origin (the result is unchanged
    # for a closed mesh).
    o = a[0]
    return float(np.einsum("ij,ij->i", a - o, np.cross(b - o, c - o)).sum() / 6.0)


def _directed_edges(f: np.ndarray) -> np.ndarray:
    f = np.asarray(f, dtype=np.int64)
    return f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def is_closed_manifold(f: np.ndarray) -> bool:
    """Whether a triangle mesh is closed, edge-manifold and consistently oriented.

    True when every edge is shared by exactly two triangles that traverse it in opposite
    directions (and no triangle repeats a vertex). Pinched vertices (two sheets touching at a single
    vertex) are not detected. A mesh without faces counts as closed.

    Args:
        f: Triangles as vertex indices, shape (k, 3).

    Returns:
        True for a closed, oriented, edge-manifold mesh.
    """
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    if f.shape[0] == 0:
        return True
    if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
        return False
    e = _directed_edges(f)
    uniq = np.unique(e, axis=0)
    if uniq.shape[0] != e.shape[0]:  # a directed edge used twice: > 2 faces or flipped orientation
        return False
    rev = np.unique(e[:, ::-1], axis=0)
    return bool(np.array_equal(uniq, rev))  # every edge also traversed the other way, once


def face_components(f: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of a triangle mesh (faces sharing a vertex are connected).

    Args:
        f: Triangles as vertex indices, shape (k, 3).

    Returns:
        ``(n, labels)``: the number of components and the component of each face, shape (k,),
        int64, in ``0 .. n - 1``.
    """
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    if f.shape[0] == 0:
        return 0, np.zeros(0, dtype=np.int64)
    e = _directed_edges(f)
    m = int(f.max()) + 1
    adj = coo_matrix((np.ones(e.shape[0]), (e[:, 0], e[:, 1])), shape=(m, m))
    _, vlabel = connected_components(adj, directed=False)
    # Relabel to the components actually used by faces (unused vertices form their own).
    _, labels = np.unique(vlabel[f[:, 0]], return_inverse=True)
    return int(labels.max()) + 1, labels.astype(np.int64)


def component_volumes(v: np.ndarray, f: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """The signed volume of each connected component of a closed triangle mesh (negative for
    a cavity: normals into it).

    Args:
        v: Vertices, (m, 3), m.
        f: Triangles, (k, 3), consistently oriented.

    Returns:
        ``(n, labels, volumes)``: :func:`face_components` and each component's signed volume,
        (n,) float64, m^3 (tetrahedra to the first face's first vertex).
    """
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    n, labels = face_components(f)
    if n == 0:
        return 0, labels, np.zeros(0)
    a, b, c = (np.asarray(v, dtype=np.float64)[f[:, k]] for k in range(3))
    o = a[0]
    tet = np.einsum("ij,ij->i", a - o, np.cross(b - o, c - o)) / 6.0
    return n, labels, np.bincount(labels, weights=tet, minlength=n)


def used_vertices_only(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh ``(v, f)`` without the vertices no face uses (the rest in their order), its
    faces re-indexed, int64."""
    used, inverse = np.unique(f, return_inverse=True)
    return np.ascontiguousarray(v[used]), inverse.reshape(np.shape(f)).astype(np.int64)


#: First header comment of a liquid surface PLY.
SURFACE_PLY_COMMENT = "vfbubbles liquid surface"


def mesh_ply_bytes(v: np.ndarray, f: np.ndarray) -> bytes:
    """Binary little-endian PLY of a liquid surface (``io.ply.mesh_ply_bytes``, its comment).

    Args:
        v: Vertices, shape (m, 3), m (stored as float32 ``x y z``).
        f: Triangles as vertex indices, shape (k, 3) (stored as an int32 ``vertex_indices`` list).

    Returns:
        The PLY file's bytes.
    """
    return ply.mesh_ply_bytes(v, f, SURFACE_PLY_COMMENT)


def write_mesh_ply(path: str | os.PathLike, v: np.ndarray, f: np.ndarray) -> None:
    """Write a liquid surface as binary PLY, atomically (see :func:`mesh_ply_bytes`).

    Args:
        path: Destination file.
        v: Vertices, shape (m, 3), m.
        f: Triangles as vertex indices, shape (k, 3).
    """
    ply.write_mesh_ply(path, v, f, SURFACE_PLY_COMMENT)
