"""One USD stage for a whole run: ``OUT/scene.usdc`` (usd-core).

:func:`write_usd` gathers the per-frame files of an output folder into a single binary USD
stage that Blender, Houdini and usdview open as an animation:

- ``/World`` (the default prim, an ``Xform``);
- ``/World/Bubbles``: a ``UsdGeom.PointInstancer`` with one unit-sphere prototype per bubble kind
  (``Prototypes/small``, ``medium``, ``large``, each with its own display colour and preview
  material), and time-sampled ``positions`` (m), ``scales`` (the radius on all three axes, m),
  ``velocities`` (m/s, which USD motion blur reads as units per second), ``ids`` (int64),
  ``protoIndices`` (the bubble kind), ``extent`` and the per-instance primvars ``radius`` (m),
  ``age`` (s) and ``kind`` (int) for shading; the bubbles of a frame in id order
  (:func:`bubble_order`: births come last, survivors keep their index unless an older bubble
  dies);
- ``/World/LiquidSurface`` and ``/World/Foam`` (only when their folders hold frames): triangle
  ``UsdGeom.Mesh`` prims with time-sampled ``points``, ``faceVertexCounts``,
  ``faceVertexIndices``, ``normals`` (area-weighted, per vertex) and ``extent``, subdivision
  scheme ``none``, right-handed, each with a preview material; the foam also gets a uniform int
  primvar ``bubble_id`` (the bubble owning each face) when its PLY files have that field (per
  vertex, as ``workflow.outputs.write_foam`` writes it, or per face). Their topology changes
  from frame to frame and they have no velocities, so they carry ``motion:blurScale = 0`` (no
  motion blur).
- ``/World/LargeBubbles`` (only when ``large/`` holds frames): the large bubbles (the gas
  regions inside the liquid, ``geometry.large``) as one triangle mesh like the liquid surface,
  its topology time-sampled, with the ``bubble_large`` look and a uniform int primvar
  ``large_id`` (the bubble owning each face, its id tracked over the frames). Its triangles are
  the liquid surface's cavities turned to face out of the gas: the liquid surface already
  refracts at them, this prim names each bubble for selection and shading. The instancer's
  ``large`` prototype stays (``protoIndices`` are the ``BubbleKind`` values) but no bubble file
  holds a large bubble, so it has no instance.

Bubble ids and order change between frames, so positions must not be interpolated between
samples; USD's rule for point-based data with ``velocities`` does exactly that (a time between
two samples takes the earlier sample's positions, moved by ``velocities`` times the elapsed
seconds, ``timeCodesPerSecond`` converting), as ``PointInstancer.ComputeInstanceTransformsAtTime``
and Hydra's motion blur apply it.

``/World/Camera`` is the preview pictures' camera, ``/World/Lights`` a sky and a sun, and
``/World/Looks`` the materials (:mod:`vfbubbles.io.usd_scene`). With ``data_up`` different from
the stage's up axis every point, velocity, normal, extent, the camera and the lights are turned
a quarter turn so that the simulation stands up in the stage's axes (exact: the matrix is a signed
permutation).

Time codes are the frame indices, ``timeCodesPerSecond``/``framesPerSecond`` the frame rate,
``metersPerUnit`` 1. A frame with no bubbles, or without a surface / foam file, gets empty arrays
at its time code (and the empty extent), so nothing from a neighbouring frame shows through.
The layer's ``customLayerData["vfbubbles"]`` records the package version, the frame indices and
their times (s), and ``run.json``'s model / source / velocity when present (``source`` as
``run.json`` has it). No path of the run folder or of the file being written goes into the stage
(nor its folder's name), so its bytes depend only on the run folder's content: the same run
written anywhere, or a run folder moved and its stage rewritten, gives the same ``scene.usdc``.
"""

from __future__ import annotations

import csv
import errno
import json
import math
import os
import secrets
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdShade, Vt

