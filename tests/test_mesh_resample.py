"""Polyhedral and split-hex meshes resampled conservatively (io/readers/polyhedra*.py, mesh.py).

References: convex pieces by brute-force vertex enumeration (every triple of bounding planes
solved, the feasible points' convex hull measured by SciPy), signed fan tetrahedra for
non-planar and non-convex cells, and the exact box path for split hexes.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull, QhullError, Voronoi

from vfbubbles.core.frames import FrameError, UniformGrid
from vfbubbles.io.readers.mesh import (
    BoxMesh,
    Resampler,
    box_mesh_from_polymesh,
    mesh_from_polymesh,
    overlap_matrix,
    resample_grid,
    uniform_mapping,
)
from vfbubbles.io.readers.polyhedra import PolyhedralMesh, polyhedral_mesh

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "data" / "openfoam"
SHARED = ROOT.parent / "shared" / "data" / "openfoam"
FEASIBLE = 1e-10  # a vertex of a half-space intersection may be off its planes by rounding


# -- references ---------------------------------------------------------------------------------


def convex_volume(normals: np.ndarray, offsets: np.ndarray) -> float:
    """Volume of ``{x : normals @ x <= offsets}`` (bounded), by enumerating its vertices."""
    triples = np.array(list(itertools.combinations(range(len(offsets)), 3)))
    a = normals[triples]
    b = offsets[triples]
    det = np.linalg.det(a)
    ok = np.abs(det) > 1e-12
    x = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    scale = max(1.0, np.abs(offsets).max())
    x = x[np.all(x @ normals.T <= offsets + FEASIBLE * scale, axis=1)]
    if len(x) < 4:
        return 0.0
    try:
        return float(ConvexHull(x).volume)
    except QhullError:  # flat: no volume
        return 0.0


def box_planes(lo, hi):
    e = np.eye(3)
    return np.vstack([e, -e]), np.concatenate([hi, -np.asarray(lo)])


def grid_boxes(grid: UniformGrid):
    """Lower and upper corners of every grid cell, C order."""
    idx = np.stack(np.unravel_index(np.arange(grid.n_cells), grid.shape), axis=1)
    lo = grid.origin + idx * grid.cell_size
    return lo, lo + grid.cell_size


def tet_planes(t: np.ndarray):
    """Half-spaces of a tetrahedron (4, 3), either orientation."""
    normals, offsets = [], []
    for k in range(4):
        face = np.delete(t, k, axis=0)
        n = np.cross(face[1] - face[0], face[2] - face[0])
        if n @ (t[k] - face[0]) > 0:
            n = -n
        normals.append(n)
        offsets.append(n @ face[0])
    return np.array(normals), np.array(offsets)


def fan_tets(mesh: PolyhedralMesh, c: int):
    """The signed tetrahedra (apex the cell centre) of cell c's faces, fans from face centres."""
    out = []
    for f, flip in zip(
        mesh.cell_faces[mesh.cell_ptr[c] : mesh.cell_ptr[c + 1]],
        mesh.cell_flip[mesh.cell_ptr[c] : mesh.cell_ptr[c + 1]],
        strict=True,
    ):
        pts = mesh.points[mesh.face_pts[mesh.face_ptr[f] : mesh.face_ptr[f + 1]]]
        if flip:
            pts = pts[::-1]
        for i in range(len(pts)):
            t = np.array([mesh.centres[c], mesh.face_centres[f], pts[i], pts[(i + 1) % len(pts)]])
            sign = np.sign(np.linalg.det(t[1:] - t[0]))
            out.append((t, sign))
    return out


