"""The ``vfbubbles`` command line: it parses options and calls the library, nothing more."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from vfbubbles import __version__

log = logging.getLogger("vfbubbles")


def _count(text: str) -> int | float:
    """A count as typed: an integer, or a number such as ``1e3`` (kept as the number when it is
    not a whole one, so the model's check names its bounds: ``substeps = 1e+21: expected an
    integer in [1, 10000]``)."""
    try:
        return int(text)
    except ValueError:
        value = float(text)  # argparse reports a ValueError here as an invalid value
    return int(value) if value.is_integer() else value


def _steps(text: str) -> int | float | str:
    """``--substeps``: ``auto`` (chosen from the flow each frame) or a count (:func:`_count`)."""
    return text if text == "auto" else _count(text)


#: The bubble-model options: flag, argparse keywords and what the option does; the defaults come
#: from the parameter classes (``_model_default``), where they are written once.
_BUBBLE_OPTIONS = (
    ("theta1", {"type": float}, "gas volume fraction between small and medium bubbles"),
    ("theta2", {"type": float},
     "gas mass fraction at which a cell is gas region, where bubbles pop"),
    ("velocity", {"choices": ["auto", "liquid", "gas", "nearest", "sph"]},
     "velocity that moves the bubbles; auto: gas when the data has it; particle data also: "
     "nearest (= liquid, the nearest particle's), sph (SPH-interpolated)"),
    ("substeps", {"type": _steps},
     "secondary steps per stored frame, or auto: enough that no bubble moves more than a cell "
     "(grid) or a particle spacing (particles) per step"),
    ("eps", {"type": float}, "particle data: control factor of Eq. 7 in [0, 1)"),
    ("kernel", {"choices": ["cubic", "wendland2"]}, "particle data: SPH kernel of Eq. 5"),
    ("spawn_jitter", {"type": float, "metavar": "FRACTION"},
     "particle data: spawn within this fraction of h of the particle (0: the paper)"),
    ("min_volume", {"type": float, "metavar": "M3"},
     "smallest bubble spawned, m^3 (default: 1e-4 of a cell; 0 spawns every deficit)"),
    ("seed", {"type": int}, "seed of every random choice"),
    ("correction", {"choices": ["paper", "persistent"]},
     "how a local volume's bubbles follow its gas: paper (Eq. 10: equal shares of an excess, "
     "a new bubble per deficit) or persistent (they grow and shrink together; only a local "
     "volume without bubbles spawns)"),
    ("size_law", {"choices": ["none", "lognormal"]},
     "how a deficit becomes bubbles: none (one bubble, the paper) or lognormal (several, "
     "diameters drawn from a log-normal law; the last takes what is left; particle data: with "
     "--correction persistent)"),
    ("bubble_diameter", {"type": float, "metavar": "M"},
     "lognormal: the law's median diameter, m (grid data: where the source has no d.<gas>)"),
    ("diameter_spread", {"type": float, "metavar": "SIGMA"},
     "lognormal: the law's standard deviation of ln d"),
)  # fmt: skip


def _model_default(name: str) -> str:
    """``"default X"``, or ``"default X grid, Y particles"`` where the two models differ; empty
    where the default is None (the option's text says what None means)."""
    import dataclasses
    import enum

    from vfbubbles import EulerianParams, LagrangianParams

    found = []
    for cls, data in ((EulerianParams, "grid"), (LagrangianParams, "particles")):
        for f in dataclasses.fields(cls):
            if f.name == name and f.default is not None:
                value = f.default.value if isinstance(f.default, enum.Enum) else f.default
                found.append((f"{value:g}" if isinstance(value, float) else str(value), data))
    if not found:
        return ""
    if len({v for v, _ in found}) == 1:
        return f"default {found[0][0]}"
    return "default " + ", ".join(f"{v} {data}" for v, data in found)


def _bubble_options(p: argparse.ArgumentParser, config: bool = True) -> None:
    g = p.add_argument_group(
        "bubble model (grid data: vfbubbles.EulerianParams; particle data: vfbubbles.LagrangianParams)"
    )
    for name, kwargs, what in _BUBBLE_OPTIONS:
        default = _model_default(name)
        g.add_argument(f"--{name.replace('_', '-')}", help=f"{what} ({default})" if default else what,
                       **kwargs)  # fmt: skip
    if config:
        g.add_argument(
            "--config",
            type=Path,
            metavar="FILE.toml",
            help="parameters from a TOML file ([bubbles] table); options given here win",
        )


def _source_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("source")
    g.add_argument("--map", metavar="NAME=FIELD,...", help="field names the reader cannot guess (VTK, EnSight): "
                   "alpha_g, c_g, u_liquid, u_gas, rho_gas, rho_liquid, solid")  # fmt: skip
    g.add_argument(
        "--gas",
        metavar="NAME",
        help="gas phase (OpenFOAM, VTK, EnSight; default: the lighter phase)",
    )
    g.add_argument("--densities", metavar="NAME=KG_M3,...", help="phase densities for data that does not carry "
                   "them (VTK, EnSight, particle files), e.g. water=1000,air=1.2")  # fmt: skip
    g.add_argument("--open", metavar="FACES", help="faces where bubbles leave the domain, for data without boundary "
                   "types (VTK, EnSight), e.g. y-,y+ (default: all walls)")  # fmt: skip
    g.add_argument("--fraction-tolerance", type=float, metavar="FRACTION",
                   help="OpenFOAM: phase fractions outside [0, 1], or phases summing off 1, by at most this "
                   "are solver round-off: clipped or renormalised and counted (clipped_cells in stats.csv); "
                   "beyond it the frame is refused (default 1e-3)")  # fmt: skip
    g.add_argument("--allow-outside", action="store_true", help="let a .pvd, .series or EnSight .case "
                   "file name files outside its own folder (refused by default)")  # fmt: skip
    g.add_argument("--smoothing-length", type=float, metavar="M", help="SPH kernel radius of particle files "
                   "without an 'h' field, m")  # fmt: skip
    g.add_argument("--cell-size", type=float, metavar="M", help="resample onto a uniform grid of this cell size, m "
                   "(default: a uniform mesh is mapped exactly, others resampled at their smallest cell)")  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``vfbubbles`` (documented by ``--help``)."""
    top = argparse.ArgumentParser(
        prog="vfbubbles",
        description="Bubbles of every size from volume-fraction multi-fluid simulations "
        "(Ren, Jiang, Li and Lin, CVM 2015).",
    )
    top.add_argument("--version", action="version", version=f"vfbubbles {__version__}")
    verbosity = argparse.ArgumentParser(add_help=False)
    verbosity.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bar, errors only"
    )
    verbosity.add_argument(
        "-v", "--verbose", action="store_true", help="more detail on what happens"
    )
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _bubbles_command(sub, verbosity)
    _info_command(sub, verbosity)
    _synthetic_command(sub, verbosity)
    _demo_command(sub, verbosity)
    _simulate_command(sub, verbosity)
    _scenes_command(sub, verbosity)
    _render_command(sub, verbosity)
    return top


def _run_mode_options(p: argparse.ArgumentParser, extend: bool = False) -> None:
    """``--resume`` / ``--extend`` / ``--overwrite``: what to do with the work already in OUT
    (``workflow.run_modes``); without one, OUT must be new, empty or hold this same run."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true",
                   help="continue the run in OUT: check every finished file, make what is "
                   "missing or corrupt, go on after the last finished frame")  # fmt: skip
    if extend:
        g.add_argument("--extend", action="store_true",
                       help="add the frames after the last one of the run in OUT (same "
                       "source and parameters); equals one run over all of them")  # fmt: skip
    g.add_argument("--overwrite", action="store_true",
                   help="replace the run in OUT: it is moved aside and deleted only once "
                   "this run finishes")  # fmt: skip