from vfbubbles import __version__
from vfbubbles.core.categories import BubbleKind
from vfbubbles.geometry.foam import icosphere
from vfbubbles.io.ply import (
    LARGE_ID_FIELD,
    mesh_field_names,
    read_bubbles_ply,
    read_mesh_ply,
)
from vfbubbles.io.run_domain import DOMAIN, grid_from_record
from vfbubbles.io.runfolder import (
    BUBBLES,
    FOAM,
    LARGE,
    RUN_JSON,
    STATS_CSV,
    SURFACES,
    USD_STAGE,
    frame_files,
)
from vfbubbles.io.usd_scene import (
    LOOKS,
    USER_PREFIX,
    define_camera,
    define_lights,
    define_material,
    rotate,
    up_rotation,
)
from vfbubbles.viz.camera import Camera, fit_camera

__all__ = ["read_usd_bubbles", "read_usd_mesh", "vertex_normals", "write_usd"]

#: Display colour (linear RGB) of each bubble kind's prototype: its material's colour.
KIND_COLORS = {kind: LOOKS[f"bubble_{kind.label}"].color for kind in BubbleKind}
LIQUID_COLOR = LOOKS["liquid"].color
FOAM_COLOR = LOOKS["foam"].color
#: Per-bubble primvars of the instancer (one value per instance): name, PLY column, USD type.
BUBBLE_PRIMVARS = (
    ("radius", "radius", Sdf.ValueTypeNames.FloatArray),
    ("age", "age", Sdf.ValueTypeNames.FloatArray),
    ("kind", "kind", Sdf.ValueTypeNames.IntArray),
)
#: The domain shown by the camera when the run records none and holds no point at all, m.
FALLBACK_BOX = (np.zeros(3), np.ones(3))

BUBBLES_PATH = "/World/Bubbles"
SURFACE_PATH = "/World/LiquidSurface"
FOAM_PATH = "/World/Foam"
LARGE_PATH = "/World/LargeBubbles"

#: Save the layer to disk after this many bubbles / mesh points have been added since the last
#: save: the crate file then holds those samples and the memory they took is released.
FLUSH_ELEMENTS = 4_000_000

_FLT_MAX = float(np.finfo(np.float32).max)
#: The extent of no points, as ``UsdGeom.PointBased.ComputeExtent`` gives it (min > max).
_EMPTY_EXTENT = Vt.Vec3fArray([Gf.Vec3f(_FLT_MAX), Gf.Vec3f(-_FLT_MAX)])


def _frames_in(folder: Path) -> dict[int, Path]:
    """``{frame index: path}`` of the ``frame_N.ply`` files in ``folder`` (empty if absent)."""
    return dict(frame_files(folder, "ply"))


