"""Numba kernels: exact overlap volumes of polyhedral cells with the cells of a uniform grid.

Used by :mod:`vfbubbles.io.readers.polyhedra` (which says what the cells are and states the error
bound); ``tests/test_mesh_resample.py`` holds them to a NumPy/SciPy reference (half-space
intersection of convex pieces) and to the box path of :mod:`vfbubbles.io.readers.mesh`.

The method is Powell and Abel's (2015, "An exact general remeshing scheme applied to physically
conservative voxelization", J. Comput. Phys. 297): a polyhedron is held as a graph in which every
node has exactly three neighbours, listed counter-clockwise as seen from outside (``nbr (cap, 3)``,
positions ``pos (cap, 3)``). A vertex where more than three faces meet is split into as many nodes
at the same place, joined in a loop (a face of zero area), so any closed polyhedron (convex or
not, faces planar) has such a graph. Walking a face: arriving at node ``w`` from ``nbr[w, k]``, go
on to ``nbr[w, (k + 1) % 3]``; faces are so walked clockwise as seen from outside.

- :func:`clip` keeps the part of a polyhedron on one side of an axis-aligned plane: the nodes on
  the other side go, a node is inserted where each edge crosses the plane (on it exactly), and the
  new nodes are linked along the faces they lie on into the cap loops. The clip follows the
  graph, not convexity: a non-convex polyhedron is clipped exactly (a cross-section of several
  loops gives several caps).
- :func:`volume` is the divergence theorem on the fan triangles of each face,
  ``V = -1/6 sum_faces sum_fan det(x_0, x_i, x_{i+1})`` (minus: faces are walked clockwise).
- :func:`cell_overlaps` builds each cell's graph from its faces (a non-planar face enters as the
  fan of triangles from its face centre, OpenFOAM's own decomposition) and cuts it, one grid plane
  at a time along x, then y, then z, into the pieces that lie in one grid cell each; the pieces'
  volumes are the overlaps ``|t ∩ i|``. Each cut splits a piece into two that together are the
  piece, so a cell's overlaps sum to its volume up to rounding.

Coordinates are taken relative to each cell's centre, so rounding is relative to the cell's size,
not to the distance from the origin.
"""

from __future__ import annotations

import numpy as np
from numba import njit

OK = 0
NOT_CLOSED = 1  # an edge of a cell is not shared by exactly two of its faces, in opposite senses
NON_MANIFOLD = 2  # the faces around a point of a cell do not form one fan
DEGENERATE = 3  # a face of a cell has fewer than three distinct points
OVERFLOW = 4  # a piece outgrew the node capacity (never seen: the capacity is generous)
CORRUPT = 5  # a face walk did not close (never seen: a guard against looping forever)

N_BUFFERS = 6  # working polyhedra: the rest and the slice at each of the three axes
CAPACITY_FACTOR = 4  # nodes of a piece, at most, per half-edge of its cell (see cell_capacity)
CAPACITY_SLACK = 64


@njit(cache=True)
def _slot(nbr: np.ndarray, v: int, u: int) -> int:
    """The k with ``nbr[v, k] == u``, or -1."""
    for k in range(3):
        if nbr[v, k] == u:
            return k
    return -1


@njit(cache=True)
def volume(pos: np.ndarray, nbr: np.ndarray, nv: int, marks: np.ndarray) -> float:
    """Volume of a polyhedron graph, ``-1/6 sum_faces sum_fan det(x_0, x_i, x_{i+1})``.

    Args:
        pos: Node positions, (cap, 3) float64; the first ``nv`` are used.
        nbr: Node neighbours, (cap, 3) int64, counter-clockwise from outside.
        nv: Number of nodes.
        marks: Scratch, (cap, 3) bool: which directed edges were walked.

    Returns:
        The volume, m^3; NaN where a face walk does not close (a corrupt graph).
    """
    for v in range(nv):
        for k in range(3):
            marks[v, k] = False
    six_v = 0.0
    for v0 in range(nv):
        for k0 in range(3):
            if marks[v0, k0]:
                continue
            marks[v0, k0] = True
            prev, cur = v0, nbr[v0, k0]
            steps = 0
            while cur != v0:
                k = (_slot(nbr, cur, prev) + 1) % 3
                marks[cur, k] = True
                nxt = nbr[cur, k]
                if nxt != v0:  # the fan triangle (x_0, x_cur, x_next)
                    a, b, c = pos[v0], pos[cur], pos[nxt]
                    six_v += (
                        a[0] * (b[1] * c[2] - b[2] * c[1])
                        - a[1] * (b[0] * c[2] - b[2] * c[0])
                        + a[2] * (b[0] * c[1] - b[1] * c[0])
                    )
                prev, cur = cur, nxt
                steps += 1
                if steps > 3 * nv:
                    return np.nan
    return -six_v / 6.0