def reference_column(mesh: PolyhedralMesh, c: int, grid: UniformGrid) -> np.ndarray:
    """``|t ∩ c|`` for every grid cell t: the signed sum over c's fan tetrahedra."""
    lo, hi = grid_boxes(grid)
    col = np.zeros(grid.n_cells)
    for t, sign in fan_tets(mesh, c):
        tn, to = tet_planes(t)
        near = np.flatnonzero(
            np.all(lo < t.max(axis=0), axis=1) & np.all(hi > t.min(axis=0), axis=1)
        )
        for g in near:
            bn, bo = box_planes(lo[g], hi[g])
            col[g] += sign * convex_volume(np.vstack([tn, bn]), np.concatenate([to, bo]))
    return col


def column(mesh, grid: UniformGrid, c: int) -> np.ndarray:
    return overlap_matrix(mesh, grid)[:, c].toarray().ravel()


# -- meshes -------------------------------------------------------------------------------------


def polygon_order(pts: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Indices ordering planar convex-boundary points counter-clockwise about ``normal``."""
    c = pts.mean(axis=0)
    normal = normal / np.linalg.norm(normal)
    u = np.cross(normal, [1.0, 0, 0] if abs(normal[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    return np.argsort(np.arctan2((pts - c) @ v, (pts - c) @ u))


def random_convex_cell(rng, n_planes: int):
    """A random convex polyhedron about the origin as a one-cell polyMesh, and its half-spaces."""
    normals = rng.normal(size=(n_planes, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    offsets = rng.uniform(0.5, 1.0, n_planes)
    bn, bo = box_planes(-np.ones(3), np.ones(3))  # keeps it bounded
    normals, offsets = np.vstack([normals, bn]), np.concatenate([offsets, bo])
    triples = np.array(list(itertools.combinations(range(len(offsets)), 3)))
    a = normals[triples]
    ok = np.abs(np.linalg.det(a)) > 1e-12
    x = np.linalg.solve(a[ok], offsets[triples][ok][..., None])[..., 0]
    x = x[np.all(x @ normals.T <= offsets + 1e-9, axis=1)]
    x = x[np.unique(np.round(x, 9), axis=0, return_index=True)[1]]  # generic: one per triple
    faces = []
    for n, o in zip(normals, offsets, strict=True):
        on = np.flatnonzero(np.abs(x @ n - o) < 1e-7)
        if len(on) >= 3:
            faces.append(on[polygon_order(x[on], n)])
    return (x, faces, np.zeros(len(faces), np.int64), np.zeros(0, np.int64)), (normals, offsets)


def boxes_to_polymesh(lo: np.ndarray, hi: np.ndarray, scale: float = 0.01):
    """A polyMesh of boxes that fill a box domain, with hanging nodes.

    Boxes are integer ``[lo, hi)`` (n, 3); a face is the overlap of two touching box sides (or a
    side on the domain boundary) and holds every box corner on its edges, so a box beside smaller
    ones has faces of 5 and more points, as refineMesh and snappyHexMesh write them.
    """
    corners = np.array(
        [np.where([i, j, k], hi, lo) for i, j, k in itertools.product((0, 1), repeat=3)]
    ).reshape(-1, 3)
    pts = np.unique(corners, axis=0)
    d_lo, d_hi = lo.min(axis=0), hi.max(axis=0)

    def face(a, x, r_lo, r_hi):
        b, c = (a + 1) % 3, (a + 2) % 3
        on = (
            (pts[:, a] == x)
            & (pts[:, b] >= r_lo[b]) & (pts[:, b] <= r_hi[b])
            & (pts[:, c] >= r_lo[c]) & (pts[:, c] <= r_hi[c])
            & ((pts[:, b] == r_lo[b]) | (pts[:, b] == r_hi[b])
               | (pts[:, c] == r_lo[c]) | (pts[:, c] == r_hi[c]))
        )  # fmt: skip
        idx = np.flatnonzero(on)
        n = np.eye(3)[a]
        return idx[polygon_order(pts[idx].astype(float), n)]

    internal, boundary = [], []
    for i in range(len(lo)):
        for a in range(3):
            if hi[i, a] == d_hi[a]:
                boundary.append((face(a, hi[i, a], lo[i], hi[i]), i))
            if lo[i, a] == d_lo[a]:
                boundary.append((face(a, lo[i, a], lo[i], hi[i])[::-1], i))
            b, c = (a + 1) % 3, (a + 2) % 3
            for j in np.flatnonzero(lo[:, a] == hi[i, a]):
                r_lo, r_hi = np.maximum(lo[i], lo[j]), np.minimum(hi[i], hi[j])
                if r_hi[b] > r_lo[b] and r_hi[c] > r_lo[c]:
                    f = face(a, hi[i, a], r_lo, r_hi)  # normal +a: out of i
                    internal.append((f, i, j) if i < j else (f[::-1], j, i))
    faces = [f for f, _, _ in internal] + [f for f, _ in boundary]
    owner = np.array([o for _, o, _ in internal] + [o for _, o in boundary])
    neighbour = np.array([n for _, _, n in internal])
    return pts * scale, faces, owner, neighbour


def refined_boxes(n=(4, 3, 2), refine=((0, 0, 0), (1, 0, 0), (2, 1, 1)), step=4):
    """Coarse boxes of ``step`` units, those at ``refine`` split 2 x 2 x 2."""
    lo, hi = [], []
    for ijk in itertools.product(*(range(m) for m in n)):
        o = np.array(ijk) * step
        if ijk in refine:
            for s in itertools.product((0, 1), repeat=3):
                lo.append(o + np.array(s) * step // 2)
                hi.append(lo[-1] + step // 2)
        else:
            lo.append(o)
            hi.append(o + step)
    return np.array(lo), np.array(hi)


def hex_grid_polymesh(n=(3, 3, 3), size=0.1, jitter=0.0, seed=0):
    """A structured hex mesh (faces of 4 points), interior points moved by ``jitter`` cells."""
    lo, hi = refined_boxes(n, refine=(), step=1)
    pts, faces, owner, neighbour = boxes_to_polymesh(lo, hi, scale=size)
    rng = np.random.default_rng(seed)
    interior = np.all((pts > 0) & (pts < np.array(n) * size - 1e-12), axis=1)
    pts = pts.copy()
    pts[interior] += rng.uniform(-jitter, jitter, (interior.sum(), 3)) * size
    return pts, faces, owner, neighbour


def voronoi_polymesh(n_seeds: int, seed: int = 0):
    """A Voronoi mesh of the unit cube (convex polyhedra, ~15 faces of ~5 points: as
    polyDualMesh and cfMesh make them); the seeds' mirror images bound the boundary cells."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.02, 0.98, (n_seeds, 3))
    mirrors = [s]
    for a in range(3):
        for side in (0.0, 1.0):
            m = s.copy()
            m[:, a] = 2 * side - m[:, a]
            mirrors.append(m)
    vor = Voronoi(np.vstack(mirrors))
    internal, boundary = [], []
    for (p, q), verts in zip(vor.ridge_points, vor.ridge_vertices, strict=True):
        if min(p, q) >= n_seeds:
            continue
        p, q = (p, q) if p < q else (q, p)
        verts = np.asarray(verts)
        normal = vor.points[q] - vor.points[p]
        verts = verts[polygon_order(vor.vertices[verts], normal)]
        (internal if q < n_seeds else boundary).append((verts, p, q))
    used = np.unique(np.concatenate([v for v, _, _ in internal + boundary]))
    new_id = np.full(len(vor.vertices), -1)
    new_id[used] = np.arange(used.size)
    pts = np.clip(vor.vertices[used], 0.0, 1.0)  # the boundary points lie on the cube to rounding
    faces = [new_id[v] for v, _, _ in internal + boundary]
    owner = np.array([p for _, p, _ in internal + boundary])
    neighbour = np.array([q for _, _, q in internal])
    return pts, faces, owner, neighbour


def as_polyhedra(mesh: PolyhedralMesh) -> PolyhedralMesh:
    """The same mesh with every cell sent through the polyhedral path."""
    return dataclasses.replace(mesh, is_box=np.zeros(mesh.n_cells, bool))


def assert_conserves(mesh, grid: UniformGrid) -> None:
    w = overlap_matrix(mesh, grid)
    np.testing.assert_allclose(np.asarray(w.sum(axis=0)).ravel(), mesh.volumes, rtol=1e-12)
    assert w.data.min() > -1e-15 * mesh.volumes.max()
    rng = np.random.default_rng(5)
    alpha = rng.uniform(size=mesh.n_cells)
    r = Resampler(mesh, grid)
    gas = (r.volume_fraction(alpha) * grid.cell_volume).sum()
    assert gas == pytest.approx((alpha * mesh.volumes).sum(), rel=1e-12)


# -- the kernel against the references ----------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_convex_cells_overlap_like_vertex_enumeration(seed):
    rng = np.random.default_rng(seed)
    (pts, faces, owner, nb), (normals, offsets) = random_convex_cell(rng, 8 + seed)
    mesh = polyhedral_mesh(pts, faces, owner, nb, "cell")
    assert not mesh.is_box[0] and mesh.face_planar.all()
    assert mesh.volumes[0] == pytest.approx(convex_volume(normals, offsets), rel=1e-9)
    origin = rng.uniform(-1.3, -1.0, 3)
    grid = UniformGrid(origin, rng.uniform(0.6, 0.9, 3), (4, 4, 4))  # covers it, cuts anywhere
    got = column(mesh, grid, 0)
    lo, hi = grid_boxes(grid)
    want = []
    for g in range(grid.n_cells):
        bn, bo = box_planes(lo[g], hi[g])
        want.append(convex_volume(np.vstack([normals, bn]), np.concatenate([offsets, bo])))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert got.sum() == pytest.approx(mesh.volumes[0], rel=1e-13)


@pytest.mark.parametrize("jitter", [0.15, 0.3])
def test_non_planar_hexes_overlap_like_their_fan_tetrahedra(jitter):
    mesh = polyhedral_mesh(*hex_grid_polymesh((2, 2, 2), jitter=jitter, seed=1), "hexes")
    assert not mesh.is_box.any() and not mesh.face_planar.all()
    grid = UniformGrid(np.zeros(3), np.full(3, 0.2 / 3), (3, 3, 3))
    for c in range(mesh.n_cells):
        np.testing.assert_allclose(column(mesh, grid, c), reference_column(mesh, c, grid),
                                   rtol=0, atol=1e-14)  # fmt: skip


def test_a_non_convex_cell_is_clipped_exactly():
    # an L-shaped prism: one cell of 8 faces, a re-entrant edge; it is two boxes
    xy = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    pts = np.vstack([np.c_[xy, np.zeros(6)], np.c_[xy, np.ones(6)]])
    faces = [list(range(5, -1, -1)), list(range(6, 12))]
    faces += [[i, (i + 1) % 6, (i + 1) % 6 + 6, i + 6] for i in range(6)]
    mesh = polyhedral_mesh(pts, faces, np.zeros(8, np.int64), np.zeros(0, np.int64), "L")
    assert mesh.volumes[0] == pytest.approx(3.0, rel=1e-14) and not mesh.is_box[0]
    two = BoxMesh(np.array([[0, 0, 0], [0, 1, 0.0]]), np.array([[2, 1, 1], [1, 2, 1.0]]))
    grid = UniformGrid([-0.1, -0.2, -0.05], [0.35, 0.45, 0.3], (7, 6, 4))
    want = np.asarray(overlap_matrix(two, grid).sum(axis=1)).ravel()
    np.testing.assert_allclose(column(mesh, grid, 0), want, rtol=0, atol=1e-14)
    # a concave hex: one corner pushed deep inside (it is no vertex of the hull any more)
    pts, faces, owner, nb = hex_grid_polymesh((1, 1, 1), size=1.0)
    pts[np.argmax(pts.sum(axis=1))] = [0.4, 0.45, 0.5]
    mesh = polyhedral_mesh(pts, faces, owner, nb, "dent")
    grid = UniformGrid([-0.05, -0.1, 0.0], [0.23, 0.31, 0.27], (5, 4, 4))
    assert len(ConvexHull(pts).vertices) == 7
    np.testing.assert_allclose(column(mesh, grid, 0), reference_column(mesh, 0, grid),
                               rtol=0, atol=1e-14)  # fmt: skip


def test_parts_outside_the_grid_overlap_nothing():
    rng = np.random.default_rng(9)
    (pts, faces, owner, nb), (normals, offsets) = random_convex_cell(rng, 10)
    mesh = polyhedral_mesh(pts, faces, owner, nb, "cell")
    grid = UniformGrid([-0.3, -0.2, -2.0], [0.4, 0.5, 1.0], (2, 2, 4))  # cuts the cell
    lo, hi = grid.origin, grid.upper
    bn, bo = box_planes(lo, hi)
    inside = convex_volume(np.vstack([normals, bn]), np.concatenate([offsets, bo]))
    assert 0 < inside < 0.9 * mesh.volumes[0]
    assert column(mesh, grid, 0).sum() == pytest.approx(inside, rel=1e-12)


# -- meshes: boxes by geometry, conservation ----------------------------------------------------


def test_split_hexes_are_boxes_and_the_polyhedral_path_agrees_with_the_box_path():
    lo, hi = refined_boxes()
    pts, faces, owner, neighbour = boxes_to_polymesh(lo, hi)
    assert max(len(f) for f in faces) >= 5  # hanging nodes: faces of 5+ points
    mesh = mesh_from_polymesh(pts, faces, owner, neighbour, "split")
    assert isinstance(mesh, BoxMesh)
    np.testing.assert_array_equal(mesh.cell_lo, lo * 0.01)
    np.testing.assert_array_equal(mesh.cell_hi, hi * 0.01)
    assert box_mesh_from_polymesh is mesh_from_polymesh
    poly = as_polyhedra(polyhedral_mesh(pts, faces, owner, neighbour, "split"))
    for cell_size in (None, 0.013, 0.04):
        grid = resample_grid(mesh, cell_size)
        a = overlap_matrix(mesh, grid).toarray()
        b = overlap_matrix(poly, grid).toarray()
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-13 * mesh.volumes.max())
        assert_conserves(poly, grid)