def _stats_times(path: Path) -> dict[int, float]:
    """``{frame: time (s)}`` from ``stats.csv``'s ``frame`` and ``time`` columns, if readable."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        return {int(r["frame"]): float(r["time"]) for r in rows}
    except (OSError, KeyError, ValueError, TypeError):
        return {}


def _ply_time(path: Path) -> float:
    """The ``time`` comment of a bubble PLY header (nan when absent), without reading the data."""
    with open(path, "rb") as f:
        for raw in f:
            line = raw.decode("ascii", "replace").strip()
            if line.startswith("comment time "):
                try:
                    return float(line.split()[2])
                except (IndexError, ValueError):
                    return math.nan
            if line == "end_header":
                break
    return math.nan


def _frame_rate(indices: np.ndarray, times: np.ndarray) -> float | None:
    """Frames per second from the spacing of the frame times: median of ``d index / d time``."""
    ok = np.isfinite(times)
    idx, t = indices[ok].astype(np.float64), times[ok]
    if len(t) < 2:
        return None
    di, dt = np.diff(idx), np.diff(t)
    good = (dt > 0) & (di > 0)
    if not good.any():
        return None
    fps = float(np.median(di[good] / dt[good]))
    # times written as decimals (1/30 s steps) give 29.999999999999996: snap what is that close
    return float(round(fps)) if abs(fps - round(fps)) < 1e-6 * fps else fps


def _extent(lo: np.ndarray, hi: np.ndarray) -> Vt.Vec3fArray:
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def _vec3f(a: np.ndarray) -> Vt.Vec3fArray:
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32).reshape(-1, 3))


def _int(a: np.ndarray) -> Vt.IntArray:
    return Vt.IntArray.FromNumpy(np.ascontiguousarray(a, dtype=np.int32).reshape(-1))


def _bind(prim: Usd.Prim, mat: UsdShade.Material) -> None:
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)


def _define_mesh(stage: Usd.Stage, path: str, color) -> UsdGeom.Mesh:
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateDoubleSidedAttr(False)
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(*color)]))
    return mesh


def _no_motion_blur(mesh: UsdGeom.Mesh) -> None:
    """``motion:blurScale = 0``: the topology changes every frame and there are no velocities,
    so interpolating points between frames for motion blur would be meaningless."""
    UsdGeom.MotionAPI.Apply(mesh.GetPrim()).CreateMotionBlurScaleAttr(0.0)


def vertex_normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of a triangle mesh.

    Args:
        points: Vertices, (m, 3).
        triangles: Vertex indices, (k, 3), counter-clockwise seen from outside (right-handed).

    Returns:
        (m, 3) float32 unit normals; zero for vertices on no (non-degenerate) triangle.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    f = np.asarray(triangles, np.int64).reshape(-1, 3)
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])  # |fn| = 2 * area
    n = np.zeros_like(p)
    for a in range(3):
        n[:, a] = sum(np.bincount(f[:, c], fn[:, a], minlength=len(p)) for c in range(3))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0).astype(np.float32)


def _set_mesh(mesh: UsdGeom.Mesh, points, counts, indices, t: float) -> None:
    """One time sample of a mesh; ``points`` (m, 3) in the stage's axes."""
    mesh.GetPointsAttr().Set(_vec3f(points), t)
    mesh.GetFaceVertexCountsAttr().Set(_int(counts), t)
    mesh.GetFaceVertexIndicesAttr().Set(_int(indices), t)
    ext = _extent(points.min(axis=0), points.max(axis=0)) if len(points) else _EMPTY_EXTENT
    mesh.GetExtentAttr().Set(ext, t)
    # smooth shading everywhere (renderers would otherwise facet a subdivision-free mesh)
    tri = len(counts) == 0 or bool(np.all(np.asarray(counts) == 3))
    normals = vertex_normals(points, indices) if tri else np.empty((0, 3), np.float32)
    mesh.GetNormalsAttr().Set(_vec3f(normals), t)


def _define_instancer(stage: Usd.Stage) -> UsdGeom.PointInstancer:
    inst = UsdGeom.PointInstancer.Define(stage, BUBBLES_PATH)
    UsdGeom.Scope.Define(stage, f"{BUBBLES_PATH}/Prototypes")
    sphere_v, sphere_f = icosphere(3)
    rel = inst.CreatePrototypesRel()
    for kind in BubbleKind:  # target order = protoIndices = BubbleKind value
        color = KIND_COLORS[kind]
        proto = _define_mesh(stage, f"{BUBBLES_PATH}/Prototypes/{kind.label}", color)
        proto.CreatePointsAttr(_vec3f(sphere_v))
        proto.CreateFaceVertexCountsAttr(_int(np.full(len(sphere_f), 3)))
        proto.CreateFaceVertexIndicesAttr(_int(sphere_f))
        proto.CreateNormalsAttr(_vec3f(sphere_v))  # the unit sphere's normals are its points
        proto.CreateExtentAttr(_extent(-np.ones(3), np.ones(3)))
        look = f"bubble_{kind.label}"
        _bind(proto.GetPrim(), define_material(stage, f"/World/Looks/{look}", LOOKS[look]))
        rel.AddTarget(proto.GetPath())
    pv = UsdGeom.PrimvarsAPI(inst)
    for name, _, type_name in BUBBLE_PRIMVARS:  # one value per instance
        pv.CreatePrimvar(name, type_name, UsdGeom.Tokens.vertex)
    return inst