@njit(cache=True)
def clip(
    pos: np.ndarray,
    nbr: np.ndarray,
    nv: int,
    axis: int,
    value: float,
    below: bool,
    sd: np.ndarray,
    remap: np.ndarray,
) -> int:
    """Keep the part of a polyhedron graph with ``x[axis] <= value`` (``below``) or ``>= value``.

    In place. A node with signed distance ``s = value - x[axis]`` (or ``x[axis] - value``) below 0
    goes; on each edge from a kept node ``a`` to a dropped node ``b`` a node is inserted at
    ``(s_a x_b - s_b x_a) / (s_a - s_b)``, its ``axis`` coordinate set to ``value`` exactly.

    Args:
        pos, nbr: The graph (see :func:`volume`); ``cap`` rows each.
        nv: Number of nodes.
        axis: 0, 1 or 2.
        value: The plane's coordinate, m (relative to the cell's centre).
        below: Keep ``x[axis] <= value`` (else ``>= value``).
        sd, remap: Scratch, (cap,) float64 and int64.

    Returns:
        Number of nodes left (0: nothing is left, or only a part of zero volume), or
        ``-OVERFLOW``, ``-CORRUPT``.
    """
    cap = pos.shape[0]
    n_in = 0
    n_out = 0
    for v in range(nv):
        s = value - pos[v, axis] if below else pos[v, axis] - value
        sd[v] = s
        if s > 0:
            n_in += 1
        elif s < 0:
            n_out += 1
    if n_out == 0:
        return nv
    if n_in == 0:
        return 0
    n_cut = 0
    for v in range(nv):
        if sd[v] >= 0:
            for k in range(3):
                if sd[nbr[v, k]] < 0:
                    n_cut += 1
    if nv + n_cut > cap:
        return -OVERFLOW
    onv = nv
    for v in range(onv):
        if sd[v] < 0:
            continue
        for k in range(3):
            u = nbr[v, k]
            if sd[u] >= 0:
                continue
            wa = -sd[u]  # each end weighs the other end's distance from the plane
            wb = sd[v]
            for a in range(3):
                pos[nv, a] = (wa * pos[v, a] + wb * pos[u, a]) / (wa + wb)
            pos[nv, axis] = value
            nbr[nv, 0] = v
            nbr[v, k] = nv
            sd[nv] = 0.0
            nv += 1
    # each new node: walk its face (the one clockwise of the edge to its kept node) on to the
    # next new node; that one is its last neighbour and it is the other's middle one
    for start in range(onv, nv):
        prev, cur = start, nbr[start, 0]
        steps = 0
        while cur < onv:
            k = _slot(nbr, cur, prev)
            prev, cur = cur, nbr[cur, (k + 1) % 3]
            steps += 1
            if steps > onv:
                return -CORRUPT
        nbr[start, 2] = cur
        nbr[cur, 1] = start
    n = 0
    for v in range(nv):
        if sd[v] >= 0:
            remap[v] = n
            for a in range(3):
                pos[n, a] = pos[v, a]
                nbr[n, a] = nbr[v, a]
            n += 1
    for v in range(n):
        for k in range(3):
            nbr[v, k] = remap[nbr[v, k]]
    return n


@njit(cache=True)
def _copy(pos_from, nbr_from, nv, pos_to, nbr_to):
    for v in range(nv):
        for a in range(3):
            pos_to[v, a] = pos_from[v, a]
            nbr_to[v, a] = nbr_from[v, a]


@njit(cache=True)
def _range(pos, nv, axis, g0, d, lo, hi):
    """Grid indices along ``axis`` the piece's nodes span, within [lo, hi]."""
    mn = np.inf
    mx = -np.inf
    for v in range(nv):
        x = pos[v, axis]
        mn = min(mn, x)
        mx = max(mx, x)
    a = max(lo, min(hi, int(np.floor((mn - g0) / d))))
    b = max(lo, min(hi, int(np.ceil((mx - g0) / d)) - 1))
    return a, max(a, b)


