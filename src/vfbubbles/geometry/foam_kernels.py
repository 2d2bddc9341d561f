"""Numba kernels of the foam tessellation (``vfbubbles.geometry.foam.foam_mesh``).

Plain arrays in, plain arrays out. The clip is the same as the readable reference
``vfbubbles.geometry.foam.clip_mesh_by_plane``, step by step and in the same order, so the kernels
give the same pieces (same faces, same vertices in the same order up to rounding: the plane values
are summed in another order than NumPy's ``@``): ``tests/test_foam.py`` compares them with
:mod:`vfbubbles.geometry.foam_reference`.

A bubble's working mesh lives in a workspace (:func:`workspace`): vertices ``V (cv, 3)``, two face
arrays ``F, T (cf, 3)`` (a clip reads one and writes the other), the split and cap vertices of one
clip ``X (cv, 3)`` and scratch. One clip (:func:`clip`) by the plane ``n . x + offset <= 0``:

1. ``s = n . x + offset`` per vertex, zero where ``|s| <= tol``; nothing to do when all ``s <= 0``;
2. each face with a vertex of ``s > 0`` is clipped as a polygon (Sutherland-Hodgman) and fanned
   from its first vertex; an edge with ``s < 0`` at one end and ``s > 0`` at the other is split
   once (the split vertex found again through a per-vertex list of the splits at its ``s < 0``
   end), at ``t = s_i / (s_i - s_j)`` from the end ``i`` met first, and projected onto the plane;
3. the boundary half-edges (whose reverse is in no face) join only vertices on the plane (split
   vertices and vertices with ``s == 0``; every other half-edge of a closed input keeps its
   reverse): the half-edges between such vertices are sorted as codes ``(u << 32) | v`` and kept
   where the reverse code is missing; the cap is a fan from the centroid of their start vertices
   (projected onto the plane), one face ``(v, u, centroid)`` per boundary half-edge ``(u, v)`` in
   sorted order;
4. unused vertices are dropped, keeping the order of the rest. Without vertices on the plane (the
   usual case) the used vertices are known before the faces (those with ``s < 0``, the splits, the
   centroid), so faces are written in the final numbering at once; otherwise they are renumbered
   at the end.

A clip reports ``FULL`` when the workspace is too small; the caller then doubles it and does the
bubble again. :func:`mesh_chunk` meshes a range of bubbles into output arrays it is given (NumPy
allocates them: large ones get transparent huge pages, fewer page faults) and stops when they are
full; it releases the GIL (``foam.foam_mesh`` runs ranges on a thread pool). :func:`place` copies
each range's pieces into the whole foam.
"""

from __future__ import annotations

import numpy as np
from numba import njit

OK = 0
FULL = 1  # the workspace is too small
SAME = 2  # a clip cut nothing
CUT = 3  # a clip cut: the result is in the second face array
SHIFT = 32  # half-edge (u, v) as the code (u << SHIFT) | v: sorted as (u, v)
LOW = (1 << SHIFT) - 1


@njit(cache=True)
def workspace(cv: int, cf: int):
    """Scratch arrays for one bubble's clips.

    Args:
        cv: Vertex capacity (current mesh, and split plus cap vertices of one clip).
        cf: Face capacity (current mesh, and the faces of one clip).

    Returns:
        ``(V (cv, 3) f8, F (cf, 3) i8, X (cv, 3) f8, T (cf, 3) i8, s (cv,) f8, head (cv,) i8,
        nxt (cv,) i8, oth (cv,) i8, codes (6 cf,) i8, remap (2 cv,) i8, poly (8,) i8)``.
    """
    return (
        np.empty((cv, 3), dtype=np.float64),
        np.empty((cf, 3), dtype=np.int64),
        np.empty((cv, 3), dtype=np.float64),
        np.empty((cf, 3), dtype=np.int64),
        np.empty(cv, dtype=np.float64),
        np.empty(cv, dtype=np.int64),
        np.empty(cv, dtype=np.int64),
        np.empty(cv, dtype=np.int64),
        np.empty(6 * cf, dtype=np.int64),
        np.empty(2 * cv, dtype=np.int64),
        np.empty(8, dtype=np.int64),
    )


