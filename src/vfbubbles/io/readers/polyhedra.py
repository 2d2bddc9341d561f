"""OpenFOAM polyMesh cells as polyhedra, and their exact overlaps with a uniform grid.

A polyMesh gives points, faces (point lists, counter-clockwise seen from the side the face's area
vector points to), and each face's owner cell (the area vector points out of it) and, for
internal faces, neighbour cell. This module reads that into a :class:`PolyhedralMesh`: the geometry
OpenFOAM itself computes (``primitiveMesh``: face centres and area vectors from the triangles of
each face's point average; cell volumes and centres from the pyramids on each face), which cells
are boxes, and the connectivity the overlap kernel needs.

**Boxes.** A cell is a box when all its points lie on the faces of its bounding box and its volume
is the box's (within :data:`BOX_POINT_RTOL` and :data:`BOX_VOLUME_RTOL`). That is decided by
geometry, not by counting faces: a split hex of snappyHexMesh or refineMesh (a hex with extra
points on its faces and edges, hanging nodes) is a box. A polyhedron lies within its bounding box,
so a cell taken for a box differs from it by at most ``BOX_VOLUME_RTOL`` of its volume. Box cells
go through the exact box/box overlaps of :mod:`vfbubbles.io.readers.mesh`.

**Polyhedra.** Every other cell is the closed surface of its faces, a non-planar face (points more
than :data:`PLANAR_RTOL` of its size off the plane through its centre) taken as the fan of
triangles from its face centre to its edges: the decomposition OpenFOAM's own geometry uses (its
cell volume is that surface's volume), so the polyhedron resampled is the one the solver
integrated over. Its overlap ``|t ∩ i|`` with each grid cell ``t`` is computed exactly (up to
rounding) by clipping the polyhedron at the grid planes (:mod:`.polyhedra_kernels`); this holds
for convex and non-convex cells alike. Each cell's overlaps sum to its volume to rounding
(relative 1e-13 and below), so resampling conserves the gas volume of every cell.

Error bound: none from the polyhedral path beyond rounding and the planar tolerance (a face kept
as a polygon is at most ``PLANAR_RTOL`` of its size off its fan: relative volume error below
``PLANAR_RTOL`` per face). The only approximation is OpenFOAM's: a non-planar face is a fan of
triangles, whereas the true shape between its points is not defined by the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfbubbles.core.frames import FrameError, UniformGrid
from vfbubbles.io.readers import polyhedra_kernels as kern

#: A point is on a face of its cell's bounding box within this fraction of the box's size
#: (as box meshes were read before: OpenFOAM writes 6 significant digits by default).
BOX_POINT_RTOL = 1e-6
#: A cell whose points are all on its bounding box's faces is that box when its volume is the
#: box's within this fraction (a hex with corners off by BOX_POINT_RTOL differs by up to 6 times it).
BOX_VOLUME_RTOL = 1e-5
#: A face enters as one polygon when no point is further than this fraction of its size off the
#: plane through its centre, else as the fan of triangles from its centre.
PLANAR_RTOL = 1e-13
#: How many times the node capacity may double when a piece outgrows it.
MAX_CAPACITY_DOUBLINGS = 4

_FAILURES = {
    kern.NOT_CLOSED: "is not closed (an edge is not shared by exactly two of its faces)",
    kern.NON_MANIFOLD: "is not a simple polyhedron (its faces around a point are not one fan)",
    kern.DEGENERATE: "has a face with fewer than three distinct points",
    kern.OVERFLOW: "is too complex to clip (more pieces than the kernel holds)",
    kern.CORRUPT: "could not be clipped (a face walk did not close)",
}


@dataclass
class PolyhedralMesh:
    """Cells of an OpenFOAM polyMesh: boxes where they are boxes, polyhedra otherwise.

    Attributes:
        cell_lo: Lower corner of each cell's bounding box, (n, 3) float64, m.
        cell_hi: Upper corner of each cell's bounding box, (n, 3) float64, m.
        centres: Cell centres (OpenFOAM's: volume-weighted pyramid centroids; the box's centre for
            a box), (n, 3) float64, m.
        volumes: Cell volumes (OpenFOAM's; the box's for a box), (n,) float64, m^3.
        is_box: (n,) bool: the cell is its bounding box (see the module doc).
        points: (n_points, 3) float64, m.
        face_ptr: (n_faces + 1,) int64: face f's points are ``face_pts[face_ptr[f]:face_ptr[f+1]]``.
        face_pts: (sum of face sizes,) int64, OpenFOAM's order.
        face_centres: (n_faces, 3) float64, m (OpenFOAM's face centres).
        face_planar: (n_faces,) bool: the face enters the clipping as one polygon.
        cell_ptr: (n + 1,) int64: cell c's faces are ``cell_faces[cell_ptr[c]:cell_ptr[c+1]]``.
        cell_faces: (n_faces + n_internal,) int64.
        cell_flip: (n_faces + n_internal,) bool: the cell is the face's neighbour.
        where: What the mesh was read from, for messages.
    """

    cell_lo: np.ndarray
    cell_hi: np.ndarray
    centres: np.ndarray
    volumes: np.ndarray
    is_box: np.ndarray
    points: np.ndarray
    face_ptr: np.ndarray
    face_pts: np.ndarray
    face_centres: np.ndarray
    face_planar: np.ndarray
    cell_ptr: np.ndarray
    cell_faces: np.ndarray
    cell_flip: np.ndarray
    where: str = "mesh"

    @property
    def n_cells(self) -> int:
        return int(self.cell_lo.shape[0])


def faces_csr(faces, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Faces as CSR ``(face_ptr, face_pts)``.

    Args:
        faces: A list of point-index lists (foamlib's ``faces``), or an (n_faces, m) array.
        where: For messages.

    Raises:
        FrameError: a face with fewer than three points.
    """
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        sizes = np.full(faces.shape[0], faces.shape[1], dtype=np.int64)
        flat = faces.astype(np.int64).ravel()
    else:
        sizes = np.fromiter(map(len, faces), dtype=np.int64, count=len(faces))
        flat = np.concatenate(faces).astype(np.int64) if len(faces) else np.zeros(0, np.int64)
    if np.any(sizes < 3):
        f = int(np.argmax(sizes < 3))
        raise FrameError(f"{where}: face {f} has {int(sizes[f])} points, expected at least 3")
    return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64), flat


