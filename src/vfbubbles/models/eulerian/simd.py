"""Hand-written LLVM IR vector code for the Eulerian advection (``kernels.advect``), and its switch.

Two numba intrinsics, each doing the operations of the scalar code in ``kernels`` (``_axis``,
``_trilinear``, ``_advance``, ``_cell_of``) in the same order on the same values, so results are
bit for bit those of the scalar path:

- :func:`weighted_sum8`: the eight-corner sum of the trilinear interpolation with the three
  velocity components (and the padding) side by side in one 4-lane vector;
- :func:`advect8`: the whole advection step of eight consecutive bubbles, one per 8-lane vector
  (loads and stores of whole rows, gathers of the corner velocities and solid flags).

The switch: ``kernels.advect`` and ``kernels.interpolate_velocity`` take a ``simd`` flag; with
False they use plain scalar numba code only (no hand-written IR), for machines or LLVM versions
where the intrinsics do not build, or to check them. The model's default is
:func:`simd_default`: on, unless the environment variable ``VFBUBBLES_SIMD`` is ``0``. The flag is
an argument, not a compile-time global, so numba's on-disk cache serves both settings.

Compile-time only: nothing here runs per bubble in Python.
"""

from __future__ import annotations

import os

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from vfbubbles.models.eulerian.constants import ALIVE, CENTRE, DEL_OUTFLOW, U_COLUMNS

#: Environment variable that turns the vector code off where it is ``0``.
SIMD_ENV = "VFBUBBLES_SIMD"

#: Bubbles per vector of :func:`advect8`.
LANES = 8
#: Velocity components.
DIM = 3
#: Trilinear corners.
CORNERS = 8

# ``advect8``'s packed arguments: the number of entries of ``geometry`` (``ox, oy, oz, ax, ay, az,
# hx, hy, hz, ex, ey, ez``) and of ``counts`` (``nx, ny, nz`` and the six open flags).
GEOMETRY_FIELDS = 12
COUNT_FIELDS = 9

_F64 = ir.DoubleType()
_I64 = ir.IntType(64)
_I32 = ir.IntType(32)
_I8 = ir.IntType(8)
_F64_BYTES = 8
_I32_BYTES = 4
_I8_BYTES = 1
_VF64 = ir.VectorType(_F64, LANES)
_VI64 = ir.VectorType(_I64, LANES)
_VI1 = ir.VectorType(ir.IntType(1), LANES)
_VI8 = ir.VectorType(_I8, LANES)
_VI32 = ir.VectorType(_I32, LANES)
_V24 = ir.VectorType(_F64, DIM * LANES)  # eight rows of an (n, 3) float64 array


def simd_default() -> bool:
    """Whether the vector code is used where no one says otherwise: True unless
    ``VFBUBBLES_SIMD=0``."""
    return os.environ.get(SIMD_ENV, "1").strip() != "0"


@intrinsic
def weighted_sum8(typingctx, u, o0, o1, o2, o3, o4, o5, o6, o7, w0, w1, w2, w3, w4, w5, w6, w7):
    """``sum_c w_c u[o_c : o_c + 4]`` over the eight corners in order, as one 4-lane vector.

    The same multiplications and additions, in the same order, as the scalar expression
    ``w0 * u[o0 + a] + w1 * u[o1 + a] + ... + w7 * u[o7 + a]`` for each component ``a``, so the
    result is bit for bit that of the scalar code; the three velocity components (and the
    padding) are just done side by side. ``u`` is a flat float64 array whose groups of four at
    the offsets ``o_c`` (uint64) are one cell's velocity and padding. Returns components 0, 1, 2.
    """
    sig = types.UniTuple(types.float64, DIM)(
        u, *([types.uint64] * CORNERS), *([types.float64] * CORNERS)
    )

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        vec = ir.VectorType(ir.DoubleType(), U_COLUMNS)
        lane = ir.IntType(32)
        splat = ir.Constant(ir.VectorType(lane, U_COLUMNS), [0] * U_COLUMNS)
        acc = None
        for c in range(CORNERS):
            row = builder.bitcast(builder.gep(data, [args[1 + c]]), vec.as_pointer())
            val = builder.load(row, align=_F64_BYTES)
            w = builder.insert_element(
                ir.Constant(vec, ir.Undefined), args[1 + CORNERS + c], lane(0)
            )
            w = builder.shuffle_vector(w, ir.Constant(vec, ir.Undefined), splat)
            prod = builder.fmul(w, val)
            acc = prod if acc is None else builder.fadd(acc, prod)
        parts = [builder.extract_element(acc, lane(a)) for a in range(DIM)]
        return context.make_tuple(builder, signature.return_type, parts)

    return sig, codegen