@njit(inline="always", error_model="numpy")
def _plane_values(V, m, nx, ny, nz, offset, tol, s):
    """Step 1: ``s[:m] = n . x + offset`` per vertex, zero within ``tol`` of the plane.

    Returns:
        ``(anypos, anyzero, nkeep)``: whether some vertex has ``s > 0``, whether some has
        ``s == 0``, and how many have ``s < 0`` (those are kept).
    """
    anypos = False
    anyzero = False
    nkeep = 0
    for i in range(m):
        si = V[i, 0] * nx + V[i, 1] * ny + V[i, 2] * nz + offset
        if abs(si) <= tol:
            si = 0.0
        s[i] = si
        if si > 0.0:
            anypos = True
        elif si == 0.0:
            anyzero = True
        else:
            nkeep += 1
    return anypos, anyzero, nkeep


@njit(inline="always")
def _output_numbering(s, m, anyzero, remap):
    """The output number of each old vertex (``remap[:m]``) and of the first split (``base``).

    Without vertices on the plane, the kept vertices (``s < 0``, all used) are numbered in order
    right away, then come the splits (``base + k``) and the cap centre; otherwise the old
    numbering is kept (splits from ``base = m``) and compacted at the end (:func:`_drop_unused`).

    Returns:
        ``base``: the output number of split vertex 0.
    """
    if anyzero:
        for i in range(m):
            remap[i] = i
        return m
    q = 0
    for i in range(m):
        if s[i] < 0.0:
            remap[i] = q
            q += 1
    return q


@njit(inline="always")
def _add_plane_edges(codes, nc, u0, u1, u2, z0, z1, z2):
    """Append the half-edges of face ``(u0, u1, u2)`` that join two plane vertices to ``codes``.

    ``z0, z1, z2`` say which corners lie on the plane; each half-edge ``(u, v)`` is stored as the
    code ``(u << SHIFT) | v``. Returns the new code count.
    """
    if z0 and z1:
        codes[nc] = (u0 << SHIFT) | u1
        nc += 1
    if z1 and z2:
        codes[nc] = (u1 << SHIFT) | u2
        nc += 1
    if z2 and z0:
        codes[nc] = (u2 << SHIFT) | u0
        nc += 1
    return nc


@njit(inline="always", error_model="numpy")
def _split_vertex(V, i, j, si, sj, nx, ny, nz, offset, nn, X, ns, head, nxt, oth):
    """The split vertex of edge ``(i, j)`` (``s_i, s_j`` of opposite signs), made once per edge.

    It is looked up in the list of splits at the edge's ``s < 0`` end; a new one lies at
    ``t = s_i / (s_i - s_j)`` from ``i``, projected onto the plane, stored as ``X[ns]``.

    Returns:
        ``(q, ns)``: the split's index in ``X`` (-1 when ``X`` is full) and the new split count.
    """
    neg, pos = (i, j) if si < 0.0 else (j, i)
    q = head[neg]
    while q >= 0 and oth[q] != pos:
        q = nxt[q]
    if q < 0:
        if ns >= X.shape[0]:
            return -1, ns
        t = si / (si - sj)
        x0 = V[i, 0] + t * (V[j, 0] - V[i, 0])
        x1 = V[i, 1] + t * (V[j, 1] - V[i, 1])
        x2 = V[i, 2] + t * (V[j, 2] - V[i, 2])
        d = (x0 * nx + x1 * ny + x2 * nz + offset) / nn
        X[ns, 0] = x0 - d * nx
        X[ns, 1] = x1 - d * ny
        X[ns, 2] = x2 - d * nz
        oth[ns] = pos
        nxt[ns] = head[neg]
        head[neg] = ns
        q = ns
        ns += 1
    return q, ns