@njit(cache=True)
def _split(wp, wn, rest, piece, n_rest, axis, value, sd, remap):
    """Cut buffer ``rest`` at ``x[axis] = value``: the part below into ``piece``, above stays.

    Returns the node counts of both (or a negative status); one call site of :func:`clip`.
    """
    _copy(wp[rest], wn[rest], n_rest, wp[piece], wn[piece])
    n = (0, 0)
    for side in range(2):
        b = piece if side == 0 else rest
        k = clip(wp[b], wn[b], n_rest, axis, value, side == 0, sd, remap)
        n = (k, n[1]) if side == 0 else (n[0], k)
    return n


@njit(cache=True)
def _voxelize(wp, wn, nv, g0, d, lo, hi, acc, sd, remap, marks):
    """Add the volume of the polyhedron in buffer 0 within each grid cell to ``acc``.

    A depth-first sweep: at level ``l`` (axis ``l``) the rest of the piece is in buffer ``2 l``
    and is cut at each grid plane of its span in turn, the slice below going to buffer
    ``2 l + 1`` (the last slice is the rest itself); a slice of level 0 or 1 is copied into the
    next level's rest buffer and swept along the next axis, a slice of level 2 lies in one grid
    cell and its volume is added there. (One loop, so that each kernel is called from one place:
    numba compiles it several times faster.)

    Args:
        wp, wn: Working buffers, (N_BUFFERS, cap, 3); the polyhedron is in buffer 0.
        nv: Its number of nodes.
        g0: Grid origin relative to the cell's centre, (3,) m.
        d: Grid cell size, (3,) m.
        lo, hi: First and last grid index the cell spans along each axis, (3,) int64.
        acc: Volumes, ((hi - lo + 1) product,) float64, C order over the cell's index box.
        sd, remap, marks: Scratch (see :func:`clip`, :func:`volume`).

    Returns:
        OK, or a status (OVERFLOW, CORRUPT).
    """
    nj = hi[1] - lo[1] + 1
    nk = hi[2] - lo[2] + 1
    at = np.empty(3, np.int64)  # next grid index to cut at, per level
    last = np.empty(3, np.int64)  # last grid index of the rest's span, per level
    n_rest = np.empty(3, np.int64)
    cell = np.empty(3, np.int64)
    n_rest[0] = nv
    at[0], last[0] = _range(wp[0], nv, 0, g0[0], d[0], lo[0], hi[0])
    level = 0
    while level >= 0:
        if at[level] > last[level]:
            level -= 1
            continue
        i = at[level]
        at[level] += 1
        rest = 2 * level
        if i < last[level]:
            value = g0[level] + (i + 1) * d[level]
            n, n_rest[level] = _split(
                wp, wn, rest, rest + 1, n_rest[level], level, value, sd, remap
            )
            piece = rest + 1
            if n < 0 or n_rest[level] < 0:
                return -min(n, n_rest[level])
        else:
            n, piece = n_rest[level], rest
        if n == 0:
            continue
        cell[level] = i
        if level == 2:
            v = volume(wp[piece], wn[piece], n, marks)
            if not np.isfinite(v):
                return CORRUPT
            acc[((cell[0] - lo[0]) * nj + (cell[1] - lo[1])) * nk + (cell[2] - lo[2])] += v
            continue
        level += 1
        _copy(wp[piece], wn[piece], n, wp[2 * level], wn[2 * level])
        n_rest[level] = n
        at[level], last[level] = _range(wp[2 * level], n, level, g0[level], d[level],
                                        lo[level], hi[level])  # fmt: skip
    return OK


