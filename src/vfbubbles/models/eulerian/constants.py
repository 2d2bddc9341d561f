"""The constants the Eulerian kernels, their vector code (``simd``) and their NumPy reference
(``reference``) share.

Plain ``int`` and ``float`` globals, so numba compiles them in as constants.

Bubble status (``vfbubbles.models.eulerian.model.Removal`` gives the deletions names): a bubble
with a status other than ``ALIVE`` is a hole in the arrays that every kernel skips.
"""

from __future__ import annotations

from vfbubbles.core.categories import BubbleKind

ALIVE = 0
DEL_VOLUME = 1  # its volume reached zero
DEL_REGION = 2  # its cell does not permit bubbles: c_g >= theta2 (popped)
DEL_OUTFLOW = 3  # it left the domain through an open face
DEL_SOLID = 4  # its cell is solid
DEL_MERGED = 5  # merged into the medium bubble of its cell (persistent correction)

# BubbleKind as plain ints for the kernels.
SMALL = int(BubbleKind.SMALL)
MEDIUM = int(BubbleKind.MEDIUM)
LARGE = int(BubbleKind.LARGE)

#: Cell centres sit half a cell above the cell's lower corner (in cell units).
CENTRE = 0.5

#: A bubble held at an upper wall stands this fraction of a cell inside it, so that its cell is
#: the last one (the upper face itself belongs to no cell).
WALL_INSET = 1e-9

#: Columns of a cell's velocity row as the advection reads it: three components and one of
#: padding, so that a cell's velocity is one aligned group of four float64.
U_COLUMNS = 4