def _bubbles_command(sub, verbosity: argparse.ArgumentParser) -> None:
    """``vfbubbles bubbles``."""
    b = sub.add_parser("bubbles", parents=[verbosity], help="add bubbles to a stored simulation",
                       description="Run the bubble model (grid data: Eulerian, paper Sec. 4.2; particle data: "
                       "Lagrangian, Sec. 4.1) on a stored simulation and write OUT/bubbles/frame_NNNNNN.ply, "
                       "OUT/stats.csv, OUT/run.json, OUT/surfaces/, OUT/foam/ and OUT/scene.usdc.")  # fmt: skip
    b.add_argument(
        "source",
        type=Path,
        help="a vfbubbles cache, an OpenFOAM case, a VTK or EnSight file, or a "
        "particle file pattern (frame_%%04d.ply, *.vtp)",
    )
    b.add_argument("--out", type=Path, required=True, help="output folder")
    b.add_argument(
        "--times",
        metavar="START:STOP",
        help="frames with START <= time < STOP (seconds; either end may be left out)",
    )
    b.add_argument(
        "--frames",
        metavar="START:STOP",
        help="frames to use, a Python slice over the stored frames (5:8 is 5, 6, 7)",
    )
    _run_mode_options(b, extend=True)
    _source_options(b)
    _bubble_options(b)
    o = b.add_argument_group("outputs beside the bubbles")
    o.add_argument(
        "--no-surfaces", action="store_true", help="no OUT/surfaces/ liquid-surface meshes"
    )
    o.add_argument(
        "--surface-threshold",
        type=float,
        metavar="LEVEL",
        help="gas fraction (grid data; default: the large-bubble boundary c_g = theta2) or "
        "colour-field level (particle data, default 0.4) on the liquid surface",
    )
    o.add_argument(
        "--large-min-samples",
        type=int,
        metavar="N",
        help="fewest cells or particles of a large bubble (a gas region inside the liquid, "
        "OUT/large/; default 8); smaller ones are filled by the liquid surface",
    )
    o.add_argument("--no-foam", action="store_true", help="no OUT/foam/ membrane meshes")
    o.add_argument("--no-usd", action="store_true", help="no OUT/scene.usdc")
    o.add_argument("--vtk", action="store_true",
                   help="also OUT/vtk/: the bubbles, surfaces and foam of each frame as VTK "
                   "PolyData (.vtp) with a .pvd collection per series, for ParaView")  # fmt: skip
    o.add_argument("--up", choices=["x", "y", "z"],
                   help="the simulation's vertical axis (default: the domain's longest side, as "
                   "the pictures; z for particle data)")  # fmt: skip
    o.add_argument("--usd-up", choices=["y", "z"], default="z",
                   help="up axis of OUT/scene.usdc, that of the tool it is for (default z: "
                   "Blender; y: Houdini, Maya); the data is turned so that --up points up")  # fmt: skip