def test_a_skewed_hex_among_boxes_is_a_polyhedron_and_the_rest_stay_boxes():
    pts, faces, owner, neighbour = hex_grid_polymesh((3, 3, 1))
    inner = np.flatnonzero(np.all(np.isclose(pts[:, :2], [0.1, 0.1]), axis=1))
    pts[inner[0], 0] += 0.02  # one point moved: its 4 cells are no longer boxes
    mesh = mesh_from_polymesh(pts, faces, owner, neighbour, "skew")
    assert isinstance(mesh, PolyhedralMesh) and (~mesh.is_box).sum() == 4
    assert uniform_mapping(mesh) is None
    assert mesh.volumes.sum() == pytest.approx(0.3 * 0.3 * 0.1, rel=1e-14)
    assert_conserves(mesh, resample_grid(mesh))
    assert_conserves(mesh, resample_grid(mesh, 0.017))


def test_a_voronoi_mesh_conserves_volume_and_constant_fields():
    mesh = mesh_from_polymesh(*voronoi_polymesh(150), "voronoi")
    assert isinstance(mesh, PolyhedralMesh) and not mesh.is_box.any()
    assert mesh.volumes.sum() == pytest.approx(1.0, rel=1e-12)
    for cell_size in (None, 0.05, 0.3):
        grid = resample_grid(mesh, cell_size)
        assert_conserves(mesh, grid)
        r = Resampler(mesh, grid)
        assert not r.solid.any()
        np.testing.assert_allclose(r.volume_fraction(np.full(mesh.n_cells, 0.3)), 0.3, rtol=1e-12)
        np.testing.assert_allclose(r.mean(np.full((mesh.n_cells, 3), 2.0)), 2.0, rtol=1e-12)


