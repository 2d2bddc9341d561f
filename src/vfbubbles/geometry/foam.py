"""Foam membranes: meshing bubbles in contact with the power (weighted Voronoi) diagram.

Sec. 3.1 of the project's foam issue (after Busaryev et al. 2012, "Animating bubble interactions
in a liquid foam"): bubbles that touch are separated by flat membranes lying on their radical
planes. Bubble ``a`` with centre ``c_a`` and radius ``r_a`` owns its power cell, the points ``x``
whose power distance ``|x - c_a|^2 - r_a^2`` is no larger than to any other bubble. Its mesh is its
sphere intersected with its power cell; two touching bubbles ``a``, ``b`` meet on the radical plane
``|x - c_a|^2 - r_a^2 = |x - c_b|^2 - r_b^2``. Bubbles are not moved and their volumes are not
changed (the clipped bubble loses volume; nothing restores it).

Method:

1. touching pairs, ``|c_a - c_b| < r_a + r_b``, are found with ``scipy.spatial.cKDTree`` and
   turned into per-bubble neighbour lists (CSR arrays, ascending);
2. each bubble starts as an icosphere (an icosahedron subdivided ``subdivisions`` times, vertices
   on the sphere, one cached unit template) of its radius at its centre;
3. the closed mesh is clipped by each neighbour's radical plane in turn (ascending neighbour
   index), keeping the half-space
   ``f(x) = |x-c_a|^2 - r_a^2 - (|x-c_b|^2 - r_b^2) <= 0``: triangles are clipped as polygons
   (Sutherland-Hodgman, crossing edges split at one shared vertex per edge, projected onto the
   plane; vertices within a small tolerance of the plane count as on it and are kept), and the
   hole is closed by a planar cap, a fan from the centroid of the cut loop to each boundary edge.
   Later planes clip earlier caps like any other triangle, so membranes of stacked foam (a cap
   cut by a third bubble's plane) come out right;
4. unused vertices are dropped after each clip.

The clipping runs in Numba kernels (``vfbubbles.geometry.foam_kernels``) on ranges of
consecutive bubbles of about equal work (bubbles plus neighbours), ``4 * numba.get_num_threads()``
ranges on a thread pool (the kernels release the GIL); the ranges' pieces are then copied into the result in input order.
:func:`clip_mesh_by_plane` is the same clip in plain NumPy/Python, kept as the readable reference;
the kernels follow it step by step, so both give the same pieces (same faces, vertices to rounding:
``tests/test_foam.py`` compares them with
:mod:`vfbubbles.geometry.foam_reference`).

:func:`foam_selection` picks the bubbles to mesh: those touching another bubble and, given the
liquid surface, lying within a depth of it.

Limits:

- the membrane of ``a`` and ``b`` is two caps, one in each bubble's piece: coincident (both on the
  radical plane), with their own vertices and triangulations, not shared vertices;
- the sphere is the icosphere's polyhedron, so curved parts are resolved only to the
  icosphere's faceting and a plane that cuts the sphere only within a facet's sag is missed;
- a bubble whose power cell misses its own icosphere (e.g. a small bubble deep inside a big one)
  gives no faces; bubbles with the same centre and radius are not separated (both stay whole);
- the cost is ``O(neighbours * faces)`` per bubble: about 15 us of CPU per bubble of a random
  foam at 2 subdivisions (about 1.8 neighbours each; 8 us of clipping, the rest writing and
  gathering the 15 kB of output per bubble), i.e. 2,000 bubbles in 20-60 ms and 20,000 in
  0.2-0.5 s on two (shared) cores (``benchmarks/foam_mesh.py``); the first call in a process
  loads the compiled kernels from Numba's disk cache (about 0.3 s; 20 s when it must compile);
- the kernels find the cut's boundary among the half-edges between vertices on the plane, which
  holds for the closed inputs every clip makes (the reference looks at all half-edges).
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numba
import numpy as np
from scipy.spatial import cKDTree

from vfbubbles.geometry import foam_kernels as _k

__all__ = [
    "clip_mesh_by_plane",
    "foam_mesh",
    "foam_selection",
    "icosphere",
    "mesh_range",
    "neighbour_lists",
    "touching_pairs",
]


def icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A unit icosphere: an icosahedron subdivided ``subdivisions`` times.

    Args:
        subdivisions: Number of 1-to-4 midpoint subdivisions (0 gives the icosahedron).

    Returns:
        ``(vertices (10 * 4**s + 2, 3) float64, faces (20 * 4**s, 3) int64)``, vertices on the
        unit sphere, faces oriented outward.
    """
    if subdivisions < 0:
        raise ValueError("subdivisions must be >= 0")
    t = (1.0 + 5.0**0.5) / 2.0
    verts = [
        [-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
        [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
        [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1],
    ]  # fmt: skip
    faces = [
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
        [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
        [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ]  # fmt: skip
    vlist = [np.array(v, dtype=np.float64) / np.linalg.norm(v) for v in verts]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(i: int, j: int, cache: dict[tuple[int, int], int] = cache) -> int:
            key = (min(i, j), max(i, j))
            if key not in cache:
                m = vlist[i] + vlist[j]
                vlist.append(m / np.linalg.norm(m))
                cache[key] = len(vlist) - 1
            return cache[key]

        new_faces = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new_faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = new_faces
    return np.array(vlist, dtype=np.float64), np.array(faces, dtype=np.int64)


def touching_pairs(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Pairs of bubbles in contact, ``|c_a - c_b| < r_a + r_b``.

    Args:
        centres: Bubble centres, ``(n, 3)`` metres.
        radii: Bubble radii, ``(n,)`` metres.

    Returns:
        ``(p, 2)`` int64 index pairs ``a < b``, sorted.
    """
    n = len(radii)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    tree = cKDTree(centres)
    pairs = tree.query_pairs(2.0 * float(radii.max()), output_type="ndarray").astype(np.int64)
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    d = np.linalg.norm(centres[pairs[:, 0]] - centres[pairs[:, 1]], axis=1)
    pairs = pairs[d < radii[pairs[:, 0]] + radii[pairs[:, 1]]]
    pairs = np.sort(pairs, axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def clip_mesh_by_plane(
    vertices: np.ndarray, faces: np.ndarray, normal: np.ndarray, offset: float, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """Clip a closed convex triangle mesh to ``normal . x + offset <= 0`` and cap the cut.

    Args:
        vertices: ``(m, 3)`` float64 vertices.
        faces: ``(k, 3)`` int64 faces, outward oriented, closed.
        normal: Plane normal (any length; zero means a constant ``offset``).
        offset: Plane offset.
        tol: Vertices with ``|normal . x + offset| <= tol`` count as on the plane (kept).

    Returns:
        ``(vertices, faces)`` of the clipped closed mesh (unused vertices removed; empty when
        everything lies outside).
    """
    s = vertices @ normal + offset
    s = np.where(np.abs(s) <= tol, 0.0, s)
    if np.all(s <= 0.0):
        return vertices, faces
    nn = float(normal @ normal)
    verts = [v for v in vertices]
    edge_vertex: dict[tuple[int, int], int] = {}

    def split(i: int, j: int) -> int:
        key = (min(i, j), max(i, j))
        if key not in edge_vertex:
            t = s[i] / (s[i] - s[j])
            x = vertices[i] + t * (vertices[j] - vertices[i])
            x = x - ((x @ normal + offset) / nn) * normal  # onto the plane
            verts.append(x)
            edge_vertex[key] = len(verts) - 1
        return edge_vertex[key]

    out: list[list[int]] = []
    for tri in faces:
        if s[tri[0]] <= 0 and s[tri[1]] <= 0 and s[tri[2]] <= 0:
            out.append([int(tri[0]), int(tri[1]), int(tri[2])])
            continue
        poly: list[int] = []
        for k in range(3):
            i, j = int(tri[k]), int(tri[(k + 1) % 3])
            if s[i] <= 0:
                poly.append(i)
            if (s[i] < 0 < s[j]) or (s[j] < 0 < s[i]):
                poly.append(split(i, j))
        if len(poly) >= 3:
            out.extend([poly[0], poly[q], poly[q + 1]] for q in range(1, len(poly) - 1))
    if not out:
        return np.zeros((0, 3), dtype=np.float64), np.zeros((0, 3), dtype=np.int64)
    # boundary half-edges (those whose twin is missing) lie on the plane: cap them
    half = set()
    for a, b, c in out:
        half.update(((a, b), (b, c), (c, a)))
    boundary = [(u, v) for (u, v) in half if (v, u) not in half]
    if boundary:
        loop = sorted({u for u, _ in boundary})
        centroid = np.mean([verts[u] for u in loop], axis=0)
        centroid = centroid - ((centroid @ normal + offset) / nn) * normal
        verts.append(centroid)
        ic = len(verts) - 1
        out.extend([v, u, ic] for (u, v) in sorted(boundary))
    f = np.array(out, dtype=np.int64)
    used = np.unique(f)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return np.asarray(verts, dtype=np.float64)[used], remap[f]


@lru_cache(maxsize=8)
def _unit_icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`icosphere`, computed once per ``subdivisions`` (read-only arrays)."""
    v, f = icosphere(subdivisions)
    v.flags.writeable = False
    f.flags.writeable = False
    return v, f


def neighbour_lists(pairs: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-bubble neighbour lists of symmetric pairs, as CSR arrays.

    Args:
        pairs: ``(p, 2)`` int64 index pairs (each unordered pair once).
        n: Number of bubbles.

    Returns:
        ``(ptr (n + 1,) int64, nbr (2 p,) int64)``: the neighbours of ``a`` are
        ``nbr[ptr[a]:ptr[a + 1]]``, ascending.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    src = np.concatenate([pairs[:, 0], pairs[:, 1]])
    dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((dst, src))
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=ptr[1:])
    return ptr, np.ascontiguousarray(dst[order])


def foam_mesh(
    centres: np.ndarray,
    radii: np.ndarray,
    ids: np.ndarray,
    subdivisions: int = 2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh a foam: each bubble's icosphere clipped to its power cell, membranes as flat caps.

    Args:
        centres: Bubble centres, ``(n, 3)`` metres.
        radii: Bubble radii, ``(n,)`` metres, positive.
        ids: Bubble ids, ``(n,)`` int64.
        subdivisions: Icosphere subdivisions per bubble.

    Returns:
        ``(vertices (m, 3) float64, faces (k, 3) int64, face_bubble_id (k,) int64)``: all pieces
        concatenated in input order, each a closed outward-oriented mesh with its own vertices;
        ``face_bubble_id`` is the id of the bubble owning each face.

    Raises:
        ValueError: Lengths differ, a radius is not positive, or a value is not finite.
    """
    centres = np.ascontiguousarray(centres, dtype=np.float64).reshape(-1, 3)
    radii = np.ascontiguousarray(radii, dtype=np.float64).reshape(-1)
    ids = np.ascontiguousarray(ids, dtype=np.int64).reshape(-1)
    n = len(centres)
    if len(radii) != n or len(ids) != n:
        raise ValueError("centres, radii and ids must have the same length")
    if n and np.any(radii <= 0):
        raise ValueError("radii must be positive")
    if not (np.all(np.isfinite(centres)) and np.all(np.isfinite(radii))):
        raise ValueError("centres and radii must be finite")
    unit_v, unit_f = _unit_icosphere(int(subdivisions))
    if n == 0:
        return (
            np.zeros((0, 3), dtype=np.float64),
            np.zeros((0, 3), dtype=np.int64),
            np.zeros(0, dtype=np.int64),
        )
    ptr, nbr = neighbour_lists(touching_pairs(centres, radii), n)
    threads = max(1, numba.get_num_threads())
    bounds = _chunks(ptr, 4 * threads if threads > 1 and n >= 64 * threads else 1)
    args = (centres, radii, ids, ptr, nbr, unit_v, unit_f)

    def chunk(lo: int, hi: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return mesh_range(lo, hi, args, 5 * (hi - lo) // 4)

    if len(bounds) == 1:
        return chunk(0, n)
    pool = _pool(threads, os.getpid())
    parts = list(pool.map(lambda lh: chunk(*lh), bounds))
    voff = np.cumsum([0] + [len(p[0]) for p in parts])
    foff = np.cumsum([0] + [len(p[1]) for p in parts])
    vertices = np.empty((int(voff[-1]), 3), dtype=np.float64)
    faces = np.empty((int(foff[-1]), 3), dtype=np.int64)
    face_id = np.empty(int(foff[-1]), dtype=np.int64)
    jobs = [
        pool.submit(_k.place, *p, int(vo), int(fo), vertices, faces, face_id)
        for p, vo, fo in zip(parts, voff[:-1], foff[:-1], strict=True)
    ]
    for job in jobs:
        job.result()
    return vertices, faces, face_id


@lru_cache(maxsize=4)
def _pool(threads: int, pid: int) -> ThreadPoolExecutor:
    """A kept pool of ``threads`` workers for process ``pid`` (a forked child makes its own)."""
    return ThreadPoolExecutor(threads, thread_name_prefix="vfbubbles-foam")


def mesh_range(
    lo: int, hi: int, args: tuple, room: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pieces of bubbles ``lo:hi`` (``foam_kernels.mesh_chunk``), output grown as needed.

    Args:
        lo: First bubble.
        hi: One past the last bubble.
        args: ``(centres, radii, ids, ptr, nbr, unit_v, unit_f)`` of the kernel.
        room: Initial output room, in icospheres.

    Returns:
        ``(vertices, faces, face_id)`` of the range, faces indexing its vertices.
    """
    unit_v, unit_f = args[5], args[6]
    mv, mf = len(unit_v), len(unit_f)
    out_v = np.empty((room * mv + 64, 3), dtype=np.float64)
    out_f = np.empty((room * mf + 128, 3), dtype=np.int64)
    out_id = np.empty(len(out_f), dtype=np.int64)
    a, tv, tf = lo, 0, 0
    while True:
        a, tv, tf = _k.mesh_chunk(
            a, hi, *args, 2 * mv + 64, 2 * mf + 128, out_v, out_f, out_id, tv, tf
        )
        if a >= hi:
            # shrink in place (no other reference to these arrays exists)
            out_v.resize((tv, 3), refcheck=False)
            out_f.resize((tf, 3), refcheck=False)
            out_id.resize(tf, refcheck=False)
            return out_v, out_f, out_id
        grow = max(2, (hi - lo) // max(1, a - lo))  # by the rate so far, at least twice
        out_v = np.concatenate([out_v[:tv], np.empty((grow * len(out_v), 3))])
        out_f = np.concatenate([out_f[:tf], np.empty((grow * len(out_f), 3), dtype=np.int64)])
        out_id = np.concatenate([out_id[:tf], np.empty(len(out_f) - tf, dtype=np.int64)])


def _chunks(ptr: np.ndarray, k: int) -> list[tuple[int, int]]:
    """About ``k`` ranges of consecutive bubbles of about equal work (one plus the neighbours).

    Args:
        ptr: ``(n + 1,)`` int64 CSR offsets of the neighbour lists.
        k: Wanted number of ranges.

    Returns:
        ``(lo, hi)`` ranges covering ``0:n`` in order, none empty.
    """
    n = len(ptr) - 1
    work = np.arange(n + 1) + ptr  # cumulative: bubbles + neighbours before each
    cuts = np.searchsorted(work, np.linspace(0, work[-1], k + 1)[1:-1])
    cuts = np.unique(np.concatenate([[0], np.clip(cuts, 0, n), [n]]))
    return [(int(lo), int(hi)) for lo, hi in itertools.pairwise(cuts)]


def foam_selection(
    centres: np.ndarray,
    radii: np.ndarray,
    surface_vertices: np.ndarray | None = None,
    depth: float | None = None,
) -> np.ndarray:
    """The bubbles of the foam: in contact with another bubble and near the liquid surface.

    Args:
        centres: Bubble centres, ``(n, 3)`` metres.
        radii: Bubble radii, ``(n,)`` metres.
        surface_vertices: Vertices of the liquid surface mesh, ``(m, 3)`` metres, or None.
        depth: Foam layer depth, metres, or None; with ``surface_vertices``, only bubbles whose
            centre lies within ``depth`` (``<=``) of the nearest surface vertex are kept.

    Returns:
        ``(n,)`` bool mask: the bubble touches at least one other (``|c_a - c_b| < r_a + r_b``)
        and, when ``surface_vertices`` and ``depth`` are given, is within ``depth`` of the
        surface (no bubble when the surface has no vertices).

    Raises:
        ValueError: Only one of ``surface_vertices`` and ``depth`` is given, or a negative depth.
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    n = len(centres)
    if len(radii) != n:
        raise ValueError("centres and radii must have the same length")
    if (surface_vertices is None) != (depth is None):
        raise ValueError("give both surface_vertices and depth, or neither")
    pick = np.zeros(n, dtype=bool)
    pairs = touching_pairs(centres, radii)
    pick[pairs.reshape(-1)] = True
    if surface_vertices is None or depth is None or not pick.any():
        return pick
    depth = float(depth)
    if depth < 0:
        raise ValueError("depth must be >= 0")
    sv = np.asarray(surface_vertices, dtype=np.float64).reshape(-1, 3)
    if len(sv) == 0:
        return np.zeros(n, dtype=bool)
    idx = np.flatnonzero(pick)
    d, _ = cKDTree(sv).query(centres[idx], distance_upper_bound=np.nextafter(depth, np.inf))
    pick[idx[~(d <= depth)]] = False
    return pick