def bubble_order(ids: np.ndarray) -> np.ndarray:
    """The order the bubbles of a frame are written in: by id.

    Ids are never reused and grow with birth, so from one frame to the next the bubbles born
    come after the ones that live on, and a bubble keeps its index while it lives unless a bubble
    of a lower id dies (then it moves down by the number of such deaths). Clients that match
    instances by index (Blender's motion blur) see the same bubble at the same index as long as
    no older bubble dies; ``ids`` is authored for those that match by id.

    Args:
        ids: Bubble ids of one frame, (n,) integers, all different.

    Returns:
        (n,) int64 indices that sort ``ids``.
    """
    return np.argsort(np.asarray(ids, dtype=np.int64), kind="stable")


def _set_bubbles(
    inst: UsdGeom.PointInstancer,
    cols: dict[str, np.ndarray] | None,
    t: float,
    rotation: np.ndarray,
    box: list[np.ndarray],
) -> int:
    """One time sample of the instancer from a bubble PLY's columns (None: no bubbles).

    Args:
        inst: The instancer.
        cols: The frame's columns (:func:`read_bubbles_ply`), or None.
        t: Time code.
        rotation: :func:`up_rotation` of the stage.
        box: ``[lo, hi]`` of everything seen so far in simulation axes, widened here (m).

    Returns:
        The number of bubbles written.
    """
    n = 0 if cols is None else len(cols["id"])
    pv = UsdGeom.PrimvarsAPI(inst)
    if n:
        order = bubble_order(cols["id"])
        pos = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)[order].astype(np.float32)
        vel = np.stack([cols["vx"], cols["vy"], cols["vz"]], axis=1)[order].astype(np.float32)
        r = np.asarray(cols["radius"], np.float32)[order]
        box[0] = np.minimum(box[0], (pos - r[:, None]).min(axis=0))
        box[1] = np.maximum(box[1], (pos + r[:, None]).max(axis=0))
        pos, vel = rotate(pos, rotation), rotate(vel, rotation)
        scales = np.repeat(r[:, None], 3, axis=1)
        ids = np.asarray(cols["id"], np.int64)[order]
        proto = np.asarray(cols["kind"], np.int32)[order]
        ext = _extent((pos - r[:, None]).min(axis=0), (pos + r[:, None]).max(axis=0))
        values = {name: np.asarray(cols[col])[order] for name, col, _ in BUBBLE_PRIMVARS}
    else:
        pos = vel = scales = np.empty((0, 3), np.float32)
        ids = np.empty(0, np.int64)
        proto = np.empty(0, np.int32)
        ext = _EMPTY_EXTENT
        values = {name: np.empty(0) for name, _, _ in BUBBLE_PRIMVARS}
    inst.GetPositionsAttr().Set(_vec3f(pos), t)
    inst.GetScalesAttr().Set(_vec3f(scales), t)
    inst.GetVelocitiesAttr().Set(_vec3f(vel), t)
    inst.GetIdsAttr().Set(Vt.Int64Array.FromNumpy(np.ascontiguousarray(ids)), t)
    inst.GetProtoIndicesAttr().Set(_int(proto), t)
    inst.GetExtentAttr().Set(ext, t)
    for name, _, type_name in BUBBLE_PRIMVARS:
        array = _int(values[name]) if type_name == Sdf.ValueTypeNames.IntArray else None
        if array is None:
            array = Vt.FloatArray.FromNumpy(np.ascontiguousarray(values[name], dtype=np.float32))
        pv.GetPrimvar(name).Set(array, t)
    return n