@njit(inline="always", error_model="numpy")
def _clip_faces(
    V, m, F, nf, nx, ny, nz, offset, base, anyzero, X, T, s, head, nxt, oth, codes, remap, poly
):
    """Step 2: every face kept, or clipped as a polygon and fanned from its first vertex.

    Faces go to ``T`` in the output numbering (:func:`_output_numbering`); the half-edges between
    plane vertices go to ``codes`` (step 3 finds the boundary among them).

    Returns:
        ``(ns, nt, nc, full)``: splits in ``X``, faces in ``T``, codes, and whether ``X`` or ``T``
        was too small.
    """
    cf = T.shape[0]
    nn = nx * nx + ny * ny + nz * nz
    for i in range(m):
        head[i] = -1
    ns = 0  # split vertices so far, X[:ns]
    nt = 0  # faces so far, T[:nt]
    nc = 0  # half-edges between plane vertices, codes[:nc]
    for k in range(nf):
        a0, a1, a2 = F[k, 0], F[k, 1], F[k, 2]
        if s[a0] <= 0.0 and s[a1] <= 0.0 and s[a2] <= 0.0:
            if nt >= cf:
                return ns, nt, nc, True
            u0, u1, u2 = remap[a0], remap[a1], remap[a2]
            T[nt, 0], T[nt, 1], T[nt, 2] = u0, u1, u2
            nt += 1
            if anyzero:
                z0, z1, z2 = s[a0] == 0.0, s[a1] == 0.0, s[a2] == 0.0
                nc = _add_plane_edges(codes, nc, u0, u1, u2, z0, z1, z2)
            continue
        npoly = 0
        for e in range(3):
            i = F[k, e]
            j = F[k, e + 1 if e < 2 else 0]
            si, sj = s[i], s[j]
            if si <= 0.0:
                poly[npoly] = remap[i]
                npoly += 1
            if (si < 0.0 < sj) or (sj < 0.0 < si):
                q, ns = _split_vertex(
                    V, i, j, si, sj, nx, ny, nz, offset, nn, X, ns, head, nxt, oth
                )
                if q < 0:
                    return ns, nt, nc, True
                poly[npoly] = base + q
                npoly += 1
        for q in range(1, npoly - 1):
            if nt >= cf:
                return ns, nt, nc, True
            p0, p1, p2 = poly[0], poly[q], poly[q + 1]
            T[nt, 0], T[nt, 1], T[nt, 2] = p0, p1, p2
            nt += 1
            # on the plane: splits (and the cap centre, not yet made), vertices with s == 0
            z0 = p0 >= base or (anyzero and s[p0] == 0.0)
            z1 = p1 >= base or (anyzero and s[p1] == 0.0)
            z2 = p2 >= base or (anyzero and s[p2] == 0.0)
            nc = _add_plane_edges(codes, nc, p0, p1, p2, z0, z1, z2)
    return ns, nt, nc, False


@njit(inline="always")
def _sorted_unique(codes, nc, half):
    """``codes[:nc]`` sorted and without repeats into ``codes[half:]`` (insertion sort: a few
    dozen codes). Returns the number of distinct codes."""
    srt = codes[half : half + nc]
    for k in range(nc):
        x = codes[k]
        q = k
        while q > 0 and srt[q - 1] > x:
            srt[q] = srt[q - 1]
            q -= 1
        srt[q] = x
    nu = 1
    for k in range(1, nc):
        if srt[k] != srt[nu - 1]:
            srt[nu] = srt[k]
            nu += 1
    return nu


@njit(inline="always")
def _boundary_edges(codes, nc):
    """Step 3: the half-edges of ``codes[:nc]`` whose reverse is missing, sorted, into
    ``codes[:nb]``. Returns ``nb``."""
    if nc == 0:
        return 0
    half = codes.shape[0] // 2
    nu = _sorted_unique(codes, nc, half)
    srt = codes[half : half + nu]
    nb = 0
    for k in range(nu):
        u = srt[k] >> SHIFT
        v = srt[k] & LOW
        rev = (v << SHIFT) | u
        lo, hi = 0, nu
        while lo < hi:  # binary search of the reverse
            mid = (lo + hi) >> 1
            if srt[mid] < rev:
                lo = mid + 1
            else:
                hi = mid
        if lo >= nu or srt[lo] != rev:
            codes[nb] = srt[k]
            nb += 1
    return nb