def _info_command(sub, verbosity: argparse.ArgumentParser) -> None:
    """``vfbubbles info``."""
    i = sub.add_parser("info", parents=[verbosity], help="what a source holds and what the bubble model will use",
                       description="Print the solver, phases and densities, mesh kind and size, fields, "
                       "times, and what the bubble model will use.")  # fmt: skip
    i.add_argument(
        "source",
        help="a vfbubbles cache, an OpenFOAM case, a VTK or EnSight file, or a "
        "particle file pattern (frame_%%04d.ply, *.vtp)",
    )
    _source_options(i)


def _synthetic_command(sub, verbosity: argparse.ArgumentParser) -> None:
    """``vfbubbles synthetic``."""
    s = sub.add_parser("synthetic", parents=[verbosity], help="write the synthetic swirling bubbly flow as a frame cache",
                       description="A 20 x 20 x 100 swirling bubbly column (gas fraction near 0.3, a box obstacle, "
                       "a gas layer on top): the flow of benchmarks/eulerian_secondary.py.")  # fmt: skip
    s.add_argument("out", type=Path, help="cache folder to write (replaced if it is a cache)")
    s.add_argument("--frames", type=int, default=50, help="number of frames (default 50)")
    s.add_argument("--fps", type=float, default=25.0, help="frames per second (default 25)")
    s.add_argument("--no-obstacle", action="store_true", help="leave out the box obstacle")


def _demo_command(sub, verbosity: argparse.ArgumentParser) -> None:
    """``vfbubbles demo``."""
    d = sub.add_parser("demo", parents=[verbosity], help="the default scene end to end: flow, bubbles, pictures, video",
                       description="Run a scene at preview size end to end (the default: soap, the paper's "
                       "Figs. 3-4; 'vfbubbles scenes' lists the others): primary simulation, bubbles, surfaces, foam, "
                       "USD stage, pictures, video and statistics plot, all under OUT/SCENE/.")  # fmt: skip
    d.add_argument("scene", nargs="?", help="scene to run (default: soap)")
    d.add_argument("--out", type=Path, default=Path("out"), help="output root (default out/)")
    d.add_argument("--frames", type=int, help="number of frames (default: the scene's preview)")
    d.add_argument("--final", action="store_true",
                   help="then render the last 5 frames with Mitsuba 3 (physically based, 640x360, "
                   "64 samples per pixel): OUT/SCENE/final/, final.mp4")  # fmt: skip
    _run_mode_options(d, extend=True)
    _bubble_options(d, config=False)