def write_usd(
    out_dir: str | os.PathLike,
    fps: float | None = None,
    up_axis: str = "Z",
    path: str | os.PathLike | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    data_up: str | None = None,
    camera: Camera | None = None,
) -> Path:
    """Build one USD stage from a run's per-frame files and write it atomically.

    Reads ``out_dir/bubbles/frame_NNNNNN.ply`` and, where present, ``surfaces/`` and ``foam/``
    frames of the same name, and the frame times from ``stats.csv`` (else the bubble PLY
    headers). Every frame index found in any of the three folders becomes a time code. The stage
    is written to a temporary file in the destination folder (``.scene.<pid>.<random>.tmp.usdc``,
    saved every few million elements so memory stays bounded) and renamed into place, so an
    interrupted or failed write leaves any earlier stage untouched and no temporary file (short of
    the process being killed). The crate file does not record the name it was saved under, and
    nothing in the stage names a path, so the bytes depend only on the run folder's content and
    the arguments. See the module docstring for the prims and attributes.

    Args:
        out_dir: The run's output folder.
        fps: Frames per second, i.e. time codes per second (frame indices advance by this many
            per simulated second). Default: from the spacing of the frame times, median of
            ``d frame / d time``; 24 when fewer than two frames have a time.
        up_axis: ``"Z"`` or ``"Y"``: the stage's up axis, that of the tool it is meant for
            (Blender: Z, which it also converts from Y; Houdini, Maya: Y).
        path: Destination file; default ``out_dir/scene.usdc`` (``.usdc``, ``.usda`` or ``.usd``).
        progress: Called after each frame with ``(done, total)``.
        data_up: The simulation's vertical axis, ``"x"``, ``"y"`` or ``"z"``; when it is not
            ``up_axis``, points, velocities, normals, extents, camera and lights are turned a
            quarter turn so that it becomes the stage's up (:func:`usd_scene.up_rotation`:
            Z-up data in a Y-up stage, ``(x, y, z) -> (x, z, -y)``). None: ``up_axis`` (the data
            written as it is).
        camera: The stage's camera in the simulation's axes (a scene's ``[render]`` table through
            :func:`vfbubbles.viz.camera.camera_from_dict`); its None fields, or all of it when
            None, are chosen as the preview pictures choose them (:func:`fit_camera`, up
            ``data_up``) for the domain recorded in ``run.json``, else the box around every
            bubble and mesh point of the run.

    Returns:
        The path of the stage written.

    Raises:
        FileNotFoundError: ``out_dir`` holds no ``frame_*.ply`` file in any of the three folders.
        ValueError: Bad ``up_axis``, ``fps`` or file extension.
    """
    out = Path(out_dir)
    dest = Path(path) if path is not None else out / USD_STAGE
    up = up_axis.upper()
    rotation = up_rotation(up if data_up is None else data_up, up)  # checks both axes
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    if dest.suffix not in (".usdc", ".usda", ".usd"):
        raise ValueError(f"{dest}: the stage must be a .usdc, .usda or .usd file")
    bubbles = _frames_in(out / BUBBLES)
    surfaces = _frames_in(out / SURFACES)
    foam = _frames_in(out / FOAM)
    large = _frames_in(out / LARGE)
    frames = sorted(set(bubbles) | set(surfaces) | set(foam) | set(large))
    if not frames:
        raise FileNotFoundError(f"{out}: no frame_*.ply in {BUBBLES}/, {SURFACES}/ or {FOAM}/")
    stats_times = _stats_times(out / STATS_CSV)
    times = np.array(
        [
            stats_times[i]
            if i in stats_times
            else (_ply_time(bubbles[i]) if i in bubbles else math.nan)
            for i in frames
        ],
        dtype=np.float64,
    )
    if fps is None:
        fps = _frame_rate(np.asarray(frames), times) or 24.0

    dest.parent.mkdir(parents=True, exist_ok=True)
    # unique: a layer of a failed try may still be in USD's registry (held by a traceback)
    tmp = dest.with_name(f".{dest.stem}.{os.getpid()}.{secrets.token_hex(4)}.tmp{dest.suffix}")
    stage = None
    try:
        stage = Usd.Stage.CreateNew(str(tmp))
        view = _View(rotation, (up if data_up is None else data_up).lower(), camera)
        _fill_stage(stage, out, frames, times, float(fps), up, view,
                    (bubbles, surfaces, foam, large), progress)  # fmt: skip
        stage.GetRootLayer().Save()
        stage = None  # release the layer (closing the file) before the rename
        os.replace(tmp, dest)
    except Tf.ErrorException as e:  # USD reports a failed write as text, not as an OSError
        stage = None
        tmp.unlink(missing_ok=True)
        raise usd_os_error(e, dest) from None
    except BaseException:
        stage = None
        tmp.unlink(missing_ok=True)
        raise
    return dest