@njit(cache=True)
def build_cell(
    points: np.ndarray,
    face_ptr: np.ndarray,
    face_pts: np.ndarray,
    face_centres: np.ndarray,
    face_planar: np.ndarray,
    faces: np.ndarray,
    flips: np.ndarray,
    centre: np.ndarray,
    pos: np.ndarray,
    nbr: np.ndarray,
    local_of: np.ndarray,
) -> int:
    """The graph of one cell (see the module doc) into ``pos``, ``nbr``.

    Args:
        points: Mesh points, (n_points, 3) float64, m.
        face_ptr, face_pts: Faces as CSR: face f's points are ``face_pts[face_ptr[f]:face_ptr[f+1]]``
            in OpenFOAM's order (counter-clockwise seen from the side its area vector points to).
        face_centres: (n_faces, 3) m: the apex of a non-planar face's fan.
        face_planar: (n_faces,) bool: the face enters as one polygon (else as its fan).
        faces: The cell's faces, (m,) int64.
        flips: (m,) bool: the cell is the face's neighbour (its area vector points in).
        centre: The cell's centre, (3,) m: positions are relative to it.
        pos, nbr: Output graph, (cap, 3).
        local_of: Scratch, (n_points + n_faces,) int64, all -1 (left so).

    Returns:
        Number of nodes, or ``-NOT_CLOSED``, ``-NON_MANIFOLD``, ``-DEGENERATE``.
    """
    n_points = points.shape[0]
    # polygons of the cell's surface, outward, as local vertex ids; vertex id p < n_points is a
    # point, n_points + f the centre of face f
    n_he = 0
    for t in range(faces.size):
        f = faces[t]
        m = face_ptr[f + 1] - face_ptr[f]
        n_he += m if face_planar[f] else 3 * m
    n_poly_max = 0
    for t in range(faces.size):
        f = faces[t]
        m = face_ptr[f + 1] - face_ptr[f]
        n_poly_max += 1 if face_planar[f] else m
    poly_ptr = np.zeros(n_poly_max + 1, np.int64)
    poly_v = np.empty(n_he, np.int64)
    gid = np.empty(n_he, np.int64)
    n_loc = 0
    n_poly = 0
    w = 0
    for t in range(faces.size):
        f = faces[t]
        a0 = face_ptr[f]
        m = face_ptr[f + 1] - a0
        if face_planar[f]:
            for r in range(m):
                q = face_pts[a0 + (m - 1 - r if flips[t] else r)]
                poly_v[w] = q
                w += 1
            n_poly += 1
            poly_ptr[n_poly] = w
        else:
            for r in range(m):
                p0 = face_pts[a0 + r]
                p1 = face_pts[a0 + (r + 1) % m]
                poly_v[w] = n_points + f
                poly_v[w + 1] = p1 if flips[t] else p0
                poly_v[w + 2] = p0 if flips[t] else p1
                w += 3
                n_poly += 1
                poly_ptr[n_poly] = w
    for e in range(w):
        g = poly_v[e]
        if local_of[g] < 0:
            local_of[g] = n_loc
            gid[n_loc] = g
            n_loc += 1
        poly_v[e] = local_of[g]
    for v in range(n_loc):
        local_of[gid[v]] = -1
    # a point in only two faces lies on the straight edge they share: drop it (the faces keep
    # their shape and the graph needs three neighbours at every node)
    occ = np.zeros(n_loc, np.int64)
    for e in range(w):
        occ[poly_v[e]] += 1
    w2 = 0
    start = 0
    for pi in range(n_poly):
        end = poly_ptr[pi + 1]
        first = w2
        for e in range(start, end):
            if occ[poly_v[e]] != 2:
                poly_v[w2] = poly_v[e]
                w2 += 1
        if w2 - first < 3:
            return -DEGENERATE
        start = end
        poly_ptr[pi + 1] = w2
    n_he = w2
    # half-edges: from, to, previous in its polygon
    h_from = np.empty(n_he, np.int64)
    h_to = np.empty(n_he, np.int64)
    h_prev = np.empty(n_he, np.int64)
    for pi in range(n_poly):
        a0 = poly_ptr[pi]
        m = poly_ptr[pi + 1] - a0
        for r in range(m):
            h = a0 + r
            h_from[h] = poly_v[h]
            h_to[h] = poly_v[a0 + (r + 1) % m]
            h_prev[h] = a0 + (r - 1) % m
    out_ptr = np.zeros(n_loc + 1, np.int64)
    for h in range(n_he):
        out_ptr[h_from[h] + 1] += 1
    for v in range(n_loc):
        out_ptr[v + 1] += out_ptr[v]
    fill = out_ptr[:-1].copy()
    out = np.empty(n_he, np.int64)
    for h in range(n_he):
        out[fill[h_from[h]]] = h
        fill[h_from[h]] += 1
    twin = np.empty(n_he, np.int64)
    for h in range(n_he):
        b = h_to[h]
        found = -1
        for r in range(out_ptr[b], out_ptr[b + 1]):
            if h_to[out[r]] == h_from[h]:
                if found >= 0:
                    return -NOT_CLOSED
                found = out[r]
        if found < 0:
            return -NOT_CLOSED
        twin[h] = found
    # around each vertex, the next outgoing half-edge counter-clockwise (seen from outside) is
    # the twin of the half-edge coming in before it in its face
    rot = np.empty(n_he, np.int64)
    for h in range(n_he):
        rot[h] = twin[h_prev[h]]
    node_of = np.empty(n_he, np.int64)
    cycle = np.empty(n_he, np.int64)  # per vertex, its outgoing half-edges in rotation order
    nn = 0
    for v in range(n_loc):
        deg = out_ptr[v + 1] - out_ptr[v]
        if deg == 0:  # a point dropped above
            continue
        h = out[out_ptr[v]]
        for r in range(deg):
            cycle[out_ptr[v] + r] = h
            h = rot[h]
            if r < deg - 1 and h == cycle[out_ptr[v]]:
                return -NON_MANIFOLD
        if h != cycle[out_ptr[v]]:
            return -NON_MANIFOLD
        if deg == 3:
            for r in range(3):
                node_of[cycle[out_ptr[v] + r]] = nn
            nn += 1
        else:
            for r in range(deg):
                node_of[cycle[out_ptr[v] + r]] = nn
                nn += 1
    if nn > pos.shape[0]:
        return -OVERFLOW
    for v in range(n_loc):
        g = gid[v]
        x = points[g] if g < n_points else face_centres[g - n_points]
        a0 = out_ptr[v]
        deg = out_ptr[v + 1] - a0
        for r in range(deg):
            h = cycle[a0 + r]
            n = node_of[h]
            for a in range(3):
                pos[n, a] = x[a] - centre[a]
            if deg == 3:
                nbr[n, r] = node_of[twin[h]]
            else:  # the split nodes: outward, the next one counter-clockwise, the one before
                nbr[n, 0] = node_of[twin[h]]
                nbr[n, 1] = node_of[cycle[a0 + (r + 1) % deg]]
                nbr[n, 2] = node_of[cycle[a0 + (r - 1) % deg]]
    return nn