def face_geometry(
    points: np.ndarray, face_ptr: np.ndarray, face_pts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """OpenFOAM's face centres and area vectors, and whether each face is planar.

    With ``e`` the mean of a face's points and the triangles ``(x_i, x_{i+1}, e)``, of normals
    ``n_i = (x_{i+1} - x_i) x (e - x_i)``: area vector ``A = 1/2 sum n_i``, centre
    ``sum |n_i| (x_i + x_{i+1} + e) / (3 sum |n_i|)`` (``primitiveMeshFaceCentresAndAreas``).

    Args:
        points: (n_points, 3) m.
        face_ptr, face_pts: Faces as CSR (see :func:`faces_csr`).

    Returns:
        ``(centres (n_faces, 3) m, areas (n_faces, 3) m^2, planar (n_faces,) bool)``.
    """
    sizes = np.diff(face_ptr)
    starts = face_ptr[:-1]
    face_of = np.repeat(np.arange(sizes.size), sizes)
    p = points[face_pts]
    nxt = np.arange(face_pts.size) + 1
    nxt[face_ptr[1:] - 1] = starts
    q = p[nxt]
    mean = np.add.reduceat(p, starts, axis=0) / sizes[:, None]
    e = mean[face_of]
    n = np.cross(q - p, e - p)
    a = np.linalg.norm(n, axis=1)
    sum_a = np.add.reduceat(a, starts)
    sum_ac = np.add.reduceat(a[:, None] * (p + q + e), starts, axis=0)
    degenerate = sum_a <= 0
    centres = np.where(
        degenerate[:, None], mean, sum_ac / (3 * np.where(degenerate, 1, sum_a))[:, None]
    )
    areas = 0.5 * np.add.reduceat(n, starts, axis=0)
    mag = np.linalg.norm(areas, axis=1)
    unit = areas / np.where(mag > 0, mag, 1)[:, None]
    rel = p - centres[face_of]
    off = np.abs(np.einsum("ij,ij->i", rel, unit[face_of]))
    size = np.sqrt(np.maximum.reduceat(np.einsum("ij,ij->i", rel, rel), starts))
    planar = (np.maximum.reduceat(off, starts) <= PLANAR_RTOL * size) & (mag > 0)
    return centres, areas, planar


def _check_topology(n_points, face_ptr, face_pts, owner, neighbour, where) -> int:
    """Index checks of a polyMesh; returns the number of cells."""
    n_faces = face_ptr.size - 1
    if face_pts.size and (face_pts.min() < 0 or face_pts.max() >= n_points):
        e = int(np.argmax((face_pts < 0) | (face_pts >= n_points)))
        f = int(np.searchsorted(face_ptr, e, side="right") - 1)
        raise FrameError(f"{where}: face {f} refers to point {int(face_pts[e])}, the mesh has "
                         f"{n_points} points")  # fmt: skip
    if owner.size != n_faces:
        raise FrameError(f"{where}: owner lists {owner.size} faces, faces holds {n_faces}")
    if neighbour.size > n_faces:
        raise FrameError(f"{where}: neighbour lists {neighbour.size} faces, more than the "
                         f"{n_faces} faces")  # fmt: skip
    if min(owner.min(initial=0), neighbour.min(initial=0)) < 0:
        raise FrameError(f"{where}: owner or neighbour holds a negative cell index")
    n_cells = int(max(owner.max(initial=-1), neighbour.max(initial=-1))) + 1
    if n_cells == 0:
        raise FrameError(f"{where}: the mesh has no cells")
    has = np.zeros(n_cells, bool)
    has[owner] = True
    has[neighbour] = True
    if not has.all():
        raise FrameError(f"{where}: cell {int(np.argmin(has))} has no faces")
    return n_cells


def _cell_faces(owner, neighbour, n_cells):
    """Cells as CSR over their faces: ``(cell_ptr, cell_faces, cell_flip, cell_of)``."""
    n_faces, n_int = owner.size, neighbour.size
    cell_of = np.concatenate([owner, neighbour])
    face = np.concatenate([np.arange(n_faces), np.arange(n_int)])
    flip = np.concatenate([np.zeros(n_faces, bool), np.ones(n_int, bool)])
    order = np.argsort(cell_of, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(cell_of, minlength=n_cells))])
    return ptr.astype(np.int64), face[order], flip[order], cell_of[order]


