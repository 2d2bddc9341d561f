"""Sizes from a distribution: how a local volume's deficit of gas becomes new bubbles.

The paper spawns one bubble per deficit (Eq. 10), so a bubble's size is whatever the deficit
was; its future work names several bubbles per local volume. With a size law the deficit ``dV``
of a local volume is split into bubbles whose diameters are drawn, one after another, from a
log-normal law, ``ln d ~ N(ln d_50, sigma^2)``, until the next one would not fit: the last
bubble takes what is left (so the new bubbles hold ``dV`` exactly and Eq. 1 still holds). A
leftover below the smallest spawned volume goes to the last drawn bubble instead. The median
``d_50`` is the law's, or the source's own diameter field where it has one (OpenFOAM's
``d.<gas>``, ``GridFrame.cell_diameter``).

Defaults: ``d_50 = 3 mm``, the air bubble diameter of OpenFOAM's ``bubbleColumn`` tutorials
(``d0 3e-3`` in ``constant/phaseProperties``); ``sigma = 0.35``, a choice of ours (log-normal
laws are the usual fit of measured bubble sizes in bubbly flows; we have no measurement of the
spread for these cases). At most :data:`MAX_PER_VOLUME` bubbles are spawned in one local volume
per step; a deficit that would need more leaves a larger last bubble.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numba import njit

#: Most bubbles one local volume's deficit spawns in one step (a coarse grid with small bubbles
#: would otherwise spawn thousands per cell).
MAX_PER_VOLUME = 64
#: The law's default median diameter, m: OpenFOAM's bubbleColumn tutorials (``d0 3e-3``).
DEFAULT_MEDIAN_DIAMETER = 3e-3
#: The law's default spread, the standard deviation of ``ln d``: a choice (module docstring).
DEFAULT_SPREAD = 0.35
#: Existing bubbles grow (persistent correction) at most to the law's quantile at this many
#: standard deviations above the median diameter (3: the 99.9th percentile), so a deficit that
#: the bubbles of a local volume cannot take within the law spawns new ones. Not tighter: at
#: 1.645 (the 95th percentile) bubbles at the cap spawn on every rise of their cell's gas while
#: a fall shrinks them, and bubbleColumn3D's churn went from 0.131 to 0.25 (README).
GROWTH_CAP_SIGMAS = 3.0
#: Particle data: the bubbles of one spawn are spread in a ball of this fraction of ``h`` where
#: ``spawn_jitter`` is 0 (else they would all stand at the particle).
SIZE_LAW_JITTER = 0.5


class SizeLaw(StrEnum):
    """How a deficit becomes bubbles."""

    NONE = "none"  # the paper: one bubble of the whole deficit
    LOGNORMAL = "lognormal"  # bubbles drawn from a log-normal law (module docstring)


@dataclass(frozen=True)
class LogNormalLaw:
    """A log-normal diameter law.

    Attributes:
        median_diameter: ``d_50``, m (used where the source gives no diameter field).
        spread: ``sigma``, the standard deviation of ``ln d`` (dimensionless, >= 0).
    """

    median_diameter: float = DEFAULT_MEDIAN_DIAMETER
    spread: float = DEFAULT_SPREAD

    def cdf(self, d: np.ndarray) -> np.ndarray:
        """Probability that a drawn diameter is at most ``d`` (m)."""
        z = (np.log(np.asarray(d, dtype=np.float64)) - math.log(self.median_diameter)) / (
            self.spread * math.sqrt(2.0)
        )
        from scipy.special import erf

        return 0.5 * (1.0 + erf(z))


def growth_cap(median_diameter: np.ndarray, spread: float) -> np.ndarray:
    """The largest volume an existing bubble grows to, m^3: a sphere of the law's diameter
    ``d_50 exp(GROWTH_CAP_SIGMAS sigma)``.

    Args:
        median_diameter: ``d_50`` per local volume, m.
        spread: ``sigma`` of ``ln d``.
    """
    d = np.asarray(median_diameter, dtype=np.float64) * math.exp(GROWTH_CAP_SIGMAS * spread)
    return (math.pi / 6.0) * d**3


def check_law(median_diameter: float, spread: float) -> None:
    """Refuse a median that is not a positive finite length or a negative / non-finite spread."""
    if not (math.isfinite(median_diameter) and median_diameter > 0):
        raise ValueError(f"bubble_diameter = {median_diameter}: expected a diameter > 0, m")
    if not (math.isfinite(spread) and spread >= 0):
        raise ValueError(f"diameter_spread = {spread}: expected a number >= 0 (sigma of ln d)")


@njit(cache=True)
def split_deficits(volume_spawn, volume_median, spread, normals, min_volume, max_per_volume,
                   item_volume, item_owner):  # fmt: skip
    """Split each local volume's deficit into bubbles drawn from a log-normal law.

    For local volume ``c`` (in order) with ``volume_spawn[c] > 0``: diameters
    ``d = volume_median[c] * exp(spread * z)``, ``z`` the next of ``normals``, are taken while
    their volume fits in what is left; the one that does not fit (or the
    ``max_per_volume``-th) takes what is left; a leftover below ``min_volume`` after a drawn
    bubble goes to that bubble. The bubbles of ``c`` sum to ``volume_spawn[c]``.

    Args:
        volume_spawn: Deficit to spawn per local volume, (n,) m^3 (0: none).
        volume_median: Median diameter per local volume, (n,) m.
        spread: sigma of ln d.
        normals: Standard normal numbers, consumed in order, (m,).
        min_volume: Smallest spawned volume, m^3.
        max_per_volume: Most bubbles per local volume.
        item_volume, item_owner: Output: the bubbles' volumes (m^3) and local volumes, in
            order, (>= number of bubbles,).

    Returns:
        ``(bubbles, normals used)``; ``bubbles = -1`` when ``normals`` or the outputs ran out
        (draw more and call again).
    """
    k = 0
    used = 0
    cap = item_volume.shape[0]
    for c in range(volume_spawn.shape[0]):
        left = volume_spawn[c]
        if not left > 0.0:
            continue
        count = 0
        while left > 0.0:
            if k >= cap:
                return -1, used
            count += 1
            if count == max_per_volume:
                v = left
            else:
                if used >= normals.shape[0]:
                    return -1, used
                d = volume_median[c] * np.exp(spread * normals[used])
                used += 1
                v = np.pi / 6.0 * d * d * d
                if v >= left:
                    v = left
                elif left - v < min_volume:
                    v = left  # the leftover would be too small to spawn: this bubble takes it
            item_volume[k] = v
            item_owner[k] = c
            k += 1
            left -= v
            if left <= 0.0:
                break
    return k, used


def split(
    rng: np.random.Generator,
    volume_spawn: np.ndarray,
    volume_median: np.ndarray,
    spread: float,
    min_volume: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`split_deficits` with the normals drawn from ``rng`` as needed.

    Args:
        rng: The model's generator (one seed drives every random choice).
        volume_spawn, volume_median, spread, min_volume: As :func:`split_deficits`.

    Returns:
        ``(item_volume, item_owner)``: the new bubbles' volumes (m^3) and local volumes.
    """
    spawning = volume_spawn > 0
    guess = int(np.ceil(volume_spawn[spawning] / (np.pi / 6 * volume_median[spawning] ** 3)).sum())
    size = max(16, min(guess + spawning.sum() * 2, spawning.sum() * MAX_PER_VOLUME))
    normals = rng.standard_normal(size)
    while True:
        item_volume = np.empty(size)
        item_owner = np.empty(size, np.int64)
        k, _ = split_deficits(volume_spawn, volume_median, spread, normals, min_volume,
                              MAX_PER_VOLUME, item_volume, item_owner)  # fmt: skip
        if k >= 0:
            return item_volume[:k], item_owner[:k]
        size *= 2
        normals = np.concatenate([normals, rng.standard_normal(size - normals.size)])