#: The C library's words for the write errors USD passes on in its messages, and their errno.
_USD_ERRNO = {
    "no space left": errno.ENOSPC,
    "disk quota": errno.EDQUOT,
    "read-only file system": errno.EROFS,
    "permission denied": errno.EACCES,
}


def usd_os_error(e: Exception, dest: Path) -> OSError:
    """An ``OSError`` naming ``dest`` for a USD write error (``pxr.Tf.ErrorException``): its
    errno read from the message (no space, quota, read-only, permission), else ``EIO`` with the
    message's first line."""
    text = " ".join(str(e).split())
    low = text.lower()
    for words, number in _USD_ERRNO.items():
        if words in low:
            return OSError(number, os.strerror(number), str(dest))
    return OSError(errno.EIO, f"cannot write the USD stage: {text[:200]}", str(dest))


@dataclass(frozen=True)
class _View:
    """How the stage is turned and looked at: :func:`up_rotation`, the simulation's vertical
    axis (``"x"``, ``"y"``, ``"z"``) and the camera asked for (simulation axes, None fields
    automatic)."""

    rotation: np.ndarray
    data_up: str
    camera: Camera | None


def _run_record(out: Path) -> dict:
    """``run.json`` as a dict (empty when absent or unreadable: the stage does without)."""
    try:
        run = json.loads((out / RUN_JSON).read_text())
    except (OSError, ValueError):
        return {}
    return run if isinstance(run, dict) else {}


