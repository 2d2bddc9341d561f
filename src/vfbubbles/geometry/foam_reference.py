"""Plain-NumPy/Python references of the foam meshing (written for clarity, not speed).

They are what the fast paths of :mod:`vfbubbles.geometry.foam` (the Numba kernels of
:mod:`vfbubbles.geometry.foam_kernels`, the k-d tree selection) are checked against:

- :func:`reference_foam_mesh` is ``foam_mesh`` as it was before the Numba kernels: each bubble's
  icosphere clipped by each neighbour's radical plane with ``foam.clip_mesh_by_plane``, in the
  same order (neighbours ascending);
- :func:`reference_pieces` gives those pieces one by one;
- :func:`reference_touching` and :func:`reference_near_surface` are the two tests of
  ``foam_selection``, by brute force over all pairs and all surface vertices.

The kernels give the same faces and the same vertices up to rounding (the plane values are summed
in another order than NumPy's ``@``).
"""

from __future__ import annotations

import numpy as np

from vfbubbles.geometry.foam import clip_mesh_by_plane, icosphere, touching_pairs


def reference_pieces(
    centres: np.ndarray, radii: np.ndarray, subdivisions: int = 2
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each bubble's piece: its icosphere clipped by every neighbour's radical plane in turn.

    Args:
        centres: ``(n, 3)`` float64 bubble centres, m.
        radii: ``(n,)`` float64 bubble radii, m, positive.
        subdivisions: Icosphere subdivisions per bubble.

    Returns:
        One ``(vertices (m, 3) float64, faces (k, 3) int64 local)`` per bubble, in input order;
        both empty when the bubble is clipped away.
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    n = len(centres)
    unit_v, unit_f = icosphere(subdivisions)
    neighbours: list[list[int]] = [[] for _ in range(n)]
    for a, b in touching_pairs(centres, radii):
        neighbours[a].append(int(b))
        neighbours[b].append(int(a))
    out = []
    for a in range(n):
        ca, ra = centres[a], radii[a]
        v, f = ca + ra * unit_v, unit_f.copy()
        scale = float(ra * ra + ca @ ca)
        for b in neighbours[a]:
            cb, rb = centres[b], radii[b]
            normal = 2.0 * (cb - ca)
            offset = float(ca @ ca - ra * ra - cb @ cb + rb * rb)
            tol = 1e-12 * max(scale, float(rb * rb + cb @ cb))
            v, f = clip_mesh_by_plane(v, f, normal, offset, tol)
            if len(f) == 0:
                break
        if len(f) == 0:
            v, f = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        out.append((v, f))
    return out


def reference_foam_mesh(
    centres: np.ndarray, radii: np.ndarray, ids: np.ndarray, subdivisions: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``foam_mesh`` of the pure-Python clip: all pieces concatenated in input order.

    Args:
        centres: ``(n, 3)`` float64 bubble centres, m.
        radii: ``(n,)`` float64 bubble radii, m, positive.
        ids: ``(n,)`` int64 bubble ids.
        subdivisions: Icosphere subdivisions per bubble.

    Returns:
        ``(vertices (m, 3) float64, faces (k, 3) int64, face_bubble_id (k,) int64)``.
    """
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    all_v, all_f, all_id = [np.zeros((0, 3))], [np.zeros((0, 3), dtype=np.int64)], [ids[:0]]
    base = 0
    for a, (v, f) in enumerate(reference_pieces(centres, radii, subdivisions)):
        if len(f) == 0:
            continue
        all_v.append(v)
        all_f.append(f + base)
        all_id.append(np.full(len(f), ids[a], dtype=np.int64))
        base += len(v)
    return np.concatenate(all_v), np.concatenate(all_f), np.concatenate(all_id)


def reference_touching(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """The bubbles touching another one (``|c_a - c_b| < r_a + r_b``), by brute force over all
    pairs: ``foam_selection`` without a surface.

    Args:
        centres: ``(n, 3)`` float64 bubble centres, m.
        radii: ``(n,)`` float64 bubble radii, m.

    Returns:
        ``(n,)`` bool mask.
    """
    c = np.asarray(centres, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    n = len(c)
    pick = np.zeros(n, dtype=bool)
    for a in range(n):
        for b in range(n):
            if a != b and np.linalg.norm(c[a] - c[b]) < r[a] + r[b]:
                pick[a] = True
    return pick


def reference_near_surface(
    centres: np.ndarray, surface_vertices: np.ndarray, depth: float
) -> np.ndarray:
    """The bubbles whose centre lies within ``depth`` (``<=``) of the nearest surface vertex, by
    brute force over all vertices: ``foam_selection`` with a surface is this and
    :func:`reference_touching`.

    Args:
        centres: ``(n, 3)`` float64 bubble centres, m.
        surface_vertices: ``(s, 3)`` float64 liquid surface vertices, m (none: no bubble is near).
        depth: Foam layer depth, m.

    Returns:
        ``(n,)`` bool mask.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    sv = np.asarray(surface_vertices, dtype=np.float64).reshape(-1, 3)
    near = np.zeros(len(c), dtype=bool)
    for a in range(len(c)):
        near[a] = len(sv) > 0 and np.min(np.linalg.norm(sv - c[a], axis=1)) <= depth
    return near