def _ir_splat(b, value, vty):
    """All lanes equal to a scalar."""
    v = b.insert_element(ir.Constant(vty, ir.Undefined), value, _I32(0))
    zeros = ir.Constant(ir.VectorType(_I32, LANES), [0] * LANES)
    return b.shuffle_vector(v, ir.Constant(vty, ir.Undefined), zeros)


def _ir_function(b, name, ret, args):
    """The module's declaration of function ``name`` (an LLVM intrinsic), added once."""
    return b.module.globals.get(name) or ir.Function(b.module, ir.FunctionType(ret, args), name)


def _ir_pointers(b, base, index, elem, size):
    """Lane pointers ``base + index * size`` (``index`` in elements)."""
    addr = b.add(_ir_splat(b, b.ptrtoint(base, _I64), _VI64), b.mul(index, _vconst(_VI64, size)))
    return b.inttoptr(addr, ir.VectorType(elem.as_pointer(), LANES))


def _vconst(vty, value):
    """A constant vector with every lane ``value``."""
    return ir.Constant(vty, [value] * LANES)


def _ir_gather(b, base, index, elem, vty, size, tag, mask=None):
    """``base[index]`` per lane (lanes off in ``mask`` read nothing and give 0)."""
    ptrs = _ir_pointers(b, base, index, elem, size)
    name = f"llvm.masked.gather.v{LANES}{tag}.v{LANES}p0"
    fn = _ir_function(b, name, vty, [ptrs.type, _I32, _VI1, vty])
    mask = _vconst(_VI1, 1) if mask is None else mask
    return b.call(fn, [ptrs, _I32(size), mask, ir.Constant(vty, None)])


def _ir_rows3_pointer(b, base, first):
    """Pointer to rows ``first .. first + 7`` of a C-ordered ``(n, 3)`` float64 array."""
    return b.bitcast(b.gep(base, [b.mul(first, _I64(DIM))]), _V24.as_pointer())


def _ir_load_rows3(b, base, first):
    """Columns 0, 1, 2 of eight consecutive rows of ``(n, 3)`` float64: one contiguous load."""
    rows = b.load(_ir_rows3_pointer(b, base, first), align=_F64_BYTES)
    return [
        b.shuffle_vector(
            rows,
            ir.Constant(_V24, ir.Undefined),
            ir.Constant(_VI32, [DIM * i + c for i in range(LANES)]),
        )
        for c in range(DIM)
    ]


def _ir_store_rows3(b, cols, base, first):
    """Store three columns as eight consecutive rows of ``(n, 3)`` float64 (one contiguous store)."""
    pair = 2 * LANES
    v16 = ir.VectorType(_I32, pair)
    xy = b.shuffle_vector(cols[0], cols[1], ir.Constant(v16, list(range(pair))))
    zz = b.shuffle_vector(cols[2], cols[2], ir.Constant(v16, list(range(pair))))
    order = [c * LANES + i if c < 2 else pair + i for i in range(LANES) for c in range(DIM)]
    rows = b.shuffle_vector(xy, zz, ir.Constant(ir.VectorType(_I32, DIM * LANES), order))
    b.store(rows, _ir_rows3_pointer(b, base, first), align=_F64_BYTES)


def _ir_cell_of(b, pts, o, a, n):
    """Vector ``_cell_of``: ``(ix * ny + iy) * nz + iz`` of truncated, clamped coordinates."""
    ijk = []
    for c in range(DIM):
        i = b.fptosi(
            b.fmul(b.fsub(pts[c], _ir_splat(b, o[c], _VF64)), _ir_splat(b, a[c], _VF64)), _VI64
        )
        i = b.select(b.icmp_signed("<", i, _vconst(_VI64, 0)), _vconst(_VI64, 0), i)
        top = _ir_splat(b, b.sub(n[c], _I64(1)), _VI64)
        ijk.append(b.select(b.icmp_signed(">", i, top), top, i))
    row = b.add(b.mul(ijk[0], _ir_splat(b, n[1], _VI64)), ijk[1])
    return b.add(b.mul(row, _ir_splat(b, n[2], _VI64)), ijk[2])