@njit(cache=True)
def cell_overlaps(
    points: np.ndarray,
    face_ptr: np.ndarray,
    face_pts: np.ndarray,
    face_centres: np.ndarray,
    face_planar: np.ndarray,
    cell_ptr: np.ndarray,
    cell_faces: np.ndarray,
    cell_flip: np.ndarray,
    cells: np.ndarray,
    centres: np.ndarray,
    volumes: np.ndarray,
    cell_lo: np.ndarray,
    cell_hi: np.ndarray,
    origin: np.ndarray,
    d: np.ndarray,
    shape: np.ndarray,
    cap: int,
):
    """Overlap volumes ``|t ∩ i|`` of the given cells with the grid's cells, as COO triplets.

    Args:
        points, face_ptr, face_pts, face_centres, face_planar: The faces (see :func:`build_cell`).
        cell_ptr, cell_faces, cell_flip: Cells as CSR over their faces, with the flip of each.
        cells: The cells to do, (m,) int64.
        centres, volumes: Per mesh cell, (n, 3) m and (n,) m^3 (a cell within one grid cell
            overlaps it by its volume).
        cell_lo, cell_hi: Per mesh cell bounding box, (n, 3) m.
        origin, d: Grid origin and cell size, (3,) m.
        shape: Grid shape, (3,) int64.
        cap: Node capacity of a working polyhedron (see :func:`cell_capacity`).

    Returns:
        ``(target, source, volume, status, cell)``: grid cell (C order) and mesh cell of each
        overlap, its volume (m^3); status OK, or the first failure and the cell it is in.
    """
    n_out = 0
    size = 8 * cells.size + 64
    tgt = np.empty(size, np.int64)
    src = np.empty(size, np.int64)
    val = np.empty(size, np.float64)
    wp = np.empty((N_BUFFERS, cap, 3), np.float64)
    wn = np.empty((N_BUFFERS, cap, 3), np.int64)
    sd = np.empty(cap, np.float64)
    remap = np.empty(cap, np.int64)
    marks = np.empty((cap, 3), np.bool_)
    local_of = np.full(points.shape[0] + face_centres.shape[0], -1, np.int64)
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    g0 = np.empty(3, np.float64)
    for t in range(cells.size):
        c = cells[t]
        for a in range(3):
            lo[a] = max(0, min(shape[a] - 1, int(np.floor((cell_lo[c, a] - origin[a]) / d[a]))))
            hi[a] = max(0, min(shape[a] - 1, int(np.ceil((cell_hi[c, a] - origin[a]) / d[a])) - 1))
            hi[a] = max(hi[a], lo[a])
            g0[a] = origin[a] - centres[c, a]
        n_box = (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1)
        inside = True
        for a in range(3):
            if cell_lo[c, a] < origin[a] or cell_hi[c, a] > origin[a] + shape[a] * d[a]:
                inside = False
        if n_out + n_box > size:
            size = max(2 * size, n_out + n_box)
            tgt2 = np.empty(size, np.int64)
            src2 = np.empty(size, np.int64)
            val2 = np.empty(size, np.float64)
            tgt2[:n_out] = tgt[:n_out]
            src2[:n_out] = src[:n_out]
            val2[:n_out] = val[:n_out]
            tgt, src, val = tgt2, src2, val2
        if n_box == 1 and inside:
            tgt[n_out] = (lo[0] * shape[1] + lo[1]) * shape[2] + lo[2]
            src[n_out] = c
            val[n_out] = volumes[c]
            n_out += 1
            continue
        a0, a1 = cell_ptr[c], cell_ptr[c + 1]
        nv = build_cell(
            points,
            face_ptr,
            face_pts,
            face_centres,
            face_planar,
            cell_faces[a0:a1],
            cell_flip[a0:a1],
            centres[c],
            wp[0],
            wn[0],
            local_of,
        )
        # the parts outside the grid overlap no grid cell (one call site: see _voxelize)
        for q in range(6):
            a = q % 3
            top = origin[a] + shape[a] * d[a]
            out = cell_lo[c, a] < origin[a] if q < 3 else cell_hi[c, a] > top
            if nv > 0 and out:
                value = g0[a] if q < 3 else g0[a] + shape[a] * d[a]
                nv = clip(wp[0], wn[0], nv, a, value, q >= 3, sd, remap)
        if nv < 0:
            return tgt[:n_out], src[:n_out], val[:n_out], -nv, c
        if nv == 0:
            continue
        acc = np.zeros(n_box, np.float64)
        status = _voxelize(wp, wn, nv, g0, d, lo, hi, acc, sd, remap, marks)
        if status != OK:
            return tgt[:n_out], src[:n_out], val[:n_out], status, c
        nj = hi[1] - lo[1] + 1
        nk = hi[2] - lo[2] + 1
        for r in range(n_box):
            if acc[r] != 0.0:
                i = lo[0] + r // (nj * nk)
                j = lo[1] + (r // nk) % nj
                k = lo[2] + r % nk
                tgt[n_out] = (i * shape[1] + j) * shape[2] + k
                src[n_out] = c
                val[n_out] = acc[r]
                n_out += 1
    return tgt[:n_out], src[:n_out], val[:n_out], OK, -1


@njit(cache=True)
def open_edge(
    face_ptr: np.ndarray,
    face_pts: np.ndarray,
    cell_ptr: np.ndarray,
    cell_faces: np.ndarray,
    cell_flip: np.ndarray,
    cells: np.ndarray,
):
    """The first edge of the given cells that is not in exactly two of the cell's faces, once
    each way (a closed cell has none).

    Args:
        face_ptr, face_pts: Faces as CSR (see :func:`build_cell`).
        cell_ptr, cell_faces, cell_flip: Cells as CSR over their faces, with the flip of each.
        cells: The cells to check, (m,) int64.

    Returns:
        ``(cell, a, b, count)``: the cell, the edge's points (a < b) and in how many of the
        cell's faces it is; cell -1 when every cell is closed.
    """
    n_points = np.int64(face_pts.max()) + 1 if face_pts.size else np.int64(1)
    for t in range(cells.size):
        c = cells[t]
        n_e = 0
        for r in range(cell_ptr[c], cell_ptr[c + 1]):
            f = cell_faces[r]
            n_e += face_ptr[f + 1] - face_ptr[f]
        code = np.empty(n_e, np.int64)  # 2 (edge key) + (1 where it runs up: a < b)
        e = 0
        for r in range(cell_ptr[c], cell_ptr[c + 1]):
            f = cell_faces[r]
            a0 = face_ptr[f]
            m = face_ptr[f + 1] - a0
            for i in range(m):
                a = face_pts[a0 + i]
                b = face_pts[a0 + (i + 1) % m]
                if cell_flip[r]:
                    a, b = b, a
                code[e] = 2 * (min(a, b) * n_points + max(a, b)) + (1 if a < b else 0)
                e += 1
        code = np.sort(code)
        # closed: the codes come in pairs 2k, 2k + 1, each key once
        i = 0
        while i < n_e:
            j = i
            while j < n_e and code[j] // 2 == code[i] // 2:
                j += 1
            if j - i != 2 or code[i] % 2 != 0 or code[i + 1] % 2 != 1:
                k = code[i] // 2
                return c, k // n_points, k % n_points, j - i
            i = j
    return -1, -1, -1, 0