@njit(inline="always", error_model="numpy")
def _cap(V, X, codes, nb, base, ns, nt, nx, ny, nz, offset, T):
    """The cap of the cut: a fan from the centroid of the boundary's start vertices (each once,
    ascending), projected onto the plane (``X[ns]``), one face ``(v, u, centre)`` per boundary
    half-edge ``(u, v)`` of ``codes[:nb]``, appended to ``T[:nt]``.

    Returns:
        ``(ns, nt, full)``: the new split and face counts, and whether ``X`` or ``T`` was too small.
    """
    if ns >= X.shape[0]:
        return ns, nt, True
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    cnt = 0
    last = -1
    for k in range(nb):
        u = codes[k] >> SHIFT
        if u != last:
            last = u
            cnt += 1
            if u < base:
                c0 += V[u, 0]
                c1 += V[u, 1]
                c2 += V[u, 2]
            else:
                c0 += X[u - base, 0]
                c1 += X[u - base, 1]
                c2 += X[u - base, 2]
    c0 /= cnt
    c1 /= cnt
    c2 /= cnt
    nn = nx * nx + ny * ny + nz * nz
    d = (c0 * nx + c1 * ny + c2 * nz + offset) / nn
    X[ns, 0] = c0 - d * nx
    X[ns, 1] = c1 - d * ny
    X[ns, 2] = c2 - d * nz
    ic = base + ns
    ns += 1
    for k in range(nb):
        if nt >= T.shape[0]:
            return ns, nt, True
        u = codes[k] >> SHIFT
        v = codes[k] & LOW
        T[nt, 0], T[nt, 1], T[nt, 2] = v, u, ic
        nt += 1
    return ns, nt, False


@njit(inline="always")
def _place_kept(V, X, s, m, remap, nkeep, ns):
    """Step 4 without vertices on the plane: the kept vertices moved to their numbers
    (``remap[i] <= i``), then the splits and the cap centre. Returns the vertex count, -1 when
    ``V`` is too small."""
    if nkeep + ns > X.shape[0]:
        return -1
    for i in range(m):
        if s[i] < 0.0:
            r = remap[i]
            V[r, 0], V[r, 1], V[r, 2] = V[i, 0], V[i, 1], V[i, 2]
    for k in range(ns):
        V[nkeep + k, 0], V[nkeep + k, 1], V[nkeep + k, 2] = X[k, 0], X[k, 1], X[k, 2]
    return nkeep + ns


@njit(inline="always")
def _drop_unused(V, X, T, nt, m, ns, remap):
    """Step 4 with vertices on the plane (some may be unused): the used vertices of
    ``V[:m]`` then ``X[:ns]`` compacted into ``V`` in order, ``T[:nt]`` renumbered. Returns the
    vertex count, -1 when ``V`` is too small."""
    cv = X.shape[0]
    total = m + ns
    for i in range(total):
        remap[i] = -1
    for k in range(nt):
        remap[T[k, 0]] = 0
        remap[T[k, 1]] = 0
        remap[T[k, 2]] = 0
    newm = 0
    for i in range(total):
        if remap[i] == 0:
            if newm >= cv:
                return -1
            if i < m:
                V[newm, 0], V[newm, 1], V[newm, 2] = V[i, 0], V[i, 1], V[i, 2]
            else:
                V[newm, 0], V[newm, 1], V[newm, 2] = X[i - m, 0], X[i - m, 1], X[i - m, 2]
            remap[i] = newm
            newm += 1
    for k in range(nt):
        T[k, 0] = remap[T[k, 0]]
        T[k, 1] = remap[T[k, 1]]
        T[k, 2] = remap[T[k, 2]]
    return newm