def test_non_planar_hex_mesh_volumes_and_centres_are_openfoams():
    pts, faces, owner, neighbour = hex_grid_polymesh((4, 3, 3), jitter=0.25, seed=3)
    mesh = mesh_from_polymesh(pts, faces, owner, neighbour, "jitter")
    assert mesh.volumes.sum() == pytest.approx(0.4 * 0.3 * 0.3, rel=1e-13)
    # the centre is the centroid of the fan tetrahedra from the face-centre estimate when the
    # faces are planar, close to it otherwise (OpenFOAM's pyramid centroids)
    for c in range(0, mesh.n_cells, 7):
        tets = fan_tets(mesh, c)
        v = np.array([s * abs(np.linalg.det(t[1:] - t[0])) / 6 for t, s in tets])
        centroid = sum(vi * t.mean(axis=0) for vi, (t, _) in zip(v, tets, strict=True)) / v.sum()
        assert v.sum() == pytest.approx(mesh.volumes[c], rel=1e-12)
        assert np.abs(centroid - mesh.centres[c]).max() < 0.02 * 0.1
    assert_conserves(mesh, resample_grid(mesh, 0.03))


def test_resampling_is_deterministic():
    mesh = mesh_from_polymesh(*voronoi_polymesh(60, seed=2), "voronoi")
    grid = resample_grid(mesh, 0.1)
    a, b = overlap_matrix(mesh, grid), overlap_matrix(mesh, grid)
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_array_equal(a.data, b.data)


