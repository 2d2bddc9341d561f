"""SPlisHSPlasH (``pysplishsplash``, DFSPH) on its bundled dam break, headless, in a subprocess.

The reference half of ``benchmarks/sph_throughput.py``. The scene is the wheel's own
``data/Scenes/DamBreakModel.json`` (a 1 x 1 x 1 m water block at the left wall of a
4 x 3 x 1.5 m box), copied into a temporary folder with absolute paths, the particle radius
(0.0125 m: about 59,000 particles), DFSPH, no GUI, no exports and no cache. Only the wall time
from the first step callback to the end is timed (scene loading, boundary volume maps and
particle sampling are left out).

Known traps of the wheel on this machine, all handled here:

* importing ``pysplishsplash`` segfaults unless ``LD_PRELOAD`` names ``libGLdispatch.so.0``, so
  the solver runs in a child process whose environment the parent sets (a crash there is a
  failed benchmark, not a dead parent);
* scene paths must be absolute (the scene's ``geometryFile`` is rewritten);
* ``timeStepNoGUI()`` crashes when called from Python, so the child calls ``initSimulation()``
  and ``runSimulation()`` (which steps until ``STOP_AT``) and counts steps in the per-step
  callback ``setTimeStepCB``.

Run alone: ``python benchmarks/splishsplash_dambreak.py --seconds 0.2``; from Python:
``run_splishsplash(seconds=0.2)`` returns a dict (see ``_child``).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

GL_DISPATCH = "/lib/x86_64-linux-gnu/libGLdispatch.so.0"
SCENE_NAME = "DamBreakModel.json"
PARTICLE_RADIUS = 0.0125
RESULT_TAG = "SPLISHSPLASH_RESULT "
DFSPH = 4  # SPlisHSPlasH's simulationMethod enum: 0 WCSPH, 1 PCISPH, 2 PBF, 3 IISPH, 4 DFSPH


def bundled_scene() -> Path:
    """The wheel's ``DamBreakModel.json`` (installed as data under the environment's scripts)."""
    try:
        files = importlib.metadata.files("pysplishsplash") or []
    except importlib.metadata.PackageNotFoundError as exc:
        raise SystemExit(
            "pysplishsplash is not installed: pip install -e '.[bench]' (or pip install pysplishsplash)"
        ) from exc
    for f in files:
        if f.name == SCENE_NAME and f.parent.name == "Scenes":
            p = Path(f.locate()).resolve()
            if p.is_file():
                return p
    p = Path(sysconfig.get_path("scripts")) / "data" / "Scenes" / SCENE_NAME
    if p.is_file():
        return p
    raise SystemExit(f"{SCENE_NAME} not found in the pysplishsplash wheel's data")


def scene_geometry(scene: dict, scene_dir: Path | None = None) -> dict:
    """Box and water block of a SPlisHSPlasH dam-break scene, as ``lo``/``hi`` corners (m).

    The box is the wall rigid body (a unit box scaled and translated); the water block is the
    first fluid block (``start``/``end`` scaled, then translated). Gravity is the scene's.
    """
    wall = next(b for b in scene["RigidBodies"] if b.get("isWall"))
    t, s = wall.get("translation", [0, 0, 0]), wall.get("scale", [1, 1, 1])
    box_lo = [t[i] - 0.5 * s[i] for i in range(3)]
    box_hi = [t[i] + 0.5 * s[i] for i in range(3)]
    fb = scene["FluidBlocks"][0]
    ft, fs = fb.get("translation", [0, 0, 0]), fb.get("scale", [1, 1, 1])
    w_lo = [fb["start"][i] * fs[i] + ft[i] for i in range(3)]
    w_hi = [fb["end"][i] * fs[i] + ft[i] for i in range(3)]
    return {
        "box_lo": box_lo,
        "box_hi": box_hi,
        "water_lo": w_lo,
        "water_hi": w_hi,
        "gravity": scene["Configuration"].get("gravitation", [0, -9.81, 0]),
    }


def make_scene(out_dir: Path, seconds: float, radius: float = PARTICLE_RADIUS) -> Path:
    """A copy of the bundled scene in ``out_dir``: absolute paths, ``radius``, DFSPH, no exports,
    stopping at ``seconds`` (the scene's ``stopAt`` wins over the one given to ``init``)."""
    src = bundled_scene()
    scene = json.loads(src.read_text())
    conf = scene["Configuration"]
    conf["particleRadius"] = float(radius)
    conf["simulationMethod"] = DFSPH
    conf["stopAt"] = float(seconds)
    for key in ("enablePartioExport", "enableVTKExport", "enableRigidBodyExport",
                "enableRigidBodyVTKExport", "enableStateExport"):  # fmt: skip
        conf[key] = False
    conf["dataExportFPS"] = 0.0
    for body in scene.get("RigidBodies", []):
        g = body.get("geometryFile")
        if g and not os.path.isabs(g):
            body["geometryFile"] = str((src.parent / g).resolve())
    dst = out_dir / SCENE_NAME
    dst.write_text(json.dumps(scene, indent=1))
    return dst


def _child(scene_file: str, seconds: float, out_dir: str) -> None:
    """Run inside the subprocess (``LD_PRELOAD`` set): step to ``seconds``, print the result."""
    import pysplishsplash as sph

    base = sph.Exec.SimulatorBase()
    base.init(
        sceneFile=scene_file,
        programName="vfbubbles-bench",
        useCache=False,
        outputDir=out_dir,
        initialPause=False,
        useGui=False,
        stopAt=float(seconds),
    )
    base.setValueFloat(base.STOP_AT, float(seconds))
    calls: list[float] = []  # wall time of each step callback
    sim_times: list[float] = []

    cpu: list[float] = []  # process CPU seconds (all threads) at the first callback

    def on_step() -> None:
        if not calls:
            cpu.append(time.process_time())
        calls.append(time.perf_counter())
        sim_times.append(sph.TimeManager.getCurrent().getTime())

    base.setTimeStepCB(on_step)
    t_setup = time.perf_counter()
    base.initSimulation()
    t_ready = time.perf_counter()
    sim = sph.Simulation.getCurrent()
    n_particles = sum(
        sim.getFluidModel(i).numActiveParticles() for i in range(sim.numberOfFluidModels())
    )
    base.runSimulation()
    t_end = time.perf_counter()
    cpu_end = time.process_time()
    tm = sph.TimeManager.getCurrent()
    t_sim_end = tm.getTime()
    base.cleanup()
    if not calls:
        raise SystemExit("SPlisHSPlasH ran no step")
    wall = t_end - calls[0]
    span = t_sim_end - sim_times[0]
    result = {
        "solver": "SPlisHSPlasH DFSPH",
        "particles": int(n_particles),
        "particle_radius": float(sim.getParticleRadius()),
        "steps_total": len(calls),
        "steps_timed": len(calls) - 1,  # steps after the first callback
        "sim_seconds_total": float(t_sim_end),
        "sim_seconds_timed": float(span),
        "wall_seconds_timed": float(wall),
        "cpu_seconds_timed": float(cpu_end - cpu[0]) if cpu else float("nan"),
        "setup_seconds": float(t_ready - t_setup),
        "first_step_seconds": float(calls[0] - t_ready),
        "last_dt": float(tm.getTimeStepSize()),
    }
    print(RESULT_TAG + json.dumps(result), flush=True)


def run_splishsplash(
    seconds: float = 0.2,
    radius: float = PARTICLE_RADIUS,
    timeout: float | None = None,
    verbose: bool = False,
    threads: int | None = None,
) -> dict:
    """SPlisHSPlasH DFSPH on the dam break for ``seconds`` simulated, in a child process.

    Returns the child's figures plus ``wall_per_sim_second`` and ``particle_updates_per_second``
    (particles x timed steps / timed wall seconds) and the scene's ``geometry``. ``threads``
    sets ``OMP_NUM_THREADS`` of the child (SPlisHSPlasH's OpenMP threads); None leaves it.
    """
    with tempfile.TemporaryDirectory(prefix="splish_dambreak_") as tmp:
        tmpd = Path(tmp)
        scene_file = make_scene(tmpd, seconds, radius)
        geometry = scene_geometry(json.loads(scene_file.read_text()))
        env = dict(os.environ)
        if threads is not None:
            env["OMP_NUM_THREADS"] = str(int(threads))
        if os.path.exists(GL_DISPATCH):
            pre = env.get("LD_PRELOAD", "")
            if GL_DISPATCH not in pre.split(":"):
                env["LD_PRELOAD"] = f"{GL_DISPATCH}:{pre}" if pre else GL_DISPATCH
        cmd = [sys.executable, os.path.abspath(__file__), "--child", str(scene_file),
               "--seconds", repr(float(seconds)), "--out", str(tmpd / "output")]  # fmt: skip
        proc = subprocess.run(
            cmd, env=env, cwd=tmp, capture_output=True, text=True, timeout=timeout, check=False
        )
    if verbose:
        sys.stderr.write(proc.stdout + proc.stderr)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(RESULT_TAG)]
    if proc.returncode != 0 or not lines:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-20:])
        raise RuntimeError(f"SPlisHSPlasH child failed (exit {proc.returncode}):\n{tail}")
    res = json.loads(lines[-1][len(RESULT_TAG) :])
    res["wall_per_sim_second"] = res["wall_seconds_timed"] / res["sim_seconds_timed"]
    res["particle_updates_per_second"] = (
        res["particles"] * res["steps_timed"] / res["wall_seconds_timed"]
    )
    res["geometry"] = geometry
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.2, help="simulated seconds (default 0.2)")
    ap.add_argument("--radius", type=float, default=PARTICLE_RADIUS, help="particle radius, m")
    ap.add_argument("--verbose", action="store_true", help="show SPlisHSPlasH's own log")
    ap.add_argument("--threads", type=int, default=None, help="OpenMP threads (default: all)")
    ap.add_argument("--child", metavar="SCENE", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args.child, args.seconds, args.out)
        return
    res = run_splishsplash(args.seconds, args.radius, verbose=args.verbose, threads=args.threads)
    for key, val in res.items():
        print(f"{key}={val}")


if __name__ == "__main__":
    main()
