"""Foam meshing cost: random bubbles in a box, ``foam.foam_mesh`` with 2 icosphere subdivisions.

``n`` bubbles with centres uniform in a cube (side 0.1 m for 2,000 bubbles, scaled with
``(n / 2000) ** (1/3)`` so the density stays the same) and radii uniform in [2, 4] mm. The kernels
are compiled (and warmed up on a small set) before the timing. Each case prints
``bubbles=<n> faces=<k> seconds=<s>`` (best of ``--repeat``); the last line is
``ms_per_1000_bubbles=<value>`` of the largest case.

Target: 2,000 bubbles in at most 0.1 s and 20,000 in about 1 s on two CPU cores.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vfbubbles.geometry.foam import foam_mesh


def make_bubbles(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``(n, 3)`` m and radii ``(n,)`` m at the density of 2,000 bubbles in 0.1^3 m^3."""
    rng = np.random.default_rng(seed)
    side = 0.1 * (n / 2000) ** (1.0 / 3.0)
    return rng.uniform(0, side, (n, 3)), rng.uniform(0.002, 0.004, n)


def main() -> None:
    """Run the cases and print one line per case and the cost per 1,000 bubbles."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 20000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--subdivisions", type=int, default=2)
    args = ap.parse_args()
    c, r = make_bubbles(200, seed=1)
    foam_mesh(c, r, np.arange(200), args.subdivisions)  # compile / warm up
    per_1000 = float("nan")
    for n in args.sizes:
        c, r = make_bubbles(n)
        best, faces = float("inf"), 0
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            _v, f, _ids = foam_mesh(c, r, np.arange(n), args.subdivisions)
            best = min(best, time.perf_counter() - t0)
            faces = len(f)
        print(f"bubbles={n} faces={faces} seconds={best:.4f}", flush=True)
        per_1000 = 1000.0 * best / n * 1000.0
    print(f"ms_per_1000_bubbles={per_1000:.2f}")


if __name__ == "__main__":
    main()
