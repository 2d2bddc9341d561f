"""Phase fractions as solvers write them: round-off repaired within a tolerance, refused beyond.

Solvers do not keep fractions exactly in [0, 1] nor their sum exactly 1: MULES (interFoam)
undershoots by 1e-6 to 1e-4, the Euler-Euler solvers bound each phase separately. The rules,
per cell, with ``tolerance`` (default ``FRACTION_TOLERANCE``):

1. A fraction below ``-tolerance`` or above ``1 + tolerance`` is an error naming the file, the
   time, how many values and their range.
2. Others outside [0, 1] are clipped into it.
3. Fractions whose sum is off 1 by more than ``tolerance`` (after clipping) are an error naming
   the files, the time, how many cells and the worst one.
4. Sums off 1 by more than the rounding of the written digits (``write_slack``) but within the
   tolerance are renormalised to 1.

Every cell changed by 2 or 4 is counted (``GridFrame.clipped_cells``), except where the change is
the rounding of a float64 (``FLOAT_NOISE``: a binary field's 1 + 2e-16 is clipped, not counted).
A sum off 1 by no more than the rounding of the digits the values were written with
(``write_slack``) is left as it is: that is the file's precision, not the solver's error, and
leaving it keeps the values as written.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfbubbles.core.frames import FrameError

#: Default tolerance on fractions outside [0, 1] and on their sum: well above solver round-off
#: (MULES: 1e-6 .. 1e-4), well below any fraction that matters to a bubble (1e-3 of a cell).
FRACTION_TOLERANCE = 1e-3
#: Changes up to this are float64 rounding (of values near 1: 1.1e-16 a value, times a few
#: phases), not solver round-off: made, not counted.
FLOAT_NOISE = 1e-12
#: OpenFOAM's default ``writePrecision`` (significant digits of ASCII fields).
WRITE_PRECISION = 6
#: The largest tolerance taken: beyond it a "fraction" could be anything.
MAX_TOLERANCE = 0.5


def check_tolerance(tolerance: float) -> float:
    """``tolerance`` as a float in [0, ``MAX_TOLERANCE``]; ValueError otherwise."""
    t = float(tolerance)
    if not 0.0 <= t <= MAX_TOLERANCE:  # NaN too
        raise ValueError(f"fraction_tolerance {tolerance!r}: expected a number in [0, "
                         f"{MAX_TOLERANCE}] (default {FRACTION_TOLERANCE})")  # fmt: skip
    return t


def write_slack(n_phases: int, precision: int | None = WRITE_PRECISION) -> float:
    """How far off 1 the sum of ``n_phases`` fractions written with ``precision`` significant
    digits can be from rounding alone: ``n_phases * 10**-precision`` (each value in [0, 1] is
    off by at most half a unit of its last digit, ``0.5 * 10**-precision`` from 0.1 up; twice
    that is taken, for the values rounded up to 1).

    Args:
        n_phases: How many fractions are summed.
        precision: ``writePrecision`` of ``system/controlDict``; None for binary fields (full
            float64 values: ``n_phases * FLOAT_NOISE``).
    """
    if precision is None:
        return n_phases * FLOAT_NOISE
    return n_phases * 10.0 ** (-precision)


@dataclass(frozen=True)
class Repaired:
    """Fractions after the round-off rules.

    Attributes:
        alpha: (n_cells, K) float64, each in [0, 1], rows summing to 1 within ``write_slack``.
        changed: Cells whose fractions were clipped or renormalised.
    """

    alpha: np.ndarray
    changed: int


def repair_fractions(
    alpha: np.ndarray,
    files: list[str],
    time: str,
    tolerance: float = FRACTION_TOLERANCE,
    slack: float = 0.0,
) -> Repaired:
    """Apply the round-off rules (module doc) to one time's fractions.

    Args:
        alpha: (n_cells, K) volume fractions as read (a derived one included).
        files: The K files they came from, for messages (``CASE/0.1/alpha.water``;
            ``... (1 - the others)`` for a derived one).
        time: The time folder's name, for messages.
        tolerance: How far outside [0, 1], and off a sum of 1, round-off may be.
        slack: How far off 1 a sum is left as written (``write_slack``).

    Raises:
        FrameError: a fraction or a sum beyond the tolerance (rules 1 and 3).
    """
    a = np.asarray(alpha, dtype=np.float64)
    for k, name in enumerate(files):
        col = a[:, k]
        beyond = (col < -tolerance) | (col > 1.0 + tolerance)
        if beyond.any():
            raise FrameError(f"{name}: {int(beyond.sum())} values outside [0, 1] by more than the "
                             f"tolerance {tolerance:g} at time {time} (range {col.min():.6g} .. "
                             f"{col.max():.6g}, first at cell {int(np.argmax(beyond))}); a "
                             "larger --fraction-tolerance takes them as round-off")  # fmt: skip
    clipped = ((a < -FLOAT_NOISE) | (a > 1.0 + FLOAT_NOISE)).any(axis=1)
    a = np.clip(a, 0.0, 1.0)
    total = a.sum(axis=1)
    off = np.abs(total - 1.0)
    beyond = off > max(tolerance, slack)
    if beyond.any():
        worst = int(np.argmax(off))
        raise FrameError(f"{', '.join(files)}: the phase fractions sum to other than 1 by more "
                         f"than the tolerance {tolerance:g} in {int(beyond.sum())} cells at time "
                         f"{time} (worst: cell {worst}, sum {total[worst]:.6g}; range "
                         f"{total.min():.6g} .. {total.max():.6g})")  # fmt: skip
    scaled = off > slack
    if scaled.any():
        a[scaled] /= total[scaled, None]
    return Repaired(a, int((clipped | scaled).sum()))