def _bounds(points, face_ptr, face_pts, cell_ptr, cell_faces):
    """Per cell: bounding box, and whether all its points lie on the box's faces."""
    sizes = np.diff(face_ptr)[cell_faces]
    ends = np.cumsum(sizes)
    idx = np.repeat(face_ptr[cell_faces] - ends + sizes, sizes) + np.arange(ends[-1])
    p = points[face_pts[idx]]  # each cell's points, once per face they are in, cell by cell
    first = np.concatenate([[0], ends])[cell_ptr[:-1]]
    lo = np.minimum.reduceat(p, first, axis=0)
    hi = np.maximum.reduceat(p, first, axis=0)
    cell = np.repeat(np.arange(cell_ptr.size - 1), np.diff(np.concatenate([first, [p.shape[0]]])))
    tol = BOX_POINT_RTOL * (hi - lo)[cell]
    on = ((np.abs(p - lo[cell]) <= tol) | (np.abs(p - hi[cell]) <= tol)).any(axis=1)
    return lo, hi, np.logical_and.reduceat(on, first)


def _check_closed(face_ptr, face_pts, cell_ptr, cell_faces, cell_flip, cells, where) -> None:
    """Every edge of each of ``cells`` is in exactly two of its faces, once each way."""
    if cells.size == 0:
        return
    c, a, b, n = kern.open_edge(face_ptr, face_pts, cell_ptr, cell_faces, cell_flip, cells)
    if c >= 0:
        raise FrameError(f"{where}: cell {c} is not closed: its edge between points {a} and {b} "
                         f"is in {n} of its faces (expected 2, once each way)")  # fmt: skip