@njit(cache=True, error_model="numpy")
def clip(V, m, F, nf, nx, ny, nz, offset, tol, X, T, s, head, nxt, oth, codes, remap, poly):
    """Clip the closed convex mesh ``V[:m], F[:nf]`` to ``n . x + offset <= 0`` and cap the cut.

    The steps of the module docstring, one helper each (inlined: the same loops as one function).

    Args:
        V: ``(cv, 3)`` float64 vertices; the first ``m`` are the mesh's (overwritten by the result).
        m: Vertex count.
        F: ``(cf, 3)`` int64 faces, outward oriented, closed; the first ``nf`` are the mesh's
            (only read).
        nf: Face count.
        nx: Plane normal, x (any length, not zero).
        ny: Plane normal, y.
        nz: Plane normal, z.
        offset: Plane offset.
        tol: Vertices with ``|n . x + offset| <= tol`` count as on the plane (kept).
        X: ``(cv, 3)`` float64 scratch: split and cap vertices.
        T: ``(cf, 3)`` int64: the faces of the result when it is ``CUT``.
        s: ``(cv,)`` float64 scratch: plane values.
        head: ``(cv,)`` int64 scratch: first split at each vertex.
        nxt: ``(cv,)`` int64 scratch: next split at the same vertex.
        oth: ``(cv,)`` int64 scratch: other end of each split edge.
        codes: ``(6 cf,)`` int64 scratch: half-edge codes (and their sorted copy).
        remap: ``(2 cv,)`` int64 scratch: old to new vertex index.
        poly: ``(8,)`` int64 scratch: one clipped polygon.

    Returns:
        ``(m, nf, status)``: the new counts (``0, 0`` when everything lies outside) and the
        status: ``SAME`` (nothing cut: the mesh is still ``V, F``), ``CUT`` (the result is
        ``V[:m], T[:nf]``) or ``FULL`` (the workspace is too small; ``V`` is then spoilt).
    """
    anypos, anyzero, nkeep = _plane_values(V, m, nx, ny, nz, offset, tol, s)
    if not anypos:
        return m, nf, SAME
    base = _output_numbering(s, m, anyzero, remap)
    ns, nt, nc, full = _clip_faces(
        V, m, F, nf, nx, ny, nz, offset, base, anyzero, X, T, s, head, nxt, oth, codes, remap, poly
    )
    if full:
        return m, nf, FULL
    if nt == 0:
        return 0, 0, CUT
    nb = _boundary_edges(codes, nc)
    if nb > 0:
        ns, nt, full = _cap(V, X, codes, nb, base, ns, nt, nx, ny, nz, offset, T)
        if full:
            return m, nf, FULL
    if anyzero:
        newm = _drop_unused(V, X, T, nt, m, ns, remap)
    else:
        newm = _place_kept(V, X, s, m, remap, nkeep, ns)
    if newm < 0:
        return m, nf, FULL
    return newm, nt, CUT


@njit(cache=True)
def bubble(a, centres, radii, ptr, nbr, unit_v, unit_f, ws):
    """Bubble ``a``'s piece: its icosphere clipped by each neighbour's radical plane in turn.

    Args:
        a: Bubble index.
        centres: ``(n, 3)`` float64 centres, m.
        radii: ``(n,)`` float64 radii, m.
        ptr: ``(n + 1,)`` int64 CSR offsets of the neighbour lists.
        nbr: ``(p,)`` int64 neighbours, ``nbr[ptr[a]:ptr[a + 1]]`` those of ``a`` (ascending).
        unit_v: ``(mv, 3)`` float64 unit icosphere vertices.
        unit_f: ``(mf, 3)`` int64 unit icosphere faces.
        ws: A :func:`workspace`.

    Returns:
        ``(m, nf, status, faces)``: the piece is ``ws[0][:m]`` (vertices) and ``faces[:nf]`` (one
        of the workspace's face arrays); ``m = nf = 0`` when it is empty; ``status`` is ``OK`` or
        ``FULL`` (the workspace is too small).
    """
    V, F, X, T, s, head, nxt, oth, codes, remap, poly = ws
    m = unit_v.shape[0]
    nf = unit_f.shape[0]
    if m > V.shape[0] or nf > F.shape[0]:
        return 0, 0, FULL, F
    ax, ay, az = centres[a, 0], centres[a, 1], centres[a, 2]
    ra = radii[a]
    for i in range(m):
        V[i, 0] = ax + ra * unit_v[i, 0]
        V[i, 1] = ay + ra * unit_v[i, 1]
        V[i, 2] = az + ra * unit_v[i, 2]
    for k in range(nf):
        F[k, 0], F[k, 1], F[k, 2] = unit_f[k, 0], unit_f[k, 1], unit_f[k, 2]
    aa = ax * ax + ay * ay + az * az
    scale = ra * ra + aa
    for p in range(ptr[a], ptr[a + 1]):
        b = nbr[p]
        bx, by, bz = centres[b, 0], centres[b, 1], centres[b, 2]
        rb = radii[b]
        bb = bx * bx + by * by + bz * bz
        # f(x) = 2 x.(c_b - c_a) + |c_a|^2 - r_a^2 - |c_b|^2 + r_b^2
        offset = aa - ra * ra - bb + rb * rb
        tol = 1e-12 * max(scale, rb * rb + bb)
        m, nf, status = clip(
            V,
            m,
            F,
            nf,
            2.0 * (bx - ax),
            2.0 * (by - ay),
            2.0 * (bz - az),
            offset,
            tol,
            X,
            T,
            s,
            head,
            nxt,
            oth,
            codes,
            remap,
            poly,
        )
        if status == FULL:
            return 0, 0, FULL, F
        if status == CUT:
            F, T = T, F
        if nf == 0:
            return 0, 0, OK, F
    return m, nf, OK, F


