"""The per-frame statistics' kernels against NumPy."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vfbubbles.models.base import median_age


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 60), st.integers(1, 6))
def test_median_age_equals_numpys(seed, n, distinct):
    """Ties (births of one step), odd and even counts, no small bubble: as np.median."""
    rng = np.random.default_rng(seed)
    birth = rng.integers(0, distinct, n) * 0.04
    kind = rng.integers(0, 2, n).astype(np.int8)
    small = kind == 0
    want = float(np.median(2.0 - birth[small])) if small.any() else math.nan
    got = median_age(2.0, birth, kind)
    assert (math.isnan(got) and math.isnan(want)) or got == want
