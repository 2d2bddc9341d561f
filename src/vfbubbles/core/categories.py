"""Bubble categories from the gas volume and mass fractions (paper Sec. 3.1).

- small: ``alpha_g < theta1`` (dispersed, sub-cell bubbles);
- medium: ``alpha_g >= theta1`` and ``c_g < theta2`` (dense bubbles, foam stacked on the surface);
- large: ``c_g >= theta2`` (large bubbles and the gas region above the liquid, reconstructed as an
  isosurface rather than simulated).

The large test comes first, so a sample with ``c_g >= theta2`` is large whatever its ``alpha_g``.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class BubbleKind(IntEnum):
    """Category of a sample or of a bubble. The integer is what files store (PLY ``kind``)."""

    SMALL = 0
    MEDIUM = 1
    LARGE = 2

    @property
    def label(self) -> str:
        """Lower-case name, as used in files and on the command line."""
        return self.name.lower()


def categorize(alpha_g: np.ndarray, c_g: np.ndarray, theta1: float, theta2: float) -> np.ndarray:
    """Category of each sample (paper Sec. 3.1).

    Args:
        alpha_g: Gas volume fraction per sample, any shape, in [0, 1].
        c_g: Gas mass fraction per sample, the shape of ``alpha_g``, in [0, 1].
        theta1: Threshold on ``alpha_g`` between small and medium bubbles.
        theta2: Threshold on ``c_g`` above which a sample belongs to a large bubble / the gas region.

    Returns:
        ``BubbleKind`` values as int8, the shape of ``alpha_g``.
    """
    alpha_g = np.asarray(alpha_g)
    c_g = np.asarray(c_g)
    if alpha_g.shape != c_g.shape:
        raise ValueError(f"categorize: alpha_g {alpha_g.shape} and c_g {c_g.shape} differ in shape")
    kind = np.where(alpha_g < theta1, BubbleKind.SMALL, BubbleKind.MEDIUM).astype(np.int8)
    kind[c_g >= theta2] = BubbleKind.LARGE
    return kind
