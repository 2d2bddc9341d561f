"""Our grid solver against OpenFOAM on the same bubble column, timed in the same run.

Runs OpenFOAM's ``twoPhaseEulerFoam`` laminar ``bubbleColumn`` tutorial (Debian's ``openfoam``
package, v1912: 25 x 75 cells, 0.15 x 1.0 m, air through the bottom) and the ``column`` scene
(``src/vfbubbles/workflow/scenes/column.toml``: the tutorial's geometry, mesh, inlet and fluids;
see its header for the gas) with ``vfbubbles.solvers.grid.simulate_grid`` for the same simulated
seconds, both writing every 0.5 s, one after the other in this process's minutes, and times the
solver of each (wall clock and CPU time of the process: OpenFOAM's ``twoPhaseEulerFoam`` runs on
one core, ours on numba's thread pool, ``NUMBA_NUM_THREADS``). Mesh generation and
``setFields`` are not timed; our numba kernels are compiled on a throw-away run first.

The holdup is measured as ``benchmarks/validate_column.py`` does (gas volume fraction averaged
over the liquid cells, ``alpha_g < 0.5``, over the frames from 5 s on), on both outputs read by
the same code.

OpenFOAM: installed with ``apt-get install openfoam`` where missing and this runs as root (as
the Makefile installs system packages); otherwise the benchmark says how and exits with status
0 having measured nothing (``skipped=...`` last).

Prints ``wall_s_openfoam``, ``wall_s_ours``, ``cpu_s_openfoam``, ``cpu_s_ours``,
``holdup_openfoam``, ``holdup_ours``, ``holdup_ratio`` and, last, ``speed_ratio=<OpenFOAM wall
/ our wall>``. Issue target: speed_ratio at least 2 with the holdup within 15%.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import tempfile
import time
import tomllib
from importlib import resources
from pathlib import Path

from validate_column import T_START, openfoam_up_axis, time_average
from vfbubbles.io.cache import FrameCache
from vfbubbles.io.readers import open_source
from vfbubbles.solvers.grid import params_from_dict, simulate_grid

TUTORIAL = Path(
    "/usr/share/doc/openfoam-examples/examples/multiphase/twoPhaseEulerFoam/laminar/bubbleColumn"
)
BASHRC = Path("/usr/share/openfoam/etc/bashrc")
SOLVER = "twoPhaseEulerFoam"
WRITE_EVERY = 0.5  # s, the tutorial's written times as shared/data/openfoam/bubbleColumn2D has them
WARMUP_SECONDS = 0.2  # simulated seconds of the throw-away run that compiles our kernels
DEBIAN_PACKAGES = ("openfoam", "openfoam-examples")


def have_openfoam() -> bool:
    return shutil.which(SOLVER) is not None and TUTORIAL.is_dir()


def install_openfoam() -> str | None:
    """Install Debian's OpenFOAM where it is missing; returns why not, or None when it is there."""
    if have_openfoam():
        return None
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        return f"OpenFOAM missing: apt-get install {' '.join(DEBIAN_PACKAGES)} (as root)"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    for cmd in (
        ["apt-get", "update", "-qq"],
        ["apt-get", "install", "-y", "-qq", *DEBIAN_PACKAGES],
    ):
        if subprocess.run(cmd, env=env, capture_output=True).returncode != 0:
            return f"OpenFOAM missing and '{' '.join(cmd)}' failed"
    return None if have_openfoam() else "OpenFOAM still missing after apt-get install"


def _foam(case: Path, *command: str) -> None:
    """Run an OpenFOAM utility in ``case`` with the package's environment; its log beside it."""
    log = case / f"log.{command[0]}"
    script = f"source {BASHRC} >/dev/null 2>&1 || true; exec {' '.join(command)}"
    with open(log, "w") as out:
        done = subprocess.run(
            ["bash", "-c", script], cwd=case, stdout=out, stderr=subprocess.STDOUT
        )
    if done.returncode != 0:
        raise SystemExit(f"{case}: {command[0]} failed (exit {done.returncode}); see {log}")


