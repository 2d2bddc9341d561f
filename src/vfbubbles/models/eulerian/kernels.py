"""Numba kernels of the Eulerian bubble model (paper Sec. 4.2, Algorithm 1).

Plain arrays in, plain arrays out; no I/O and no configuration inside. Cells are addressed by their
linear index ``(ix * ny + iy) * nz + iz``. Each kernel has a plain-NumPy reference in
``vfbubbles.models.eulerian.reference`` that the tests compare it against.

Bubble status codes (``constants``; ``model.Removal`` gives them names): 0 alive, 1 deleted because
its volume reached zero, 2 deleted because its cell does not permit bubbles (``c_g >= theta2`` or
solid), 3 left the domain through an open face.

The advection's vector code (hand-written LLVM IR) lives in ``simd``; :func:`advect` and
:func:`interpolate_velocity` take a ``simd`` flag, False for plain scalar code with the same
results bit for bit.

Data flow of one substep (``EulerianBubbleModel``): the bubbles stay where they are in the arrays
during a frame; a deleted bubble leaves a hole (status other than 0) that every kernel skips, or
its slot is taken by a new bubble.

1. :func:`bucket_by_cell`: a stable counting sort of the live bubbles by the cell that
   :func:`advect` (or :func:`spawn`, :func:`locate`) recorded, as a permutation ``perm`` and the
   run ``cell_start[c] : cell_start[c + 1]`` of each cell;
2. :func:`correct_cells`: Eq. 9, deletion and Eq. 10 for each cell from its run (sums in run
   order, water filling), applied to the bubbles in place;
3. :func:`spawn`: the new bubbles, in cell order, in the slots the correction freed (also in
   cell order, so the arrays stay close to cell order), the rest appended;
4. :func:`advect`, which also counts the bubbles per cell for the next :func:`bucket_by_cell`.

Once per frame :func:`gather_sorted` drops the holes and orders the bubbles by cell, so that the
per-cell gathers of the next frame walk memory nearly in order.

A cell's run keeps the bubbles' order in the arrays, and every float sum runs either along one run
or over fixed chunks of cells, so the results do not depend on the number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, uint64

from vfbubbles.models.eulerian.constants import (
    ALIVE,
    CENTRE,
    DEL_MERGED,
    DEL_OUTFLOW,
    DEL_REGION,
    DEL_SOLID,
    DEL_VOLUME,
    LARGE,
    MEDIUM,
    SMALL,
    U_COLUMNS,
    WALL_INSET,
)
from vfbubbles.models.eulerian.simd import LANES, advect8, weighted_sum8

__all__ = [
    "ALIVE", "CELL_CHUNKS", "DEL_MERGED", "DEL_OUTFLOW", "DEL_REGION", "DEL_SOLID", "DEL_VOLUME", "LARGE", "MEDIUM", "SMALL",
    "WALL_INSET", "advect", "blend_fields", "bucket_by_cell", "cell_bubble_volume",
    "correct_cells", "eq1_residual", "fill_holes", "gather_sorted", "interpolate_velocity",
    "locate", "spawn", "spawn_items",
]  # fmt: skip

# Fixed chunks of cells: the Eq. 1 residual sums run over them (so they do not depend on the
# number of threads); other loops split their work by them.
CELL_CHUNKS = 16


@njit(cache=True, inline="always")
def _chunk(n, n_chunks, ch):
    """Bounds ``[lo, hi)`` of chunk ``ch`` of ``n_chunks`` nearly equal parts of ``range(n)``."""
    return (n * ch) // n_chunks, (n * (ch + 1)) // n_chunks


@njit(cache=True, inline="always")
def _cell_of(px, py, pz, ox, oy, oz, ax, ay, az, nx, ny, nz):
    """Linear index of the cell holding a point (clamped into the grid).

    ``int`` truncates toward zero, which differs from ``floor`` only below 0, where the clamp
    gives 0 either way.
    """
    ix = min(max(int((px - ox) * ax), 0), nx - 1)
    iy = min(max(int((py - oy) * ay), 0), ny - 1)
    iz = min(max(int((pz - oz) * az), 0), nz - 1)
    return (ix * ny + iy) * nz + iz


@njit(cache=True, parallel=True)
def blend_fields(
    s, a_alpha, b_alpha, a_c_g, b_c_g, a_solid, b_solid, a_u, b_u, theta1, theta2, cell_volume,
    cell_alpha, cell_gas_volume, cell_kind, cell_permitted, cell_solid, cell_u,
):  # fmt: skip
    """The cell fields at ``(1 - s) a + s b`` (linear in time) and what the model derives from them.

    ``alpha_g``, ``c_g`` and the velocity are blended as ``(1 - s) a + s b`` (taken from ``a`` as
    they are when ``s == 0``); a cell solid in either frame is solid (only ``a`` counts when
    ``s == 0``). The category follows Sec. 3.1 (``categories.categorize``): large where
    ``c_g >= theta2``, else small where ``alpha_g < theta1``, else medium; a cell permits bubbles
    when it is not large and not solid.

    Args:
        s: Blend weight of ``b`` in [0, 1].
        a_alpha, b_alpha: Gas volume fraction of the two frames, (n_cells,) float64.
        a_c_g, b_c_g: Gas mass fraction of the two frames, (n_cells,) float64.
        a_solid, b_solid: Solid flags of the two frames, (n_cells,) bool.
        a_u, b_u: Advecting velocity of the two frames, (n_cells, 3) float64, m/s.
        theta1, theta2: Category thresholds (``EulerianParams``).
        cell_volume: Volume of one cell, m^3.
        cell_alpha: Output gas volume fraction, (n_cells,) float64.
        cell_gas_volume: Output ``alpha_g V``, (n_cells,) float64, m^3.
        cell_kind: Output category (``BubbleKind``), (n_cells,) int8.
        cell_permitted: Output: may hold bubbles, (n_cells,) bool.
        cell_solid: Output solid flag, (n_cells,) bool.
        cell_u: Output velocity, (n_cells, 4) float64, m/s; the fourth column is 0 (padding, so
            that :func:`advect` reads a cell's velocity as one aligned group of four).
    """
    n_cells = a_alpha.shape[0]
    blend = s != 0.0
    r = 1.0 - s
    for c in prange(n_cells):
        if blend:
            al = r * a_alpha[c] + s * b_alpha[c]
            cg = r * a_c_g[c] + s * b_c_g[c]
            sd = a_solid[c] or b_solid[c]
            for a in range(3):
                cell_u[c, a] = r * a_u[c, a] + s * b_u[c, a]
        else:
            al = a_alpha[c]
            cg = a_c_g[c]
            sd = a_solid[c]
            for a in range(3):
                cell_u[c, a] = a_u[c, a]
        cell_u[c, 3] = 0.0
        kind = SMALL if al < theta1 else MEDIUM
        if cg >= theta2:
            kind = LARGE
        cell_alpha[c] = al
        cell_gas_volume[c] = al * cell_volume
        cell_kind[c] = kind
        cell_solid[c] = sd
        cell_permitted[c] = kind != LARGE and not sd


@njit(cache=True)
def locate(n, bubble_x, origin, inv_dx, shape, bubble_cell):
    """Record the cell of each of the first ``n`` bubbles from its position."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    ax, ay, az = inv_dx[0], inv_dx[1], inv_dx[2]
    nx, ny, nz = shape[0], shape[1], shape[2]
    for b in range(n):
        bubble_cell[b] = _cell_of(
            bubble_x[b, 0], bubble_x[b, 1], bubble_x[b, 2], ox, oy, oz, ax, ay, az, nx, ny, nz
        )


@njit(cache=True, parallel=True)
def bucket_by_cell(
    part_bounds, counted, check_permitted, cell_permitted, bubble_cell, bubble_status, part_count,
    cell_start, perm,
):  # fmt: skip
    """Stable counting sort of the live bubbles by cell.

    Bubbles with a status other than 0 are left out; with ``check_permitted`` so is every bubble
    whose cell does not permit bubbles, which gets status 2 (it popped). Within a cell the bubbles
    keep their order in the arrays, whatever the parts the work is split into.

    Args:
        part_bounds: The bubbles ``part_bounds[p]:part_bounds[p + 1]`` form part ``p``,
            (n_parts + 1,) int64, ascending, covering all bubbles.
        counted: Whether ``part_count`` already holds the live bubbles per part and cell (as
            :func:`advect` leaves it); else it is counted here.
        check_permitted: Whether to delete bubbles where ``cell_permitted`` is False.
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.
        bubble_cell: Cell of each bubble, (n,) int.
        bubble_status: Status of each bubble, (n,) int8; set to 2 for those that popped.
        part_count: Bubbles per part and cell, (>= n_parts, n_cells) int; overwritten.
        cell_start: Output: the bubbles of cell ``c`` are ``perm[cell_start[c]:cell_start[c+1]]``,
            (n_cells + 1,) int64.
        perm: Output bubble indices ordered by cell, (>= n,) int.

    Returns:
        ``(n_live, n_popped)``.
    """
    n_parts = part_bounds.shape[0] - 1
    n_cells = part_count.shape[1]
    popped = np.zeros(n_parts, np.int64)
    if not counted:
        for p in prange(n_parts):
            pc = part_count[p]
            pc[:] = 0
            gone = 0
            for b in range(part_bounds[p], part_bounds[p + 1]):
                if bubble_status[b] == ALIVE:
                    c = bubble_cell[b]
                    if check_permitted and not cell_permitted[c]:
                        bubble_status[b] = DEL_REGION
                        gone += 1
                    else:
                        pc[c] += 1
            popped[p] = gone
    # With counts from advect and check_permitted, the bubbles of cells that permit none are
    # counted but get no room: the scatter below deletes them instead (the same outcome).
    late_check = counted and check_permitted
    # Exclusive offsets, cell-major then part: two passes over chunks of cells.
    n_chunks = CELL_CHUNKS
    totals = np.zeros(n_chunks + 1, np.int64)
    dropped = np.zeros(n_chunks, np.int64)
    for ch in prange(n_chunks):
        c_lo, c_hi = _chunk(n_cells, n_chunks, ch)
        t = 0
        d = 0
        for c in range(c_lo, c_hi):
            m = 0
            for p in range(n_parts):
                m += part_count[p, c]
            if late_check and not cell_permitted[c]:
                d += m
            else:
                t += m
        totals[ch + 1] = t
        dropped[ch] = d
    for ch in range(n_chunks):
        totals[ch + 1] += totals[ch]
    for ch in prange(n_chunks):
        c_lo, c_hi = _chunk(n_cells, n_chunks, ch)
        pos = totals[ch]
        for c in range(c_lo, c_hi):
            cell_start[c] = pos
            room = not (late_check and not cell_permitted[c])
            for p in range(n_parts):
                m = part_count[p, c]
                part_count[p, c] = pos
                if room:
                    pos += m
    cell_start[n_cells] = totals[n_chunks]
    for p in prange(n_parts):
        off = part_count[p]
        for b in range(part_bounds[p], part_bounds[p + 1]):
            if bubble_status[b] == ALIVE:
                c = bubble_cell[b]
                if late_check and not cell_permitted[c]:
                    bubble_status[b] = DEL_REGION
                    continue
                j = off[c]
                perm[j] = b
                off[c] = j + 1
    return totals[n_chunks], popped.sum() + dropped.sum()


@njit(cache=True, inline="always")
def _water_fill(values, lo, hi, excess, left):
    """Final share of a hard cell: the fixed point ``s`` of ``sum_b min(V_b, s) = E``.

    ``values[lo:hi]`` holds the cell's volumes (NaN where a bubble is already deleted) and is
    overwritten: a
    bubble that cannot give the share is deleted (its value becomes NaN, which compares false, so
    the deleted set only grows and rounding cannot make the iteration cycle), and the others share
    the rest: ``s = (E - sum_{V_b <= s} V_b) / #{V_b > s}``.
    """
    gone = 0.0
    share = excess / left
    while True:
        more = False
        for q in range(lo, hi):
            v = values[q]
            if v <= share:
                values[q] = np.nan
                gone += v
                left -= 1
                more = True
        if not more:
            break
        share = (excess - gone) / left if left > 0 else np.inf
        if left == 0:
            break
    return share


@njit(cache=True, inline="always")
def _update_run(perm, lo, hi, scaled, factor, share, a, kind, bubble_volume, bubble_alpha_prev,
                bubble_kind, bubble_status, holes, h, merges):  # fmt: skip
    """Give each live bubble of a cell's run (in run order) its corrected volume
    ``scaled * factor - share``, the cell's gas fraction ``a`` and category ``kind``; one left
    with ``<= 0`` is deleted (``DEL_VOLUME``, recorded as a hole from ``h`` on). With
    ``merges`` (the persistent correction) bubbles merged just before are skipped (the paper's
    runs hold live bubbles only: it saves a scattered read per bubble). Returns ``(sum of the
    survivors' volumes, deleted, next free hole position)``."""
    after = 0.0
    gone = 0
    for i in range(lo, hi):
        v = scaled[i]
        p = perm[i]
        if merges and bubble_status[p] != ALIVE:
            continue  # merged
        if v > 0.0:
            v = v * factor - share  # factor 1 (paper) leaves v - share exact
            if v > 0.0:
                after += v
                bubble_volume[p] = v
                bubble_alpha_prev[p] = a
                bubble_kind[p] = kind
                continue
        bubble_status[p] = DEL_VOLUME
        holes[h] = p
        h += 1
        gone += 1
    return after, gone, h


@njit(cache=True, inline="always")
def _delete_run(perm, lo, hi, reason, bubble_status, holes, h):
    """Delete the bubbles ``perm[lo:hi]`` of a cell with status ``reason``, recording them as
    holes from ``h`` on; returns the next free hole position."""
    for i in range(lo, hi):
        p = perm[i]
        bubble_status[p] = reason
        holes[h] = p
        h += 1
    return h


@njit(cache=True, inline="always")
def _equal_share(scaled, work, lo, hi, total, gas, count, smallest):
    """The paper's share of a cell's excess ``total - gas`` for each of its ``count`` bubbles:
    equal, or by water filling where some bubble cannot give it (:func:`_water_fill`)."""
    share = (total - gas) / count
    if share >= smallest:  # some bubble would reach zero: water filling
        for i in range(lo, hi):
            v = scaled[i]
            work[i] = v if v > 0.0 else np.nan
        share = _water_fill(work, lo, hi, total - gas, count)
    return share


@njit(cache=True, inline="always")
def _merge_into_largest(perm, lo, hi, scaled, bubble_status, holes, h):
    """A medium cell keeps one bubble: the largest (the first of equals in run order) takes the
    others' place; they are deleted as merged. Returns ``(largest's volume, merged, h)``."""
    big = -1
    for i in range(lo, hi):
        if scaled[i] > 0.0 and (big < 0 or scaled[i] > scaled[big]):
            big = i
    merged = 0
    for i in range(lo, hi):
        if i != big and scaled[i] > 0.0:
            p = perm[i]
            bubble_status[p] = DEL_MERGED
            holes[h] = p
            h += 1
            merged += 1
    return (scaled[big] if big >= 0 else 0.0), merged, h


@njit(cache=True, inline="always")
def _grow_within(lo, hi, scaled, total, gas, cap, min_volume):
    """A persistent small cell's deficit under a size law: its bubbles grow together (scaled by
    ``gas / total``) but none beyond ``cap`` (one already larger keeps its volume), so that
    growth stays within the law; what they cannot take is spawned when it reaches
    ``min_volume``. ``scaled[lo:hi]`` (volumes after Eq. 9, <= 0 for a bubble to delete) gets
    the grown volumes. Returns ``(volume to spawn, factor still to apply)``: where the rest is
    below ``min_volume`` the bubbles take it too (the factor that makes them sum to ``gas``),
    so the cell ends at exactly ``gas`` either way."""
    factor = gas / total
    grown = 0.0
    capped = False
    for i in range(lo, hi):
        v = scaled[i]
        if v > 0.0:
            w = v * factor
            if w > cap:
                w = max(v, cap)
                capped = True
            scaled[i] = w
            grown += w
    rest = gas - grown
    # without a capped bubble ``rest`` is rounding only: no spawn
    if capped and rest > 0.0 and rest >= min_volume:
        return rest, 1.0
    return 0.0, gas / grown


@njit(cache=True, inline="always")
def _persistent_change(lo, hi, scaled, total, gas, cap, min_volume):
    """The persistent correction of one cell whose bubbles (after Eq. 9) sum to ``total``:
    ``(volume to spawn, factor for the bubbles)``. Bubbles there: scaled together to ``gas``,
    within ``cap`` on a deficit (:func:`_grow_within`; ``inf`` for none); none: a spawn of the
    gas when it reaches ``min_volume``."""
    if total > 0.0:
        if gas > total and cap < np.inf:
            return _grow_within(lo, hi, scaled, total, gas, cap, min_volume)
        return 0.0, gas / total
    if gas > 0.0 and gas >= min_volume:
        return gas, 1.0
    return 0.0, 1.0


@njit(cache=True, parallel=True, error_model="numpy")
def correct_cells(
    perm, cell_start, cell_alpha, cell_kind, cell_gas_volume, cell_permitted, cell_solid,
    min_volume, persistent, cell_cap, chunk_cells, bubble_volume, bubble_alpha_prev, bubble_kind,
    bubble_status, scaled, work, cell_share, cell_spawn, cell_after, holes, chunk_out,
):  # fmt: skip
    """Eq. 9, deletion and Eq. 10 for every cell, from its run of bubbles, applied in place.

    For each bubble of a cell (in run order) ``V'_b = (1 + alpha_g,t - alpha_g,t-1) V_b``
    (paper Eq. 9), with ``alpha_g,t-1`` the gas fraction the bubble's cell had at its previous
    correction; in a cell that does not permit bubbles all are deleted (status ``DEL_SOLID`` in a
    solid cell, else ``DEL_REGION``: popped), and one whose scaled volume is <= 0 is deleted
    (``DEL_VOLUME``). Then ``dV = alpha_g V - sum_b V'_b`` (Eq. 10), in one of two ways:

    - paper (``persistent`` False): an excess ``E = -dV`` is shared equally by the cell's
      bubbles; where a bubble cannot give its share it is deleted and the others share the rest
      (water filling, :func:`_water_fill`); a deficit ``dV >= min_volume`` (and ``> 0``) spawns
      one bubble of volume ``dV`` (:func:`spawn`);
    - persistent: the change goes to the bubbles already there, weighted by volume: each is
      scaled by ``alpha_g V / sum_b V'_b``, so they grow or shrink together and none is deleted
      but by its gas going away (``alpha_g = 0``: ``DEL_VOLUME``, dissolved). Only a cell without
      bubbles spawns, one bubble of its deficit when that is ``>= min_volume``. A medium cell
      keeps one bubble, the largest; the others merge into it (``DEL_MERGED``). With a size
      law (``cell_cap`` not empty) a small cell's bubbles grow at most to its cap and the rest
      of a deficit spawns (:func:`_grow_within`).

    Either way the cell ends at exactly ``alpha_g V`` (a deficit below ``min_volume`` aside).
    Each survivor gets its new volume, the cell's gas fraction as ``alpha_prev`` (for the next
    Eq. 9) and the cell's category as kind; one left with ``<= 0`` is deleted (``DEL_VOLUME``).

    Args:
        perm, cell_start: The runs of :func:`bucket_by_cell`.
        cell_alpha: Gas volume fraction per cell now, (n_cells,).
        cell_kind: Category per cell (0 small, 1 medium), (n_cells,) int8.
        cell_gas_volume: ``alpha_g V`` per cell, (n_cells,) m^3.
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.
        cell_solid: Whether a cell is solid, (n_cells,) bool (names the reason of a deletion).
        min_volume: Smallest volume spawned, m^3 (0 spawns every positive deficit).
        persistent: The persistent correction instead of the paper's (above).
        cell_cap: Persistent with a size law: the largest volume a bubble of a small cell grows
            to, (n_cells,) m^3; empty (shape (0,)) for no cap.
        chunk_cells: Cell bounds of the work chunks, (n_chunks + 1,) int64, ascending.
        bubble_volume, bubble_alpha_prev, bubble_kind, bubble_status: Bubble state, updated.
        scaled, work: Work arrays, (>= n_live,) float64.
        cell_share: Output volume each surviving bubble of the cell gave up (paper), (n_cells,)
            m^3.
        cell_spawn: Output volume of the bubble to spawn per cell, 0 for none, (n_cells,) m^3.
        cell_after: Output bubble volume per cell after the correction (survivors in run order,
            then the bubble to spawn), (n_cells,) m^3.
        holes: Output: the deleted bubbles of chunk ``ch``, in run order, from position
            ``cell_start[chunk_cells[ch]]`` on, (>= n_live,) int.
        chunk_out: Output per chunk: bubbles to spawn, deleted with ``DEL_VOLUME``,
            ``DEL_REGION``, ``DEL_SOLID``, ``DEL_MERGED``, (n_chunks, 5) int64.
    """
    n_chunks = chunk_cells.shape[0] - 1
    for ch in prange(n_chunks):
        n_spawn = 0
        n_volume = 0
        n_region = 0
        n_solid = 0
        n_merged = 0
        h = cell_start[chunk_cells[ch]]
        for c in range(chunk_cells[ch], chunk_cells[ch + 1]):
            lo = cell_start[c]
            hi = cell_start[c + 1]
            spawn = 0.0
            after = 0.0
            share = 0.0
            factor = 1.0
            if not cell_permitted[c]:
                h = _delete_run(perm, lo, hi, DEL_SOLID if cell_solid[c] else DEL_REGION,
                                bubble_status, holes, h)  # fmt: skip
                if cell_solid[c]:
                    n_solid += hi - lo
                else:
                    n_region += hi - lo
            else:
                a = cell_alpha[c]
                total = 0.0
                count = 0
                smallest = np.inf
                for i in range(lo, hi):
                    p = perm[i]
                    v = (1.0 + a - bubble_alpha_prev[p]) * bubble_volume[p]
                    scaled[i] = v
                    if v > 0.0:
                        total += v
                        count += 1
                        smallest = min(smallest, v)
                gas = cell_gas_volume[c]
                dv = gas - total
                kind = cell_kind[c]
                if persistent:
                    if kind == MEDIUM and count > 1:
                        total, merged, h = _merge_into_largest(perm, lo, hi, scaled,
                                                               bubble_status, holes, h)  # fmt: skip
                        n_merged += merged
                    cap = cell_cap[c] if cell_cap.shape[0] > 0 and kind != MEDIUM else np.inf
                    spawn, factor = _persistent_change(lo, hi, scaled, total, gas, cap, min_volume)
                    if spawn > 0.0:
                        n_spawn += 1
                elif dv < 0.0:
                    share = _equal_share(scaled, work, lo, hi, total, gas, count, smallest)
                elif dv > 0.0 and dv >= min_volume:
                    spawn = dv
                    n_spawn += 1
                after, gone, h = _update_run(perm, lo, hi, scaled, factor, share, a, kind,
                                             bubble_volume, bubble_alpha_prev, bubble_kind,
                                             bubble_status, holes, h, persistent)  # fmt: skip
                n_volume += gone
                after += spawn
            cell_share[c] = share
            cell_spawn[c] = spawn
            cell_after[c] = after
        chunk_out[ch, 0] = n_spawn
        chunk_out[ch, 1] = n_volume
        chunk_out[ch, 2] = n_region
        chunk_out[ch, 3] = n_solid
        chunk_out[ch, 4] = n_merged


#: How deep into the empty cell a handed-over bubble is put, at least, in cells: off the face,
#: so that locating it by ``int`` truncation finds the empty cell and not the one it came from.
HAND_OVER_MIN_DEPTH = 1e-6
#: How deep at most, in cells: the mirror image of the bubble across the face, capped at half a
#: cell so a bubble is never moved more than a cell.
HAND_OVER_MAX_DEPTH = 0.5


@njit(cache=True, inline="always")
def _hand_over_depth(outside, dx):
    """How deep into the empty cell a bubble ``outside`` of it along one axis is put (its
    mirror image, clamped: :data:`HAND_OVER_MIN_DEPTH`, :data:`HAND_OVER_MAX_DEPTH`), m."""
    return min(max(outside, HAND_OVER_MIN_DEPTH * dx), HAND_OVER_MAX_DEPTH * dx)


@njit(cache=True, inline="always")
def _largest_of_run(perm, lo, hi, bubble_cell, c, bubble_volume):
    """The largest bubble (the first of equals) of ``perm[lo:hi]`` still in cell ``c``."""
    best = -1
    big = -np.inf
    for i in range(lo, hi):
        p = perm[i]
        if bubble_cell[p] == c and bubble_volume[p] > big:
            best, big = p, bubble_volume[p]
    return best


@njit(cache=True)
def fill_holes(
    perm, cell_start, cell_kind, cell_gas_volume, cell_permitted, min_volume, shape, origin, dx,
    bubble_x, bubble_cell, bubble_volume, cell_count,
):  # fmt: skip
    """Hand a bubble to each cell that has gas but no bubble, from a face neighbour that has two
    or more, instead of spawning one there (the persistent correction's rule for holes).

    After advection the point bubbles leave cells empty that still hold gas (they cluster where
    the gas velocity converges); the paper spawns a new bubble in each, and the next steps delete
    the surplus elsewhere, so bubbles are replaced all the time. Here, in cell order, each
    permitted cell with ``cell_gas_volume >= min_volume`` (and > 0) and no bubble takes, of the
    bubbles of its 26 neighbours that hold at least two (not large; a medium one gives any but
    its largest, which it keeps, as the others would merge into it), the one nearest to the cell
    (Euclidean distance to its box; the first among equals, neighbours in cell order, bubbles in
    run order); each of its coordinates outside the cell goes to its mirror image inside (at
    least :data:`HAND_OVER_MIN_DEPTH`, at most :data:`HAND_OVER_MAX_DEPTH` cells deep), so it
    moves by at most 1.5 cells per axis. The correction that follows gives it the cell's gas
    (Eq. 1). Only cells with no such neighbour spawn.

    Args:
        perm, cell_start: The runs of :func:`bucket_by_cell` (live bubbles by cell); not updated:
            re-bucket after a hand-over.
        cell_kind: Category per cell with hysteresis (0 small, 1 medium, 2 large), (n_cells,).
        cell_gas_volume: ``alpha_g V`` per cell, (n_cells,) m^3.
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.
        min_volume: Smallest volume the correction spawns, m^3: cells with less gas are no holes.
        shape, origin, dx: The grid: cells per axis (3,) int64, lower corner (3,) m, cell size
            (3,) m.
        bubble_x: Bubble positions, (n, 3) m; the handed-over ones are moved.
        bubble_cell: Cell of each bubble, (n,); updated for the handed-over ones.
        bubble_volume: Bubble volumes, (n,) m^3 (a medium cell keeps its largest).
        cell_count: Work array, (n_cells,) int32 (overwritten: bubbles per cell after hand-over).

    Returns:
        The number of bubbles handed over.
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    n_cells = nx * ny * nz
    for c in range(n_cells):
        cell_count[c] = cell_start[c + 1] - cell_start[c]
    moved = 0
    lo = np.empty(3)
    for c in range(n_cells):
        if cell_count[c] or not cell_permitted[c]:
            continue
        gas = cell_gas_volume[c]
        if not (gas > 0.0 and gas >= min_volume):
            continue
        ix, iy, iz = c // (ny * nz), (c // nz) % ny, c % nz
        lo[0] = origin[0] + ix * dx[0]
        lo[1] = origin[1] + iy * dx[1]
        lo[2] = origin[2] + iz * dx[2]
        best = -1
        best_d = np.inf
        for jx in range(max(ix - 1, 0), min(ix + 2, nx)):
            for jy in range(max(iy - 1, 0), min(iy + 2, ny)):
                for jz in range(max(iz - 1, 0), min(iz + 2, nz)):
                    nb = (jx * ny + jy) * nz + jz
                    if cell_count[nb] < 2 or cell_kind[nb] == LARGE or not cell_permitted[nb]:
                        continue
                    keep = -1  # a medium cell keeps its largest (the others would merge into it)
                    if cell_kind[nb] == MEDIUM:
                        keep = _largest_of_run(perm, cell_start[nb], cell_start[nb + 1],
                                               bubble_cell, nb, bubble_volume)  # fmt: skip
                    for i in range(cell_start[nb], cell_start[nb + 1]):
                        p = perm[i]
                        if bubble_cell[p] != nb or p == keep:
                            continue  # handed over already, or the medium cell's own
                        d = 0.0
                        for a in range(3):
                            out = max(lo[a] - bubble_x[p, a], bubble_x[p, a] - lo[a] - dx[a], 0.0)
                            d += out * out
                        if d < best_d:
                            best, best_d = p, d
        if best < 0:
            continue
        for a in range(3):  # each coordinate outside the cell to its mirror image inside
            below = lo[a] - bubble_x[best, a]
            above = bubble_x[best, a] - lo[a] - dx[a]
            if below > 0.0:
                bubble_x[best, a] = lo[a] + _hand_over_depth(below, dx[a])
            elif above > 0.0:
                bubble_x[best, a] = lo[a] + dx[a] - _hand_over_depth(above, dx[a])
        cell_count[bubble_cell[best]] -= 1
        bubble_cell[best] = c
        cell_count[c] += 1
        moved += 1
    return moved


@njit(cache=True, inline="always")
def _new_bubble(j, bid, ix, iy, iz, u, volume, alpha, kind, time, origin, dx, inv_dx, shape,
                bubble_x, bubble_v, bubble_volume, bubble_alpha_prev, bubble_id, bubble_birth,
                bubble_kind, bubble_cell, bubble_status):  # fmt: skip
    """Write a new bubble in slot ``j``: id ``bid``, at the point ``u`` (three uniform [0, 1)
    numbers) of cell ``(ix, iy, iz)``, at rest, of ``volume`` (m^3), with its cell's gas
    fraction ``alpha`` (for the next Eq. 9) and category ``kind``, born at ``time`` (s)."""
    px = origin[0] + (ix + u[0]) * dx[0]
    py = origin[1] + (iy + u[1]) * dx[1]
    pz = origin[2] + (iz + u[2]) * dx[2]
    bubble_x[j, 0] = px
    bubble_x[j, 1] = py
    bubble_x[j, 2] = pz
    bubble_v[j, 0] = 0.0
    bubble_v[j, 1] = 0.0
    bubble_v[j, 2] = 0.0
    bubble_volume[j] = volume
    bubble_alpha_prev[j] = alpha
    bubble_id[j] = bid
    bubble_birth[j] = time
    bubble_kind[j] = kind
    bubble_cell[j] = _cell_of(px, py, pz, origin[0], origin[1], origin[2], inv_dx[0], inv_dx[1],
                              inv_dx[2], shape[0], shape[1], shape[2])  # fmt: skip
    bubble_status[j] = ALIVE


@njit(cache=True, parallel=True)
def spawn(
    n, holes, chunk_cells, chunk_first, cell_spawn, uniform, origin, dx, inv_dx, shape,
    cell_alpha, cell_kind, next_id, time, bubble_x, bubble_v, bubble_volume, bubble_alpha_prev,
    bubble_id, bubble_birth, bubble_kind, bubble_cell, bubble_status,
):  # fmt: skip
    """Add one bubble per cell with ``cell_spawn > 0``, at a uniformly random point of the cell.

    The ``k``-th spawning cell in cell order takes row ``k`` of ``uniform`` and the slot
    ``holes[k]`` (a bubble deleted by the correction, in the same cell order, so the arrays stay
    nearly ordered by cell), or once the holes are used up slot ``n + k - len(holes)``.

    Args:
        n: Number of slots in use (capacity must suffice for the bubbles beyond the holes).
        holes: Free slots, (n_holes,) int.
        chunk_cells: Cell bounds of the work chunks, (n_chunks + 1,) int64, ascending.
        chunk_first: Number of spawning cells before each chunk, (n_chunks,) int64.
        cell_spawn: Volume to spawn per cell, 0 for none, (n_cells,) m^3.
        uniform: Uniform [0, 1) numbers, (n_spawn, 3), one row per spawned bubble in cell order.
        origin, dx, inv_dx, shape: Grid lower corner (3,) m, cell size (3,) m, its inverse (3,)
            1/m, cell counts (3,).
        cell_alpha, cell_kind: Gas fraction and category per cell.
        next_id: Id of the first new bubble; ids increase by one.
        time: Birth time of the new bubbles, s.
        bubble_*: Bubble state arrays, written at the new bubbles' slots (velocity 0, status 0,
            the cell of the point).
    """
    n_chunks = chunk_cells.shape[0] - 1
    n_holes = holes.shape[0]
    ny, nz = shape[1], shape[2]
    for ch in prange(n_chunks):
        k = chunk_first[ch]
        c_lo = chunk_cells[ch]
        ix = c_lo // (ny * nz)  # cell coordinates, stepped along with c
        iy = (c_lo // nz) % ny
        iz = c_lo % nz
        for c in range(c_lo, chunk_cells[ch + 1]):
            v = cell_spawn[c]
            if v > 0.0:
                j = holes[k] if k < n_holes else n + k - n_holes
                _new_bubble(j, next_id + k, ix, iy, iz, uniform[k], v, cell_alpha[c],
                            cell_kind[c], time, origin, dx, inv_dx, shape, bubble_x, bubble_v,
                            bubble_volume, bubble_alpha_prev, bubble_id, bubble_birth,
                            bubble_kind, bubble_cell, bubble_status)  # fmt: skip
                k += 1
            iz += 1
            if iz == nz:
                iz = 0
                iy += 1
                if iy == ny:
                    iy = 0
                    ix += 1


@njit(cache=True, parallel=True)
def spawn_items(
    n, holes, item_cell, item_volume, uniform, origin, dx, inv_dx, shape, cell_alpha, cell_kind,
    next_id, time, bubble_x, bubble_v, bubble_volume, bubble_alpha_prev, bubble_id, bubble_birth,
    bubble_kind, bubble_cell, bubble_status,
):  # fmt: skip
    """Add bubble ``k`` of volume ``item_volume[k]`` at a uniformly random point of cell
    ``item_cell[k]`` (the size law's bubbles, ``models.size_law.split``), in slot ``holes[k]``
    or, once the holes are used up, ``n + k - len(holes)``; as :func:`spawn` otherwise.

    Args:
        item_cell: Cell of each new bubble, (m,) int64.
        item_volume: Its volume, (m,) m^3.
        uniform: Uniform [0, 1) numbers, (m, 3), one row per new bubble.
        (the others as :func:`spawn`)
    """
    n_holes = holes.shape[0]
    ny, nz = shape[1], shape[2]
    for k in prange(item_cell.shape[0]):
        c = item_cell[k]
        j = holes[k] if k < n_holes else n + k - n_holes
        _new_bubble(j, next_id + k, c // (ny * nz), (c // nz) % ny, c % nz, uniform[k],
                    item_volume[k], cell_alpha[c], cell_kind[c], time, origin, dx, inv_dx, shape,
                    bubble_x, bubble_v, bubble_volume, bubble_alpha_prev, bubble_id,
                    bubble_birth, bubble_kind, bubble_cell, bubble_status)  # fmt: skip


@njit(cache=True, inline="always")
def _axis(p, o, a, n, stride):
    """Cell-centred linear interpolation along one axis at coordinate ``p``.

    Returns the lower sample's offset (index times ``stride``), the step to the upper one
    (``stride``, or 0 where the lower one is the last or ``p`` lies below the first centre:
    constant extension) and the weight of the upper one.
    """
    f = (p - o) * a - CENTRE
    fl = np.floor(f)
    if fl < 0.0:
        return 0, 0, 0.0
    if fl >= n - 1:
        return (n - 1) * stride, 0, 0.0
    return int(fl) * stride, stride, f - fl


@njit(cache=True, inline="always")
def _trilinear(u, px, py, pz, ox, oy, oz, ax, ay, az, nx, ny, nz, simd):
    """Trilinear interpolation of a cell-centred 3-vector field, constant beyond the outer centres.

    ``u`` is the field flattened from ``(n_cells, 4)`` (three components and padding). The result
    is ``sum_corners w_corner u_corner`` with the weights products of the axis weights, summed
    in corner order ``000, 001, ..., 111``: with ``simd`` the components side by side
    (``simd.weighted_sum8``), else one at a time (the same operations, the same result).
    """
    sz = U_COLUMNS
    sy = nz * sz
    sx = ny * sy
    i0, di, tx = _axis(px, ox, ax, nx, sx)
    j0, dj, ty = _axis(py, oy, ay, ny, sy)
    k0, dk, tz = _axis(pz, oz, az, nz, sz)
    w000 = (1 - tx) * (1 - ty) * (1 - tz)
    w001 = (1 - tx) * (1 - ty) * tz
    w010 = (1 - tx) * ty * (1 - tz)
    w011 = (1 - tx) * ty * tz
    w100 = tx * (1 - ty) * (1 - tz)
    w101 = tx * (1 - ty) * tz
    w110 = tx * ty * (1 - tz)
    w111 = tx * ty * tz
    o000 = uint64(i0 + j0 + k0)  # unsigned offsets: no negative-index wraparound code
    o001 = o000 + uint64(dk)
    o010 = o000 + uint64(dj)
    o011 = o010 + uint64(dk)
    o100 = o000 + uint64(di)
    o101 = o100 + uint64(dk)
    o110 = o100 + uint64(dj)
    o111 = o110 + uint64(dk)
    if simd:
        return weighted_sum8(
            u, o000, o001, o010, o011, o100, o101, o110, o111,
            w000, w001, w010, w011, w100, w101, w110, w111,
        )  # fmt: skip
    return (
        _corner_sum(u, 0, o000, o001, o010, o011, o100, o101, o110, o111,
                    w000, w001, w010, w011, w100, w101, w110, w111),
        _corner_sum(u, 1, o000, o001, o010, o011, o100, o101, o110, o111,
                    w000, w001, w010, w011, w100, w101, w110, w111),
        _corner_sum(u, 2, o000, o001, o010, o011, o100, o101, o110, o111,
                    w000, w001, w010, w011, w100, w101, w110, w111),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _corner_sum(u, a, o0, o1, o2, o3, o4, o5, o6, o7, w0, w1, w2, w3, w4, w5, w6, w7):
    """Component ``a`` of ``sum_c w_c u[o_c + a]``, summed in corner order (scalar path)."""
    a = uint64(a)
    return (
        w0 * u[o0 + a] + w1 * u[o1 + a] + w2 * u[o2 + a] + w3 * u[o3 + a]
        + w4 * u[o4 + a] + w5 * u[o5 + a] + w6 * u[o6 + a] + w7 * u[o7 + a]
    )  # fmt: skip


@njit(cache=True)
def interpolate_velocity(points, cell_u, origin, inv_dx, shape, out, simd=True):
    """Trilinear interpolation of a cell-centred velocity field at points.

    Args:
        points: (n, 3) float64, m.
        cell_u: Velocity per cell, (n_cells, 4) float64 (three components and padding), m/s.
        origin, inv_dx, shape: Grid lower corner (3,) m, inverse cell size (3,) 1/m, counts (3,).
        out: Output velocities, (n, 3) float64, m/s.
        simd: Whether the corner sums use the vector code (``simd``); False for scalar code with
            the same results.
    """
    u = cell_u.reshape(-1)
    for b in range(points.shape[0]):
        ux, uy, uz = _trilinear(
            u, points[b, 0], points[b, 1], points[b, 2], origin[0], origin[1], origin[2],
            inv_dx[0], inv_dx[1], inv_dx[2], shape[0], shape[1], shape[2], simd,
        )  # fmt: skip
        out[b, 0] = ux
        out[b, 1] = uy
        out[b, 2] = uz


@njit(cache=True, inline="always")
def _upper_faces(ox, oy, oz, ax, ay, az, nx, ny, nz):
    """Upper faces of the domain, and the last coordinates held inside at a wall there."""
    hx = ox + nx / ax
    hy = oy + ny / ay
    hz = oz + nz / az
    return hx, hy, hz, hx - WALL_INSET / ax, hy - WALL_INSET / ay, hz - WALL_INSET / az


@njit(cache=True, inline="always")
def _hold(q, lo, hi, held, open_lo, open_hi):
    """A stepped coordinate ``q`` kept inside ``[lo, hi)`` along one axis (at ``lo``, or at
    ``held`` just below ``hi``), and whether it crossed that face where the face is open."""
    if q < lo:
        return lo, open_lo
    if q >= hi:
        return held, open_hi
    return q, False


@njit(cache=True, inline="always")
def _advance(
    u, px, py, pz, dt, ox, oy, oz, ax, ay, az, nx, ny, nz, hx, hy, hz, ex, ey, ez,
    open_x0, open_x1, open_y0, open_y1, open_z0, open_z1, simd,
):  # fmt: skip
    """One forward-Euler step from ``p`` with the interpolated velocity, held inside at walls.

    Returns ``(qx, qy, qz, gone)``; ``gone`` where the step crossed an open face.
    """
    ux, uy, uz = _trilinear(u, px, py, pz, ox, oy, oz, ax, ay, az, nx, ny, nz, simd)
    qx, gone_x = _hold(px + dt * ux, ox, hx, ex, open_x0, open_x1)
    qy, gone_y = _hold(py + dt * uy, oy, hy, ey, open_y0, open_y1)
    qz, gone_z = _hold(pz + dt * uz, oz, hz, ez, open_z0, open_z1)
    return qx, qy, qz, gone_x or gone_y or gone_z


@njit(cache=True, inline="always")
def _popcount8(m):
    """Number of bits set among the low eight of ``m`` (pairwise sums of bits in the word)."""
    m = (m & 0x55) + ((m >> 1) & 0x55)
    m = (m & 0x33) + ((m >> 2) & 0x33)
    return (m & 0x0F) + ((m >> 4) & 0x0F)


@njit(cache=True, inline="always")
def _count_moved(pc, bubble_cell, first, bits):
    """Count in ``pc`` the cells of the bubbles ``first + i`` whose bit ``i`` is set."""
    for i in range(LANES):
        if (bits >> i) & 1:
            pc[bubble_cell[first + i]] += 1


@njit(cache=True, inline="always")
def _advect_blocks(
    lo, n_vector, bubble_x, bubble_status, u, solid, bubble_v, bubble_cell, geometry, counts, dt,
    velocity, pc,
):  # fmt: skip
    """:func:`advect` of the bubbles ``lo .. lo + n_vector - 1`` eight at a time (``advect8``);
    counts the moved ones in ``pc``. Returns the number that left through open faces."""
    gone = 0
    # Each block's bubbles are counted after the next block is advected: the cells written by
    # the vector store are read back once the store has long completed.
    last = -1
    last_bits = 0
    for block in range(lo, lo + n_vector, LANES):
        bits = advect8(
            block, bubble_x, bubble_status, u, solid, bubble_v, bubble_cell, geometry, counts, dt,
            velocity,
        )  # fmt: skip
        if last >= 0:
            _count_moved(pc, bubble_cell, last, last_bits)
        gone += _popcount8(bits >> LANES)
        last = block
        last_bits = bits
    if last >= 0:
        _count_moved(pc, bubble_cell, last, last_bits)
    return gone


@njit(cache=True, parallel=True, error_model="numpy")
def advect(
    part_bounds, cell_u, origin, inv_dx, shape, open_faces, cell_solid, dt, velocity, bubble_x,
    bubble_v, bubble_cell, bubble_status, part_count, simd,
):  # fmt: skip
    """Forward-Euler advection with the trilinearly interpolated cell-centred velocity.

    At a wall face the bubble is held inside the domain; at an open face it leaves (status 3).
    A bubble whose step would end in a solid cell stays where it is. Each bubble's cell is
    recorded where it ends, and counted per part, for the next correction
    (:func:`bucket_by_cell`). With ``velocity``, ``bubble_v`` is set to the displacement over
    ``dt``, the velocity the bubble really moved with.

    Args:
        part_bounds: The bubbles ``part_bounds[p]:part_bounds[p + 1]`` form part ``p``,
            (n_parts + 1,) int64, ascending; only those with status 0 move.
        cell_u: Velocity per cell, (n_cells, 4) float64 (three components and padding), m/s.
        origin, inv_dx, shape: Grid lower corner (3,) m, inverse cell size (3,) 1/m, counts (3,).
        open_faces: Open flag per face x-, x+, y-, y+, z-, z+, (6,) bool.
        cell_solid: Solid flag per cell, (n_cells,) bool.
        dt: Time step, s.
        velocity: Whether to write ``bubble_v``.
        bubble_x: Positions (>= n, 3), m, advanced in place.
        bubble_v: Output velocities (>= n, 3), m/s (with ``velocity``).
        bubble_cell: Output cell per bubble (>= n,) int.
        bubble_status: Status (>= n,) int8: set to 3 for outflow.
        part_count: Output bubbles per part and cell after the step, (>= n_parts, n_cells) int.
        simd: With True, runs of eight bubbles of each part go through ``simd.advect8`` (vector
            lanes), the rest one at a time; with False all one at a time in scalar code. The
            results are the same bit for bit.

    Returns:
        Number of bubbles that left through open faces.
    """
    n_parts = part_bounds.shape[0] - 1
    u = cell_u.reshape(-1)
    ox, oy, oz = origin[0], origin[1], origin[2]
    ax, ay, az = inv_dx[0], inv_dx[1], inv_dx[2]
    nx, ny, nz = shape[0], shape[1], shape[2]
    hx, hy, hz, ex, ey, ez = _upper_faces(ox, oy, oz, ax, ay, az, nx, ny, nz)
    open_x0, open_x1 = open_faces[0], open_faces[1]
    open_y0, open_y1 = open_faces[2], open_faces[3]
    open_z0, open_z1 = open_faces[4], open_faces[5]
    geometry = np.array([ox, oy, oz, ax, ay, az, hx, hy, hz, ex, ey, ez])
    counts = np.array([nx, ny, nz, open_x0, open_x1, open_y0, open_y1, open_z0, open_z1], np.int64)
    solid = cell_solid.view(np.uint8)
    outflow = np.zeros(n_parts, np.int64)
    for part in prange(n_parts):
        pc = part_count[part]
        pc[:] = 0
        lo = part_bounds[part]
        hi = part_bounds[part + 1]
        n_vector = ((hi - lo) // LANES) * LANES if simd else 0
        gone_here = _advect_blocks(
            lo, n_vector, bubble_x, bubble_status, u, solid, bubble_v, bubble_cell, geometry,
            counts, dt, velocity, pc,
        )  # fmt: skip
        for b in range(lo + n_vector, hi):  # one at a time
            if bubble_status[b] != ALIVE:
                continue
            px = bubble_x[b, 0]
            py = bubble_x[b, 1]
            pz = bubble_x[b, 2]
            qx, qy, qz, gone = _advance(
                u, px, py, pz, dt, ox, oy, oz, ax, ay, az, nx, ny, nz, hx, hy, hz, ex, ey, ez,
                open_x0, open_x1, open_y0, open_y1, open_z0, open_z1, simd,
            )  # fmt: skip
            if gone:
                bubble_status[b] = DEL_OUTFLOW
                gone_here += 1
                continue
            c = _cell_of(qx, qy, qz, ox, oy, oz, ax, ay, az, nx, ny, nz)
            if cell_solid[c]:
                qx = px
                qy = py
                qz = pz
                c = _cell_of(px, py, pz, ox, oy, oz, ax, ay, az, nx, ny, nz)
            if velocity:
                bubble_v[b, 0] = (qx - px) / dt
                bubble_v[b, 1] = (qy - py) / dt
                bubble_v[b, 2] = (qz - pz) / dt
            bubble_x[b, 0] = qx
            bubble_x[b, 1] = qy
            bubble_x[b, 2] = qz
            bubble_cell[b] = c
            pc[c] += 1
        outflow[part] = gone_here
    return outflow.sum()


@njit(cache=True, parallel=True)
def gather_sorted(
    n_live, perm, cell_start,
    bubble_x, bubble_v, bubble_volume, bubble_alpha_prev, bubble_id, bubble_birth, bubble_kind,
    bubble_cell,
    out_x, out_v, out_volume, out_alpha_prev, out_id, out_birth, out_kind, out_cell, out_status,
    cell_volume,
):  # fmt: skip
    """Copy the bubbles ``perm[:n_live]`` (the runs of :func:`bucket_by_cell`) in that order.

    Also gives the bubble volume per cell, summed in run order, and the number of small and
    medium bubbles, and leaves ``perm[:n_live]`` as ``0, 1, ...``: the runs of the sorted arrays.

    Returns:
        ``(n_small, n_medium)``.
    """
    n_cells = cell_start.shape[0] - 1
    n_parts = CELL_CHUNKS
    kinds = np.zeros((n_parts, 2), np.int64)
    for p in prange(n_parts):
        lo, hi = _chunk(n_live, n_parts, p)
        small = 0
        medium = 0
        # One pass per few arrays: fewer memory streams at a time for the hardware prefetchers.
        for j in range(lo, hi):
            b = perm[j]
            out_x[j, 0] = bubble_x[b, 0]
            out_x[j, 1] = bubble_x[b, 1]
            out_x[j, 2] = bubble_x[b, 2]
        for j in range(lo, hi):
            b = perm[j]
            out_v[j, 0] = bubble_v[b, 0]
            out_v[j, 1] = bubble_v[b, 1]
            out_v[j, 2] = bubble_v[b, 2]
        for j in range(lo, hi):
            b = perm[j]
            out_volume[j] = bubble_volume[b]
            out_alpha_prev[j] = bubble_alpha_prev[b]
        for j in range(lo, hi):
            b = perm[j]
            out_id[j] = bubble_id[b]
            out_birth[j] = bubble_birth[b]
        for j in range(lo, hi):
            b = perm[j]
            kind = bubble_kind[b]
            out_kind[j] = kind
            out_cell[j] = bubble_cell[b]
            out_status[j] = ALIVE
            perm[j] = j  # the runs of the sorted arrays (perm[j] is read only here)
            if kind == SMALL:
                small += 1
            elif kind == MEDIUM:
                medium += 1
        kinds[p, 0] = small
        kinds[p, 1] = medium
    for c in prange(n_cells):
        s = 0.0
        for j in range(cell_start[c], cell_start[c + 1]):
            s += out_volume[j]
        cell_volume[c] = s
    return kinds[:, 0].sum(), kinds[:, 1].sum()


@njit(cache=True, inline="always")
def _residual_sums(after, cell_gas_volume, cell_permitted, lo, hi):
    """``(sum alpha_g V, sum |after - alpha_g V|)`` over the permitted cells in ``[lo, hi)``."""
    gas = 0.0
    diff = 0.0
    for c in range(lo, hi):
        if cell_permitted[c]:
            g = cell_gas_volume[c]
            gas += g
            diff += abs(after[c] - g)
    return gas, diff


@njit(cache=True, parallel=True)
def eq1_residual(cell_bubble_volume, cell_gas_volume, cell_permitted):
    """Eq. 1 residual ``sum |sum_b V_b - alpha_g V| / sum alpha_g V`` over the permitted cells.

    Summed over ``CELL_CHUNKS`` fixed chunks of cells, then over the chunks in order.

    Returns:
        ``(residual, gas_volume)``: the residual (0 where there is no gas) and
        ``sum alpha_g V`` over the permitted cells, m^3.
    """
    n_cells = cell_gas_volume.shape[0]
    n_chunks = CELL_CHUNKS
    gas = np.zeros(n_chunks)
    diff = np.zeros(n_chunks)
    for ch in prange(n_chunks):
        lo, hi = _chunk(n_cells, n_chunks, ch)
        gas[ch], diff[ch] = _residual_sums(
            cell_bubble_volume, cell_gas_volume, cell_permitted, lo, hi
        )
    g = 0.0
    d = 0.0
    for ch in range(n_chunks):
        g += gas[ch]
        d += diff[ch]
    return (d / g if g > 0.0 else 0.0), g


@njit(cache=True)
def cell_bubble_volume(n, bubble_x, bubble_volume, bubble_status, origin, inv_dx, shape, n_cells):
    """Sum of bubble volumes per cell for the live bubbles at their positions, (n_cells,) m^3."""
    out = np.zeros(n_cells)
    ox, oy, oz = origin[0], origin[1], origin[2]
    ax, ay, az = inv_dx[0], inv_dx[1], inv_dx[2]
    nx, ny, nz = shape[0], shape[1], shape[2]
    for b in range(n):
        if bubble_status[b] == ALIVE:
            c = _cell_of(
                bubble_x[b, 0], bubble_x[b, 1], bubble_x[b, 2], ox, oy, oz, ax, ay, az, nx, ny, nz
            )
            out[c] += bubble_volume[b]
    return out
