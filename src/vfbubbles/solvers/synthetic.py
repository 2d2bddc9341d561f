"""A synthetic grid sequence: a swirling, rising bubbly flow in a 20 x 20 x 100 column.

It stands in for a primary simulation in the benchmark and the demo: the gas fraction is near 0.3
in the liquid (the paper's Fig. 6 regime) with waves that travel up the column, a box obstacle sits
in the lower part, and a gas layer (``c_g`` near 1) fills the top tenth, where bubbles pop. The
liquid velocity is a divergence-free swirl plus an axial flow; the gas velocity adds a rise
(slip) velocity. Nothing here is physics the bubble model is tested against; it is a flow with
the features the model must handle.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from vfbubbles.core.frames import GridFrame, UniformGrid
from vfbubbles.core.phases import Phases, gas_mass_fraction_two_phase

PHASES = Phases.two_phase("water", "air", 1000.0, 1.2)


def swirl_grid(shape: tuple[int, int, int] = (20, 20, 100), cell_size: float = 0.01) -> UniformGrid:
    """The column: walls on the sides and bottom, open at the top."""
    bnd = {"z+": "open"}
    return UniformGrid(np.zeros(3), np.full(3, cell_size), shape, bnd)


def swirl_frame(grid: UniformGrid, time: float, obstacle: bool = True) -> GridFrame:
    """The synthetic flow at ``time`` seconds."""
    c = grid.cell_centres()
    x, y, z = c[..., 0], c[..., 1], c[..., 2]
    lo, hi = grid.origin, grid.upper
    xc, yc = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])
    height = hi[2] - lo[2]
    rx, ry = x - xc, y - yc
    r = np.hypot(rx, ry) / (0.5 * (hi[0] - lo[0]))
    omega = 2.0 * np.pi * 0.5 * (1.0 - 0.5 * np.cos(2.0 * np.pi * 0.25 * time))
    u = np.stack([-omega * ry, omega * rx, 0.15 * np.clip(1.0 - r**2, 0.0, None)], axis=-1)
    surface = lo[2] + 0.9 * height
    wave = 0.08 * np.sin(2.0 * np.pi * (z / (0.3 * height) - 0.8 * time)) * np.cos(np.pi * r)
    alpha = np.clip(0.3 + wave, 0.0, 1.0)
    blend = np.clip((z - surface) / (2.0 * grid.cell_size[2]), 0.0, 1.0)
    alpha = (1.0 - blend) * alpha + blend * 1.0
    u_gas = u.copy()
    u_gas[..., 2] += 0.1 * (1.0 - blend)  # slip: gas rises through the liquid
    solid = None
    if obstacle:
        solid = (np.abs(rx) < 0.2 * (hi[0] - lo[0])) & (np.abs(ry) < 0.2 * (hi[1] - lo[1]))
        solid &= np.abs(z - (lo[2] + 0.3 * height)) < 0.05 * height
        alpha = np.where(solid, 0.0, alpha)
        u = np.where(solid[..., None], 0.0, u)
        u_gas = np.where(solid[..., None], 0.0, u_gas)
    c_g = gas_mass_fraction_two_phase(alpha, PHASES.rest_density[0], PHASES.rest_density[1])
    return GridFrame(float(time), alpha, c_g, u, u_gas, solid)


def swirl_frames(
    grid: UniformGrid, n_frames: int, fps: float = 25.0, obstacle: bool = True
) -> Iterator[tuple[int, GridFrame]]:
    """``n_frames`` frames at ``fps``, as ``(index, frame)`` pairs."""
    for i in range(n_frames):
        yield i, swirl_frame(grid, i / fps, obstacle)


def write_swirl_cache(
    path, n_frames: int = 50, fps: float = 25.0, obstacle: bool = True, progress=None
) -> None:
    """Write the synthetic flow as a frame cache (``vfbubbles synthetic``).

    Args:
        path: Cache folder to create (an existing cache of the same grid is appended to).
        n_frames: Number of frames.
        fps: Frames per second of simulated time.
        obstacle: Whether the box obstacle is present.
        progress: Called with ``(done, total)`` after each frame.
    """
    from vfbubbles.io.cache import CacheWriter

    grid = swirl_grid()
    attrs = {"scene": "synthetic-swirl", "fps": fps}
    with CacheWriter(path, kind="grid", phases=PHASES, grid=grid, attrs=attrs, overwrite=True) as w:
        for i, frame in swirl_frames(grid, n_frames, fps, obstacle):
            w.write(i, frame)
            if progress:
                progress(i + 1, n_frames)