def _domain_box(
    out: Path, run: dict, plys: list[Path], seen: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """The box the default camera frames, simulation axes (m), as the preview pictures take it
    from the run folder: ``run.json``'s ``domain`` when recorded, else the padded box of the
    bubbles of ``plys`` (``viz.run_inputs.bubble_extent``; particle runs), else ``seen`` (every
    mesh point of a run without bubble files), else :data:`FALLBACK_BOX`.

    Raises:
        FrameError: ``run.json``'s ``domain`` is malformed (the message names the file).
    """
    if run.get(DOMAIN) is not None:  # particle runs record ``"domain": null``: no grid
        grid = grid_from_record(run[DOMAIN], f"{out / RUN_JSON}: {DOMAIN}")
        return grid.origin.astype(np.float64), np.asarray(grid.upper, np.float64)
    if plys:
        from vfbubbles.viz.run_inputs import bubble_extent

        return bubble_extent(plys)
    lo, hi = (np.asarray(v, np.float64) for v in seen)
    return (lo, hi) if np.all(hi >= lo) else FALLBACK_BOX


def _fill_stage(stage, out, frames, times, fps, up, view: _View, files, progress) -> None:
    """Author everything on ``stage`` (see the module docstring); saves the layer as it goes.

    ``files`` is ``(bubbles, surfaces, foam, large)``, each ``{frame index: PLY path}``."""
    bubbles, surfaces, foam, large = files
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(frames[0])
    stage.SetEndTimeCode(frames[-1])
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    # Blender's importer keeps its scene at 24 fps whatever the stage says; it imports this
    # attribute as a custom property, which io.usd_blender applies
    world.GetPrim().CreateAttribute(
        USER_PREFIX + "framesPerSecond", Sdf.ValueTypeNames.Double, custom=True
    ).Set(float(fps))
    info = {
        "version": __version__,
        "frames": Vt.IntArray(list(frames)),
        "times": Vt.DoubleArray([float(t) for t in times]),
        "dataUp": view.data_up,
    }
    run = _run_record(out)
    info |= {k: str(run[k]) for k in ("model", "source", "velocity") if k in run}
    layer = stage.GetRootLayer()
    layer.customLayerData = {"vfbubbles": info}
    # no folder name or path here: the stage's bytes must not depend on where the run lies
    layer.comment = f"vfbubbles {__version__}: bubbles, liquid surface and foam of a run"

    UsdGeom.Scope.Define(stage, "/World/Looks")
    inst = _define_instancer(stage) if bubbles else None
    surf = _define_mesh(stage, SURFACE_PATH, LIQUID_COLOR) if surfaces else None
    if surf is not None:
        _no_motion_blur(surf)
        _bind(surf.GetPrim(), define_material(stage, "/World/Looks/liquid", LOOKS["liquid"]))
    fm = _define_mesh(stage, FOAM_PATH, FOAM_COLOR) if foam else None
    foam_id = None
    if fm is not None:
        _no_motion_blur(fm)
        _bind(fm.GetPrim(), define_material(stage, "/World/Looks/foam", LOOKS["foam"]))
        # per vertex in the foam files we write, per face in older ones: either reads per face
        has_ids = any("bubble_id" in mesh_field_names(p) for p in foam.values())
        if has_ids:
            foam_id = UsdGeom.PrimvarsAPI(fm).CreatePrimvar(
                "bubble_id", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform
            )

    lg = _define_mesh(stage, LARGE_PATH, KIND_COLORS[BubbleKind.LARGE]) if large else None
    large_id = None
    if lg is not None:
        _no_motion_blur(lg)
        look = "bubble_large"  # defined with the instancer's prototypes, or here
        _bind(lg.GetPrim(), define_material(stage, f"/World/Looks/{look}", LOOKS[look]))
        large_id = UsdGeom.PrimvarsAPI(lg).CreatePrimvar(
            LARGE_ID_FIELD, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform
        )

    crate = Path(layer.realPath).suffix != ".usda"  # a text layer would be rewritten whole
    seen = [np.full(3, np.inf), np.full(3, -np.inf)]  # box of all points, simulation axes
    pending = 0
    for done, i in enumerate(frames, 1):
        t = float(i)
        if inst is not None:
            cols = read_bubbles_ply(bubbles[i])[0] if i in bubbles else None
            pending += _set_bubbles(inst, cols, t, view.rotation, seen)
        for mesh, files_of in ((surf, surfaces), (fm, foam), (lg, large)):
            if mesh is None:
                continue
            if i in files_of:
                pts, tris, props = read_mesh_ply(files_of[i])
                counts, idx = np.full(len(tris), 3, np.int32), tris.reshape(-1)
            else:
                pts, counts, idx, props = np.empty((0, 3)), np.empty(0), np.empty(0), {}
            if len(pts):
                seen = [np.minimum(seen[0], pts.min(axis=0)), np.maximum(seen[1], pts.max(axis=0))]
            _set_mesh(mesh, rotate(pts, view.rotation), counts, idx, t)
            pending += len(pts) + len(idx)
            if mesh is fm and foam_id is not None:
                bid = props.get("bubble_id", np.full(len(counts), -1))
                foam_id.Set(_int(bid), t)
            if mesh is lg:
                large_id.Set(_int(props.get(LARGE_ID_FIELD, np.full(len(counts), -1))), t)
        if crate and pending >= FLUSH_ELEMENTS:
            layer.Save()  # the crate file now holds these samples; their memory goes
            pending = 0
        if progress:
            progress(done, len(frames))

    lo, hi = _domain_box(out, run, [bubbles[i] for i in sorted(bubbles)], seen)
    cam = fit_camera(lo, hi, view.camera, up=view.data_up)
    define_camera(stage, cam, view.rotation, float(np.linalg.norm(hi - lo)))
    define_lights(stage, cam, view.rotation)


def _open(stage: str | os.PathLike | Usd.Stage) -> Usd.Stage:
    return stage if isinstance(stage, Usd.Stage) else Usd.Stage.Open(str(stage))


def _array(value, dtype) -> np.ndarray:
    return np.empty(0, dtype) if value is None else np.asarray(value, dtype=dtype)


def read_usd_bubbles(stage: str | os.PathLike | Usd.Stage, time: float) -> dict[str, np.ndarray]:
    """The bubbles of a stage written by :func:`write_usd` at one time code.

    Args:
        stage: The stage's file (``scene.usdc``), or the stage opened (cheaper for many times).
        time: Time code, i.e. the frame index.

    Returns:
        ``positions`` (n, 3) float32 m, ``scales`` (n, 3) float32 m (the radius three times),
        ``velocities`` (n, 3) float32 m/s, ``ids`` (n,) int64, ``proto_indices`` (n,) int32
        (the ``BubbleKind`` value). Empty arrays when the stage has no bubbles then.
    """
    stage = _open(stage)  # held here: prims do not keep their stage alive
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(BUBBLES_PATH))
    tc = Usd.TimeCode(time)

    def get(name: str, dtype) -> np.ndarray:
        return _array(inst.GetPrim().GetAttribute(name).Get(tc) if inst else None, dtype)

    return {
        "positions": get("positions", np.float32).reshape(-1, 3),
        "scales": get("scales", np.float32).reshape(-1, 3),
        "velocities": get("velocities", np.float32).reshape(-1, 3),
        "ids": get("ids", np.int64),
        "proto_indices": get("protoIndices", np.int32),
    }