def _simulate_command(sub, verbosity: argparse.ArgumentParser) -> None:
    """``vfbubbles simulate``."""
    sim = sub.add_parser("simulate", parents=[verbosity], help="run a built-in scene: primary simulation, bubbles, meshes, USD, pictures",
                         description="Simulate a scene with the built-in primary solver (grid or SPH), then add bubbles "
                         "and write surfaces, foam, scene.usdc, frames and a video into OUT.")  # fmt: skip
    sim.add_argument(
        "scene", help="a shipped scene name ('vfbubbles scenes' lists them) or a .toml file"
    )
    sim.add_argument("--out", type=Path, required=True, help="output folder")
    _scene_options(sim)
    _bubble_options(sim, config=False)


def _scenes_command(sub, verbosity: argparse.ArgumentParser) -> None:
    """``vfbubbles scenes``."""
    sc = sub.add_parser("scenes", parents=[verbosity], help="list the shipped scenes",
                        description="The shipped scenes: name, solver, frames and what each shows.")  # fmt: skip
    sc.add_argument("--quality", choices=["preview", "full"], default="preview",
                    help="show frame counts at this quality (default preview)")  # fmt: skip


def _render_command(sub, verbosity: argparse.ArgumentParser) -> None:
    """``vfbubbles render``."""
    r = sub.add_parser("render", parents=[verbosity], help="draw the frames of a run, its video and stats plot",
                       description="Pictures with pyvista (headless EGL): translucent liquid surface, bubbles as spheres "
                       "coloured by kind, foam, obstacles. Writes OUT/frames/frame_NNNNNN.png, OUT/video.mp4 and "
                       "OUT/stats.png. The camera is the scene's (saved by 'simulate') or an automatic 3/4 view; "
                       "the options below override it.")  # fmt: skip
    r.add_argument("out", type=Path, help="a folder written by 'vfbubbles bubbles' or 'simulate'")
    r.add_argument("--fps", type=float, default=25.0, help="video frames per second (default 25)")
    r.add_argument("--up", choices=["x", "y", "z"],
                   help="vertical axis (default: the scene's, else the domain's longest side)")  # fmt: skip
    for name, what in (("position", "camera position"), ("focal-point", "point looked at"),
                       ("view-up", "direction that is up in the picture")):  # fmt: skip
        r.add_argument(f"--{name}", metavar="X,Y,Z", help=f"{what}, m")
    r.add_argument("--zoom", type=float, help="zoom factor on the camera (default 1)")
    r.add_argument(
        "--size",
        default="1280x720",
        metavar="WxH",
        help="picture size in pixels (default 1280x720)",
    )
    r.add_argument("--force", action="store_true", help="redraw pictures that are up to date")
    f = r.add_argument_group("final render (Mitsuba 3, physically based: OUT/final/frame_NNNNNN.png, "
                             "OUT/final.mp4)")  # fmt: skip
    f.add_argument("--final", action="store_true",
                   help="render the final pictures instead of the previews: refracting liquid, "
                   "bubbles as air in it, foam as thin films, a floor and a sky")  # fmt: skip
    f.add_argument("--samples", type=int, metavar="N",
                   help="with --final: samples per pixel (default 64)")  # fmt: skip
    f.add_argument("--denoise", choices=["auto", "oidn", "optix", "none"],
                   help="with --final: denoiser; auto: OptiX on the GPU, else Intel OIDN where "
                   "the 'oidn' package is installed, else none (default auto)")  # fmt: skip
    f.add_argument("--variant", choices=["auto", "llvm_ad_rgb", "cuda_ad_rgb"],
                   help="with --final: Mitsuba variant; auto: cuda_ad_rgb where a CUDA GPU is "
                   "there, else llvm_ad_rgb on the CPU (default auto)")  # fmt: skip
    f.add_argument("--last", type=int, metavar="N",
                   help="with --final: only the last N frames (default: all)")  # fmt: skip
    r.add_argument("--thin", type=int, metavar="N",
                   help="draw one small bubble in N, those with id %% N == 0 (the same ones every "
                        "frame); medium and large all (default: the scene's thin, else 1)")  # fmt: skip
    r.add_argument("--clip", metavar="OX,OY,OZ,NX,NY,NZ",
                   help="cut away what is in front of the plane through O (m) with normal N "
                        "(pointing to the removed side); 'none': no cut (default: the scene's)")  # fmt: skip
    r.add_argument("--colour", choices=["kind", "speed"],
                   help="colour bubbles by kind or by speed (default: the scene's, else kind)")  # fmt: skip