def polyhedral_mesh(
    points: np.ndarray, faces, owner: np.ndarray, neighbour: np.ndarray, where: str
) -> PolyhedralMesh:
    """A polyMesh's cells, boxes told apart from polyhedra (see the module doc).

    Args:
        points: (n_points, 3) m.
        faces: Each face's point indices (foamlib's ``faces``: a list of arrays, or one array).
        owner: (n_faces,) int: the cell each face's area vector points out of.
        neighbour: (n_internal,) int: the cell on the other side of each internal face (the
            internal faces come first, as OpenFOAM writes them).
        where: What the mesh is read from, e.g. ``case/constant/polyMesh``; starts each message.

    Raises:
        FrameError: indices out of range, a face of fewer than three points, a cell without
            faces, a polyhedral cell that is not closed or has a volume <= 0.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise FrameError(f"{where}: points must be finite (x y z) triples")
    owner = np.asarray(owner, dtype=np.int64).ravel()
    neighbour = np.asarray(neighbour, dtype=np.int64).ravel()
    face_ptr, face_pts = faces_csr(faces, where)
    n_cells = _check_topology(points.shape[0], face_ptr, face_pts, owner, neighbour, where)
    fc, fa, planar = face_geometry(points, face_ptr, face_pts)
    cell_ptr, cell_faces, cell_flip, cell_of = _cell_faces(owner, neighbour, n_cells)
    lo, hi, on_box = _bounds(points, face_ptr, face_pts, cell_ptr, cell_faces)
    volumes, centres = _cell_geometry(fc, fa, cell_faces, cell_flip, cell_of, n_cells)
    box_volume = np.prod(hi - lo, axis=1)
    is_box = on_box & (np.abs(volumes - box_volume) <= BOX_VOLUME_RTOL * box_volume)
    poly = np.flatnonzero(~is_box)
    _check_closed(face_ptr, face_pts, cell_ptr, cell_faces, cell_flip, poly, where)
    if np.any(volumes[poly] <= 0):
        c = int(poly[np.argmax(volumes[poly] <= 0)])
        raise FrameError(f"{where}: cell {c} has volume {volumes[c]:.3g} m^3, expected > 0 "
                         "(faces listed clockwise?)")  # fmt: skip
    volumes = np.where(is_box, box_volume, volumes)
    centres = np.where(is_box[:, None], 0.5 * (lo + hi), centres)
    return PolyhedralMesh(
        lo,
        hi,
        centres,
        volumes,
        is_box,
        points,
        face_ptr,
        face_pts,
        fc,
        planar,
        cell_ptr,
        cell_faces,
        cell_flip,
        where,
    )


def _cell_geometry(fc, fa, cell_faces, cell_flip, cell_of, n_cells):
    """OpenFOAM's cell volumes and centres (``primitiveMeshCellCentresAndVols``).

    With ``c_e`` the mean of a cell's face centres, each face ``f`` (centre ``x_f``, outward area
    vector ``A_f``) gives the pyramid of ``3 V_f = A_f . (x_f - c_e)`` and centroid
    ``3/4 x_f + 1/4 c_e``: ``V = sum V_f``, ``c = sum V_f (3/4 x_f + 1/4 c_e) / V``. The signed sum
    is the exact volume of the faces' surface (fans for non-planar faces), convex or not.
    """
    count = np.bincount(cell_of, minlength=n_cells)
    x = fc[cell_faces]
    c_e = (
        np.stack(
            [np.bincount(cell_of, weights=x[:, a], minlength=n_cells) for a in range(3)], axis=1
        )
        / count[:, None]
    )
    sign = np.where(cell_flip, -1.0, 1.0)
    v3 = sign * np.einsum("ij,ij->i", fa[cell_faces], x - c_e[cell_of])
    vol3 = np.bincount(cell_of, weights=v3, minlength=n_cells)
    pc = 0.75 * x + 0.25 * c_e[cell_of]
    num = np.stack(
        [np.bincount(cell_of, weights=v3 * pc[:, a], minlength=n_cells) for a in range(3)], axis=1
    )
    centres = np.where(vol3[:, None] != 0, num / np.where(vol3 != 0, vol3, 1)[:, None], c_e)
    return vol3 / 3.0, centres


def _capacity(mesh: PolyhedralMesh, cells: np.ndarray) -> int:
    """Node capacity of the working polyhedra: a multiple of the cells' most half-edges."""
    sizes = np.diff(mesh.face_ptr)
    he = np.where(mesh.face_planar, sizes, 3 * sizes)
    counts = mesh.cell_ptr[cells + 1] - mesh.cell_ptr[cells]
    at = (
        np.repeat(mesh.cell_ptr[cells], counts)
        + np.arange(counts.sum())
        - np.repeat(np.cumsum(counts) - counts, counts)
    )
    per_cell = np.add.reduceat(he[mesh.cell_faces[at]], np.cumsum(counts) - counts)
    return kern.CAPACITY_FACTOR * int(per_cell.max()) + kern.CAPACITY_SLACK


def polyhedral_overlaps(
    mesh: PolyhedralMesh, grid: UniformGrid, cells: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact overlaps ``|t ∩ i|`` of the polyhedral cells ``cells`` with the grid's cells.

    Args:
        mesh: The mesh.
        grid: The uniform grid.
        cells: Mesh cells to do, (m,) int64 (the non-box ones).

    Returns:
        ``(target, source, volume)``: grid cell (C order), mesh cell, overlap volume (m^3) of
        each non-zero overlap; the overlaps of each cell sum to its volume (to rounding).

    Raises:
        FrameError: a cell that cannot be clipped (not closed, not a simple polyhedron).
    """
    cells = np.asarray(cells, dtype=np.int64)
    if cells.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    cap = _capacity(mesh, cells)
    for _ in range(MAX_CAPACITY_DOUBLINGS + 1):
        tgt, src, val, status, bad = kern.cell_overlaps(
            mesh.points, mesh.face_ptr, mesh.face_pts, mesh.face_centres, mesh.face_planar,
            mesh.cell_ptr, mesh.cell_faces, mesh.cell_flip, cells, mesh.centres, mesh.volumes,
            mesh.cell_lo, mesh.cell_hi, grid.origin, grid.cell_size,
            np.asarray(grid.shape, dtype=np.int64), cap,
        )  # fmt: skip
        if status != kern.OVERFLOW:
            break
        cap *= 2
    if status != kern.OK:
        raise FrameError(f"{mesh.where}: cell {bad} {_FAILURES[status]}")
    return tgt, src, val