def _ir_axes(b, p, o, a, n):
    """Vector ``_axis`` on the three axes: per axis the lower corner's offset into the flat
    velocity, the step to the upper corner and the upper corner's weight."""
    zero, half = _vconst(_VF64, 0.0), _vconst(_VF64, CENTRE)
    izero = _vconst(_VI64, 0)
    strides = [b.mul(b.mul(n[1], n[2]), _I64(U_COLUMNS)), b.mul(n[2], _I64(U_COLUMNS))]
    strides.append(_I64(U_COLUMNS))
    low, step, weight = [], [], []
    for c in range(DIM):
        f = b.fsub(b.fmul(b.fsub(p[c], _ir_splat(b, o[c], _VF64)), _ir_splat(b, a[c], _VF64)), half)
        fl = b.call(_ir_function(b, f"llvm.floor.v{LANES}f64", _VF64, [_VF64]), [f])
        last = b.sub(n[c], _I64(1))
        below = b.fcmp_ordered("<", fl, zero)
        beyond = b.fcmp_ordered(">=", fl, _ir_splat(b, b.sitofp(last, _F64), _VF64))
        stride = _ir_splat(b, strides[c], _VI64)
        top = _ir_splat(b, b.mul(last, strides[c]), _VI64)
        low.append(
            b.select(below, izero, b.select(beyond, top, b.mul(b.fptosi(fl, _VI64), stride)))
        )
        flat = b.or_(below, beyond)
        step.append(b.select(flat, izero, stride))
        weight.append(b.select(flat, zero, b.fsub(f, fl)))
    return low, step, weight


def _ir_trilinear(b, us, p, o, a, n):
    """Vector ``_trilinear``: the interpolated velocity of each lane, three component vectors."""
    one = _vconst(_VF64, 1.0)
    low, step, weight = _ir_axes(b, p, o, a, n)
    tx, ty, tz = weight
    sx, sy, sz = b.fsub(one, tx), b.fsub(one, ty), b.fsub(one, tz)
    w = [b.fmul(b.fmul(i, j), k) for i in (sx, tx) for j in (sy, ty) for k in (sz, tz)]
    o000 = b.add(b.add(low[0], low[1]), low[2])
    di, dj, dk = step
    o100 = b.add(o000, di)
    corners = [o000, b.add(o000, dk), b.add(o000, dj), b.add(b.add(o000, dj), dk),
               o100, b.add(o100, dk), b.add(o100, dj), b.add(b.add(o100, dj), dk)]  # fmt: skip
    vel = []
    for c in range(DIM):
        acc = None
        for q in range(CORNERS):
            index = b.add(corners[q], _vconst(_VI64, c))
            uq = _ir_gather(b, us, index, _F64, _VF64, _F64_BYTES, "f64")
            term = b.fmul(w[q], uq)
            acc = term if acc is None else b.fadd(acc, term)
        vel.append(acc)
    return vel


def _ir_step(b, p, vel, dt, o, hi, held, opened):
    """Vector ``_advance`` after the interpolation: the stepped positions, held inside at walls,
    and which lanes crossed an open face."""
    gone = _vconst(_VI1, 0)
    qs = []
    for c in range(DIM):
        qc = b.fadd(p[c], b.fmul(dt, vel[c]))
        lo_c = _ir_splat(b, o[c], _VF64)
        below = b.fcmp_ordered("<", qc, lo_c)
        above = b.fcmp_ordered(">=", qc, _ir_splat(b, hi[c], _VF64))
        open_lo = _ir_splat(b, b.icmp_signed("!=", opened[2 * c], _I64(0)), _VI1)
        open_hi = _ir_splat(b, b.icmp_signed("!=", opened[2 * c + 1], _I64(0)), _VI1)
        qs.append(b.select(below, lo_c, b.select(above, _ir_splat(b, held[c], _VF64), qc)))
        gone = b.or_(gone, b.select(below, open_lo, b.select(above, open_hi, _vconst(_VI1, 0))))
    return qs, gone