def openfoam_case(case: Path, seconds: float) -> None:
    """The tutorial copied to ``case``, its end time ``seconds``, mesh and initial fields made."""
    for part in ("0", "constant", "system"):
        shutil.copytree(TUTORIAL / part, case / part)
    for gz in case.rglob("*.gz"):  # Debian gzips some tutorial files
        subprocess.run(["gunzip", "-f", str(gz)], check=True)
    shutil.copy(case / "0" / "alpha.air.orig", case / "0" / "alpha.air")
    control = case / "system" / "controlDict"
    lines = []
    for line in control.read_text().splitlines():
        if line.startswith("endTime "):
            line = f"endTime         {seconds:g};"
        elif line.startswith("writeInterval "):
            line = f"writeInterval   {WRITE_EVERY:g};"
        lines.append(line)
    control.write_text("\n".join(lines) + "\n")
    _foam(case, "blockMesh")
    _foam(case, "setFields")


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cpu_self() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_openfoam(case: Path) -> tuple[float, float]:
    """(wall s, CPU s) of the solver on the prepared case."""
    cpu0 = _cpu_children()
    t0 = time.perf_counter()
    _foam(case, SOLVER)
    return time.perf_counter() - t0, _cpu_children() - cpu0


def run_ours(out: Path, seconds: float) -> tuple[float, float, int]:
    """(wall s, CPU s, vertical axis) of the ``column`` scene for ``seconds`` into the cache
    ``out``."""
    scene = tomllib.loads(
        resources.files("vfbubbles.workflow.scenes").joinpath("column.toml").read_text()
    )
    params = params_from_dict(scene["solver"], "column.toml [solver]")
    fps = 1.0 / WRITE_EVERY
    warm = out.with_name("warmup.zarr")
    simulate_grid(params, warm, 2, 1.0 / WARMUP_SECONDS, steps_per_frame=1)
    cpu0 = _cpu_self()
    t0 = time.perf_counter()
    simulate_grid(params, out, round(seconds * fps) + 1, fps, steps_per_frame=1)
    return time.perf_counter() - t0, _cpu_self() - cpu0, params.up_axis


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds (default 20)")
    args = ap.parse_args()
    if not args.seconds > T_START:
        raise SystemExit(f"--seconds {args.seconds}: expected more than {T_START:g} (the holdup "
                         f"is averaged from {T_START:g} s on)")  # fmt: skip
    why = install_openfoam()
    if why is not None:
        print(f"skipped={why}")
        return
    with tempfile.TemporaryDirectory() as tmp:
        case = Path(tmp) / "bubbleColumn"
        case.mkdir()
        openfoam_case(case, args.seconds)
        wall_f, cpu_f = run_openfoam(case)
        wall_o, cpu_o, up = run_ours(Path(tmp) / "column.zarr", args.seconds)
        ours = FrameCache.open(Path(tmp) / "column.zarr")
        h_o, _, n_o = time_average(
            ((f.time, f.cell_alpha_g) for f in ours), ours.grid.cell_size, up
        )
        src = open_source(case)
        h_f, _, n_f = time_average(
            ((float(src.times[i]), src.frame(i).cell_alpha_g) for i in range(len(src))),
            src.grid.cell_size, openfoam_up_axis(case),
        )  # fmt: skip
    print(f"simulated_s={args.seconds:g} cells=25x75 frames_averaged={n_o},{n_f}")
    print(f"wall_s_openfoam={wall_f:.1f}")
    print(f"wall_s_ours={wall_o:.1f}")
    print(f"cpu_s_openfoam={cpu_f:.1f}")
    print(f"cpu_s_ours={cpu_o:.1f}")
    print(f"holdup_openfoam={h_f:.4f}")
    print(f"holdup_ours={h_o:.4f}")
    print(f"holdup_ratio={h_o / h_f:.4f}")
    print(f"speed_ratio={wall_f / wall_o:.3f}")


if __name__ == "__main__":
    main()
