"""Kernels of the per-frame statistics both bubble models write (``models.base.stats_row``).

The median age of the small bubbles is taken every stored frame over every live bubble (150,000
in the Eulerian benchmark), where ``np.median`` cost about a tenth of the frame: births take
few distinct values (one per secondary step), which quickselect with three-way partitions
handles in one pass.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _select(a, k):
    """The ``k``-th smallest value of ``a`` (0-based); ``a`` is reordered. Quickselect with
    three-way partitions, so runs of equal values cost nothing."""
    lo, hi = 0, a.shape[0] - 1
    while lo < hi:
        p = a[(lo + hi) // 2]
        lt, i, gt = lo, lo, hi
        while i <= gt:
            if a[i] < p:
                a[lt], a[i] = a[i], a[lt]
                lt += 1
                i += 1
            elif a[i] > p:
                a[gt], a[i] = a[i], a[gt]
                gt -= 1
            else:
                i += 1
        if k < lt:
            hi = lt - 1
        elif k > gt:
            lo = gt + 1
        else:
            return p
    return a[lo]


@njit(cache=True)
def median_age(time, birth, kind):
    """Median of ``time - birth`` over the bubbles of kind 0 (small), as ``np.median`` gives it
    (the mean of the two middle values for an even count); NaN when there are none.

    Args:
        time: The frame's time, s.
        birth: Birth time per bubble, (n,) s.
        kind: Kind per bubble, (n,) integer.
    """
    n = birth.shape[0]
    age = np.empty(n)
    m = 0
    for i in range(n):
        if kind[i] == 0:
            age[m] = time - birth[i]
            m += 1
    if m == 0:
        return np.nan
    a = age[:m]
    upper = _select(a, m // 2)
    if m % 2:
        return upper
    return 0.5 * (_select(a, m // 2 - 1) + upper)