@njit(cache=True, nogil=True)
def mesh_chunk(
    lo, hi, centres, radii, ids, ptr, nbr, unit_v, unit_f, cv, cf, out_v, out_f, out_id, tv, tf
):
    """Mesh bubbles ``lo:hi`` one after the other, appending their pieces to the output arrays.

    Args:
        lo: First bubble.
        hi: One past the last bubble.
        centres: ``(n, 3)`` float64 centres, m.
        radii: ``(n,)`` float64 radii, m.
        ids: ``(n,)`` int64 bubble ids.
        ptr: ``(n + 1,)`` int64 CSR offsets of the neighbour lists.
        nbr: ``(p,)`` int64 neighbours, ascending per bubble.
        unit_v: ``(mv, 3)`` float64 unit icosphere vertices.
        unit_f: ``(mf, 3)`` int64 unit icosphere faces.
        cv: Initial vertex capacity of the workspace (doubled whenever too small).
        cf: Initial face capacity of the workspace (doubled whenever too small).
        out_v: ``(cap_v, 3)`` float64 output vertices; ``out_v[:tv]`` are already taken.
        out_f: ``(cap_f, 3)`` int64 output faces (indexing ``out_v``); ``out_f[:tf]`` are taken.
        out_id: ``(cap_f,)`` int64 output owner id per face.
        tv: Vertices already in ``out_v``.
        tf: Faces already in ``out_f``.

    Returns:
        ``(a, tv, tf)``: bubbles ``lo:a`` are done (their non-empty pieces, in order, fill
        ``out_v[:tv]``, ``out_f[:tf]``, ``out_id[:tf]``); ``a < hi`` when the output is full (give
        larger arrays holding the same first rows and go on from ``a``).
    """
    cap_v = out_v.shape[0]
    cap_f = out_f.shape[0]
    ws = workspace(cv, cf)
    a = lo
    while a < hi:
        m, k, status, F = bubble(a, centres, radii, ptr, nbr, unit_v, unit_f, ws)
        if status != OK:
            cv *= 2
            cf *= 2
            ws = workspace(cv, cf)
            continue
        if tv + m > cap_v or tf + k > cap_f:
            return a, tv, tf
        V = ws[0]
        for i in range(m):
            out_v[tv + i, 0] = V[i, 0]
            out_v[tv + i, 1] = V[i, 1]
            out_v[tv + i, 2] = V[i, 2]
        for q in range(k):
            out_f[tf + q, 0] = F[q, 0] + tv
            out_f[tf + q, 1] = F[q, 1] + tv
            out_f[tf + q, 2] = F[q, 2] + tv
            out_id[tf + q] = ids[a]
        tv += m
        tf += k
        a += 1
    return a, tv, tf


@njit(cache=True, nogil=True)
def place(src_v, src_f, src_id, vo, fo, out_v, out_f, out_id):
    """Copy one chunk's pieces into the whole foam at vertex offset ``vo``, face offset ``fo``.

    Args:
        src_v: ``(k_v, 3)`` float64 chunk vertices.
        src_f: ``(k_f, 3)`` int64 chunk faces (chunk vertex indices).
        src_id: ``(k_f,)`` int64 chunk face owners.
        vo: Offset of the chunk's first vertex in ``out_v``.
        fo: Offset of the chunk's first face in ``out_f``.
        out_v: ``(m, 3)`` float64 all vertices.
        out_f: ``(k, 3)`` int64 all faces (written ``src_f + vo``).
        out_id: ``(k,)`` int64 all owners.
    """
    for i in range(src_v.shape[0]):
        out_v[vo + i, 0] = src_v[i, 0]
        out_v[vo + i, 1] = src_v[i, 1]
        out_v[vo + i, 2] = src_v[i, 2]
    for q in range(src_f.shape[0]):
        out_f[fo + q, 0] = src_f[q, 0] + vo
        out_f[fo + q, 1] = src_f[q, 1] + vo
        out_f[fo + q, 2] = src_f[q, 2] + vo
        out_id[fo + q] = src_id[q]