def test_a_uniform_box_mesh_still_maps_exactly():
    pts, faces, owner, neighbour = hex_grid_polymesh((3, 2, 2))
    mesh = mesh_from_polymesh(pts, faces, owner, neighbour, "uniform")
    assert isinstance(mesh, BoxMesh)
    grid, perm = uniform_mapping(mesh)
    assert grid.shape == (3, 2, 2)
    np.testing.assert_allclose(mesh.centres[perm], grid_boxes(grid)[0] + 0.05, atol=1e-15)


# -- bad meshes: one line, naming the mesh and the cell ----------------------------------------


def test_bad_polyhedral_meshes_are_refused_in_one_line():
    pts, faces, owner, neighbour = hex_grid_polymesh((2, 2, 2), jitter=0.2)  # 8 polyhedra
    bad_point = [*faces[:3], np.array([0, 1, 99]), *faces[4:]]
    with pytest.raises(FrameError, match=r"^m: face 3 refers to point 99, the mesh has 27 points$"):
        mesh_from_polymesh(pts, bad_point, owner, neighbour, "m")
    with pytest.raises(FrameError, match=r"^m: owner lists 35 faces, faces holds 36$"):
        mesh_from_polymesh(pts, faces, owner[:-1], neighbour, "m")
    with pytest.raises(FrameError, match=r"^m: face 0 has 2 points, expected at least 3$"):
        mesh_from_polymesh(pts, [faces[0][:2], *faces[1:]], owner, neighbour, "m")
    last = int(owner[-1])
    with pytest.raises(
        FrameError, match=rf"^m: cell {last} is not closed: its edge between points"
    ):
        mesh_from_polymesh(pts, faces[:-1], owner[:-1], neighbour, "m")
    flipped = [f[::-1] for f in faces]
    with pytest.raises(FrameError, match=r"^m: cell 0 has volume -[0-9.e-]+ m\^3, expected > 0"):
        mesh_from_polymesh(pts, flipped, owner, neighbour, "m")


