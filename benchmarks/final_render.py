"""Time of one final (Mitsuba 3) frame of the soap demo: frame 49 at 640 x 360, 64 samples per
pixel, the scene's camera (``OUT/render.json``), as ``vfbubbles render OUT --final`` renders it.

The run: ``--run OUT``; else ``out/soap`` (what ``make demo`` writes) where it holds frame 49;
else one made here, ``vfbubbles simulate soap --out <temporary folder> --frames 50`` (5 to 6
minutes on two cores), deleted afterwards.

Timed: :func:`vfbubbles.viz.final_render.final_frame` (read the frame's files, find the bubbles
inside the liquid, build the Mitsuba scene, render, tone-map) ``--repeat`` times in one process
after one untimed warm-up frame at 16 x 16 pixels (Mitsuba's import, the variant's start and the
kernel compilation, which Dr.Jit caches on disk across runs anyway). No file is written to the
run folder. The denoiser is ``none`` unless ``--denoise`` says otherwise, so that the figure is
the renderer's alone. The last line is ``s_per_frame=<median seconds>``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vfbubbles.io.runfolder import BUBBLES, frame_name

#: The frame, picture size and samples of the benchmark.
FRAME = 49
SIZE = (640, 360)
SAMPLES = 64
#: The demo's run folder, relative to the repository.
DEMO_RUN = Path(__file__).resolve().parents[1] / "out" / "soap"


def has_frame(out: Path, index: int) -> bool:
    """Whether the run folder ``out`` holds the bubble file of frame ``index``."""
    return (out / BUBBLES / frame_name(index, "ply")).is_file()


def simulate_soap(out: Path, frames: int) -> None:
    """``vfbubbles simulate soap --out OUT --frames N`` (the same command line as a user's)."""
    cmd = [sys.executable, "-m", "vfbubbles", "simulate", "soap", "--out", str(out),
           "--frames", str(frames), "-q"]  # fmt: skip
    print("making the run:", " ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, check=True)


def time_frame(out: Path, args: argparse.Namespace) -> list[float]:
    """Seconds of each of ``args.repeat`` renders of frame ``args.frame`` of ``out``."""
    from vfbubbles.viz.final_render import Settings, final_frame, load_mitsuba

    mi, variant = load_mitsuba(args.variant)
    print(f"mitsuba {mi.__version__}, variant {variant}, {os.cpu_count()} cpus, "
          f"load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    final_frame(out, args.frame, settings=Settings(size=(16, 16), samples=1),
                denoise=args.denoise, variant=args.variant)  # fmt: skip
    times = []
    for k in range(args.repeat):
        t0 = time.perf_counter()
        img = final_frame(out, args.frame, settings=Settings(size=SIZE, samples=args.samples),
                          denoise=args.denoise, variant=args.variant)  # fmt: skip
        times.append(time.perf_counter() - t0)
        print(f"render {k + 1}: {times[-1]:.2f} s, {img.shape[1]} x {img.shape[0]}, mean "
              f"{img.mean():.1f}", flush=True)  # fmt: skip
    return times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, help="a soap run folder holding the frame")
    p.add_argument("--frame", type=int, default=FRAME, help=f"frame index (default {FRAME})")
    p.add_argument("--samples", type=int, default=SAMPLES, help=f"samples per pixel ({SAMPLES})")
    p.add_argument("--repeat", type=int, default=1, help="timed renders (default 1)")
    p.add_argument("--variant", default="auto", help="Mitsuba variant (default auto)")
    p.add_argument("--denoise", default="none", help="denoiser (default none)")
    args = p.parse_args()
    if args.run is not None:
        times = time_frame(args.run, args)
    elif has_frame(DEMO_RUN, args.frame):
        times = time_frame(DEMO_RUN, args)
    else:
        with tempfile.TemporaryDirectory(prefix="vfb-final-bench-") as tmp:
            out = Path(tmp) / "soap"
            simulate_soap(out, args.frame + 1)
            times = time_frame(out, args)
    print(f"s_per_frame={statistics.median(times):.2f}")


if __name__ == "__main__":
    main()