def _scene_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quality", choices=["preview", "full"], default="preview",
                   help="preview: small and quick (default); full: the paper's resolution")  # fmt: skip
    p.add_argument("--frames", type=int, help="number of frames (default: the scene's)")
    p.add_argument("--no-bubbles", action="store_true",
                   help="only the primary simulation (OUT/flow.zarr)")  # fmt: skip
    p.add_argument("--no-pictures", action="store_true", help="no frames, video or stats plot")
    _run_mode_options(p, extend=True)
    p.add_argument("--coupled", action="store_true",
                   help="SPH scenes: run the bubble model inside the primary loop, at every solver step")  # fmt: skip
    p.add_argument("--coupled-steps", type=int, metavar="N",
                   help="with --coupled: N bubble steps a frame (the paper: 8) instead of one per "
                        "solver step")  # fmt: skip


def _overrides(args) -> dict:
    """The bubble-model options given on the command line (None where not given)."""
    names = ("theta1", "theta2", "velocity", "substeps", "min_volume", "seed", "eps", "kernel",
             "spawn_jitter", "correction", "size_law", "bubble_diameter", "diameter_spread")  # fmt: skip
    return {n: getattr(args, n, None) for n in names}


class _Progress:
    """A tqdm bar when wanted, else nothing."""

    def __init__(self, enabled: bool, desc: str, unit: str = "frame"):
        self.bar = None
        self.enabled = enabled
        self.desc = desc
        self.unit = unit

    def __call__(self, done: int, total: int, row: dict | None = None) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit=self.unit, initial=done - 1)
        self.bar.update(done - self.bar.n)
        if row:
            # the steps taken to this frame (chosen from the flow with --substeps auto)
            self.bar.set_postfix(
                bubbles=row["n_small"] + row["n_medium"],
                eq1=f"{row['eq1_residual']:.1e}",
                steps=row.get("substeps", 0),
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _source_values(args) -> dict:
    """``field_map``, ``densities`` and ``open_faces`` parsed from ``--map``, ``--densities`` and
    ``--open`` (a parse error names the option as typed), and ``--fraction-tolerance``."""
    from vfbubbles.io.readers import parse_densities, parse_faces, parse_map

    values = {"fraction_tolerance": getattr(args, "fraction_tolerance", None)}
    for key, flag, parse in (("field_map", "map", parse_map), ("densities", "densities",
                             parse_densities), ("open_faces", "open", parse_faces)):  # fmt: skip
        try:
            values[key] = parse(getattr(args, flag))
        except ValueError as e:
            raise ValueError(f"--{flag}{str(e).removeprefix(key)}") from None
    return values


def cmd_bubbles(args) -> int:
    from vfbubbles.workflow.pipeline import parse_slice, parse_time_range, run_bubbles
    from vfbubbles.workflow.scene import Outputs

    if args.surface_threshold is not None and not 0.0 < args.surface_threshold < 1.0:
        raise ValueError(f"--surface-threshold {args.surface_threshold}: expected (0, 1)")
    outputs = Outputs(surfaces=not args.no_surfaces, surface_threshold=args.surface_threshold,
                      foam=not args.no_foam, usd=not args.no_usd, vtk=args.vtk)  # fmt: skip
    large = None
    if args.large_min_samples is not None:
        from vfbubbles.geometry.large import LargeParams

        if args.large_min_samples < 1:
            raise ValueError(f"--large-min-samples {args.large_min_samples}: expected >= 1")
        large = LargeParams(min_samples=args.large_min_samples)
    t0 = time.perf_counter()
    r = run_bubbles(
        args.source, args.out, outputs, args.up, _stage_bars(args.quiet), args.usd_up,
        params=_overrides(args), config=args.config, resume=args.resume,
        extend=args.extend, overwrite=args.overwrite,
        frames=parse_slice(args.frames) if args.frames else None,
        times=parse_time_range(args.times) if args.times else None,
        smoothing_length=args.smoothing_length, gas=args.gas, cell_size=args.cell_size,
        allow_outside=args.allow_outside, large=large, **_source_values(args),
    )  # fmt: skip
    s = r.bubbles
    last = s.stats[-1]
    log.info(
        "%d frames in %.1f s (velocity: %s); last frame: %d small, %d medium bubbles, "
        "eq1_residual %.2e; wrote %s/bubbles/, %s/stats.csv",
        len(s.frames), time.perf_counter() - t0, s.velocity, last["n_small"], last["n_medium"],
        last["eq1_residual"], s.out, s.out,
    )  # fmt: skip
    if r.written:
        log.info("wrote %s", ", ".join(f"{p}" for p in r.written.values()))
    return 0


def cmd_info(args) -> int:
    from vfbubbles.io.readers import describe, open_source

    src = open_source(
        args.source, gas=args.gas, cell_size=args.cell_size, allow_outside=args.allow_outside,
        **_source_values(args),
        smoothing_length=args.smoothing_length,
    )  # fmt: skip
    lines = describe(src)
    width = max(len(k) for k, _ in lines)
    print("\n".join(f"{k:>{width}}: {v}" for k, v in lines))
    return 0


def cmd_synthetic(args) -> int:
    from vfbubbles.solvers.synthetic import write_swirl_cache

    if args.frames < 1:
        raise ValueError(f"--frames {args.frames}: expected at least 1 frame")
    if not args.fps > 0:
        raise ValueError(f"--fps {args.fps}: expected a number of frames per second > 0")
    bar = _Progress(not args.quiet, "synthetic flow")
    try:
        write_swirl_cache(args.out, args.frames, args.fps, not args.no_obstacle, progress=bar)
    finally:
        bar.close()
    log.info("wrote %d frames to %s", args.frames, args.out)
    return 0


def _triple(text: str, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise ValueError(f"--{option} {text!r}: expected three numbers X,Y,Z (m)")
    return values


def _clip_option(text: str) -> dict | None:
    """``--clip``: ``"none"``, or six numbers (the plane's origin, m, and its normal)."""
    if text.strip().lower() == "none":
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6:
        raise ValueError(f"--clip {text!r}: expected six numbers OX,OY,OZ,NX,NY,NZ or 'none'")
    return {"origin": values[:3], "normal": values[3:]}


def _view_options(args, camera: dict) -> None:
    """Put ``--thin``, ``--clip`` and ``--colour`` into the ``[render]`` table ``camera``, checked."""
    from vfbubbles.viz.views import view_from_dict

    if args.thin is not None:
        camera["thin"] = args.thin
    if args.clip is not None:
        clip = _clip_option(args.clip)
        if clip is None:
            camera.pop("clip", None)
        else:
            camera["clip"] = clip
    if args.colour is not None:
        camera["colour"] = args.colour
    view_from_dict(camera, "render options")


def cmd_render(args) -> int:
    import json

    from vfbubbles.workflow.scene_run import RENDER_JSON, render_outputs

    saved = args.out / RENDER_JSON
    camera = json.loads(saved.read_text()) if saved.exists() else {}
    for name in ("position", "focal_point", "view_up"):
        text = getattr(args, name)
        if text is not None:
            camera[name] = _triple(text, name.replace("_", "-"))
    if args.zoom is not None:
        camera["zoom"] = args.zoom
    if args.up is not None:
        camera["up"] = args.up
    _view_options(args, camera)
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size {args.size!r}: expected WIDTHxHEIGHT in pixels") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ValueError(f"--size {args.size}: expected 16 to 8192 pixels each way")
    from vfbubbles.io import runfolder as rf

    if not (args.out / rf.BUBBLES).is_dir():
        raise FileNotFoundError(f"{args.out}: no bubbles/ folder; run 'vfbubbles bubbles' first")
    if args.final:
        return _final(args.out, camera, (w, h), args.samples, args.denoise, args.variant,
                      args.last, args.fps, args.force, args.quiet)  # fmt: skip
    for name in ("samples", "denoise", "variant", "last"):
        if getattr(args, name) is not None:
            raise ValueError(f"--{name} is an option of the final render: add --final")
    bar = _Progress(not args.quiet, "pictures")
    try:
        paths = render_outputs(args.out, camera, args.fps, (w, h), args.force, bar)
    finally:
        bar.close()
    log.info("wrote %s/, %s and %s", paths["frames"], paths["video"], paths["stats_plot"])
    return 0


def _final(out: Path, camera: dict | None, size: tuple[int, int], samples: int | None,
           denoise: str | None, variant: str | None, last: int | None, fps: float, force: bool,
           quiet: bool) -> int:  # fmt: skip
    """The final render of a run folder (``render --final``, ``demo --final``; None: the
    default), with a progress bar that shows the seconds of each frame."""
    from vfbubbles.viz.final_render import SAMPLES, Settings, final_outputs

    samples = SAMPLES if samples is None else samples
    if samples < 1:
        raise ValueError(f"--samples {samples}: expected at least 1 sample per pixel")
    bars: list = []  # made at the first call, when the kept frames are known

    def progress(done: int, total: int, seconds: float | None) -> None:
        if quiet:
            return
        if not bars:
            from tqdm import tqdm

            bars.append(tqdm(total=total, initial=done, desc="final render", unit="frame"))
        bars[0].update(done - bars[0].n)
        if seconds is not None:
            bars[0].set_postfix_str(f"last frame {seconds:.1f} s")

    try:
        paths = final_outputs(out, camera, Settings(size=size, samples=samples), last=last,
                              denoise=denoise or "auto", variant=variant or "auto", fps=fps,
                              force=force, progress=progress)  # fmt: skip
    finally:
        for bar in bars:
            bar.close()
    log.info("wrote %s/ and %s", paths["final"], paths["final_video"])
    return 0


_STAGE_LABEL = {"simulate": ("primary simulation", "frame"), "bubbles": ("bubbles", "frame"),
                "surfaces": ("surfaces", "frame"), "large": ("large bubbles", "frame"),
                "foam": ("foam", "frame"),
                "vtk": ("VTK files", "frame"), "usd": ("USD stage", "frame"),
                "render": ("pictures", "frame"), "final": ("final render", "frame")}  # fmt: skip


def _stage_bars(quiet: bool):
    """A progress-bar factory for ``run_scene``: one tqdm bar per stage."""

    def factory(stage: str):
        if quiet:
            return None
        desc, unit = _STAGE_LABEL.get(stage, (stage, "frame"))
        return _Progress(True, desc, unit)

    return factory


def _scene_summary(s, t0: float) -> list[str]:
    """The closing lines of a scene run: what was written where."""
    lines = [f"{s.scene.name} ({s.scene.quality}) finished in {time.perf_counter() - t0:.0f} s: "
             + ", ".join(f"{k} {v:.0f} s" for k, v in s.seconds.items())]  # fmt: skip
    if s.stats:
        last = s.stats[-1]
        lines.append(
            f"  {len(s.stats)} frames; last frame {last['n_small']} small and {last['n_medium']} "
            f"medium bubbles; max eq1_residual {max(r['eq1_residual'] for r in s.stats):.1e}"
        )
    labels = {"flow": "flow (frame cache)", "bubbles": "bubbles (PLY)", "stats": "statistics",
              "surfaces": "liquid surface (PLY)", "large": "large bubbles (CSV, PLY)",
              "foam": "foam membranes (PLY)",
              "vtk": "ParaView files (VTP)", "usd": "USD stage", "frames": "pictures",
              "video": "video", "stats_plot": "statistics plot"}  # fmt: skip
    for key, label in labels.items():
        if key in s.written:
            path = s.written[key]
            lines.append(f"  {label:<22}{path}{'/' if Path(path).is_dir() else ''}")
    return lines


def _with_overrides(scene, args):
    """The scene with the bubble-model options of the command line on top of its [bubbles]."""
    import dataclasses

    from vfbubbles.workflow.config import params_from_dict

    given = {k: v for k, v in _overrides(args).items() if v is not None}
    if not given:
        return scene
    merged = {**scene.bubble_params.to_dict(), **given}
    params = params_from_dict({}, "command line", merged, scene.model)
    return dataclasses.replace(scene, bubble_params=params)


def cmd_simulate(args) -> int:
    from vfbubbles.workflow.scene import load_scene
    from vfbubbles.workflow.scene_run import run_scene

    t0 = time.perf_counter()
    scene = _with_overrides(load_scene(args.scene, args.quality), args)
    s = run_scene(scene, args.out, frames=args.frames, bubbles=not args.no_bubbles,
                  pictures=not args.no_pictures, resume=args.resume, extend=args.extend,
                  overwrite=args.overwrite,
                  progress=_stage_bars(args.quiet), coupled=args.coupled,
                  coupled_steps=args.coupled_steps)  # fmt: skip
    if not args.quiet:
        print("\n".join(_scene_summary(s, t0)))
    return 0


def cmd_scenes(args) -> int:
    from vfbubbles.workflow.scene import SceneError, list_scenes, load_scene

    rows = []
    for name in list_scenes():
        try:
            sc = load_scene(name, args.quality)
            rows.append((name, sc.solver.value, f"{sc.frames} frames", sc.description))
        except SceneError as e:
            rows.append((name, "-", "unavailable", str(e).split(": ", 1)[-1]))
    width = max((len(r[0]) for r in rows), default=4)
    for name, solver, frames, desc in rows:
        print(f"{name:<{width}}  {solver:<4}  {frames:<11}  {desc}")
    return 0


def default_scene() -> str | None:
    """The demo's scene: ``soap`` when the SPH solver is there, else ``pipe``, else None."""
    from vfbubbles.workflow.scene import SceneError, list_scenes, load_scene

    for name in ("soap", "pipe"):
        if name in list_scenes():
            try:
                load_scene(name)
            except SceneError:
                continue
            return name
    return None


def cmd_demo(args) -> int:
    scene = args.scene or default_scene()
    if scene is not None:
        from vfbubbles.workflow.scene import load_scene
        from vfbubbles.workflow.scene_run import run_scene

        t0 = time.perf_counter()
        sc = _with_overrides(load_scene(scene, "preview"), args)
        s = run_scene(sc, args.out / sc.name, frames=args.frames, resume=args.resume,
                      extend=args.extend, overwrite=args.overwrite,
                      progress=_stage_bars(args.quiet))  # fmt: skip
        if not args.quiet:
            print("\n".join(_scene_summary(s, t0)))
        if args.final:
            from vfbubbles.viz import final_render as fr

            return _final(args.out / sc.name, None, fr.DEMO_SIZE, None, None, None,
                          fr.DEMO_FRAMES, sc.fps, False, args.quiet)  # fmt: skip
        return 0
    raise ValueError("no scene to run: the built-in solvers are missing from this install")


COMMANDS = {
    "info": cmd_info,
    "bubbles": cmd_bubbles,
    "synthetic": cmd_synthetic,
    "demo": cmd_demo,
    "render": cmd_render,
    "simulate": cmd_simulate,
    "scenes": cmd_scenes,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point: returns the exit status, one of ``vfbubbles.core.failures`` (0 ok, 2 bad
    input or options, 3 no space, 4 read-only or permission denied, 5 not a folder, 6 out of
    memory, 7 corrupt checkpoint, 130 interrupted). Every failure is one line on stderr; ``-v``
    prints its traceback too."""
    args = build_parser().parse_args(argv)
    level = logging.ERROR if args.quiet else logging.DEBUG if args.verbose else logging.INFO
    logging.basicConfig(level=level, format="%(message)s", stream=sys.stderr, force=True)
    try:
        return COMMANDS[args.command](args)
    except (Exception, KeyboardInterrupt) as e:
        return _report_failure(args, e)


def _report_failure(args, e: BaseException) -> int:
    """Print the one line of ``e`` on stderr (after its traceback with ``-v``); returns its exit
    code."""
    from vfbubbles.core.failures import INTERRUPTED, failure

    f = failure(e, getattr(args, "out", None))
    if args.verbose:
        import traceback

        traceback.print_exception(e, file=sys.stderr)
    message = " ".join(f.message.split("\n"))
    label = "" if f.code == INTERRUPTED else "error: "
    print(f"vfbubbles {args.command}: {label}{message}", file=sys.stderr)
    return f.code


if __name__ == "__main__":
    sys.exit(main())