def test_a_cell_of_two_tetrahedra_touching_at_a_point_is_refused_when_clipped():
    pts = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1.0]]
    )
    faces = []
    for tet in ([0, 1, 2, 3], [0, 4, 5, 6]):
        for k in range(4):
            f = [v for v in tet if v != tet[k]]
            n = np.cross(pts[f[1]] - pts[f[0]], pts[f[2]] - pts[f[0]])
            faces.append(f if n @ (pts[f[0]] - pts[tet[k]]) > 0 else f[::-1])  # outward
    mesh = mesh_from_polymesh(pts, faces, np.zeros(8, np.int64), np.zeros(0, np.int64), "m")
    assert mesh.volumes[0] == pytest.approx(1 / 3, rel=1e-14)  # closed: each edge twice
    with pytest.raises(FrameError, match=r"^m: cell 0 is not a simple polyhedron \(its faces "):
        overlap_matrix(mesh, resample_grid(mesh, 1.0))


# -- real OpenFOAM meshes -----------------------------------------------------------------------


def read_foam_mesh(case: Path):
    """points, faces, owner, neighbour and the folder of a case's polyMesh, as the reader reads
    them (foamlib; an ASCII faceList of mixed sizes parsed here, which foamlib is slow at)."""
    from foamlib import FoamFile

    d = case / "constant" / "polyMesh"
    points, owner, neighbour = (FoamFile(d / n)[None] for n in ("points", "owner", "neighbour"))
    text = (d / "faces").read_bytes()
    if b"binary" in text[:1000]:
        offsets, flat = (np.asarray(a) for a in FoamFile(d / "faces")[None])  # faceCompactList
        faces = np.split(flat, offsets[1:-1])
    else:
        body = text[text.index(b"\n(") : text.rindex(b")") + 1]  # the list, not the comments
        values = np.array(body.replace(b"(", b" ").replace(b")", b" ").split(), dtype=np.int64)
        faces, i = [], 0
        while i < values.size:
            faces.append(values[i + 1 : i + 1 + values[i]])
            i += 1 + values[i]
    return points, faces, owner, neighbour, str(d)