def read_usd_mesh(
    stage: str | os.PathLike | Usd.Stage, prim_path: str, time: float
) -> dict[str, np.ndarray]:
    """A mesh of a stage written by :func:`write_usd` at one time code.

    Args:
        stage: The stage's file (``scene.usdc``), or the stage opened.
        prim_path: ``"/World/LiquidSurface"``, ``"/World/Foam"`` or ``"/World/LargeBubbles"``.
        time: Time code, i.e. the frame index.

    Returns:
        ``points`` (m, 3) float32 m, ``normals`` (m, 3) float32, ``face_vertex_counts`` (k,)
        int32, ``face_vertex_indices`` (sum counts,) int32, and ``bubble_id`` / ``large_id``
        (k,) int32 when the mesh has that primvar.

    Raises:
        KeyError: The stage has no mesh at ``prim_path``.
    """
    stage = _open(stage)  # held here: prims do not keep their stage alive
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(prim_path))
    if not mesh:
        raise KeyError(f"{stage.GetRootLayer().identifier}: no mesh at {prim_path}")
    tc = Usd.TimeCode(time)
    res = {
        "points": _array(mesh.GetPointsAttr().Get(tc), np.float32).reshape(-1, 3),
        "normals": _array(mesh.GetNormalsAttr().Get(tc), np.float32).reshape(-1, 3),
        "face_vertex_counts": _array(mesh.GetFaceVertexCountsAttr().Get(tc), np.int32),
        "face_vertex_indices": _array(mesh.GetFaceVertexIndicesAttr().Get(tc), np.int32),
    }
    for name in ("bubble_id", LARGE_ID_FIELD):
        pv = UsdGeom.PrimvarsAPI(mesh).GetPrimvar(name)
        if pv and pv.HasValue():
            res[name] = _array(pv.Get(tc), np.int32)
    return res
