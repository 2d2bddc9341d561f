"""Time steps from the flow: how many secondary steps a frame interval takes.

The paper takes a fixed number of secondary steps between two stored frames (5 for its grid
figure, 8 for its particle figures). With ``substeps = "auto"`` the count is chosen for each
frame interval from the flow, so that no bubble moves more than :data:`MAX_MOVE_PER_STEP` cells
(grid data, along any axis) or particle spacings (particle data) in one step: the fastest
advecting velocity where bubbles may be (local volumes with gas, in either frame; the blend of
the two frames is never faster than the faster of them) times the interval, over the spacing.
The count chosen for each frame is in ``stats.csv`` (``substeps``) and on the progress bar.
"""

from __future__ import annotations

import math

import numpy as np

from vfbubbles.core.failures import MAX_SUBSTEPS, check_count

#: ``substeps`` value that picks the count from the flow.
AUTO = "auto"
#: With ``substeps = "auto"``, the most a bubble moves in one step: cells (grid, per axis) or
#: particle spacings (particles). One: a bubble then meets every cell or particle on its way,
#: so no correction is skipped where it passes.
MAX_MOVE_PER_STEP = 1.0


def check_substeps(value: int | str) -> None:
    """``"auto"`` or a count in ``[1, MAX_SUBSTEPS]``; else a ``ValueError`` naming the field."""
    if isinstance(value, str):
        if value != AUTO:
            raise ValueError(
                f"substeps = {value!r}: expected {AUTO!r} or an integer in [1, {MAX_SUBSTEPS}]"
            )
        return
    # bounded above: a typo such as 1e21 would otherwise run for ever
    check_count(value, "substeps", 1, MAX_SUBSTEPS)


def steps_for(moves: float) -> int:
    """The steps that keep each one within :data:`MAX_MOVE_PER_STEP`, for the largest move
    over the interval ``moves`` (in cells or spacings): at least 1, at most ``MAX_SUBSTEPS``."""
    if not math.isfinite(moves):
        return MAX_SUBSTEPS
    return int(min(MAX_SUBSTEPS, max(1, math.ceil(moves / MAX_MOVE_PER_STEP))))


def grid_moves(
    u_a: np.ndarray, u_b: np.ndarray, where: np.ndarray, cell_size: np.ndarray, interval: float
) -> float:
    """The largest move over a frame interval, in cells along any axis.

    Args:
        u_a, u_b: The advecting velocity at the two frames, (n_cells, 3) m/s.
        where: The cells bubbles may be in (gas in either frame, not solid), (n_cells,) bool.
        cell_size: The grid's cell size per axis, (3,) m.
        interval: The frames' time apart, s.
    """
    if not where.any():
        return 0.0
    fast = np.maximum(np.abs(u_a[where]).max(axis=0), np.abs(u_b[where]).max(axis=0))
    return float((fast * interval / np.asarray(cell_size, dtype=np.float64)).max())


def particle_moves(
    u_a: np.ndarray, u_b: np.ndarray, where_a: np.ndarray, where_b: np.ndarray, spacing: float,
    interval: float,
) -> float:  # fmt: skip
    """The largest move over a frame interval, in particle spacings.

    Args:
        u_a, u_b: The advecting velocity of the particles of each frame, (n_a, 3), (n_b, 3) m/s.
        where_a, where_b: The particles near which bubbles may be (with gas), (n_a,), (n_b,) bool.
        spacing: The particle spacing, m (the cube root of the median particle volume).
        interval: The frames' time apart, s.
    """
    fast = 0.0
    for u, w in ((u_a, where_a), (u_b, where_b)):
        if w.any():
            fast = max(fast, float(np.sqrt((u[w] ** 2).sum(axis=1)).max()))
    return fast * interval / spacing