def test_a_real_mesh_with_a_skewed_point_resamples_conserving_volume():
    case = SHARED / "bubbleColumn2D"
    if not case.is_dir():
        pytest.skip("shared/data/openfoam is not beside the repo")
    pts, faces, owner, neighbour, where = read_foam_mesh(case)
    assert isinstance(mesh_from_polymesh(pts, faces, owner, neighbour, where), BoxMesh)
    pts = np.array(pts)
    pts[30, 0] += 0.002  # its cells are no longer boxes
    mesh = mesh_from_polymesh(pts, faces, owner, neighbour, where)
    assert isinstance(mesh, PolyhedralMesh) and 0 < (~mesh.is_box).sum() <= 4
    assert_conserves(mesh, resample_grid(mesh))


@pytest.mark.parametrize(
    "name", ["interFoam_damBreak_refined", "compressibleInterFoam_depthCharge3D_polyDual"]
)
def test_fixture_meshes_are_boxes_by_geometry_and_resample_conserving_volume(name):
    # refineMesh's split hexes (faces of 5 points) and polyDualMesh's cells of a hex box (the
    # half and quarter cells at the walls have 8 faces) are boxes: checkMesh calls them polyhedra
    case = FIXTURES / name
    if not (case / "constant" / "polyMesh" / "faces").is_file():
        pytest.skip(f"fixture {name} is not built")
    args = read_foam_mesh(case)
    mesh = mesh_from_polymesh(*args)
    assert isinstance(mesh, BoxMesh)
    poly = as_polyhedra(polyhedral_mesh(*args))
    assert max(len(f) for f in args[1]) >= 5 or np.diff(poly.cell_ptr).max() > 6
    for cell_size in (None, 0.037):  # the default grid, and one that cuts cells anywhere
        grid = resample_grid(mesh, cell_size)
        assert_conserves(mesh, grid)
        a = overlap_matrix(mesh, grid)
        b = overlap_matrix(poly, grid)  # the clipping path on the same cells agrees
        assert abs(a - b).max() <= 1e-13 * mesh.volumes.max()