@intrinsic
def advect8(typingctx, start, x, status, u, solid, v, cell, geometry, counts, dt, velocity):
    """``kernels.advect`` of the eight bubbles ``start .. start + 7``, one per vector lane.

    Each lane does the operations of the scalar code (``_axis``, ``_trilinear``, ``_advance``,
    ``_cell_of`` in ``kernels``) in the same order, so the results are bit for bit the same; only
    the bubbles with status 0 change (the eight rows are loaded and stored contiguously, the
    others get their own values back).

    Args (typed at compile time):
        start: First of the eight bubbles, int64.
        x, v: Bubble positions and velocities, (n, 3) float64 C-ordered.
        status: Bubble status, (n,) int8; set to ``DEL_OUTFLOW`` for the lanes that left.
        u: Cell velocities flattened from (n_cells, 4) float64.
        solid: Solid flags as uint8, (n_cells,).
        cell: Bubble cells, (n,) int32.
        geometry: ``ox, oy, oz, ax, ay, az, hx, hy, hz, ex, ey, ez``, float64 (see
            ``kernels.advect``).
        counts: ``nx, ny, nz`` and the six open flags (0 or 1), int64.
        dt: Time step, s.
        velocity: Whether to write ``v``.

    Returns:
        A bit mask: bit ``i`` where bubble ``start + i`` moved (it has a new cell), bit ``8 + i``
        where it left through an open face.
    """
    sig = types.int64(
        types.int64, x, status, u, solid, v, cell, geometry, counts, types.float64, types.boolean
    )

    def codegen(context, b, signature, args):
        def data(i):
            return context.make_array(signature.args[i])(context, b, args[i]).data

        first, xs, sts, us, sols, vs, cells = args[0], *(data(i) for i in range(1, 7))
        geo = [b.load(b.gep(data(7), [_I64(i)])) for i in range(GEOMETRY_FIELDS)]
        cnt = [b.load(b.gep(data(8), [_I64(i)])) for i in range(COUNT_FIELDS)]
        o, a, hi, held = geo[0:3], geo[3:6], geo[6:9], geo[9:12]
        n, opened = cnt[0:3], cnt[3:9]
        dt = _ir_splat(b, args[9], _VF64)
        state = b.load(b.bitcast(b.gep(sts, [first]), _VI8.as_pointer()), align=_I8_BYTES)
        alive = b.icmp_unsigned("==", state, _vconst(_VI8, ALIVE))
        p = _ir_load_rows3(b, xs, first)
        vel = _ir_trilinear(b, us, p, o, a, n)
        qs, gone = _ir_step(b, p, vel, dt, o, hi, held, opened)
        moved = b.and_(alive, b.not_(gone))
        to = _ir_cell_of(b, qs, o, a, n)
        hit = _ir_gather(b, sols, to, _I8, _VI8, _I8_BYTES, "i8", moved)
        blocked = b.and_(b.icmp_unsigned("!=", hit, _vconst(_VI8, 0)), moved)
        qs = [b.select(blocked, p[c], qs[c]) for c in range(DIM)]
        to = b.select(blocked, _ir_cell_of(b, p, o, a, n), to)
        # Contiguous stores of the eight rows: lanes that did not move get their old values back
        # (each part's bubbles belong to one thread), so only the moved lanes change.
        with b.if_then(args[10]):
            old = _ir_load_rows3(b, vs, first)
            vc = [b.select(moved, b.fdiv(b.fsub(qs[c], p[c]), dt), old[c]) for c in range(DIM)]
            _ir_store_rows3(b, vc, vs, first)
        _ir_store_rows3(b, [b.select(moved, qs[c], p[c]) for c in range(DIM)], xs, first)
        cell_ptr = b.bitcast(b.gep(cells, [first]), _VI32.as_pointer())
        old_cell = b.load(cell_ptr, align=_I32_BYTES)
        b.store(b.select(moved, b.trunc(to, _VI32), old_cell), cell_ptr, align=_I32_BYTES)
        left = b.and_(alive, gone)
        state_ptr = b.bitcast(b.gep(sts, [first]), _VI8.as_pointer())
        b.store(b.select(left, _vconst(_VI8, DEL_OUTFLOW), state), state_ptr, align=_I8_BYTES)
        bits = ir.IntType(LANES)
        moved_bits = b.zext(b.bitcast(moved, bits), _I64)
        left_bits = b.zext(b.bitcast(left, bits), _I64)
        return b.or_(moved_bits, b.shl(left_bits, _I64(LANES)))

    return sig, codegen
