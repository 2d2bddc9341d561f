"""Our bubble column against OpenFOAM's (twoPhaseEulerFoam bubbleColumn tutorial), 5-20 s.

Runs the ``column`` scene (``src/vfbubbles/workflow/scenes/column.toml``: the tutorial's geometry, inlet,
water density, viscosities and bubble diameter; its air is the tutorial's at the column's 350 K
and mean pressure, entering with the tutorial's mass flux, because our gas is incompressible and
isothermal while OpenFOAM's heats from 300 K to the water's 350 K in the first cells) with
``vfbubbles.solvers.grid.simulate_grid`` into a temporary cache, frames every 0.5 s as OpenFOAM
wrote them, and reads both with the same code:
ours with ``FrameCache``, OpenFOAM's ``shared/data/openfoam/bubbleColumn2D`` with
``vfbubbles.io.readers.open_source``.

Definitions, identical for both, per frame, then averaged over the frames at 5 s <= t <= 20 s
(the tutorial's transient start is over by 5 s):

- liquid cells: cells with gas volume fraction ``alpha_g < 0.5`` (the liquid is continuous);
- free-surface height: per vertical column of cells (one per horizontal cell position), the
  summed height of its liquid cells, averaged over the columns (m above the bottom);
- gas holdup in the liquid: ``sum(alpha_g V) / sum(V)`` over the liquid cells.

Grid: the scene uses OpenFOAM's own mesh, 25 x 75 cells (one cell deep: 2D); our solver takes
under a minute for the 20 s on two cores at that size, so nothing coarser is needed. The vertical
axis is z in ours and y in OpenFOAM's case (from its ``constant/g``).

Prints ``holdup_ours``, ``holdup_openfoam``, ``surface_ours``, ``surface_openfoam`` (m),
``surface_ratio=<ours/openfoam>`` and, last, ``holdup_ratio=<ours/openfoam>``. Target: both
ratios in 0.85-1.15.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from vfbubbles.io.cache import FrameCache
from vfbubbles.io.readers import open_source
from vfbubbles.solvers.grid import params_from_dict, simulate_grid

SHARED = Path(__file__).resolve().parents[2] / "shared"
CASE = SHARED / "data" / "openfoam" / "bubbleColumn2D"
T_START, T_END = 5.0, 20.0
LIQUID_BELOW = 0.5  # alpha_g below which a cell counts as liquid


def column_measures(alpha_g: np.ndarray, cell_size: np.ndarray, up: int) -> tuple[float, float]:
    """(gas holdup in the liquid, free-surface height in m) of one frame, as defined above.

    Args:
        alpha_g: Gas volume fraction, (nx, ny, nz) float64.
        cell_size: Cell edge lengths, (3,) m (uniform grid).
        up: The vertical axis.
    """
    liquid = alpha_g < LIQUID_BELOW
    holdup = float(alpha_g[liquid].sum() / max(int(liquid.sum()), 1))
    height = liquid.sum(axis=up) * float(cell_size[up])
    return holdup, float(height.mean())


def time_average(frames, cell_size: np.ndarray, up: int) -> tuple[float, float, int]:
    """Mean (holdup, surface height) over ``(time, alpha_g)`` pairs in [T_START, T_END]."""
    hs, ss = [], []
    for t, alpha in frames:
        if T_START - 1e-9 <= t <= T_END + 1e-9:
            h, s = column_measures(alpha, cell_size, up)
            hs.append(h)
            ss.append(s)
    return float(np.mean(hs)), float(np.mean(ss)), len(hs)


def openfoam_up_axis(case: Path) -> int:
    """The axis of gravity in the case's ``constant/g``."""
    import foamlib

    g = np.asarray(foamlib.FoamFile(case / "constant" / "g")["value"], dtype=float)
    return int(np.argmax(np.abs(g)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, default=None, help="write our cache here and keep it")
    args = ap.parse_args()
    if not CASE.is_dir():
        raise SystemExit(f"OpenFOAM case not found: {CASE}")
    scene = tomllib.loads(
        resources.files("vfbubbles.workflow.scenes").joinpath("column.toml").read_text()
    )
    params = params_from_dict(scene["solver"], "column.toml [solver]")
    fps = 2.0  # OpenFOAM's writeInterval 0.5 s
    n_frames = round(T_END * fps) + 1
    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or Path(tmp) / "column.zarr"
        t0 = time.perf_counter()
        simulate_grid(params, out, n_frames, fps, steps_per_frame=1)
        wall = time.perf_counter() - t0
        ours = FrameCache.open(out)
        up = params.up_axis
        h_o, s_o, n_o = time_average(
            ((f.time, f.cell_alpha_g) for f in ours), ours.grid.cell_size, up
        )
    src = open_source(CASE)
    of_up = openfoam_up_axis(CASE)
    h_f, s_f, n_f = time_average(
        ((float(src.times[i]), src.frame(i).cell_alpha_g) for i in range(len(src))),
        src.grid.cell_size,
        of_up,
    )
    print(f"grid_ours={list(params.domain.cells)} grid_openfoam={list(src.grid.shape)}")
    print(f"simulated={T_END:g}s wall_s={wall:.1f} frames_averaged_ours={n_o} openfoam={n_f}")
    print(f"holdup_ours={h_o:.4f} holdup_openfoam={h_f:.4f}")
    print(f"surface_ours={s_o:.4f} surface_openfoam={s_f:.4f}")
    print(f"surface_ratio={s_o / s_f:.4f}")
    print(f"holdup_ratio={h_o / h_f:.4f}")


if __name__ == "__main__":
    main()
