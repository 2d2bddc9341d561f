"""Final pictures of a run: physically based frames rendered with Mitsuba 3.

``vfbubbles render OUT --final`` writes ``OUT/final/frame_NNNNNN.png`` and ``OUT/final.mp4``
beside the previews (:mod:`vfbubbles.viz.render`): the bubbles as air in the liquid, the liquid
surface and its cavities as a refracting dielectric, the foam as thin films, obstacles, a floor
and a sky (the scene: :mod:`vfbubbles.viz.final_scene`), seen by the previews' camera
(:mod:`vfbubbles.viz.camera`).

- The Mitsuba variant: ``cuda_ad_rgb`` where a CUDA GPU is there, else ``llvm_ad_rgb`` on the CPU
  (which needs the LLVM shared library: Debian ``libllvm19``, installed by ``make sysdeps``);
  ``variant`` forces one. A missing Mitsuba or LLVM is one line naming what to install
  (:class:`RendererMissing`).
- The denoiser: ``optix`` (Mitsuba's ``OptixDenoiser``, CUDA only), ``oidn`` (Intel Open Image
  Denoise through the PyPI package ``oidn``, where installed), ``none``; ``auto`` takes the first
  there is for the variant and logs which.
- Same run, same settings, same Mitsuba: the same PNG bytes (a fixed sampler seed, the box
  pixel filter, and one sample per pixel per ``mi.render`` pass, the passes summed in order by
  :func:`accumulate`: within one pass of many samples the order of the atomic additions of a
  pixel's samples is not fixed, on the CPU's threads either).
- A PNG is kept (not rendered again) while it is newer than its frame's inputs, has the bytes the
  run folder's manifest records and was made with the same settings, camera and renderer (the
  manifest's ``inputs`` digest of them), unless ``force``. Every file is written atomically.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import logging
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vfbubbles.io.ply import atomic_write_bytes
from vfbubbles.io.runfolder import (
    BUBBLES,
    FINAL,
    FINAL_VIDEO,
    RunFolder,
    frame_files,
    frame_name,
)
from vfbubbles.viz.camera import AXIS_NAMES, Camera, fit_camera
from vfbubbles.viz.final_scene import (
    LIQUID,
    FrameGeometry,
    MeshSpec,
    Settings,
    scene_spec,
)
from vfbubbles.viz.run_inputs import (
    PLY,
    PNG,
    bubble_files,
    domain_box,
    frame_up_to_date,
    read_frame,
)
from vfbubbles.viz.views import FINAL_SAMPLES, thinned, view_from_dict

log = logging.getLogger("vfbubbles")

#: Mitsuba variants: the GPU's and the CPU's; "auto" picks the GPU's where CUDA is there.
CUDA_VARIANT = "cuda_ad_rgb"
LLVM_VARIANT = "llvm_ad_rgb"
VARIANTS = ("auto", CUDA_VARIANT, LLVM_VARIANT)
#: Denoisers ("auto": optix on the GPU, else oidn where installed, else none).
DENOISERS = ("auto", "oidn", "optix", "none")
#: Default samples per pixel.
SAMPLES = FINAL_SAMPLES
#: Frames of ``vfbubbles demo --final``: the last few, at this size (the CPU takes a while).
DEMO_FRAMES = 5
DEMO_SIZE = (640, 360)
#: Bumped when the picture made from the same inputs and settings changes (re-renders frames).
RENDERER_VERSION = 1
#: Direction of the rays that tell whether a bubble is in the liquid: no axis (an axis-aligned
#: ray from a cell-centred point can run along the edges of a marching-cubes mesh).
INSIDE_RAY = (0.2672612419124244, 0.5345224838248488, 0.8017837257372732)
#: What the log adds where ``auto`` finds no denoiser on the CPU.
NO_CPU_DENOISER = " (none there for the CPU: pip install oidn, with libtbb12, adds OIDN)"
#: PNG compression level (bytes depend on it; 6 is zlib's default trade-off).
PNG_COMPRESSION = 6

#: ``(done, total, seconds of the frame just rendered or None for a kept one)``.
Progress = Callable[[int, int, float | None], None]


class RendererMissing(OSError):
    """Mitsuba, its variant or a library it needs is not there (one line: what to install)."""


# --------------------------------------------------------------------------------------------------
# Mitsuba: variant, denoiser


def load_mitsuba(variant: str = "auto") -> tuple[Any, str]:
    """Import Mitsuba 3 and set its variant.

    Args:
        variant: ``"auto"`` (``cuda_ad_rgb`` where a CUDA GPU is there, else ``llvm_ad_rgb``), or
            one of those two.

    Returns:
        ``(the mitsuba module, the variant set)``.

    Raises:
        RendererMissing: Mitsuba is not installed, lacks the variant, or the variant's backend
            (LLVM, CUDA) cannot start; the message names what to install.
        ValueError: an unknown variant.
    """
    if variant not in VARIANTS:
        raise ValueError(f"--variant {variant}: expected one of {list(VARIANTS)}")
    # Dr.Jit prints its backend's start-up failures itself (C stdio, at import or first use):
    # held back here, so that a missing library is one line (ours), and logged for -v
    with _held_stderr() as held:
        try:
            mi, chosen = _set_variant(variant)
        except RendererMissing:
            log.debug("final render: Dr.Jit said: %s", held.read().strip())
            raise
    return mi, chosen


def _set_variant(variant: str) -> tuple[Any, str]:
    """:func:`load_mitsuba` itself (its stderr held back)."""
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError as e:
        raise RendererMissing(
            f"final render: Mitsuba 3 is not installed ({e}); pip install 'mitsuba>=3.5'"
        ) from None
    chosen = variant
    if variant == "auto":
        chosen = CUDA_VARIANT if _has_cuda(mi, dr) else LLVM_VARIANT
    if chosen not in mi.variants():
        raise RendererMissing(
            f"final render: this Mitsuba build has no {chosen} variant (it has "
            f"{', '.join(mi.variants())})"
        )
    try:
        mi.set_variant(chosen)
        np.asarray(mi.Float([1.0]) + 1.0)  # starts the backend: a missing library fails here
    except (ImportError, RuntimeError) as e:
        raise RendererMissing(_backend_missing(chosen, e)) from None
    return mi, chosen


class _Held:
    """What :func:`_held_stderr` held back (``read`` once the block is over)."""

    def __init__(self) -> None:
        self.text = ""

    def read(self) -> str:
        return self.text


@contextlib.contextmanager
def _held_stderr() -> Iterator[_Held]:
    """Hold back what is written to file descriptor 2 (C libraries' stderr) in the block; on
    leaving without an error it is written out after all (warnings are not lost), with an error
    it is kept in the yielded object only."""
    held = _Held()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        ok = False
        try:
            yield held
            ok = True
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            held.text = tmp.read().decode(errors="replace")
            if ok and held.text:
                sys.stderr.write(held.text)


def _has_cuda(mi: Any, dr: Any) -> bool:
    """Whether Mitsuba has its CUDA variant and Dr.Jit finds a CUDA device."""
    if CUDA_VARIANT not in mi.variants():
        return False
    try:
        return bool(dr.has_backend(dr.JitBackend.CUDA))
    except (RuntimeError, AttributeError):
        return False


def _backend_missing(variant: str, e: BaseException) -> str:
    """The one line for a variant whose backend did not start."""
    text = " ".join(str(e).split())
    # Dr.Jit's first sentence says what failed; the rest is advice we give in our own words
    first = text.split("! ")[0].rstrip("!") if text else type(e).__name__
    if variant == LLVM_VARIANT:
        return ("final render: Mitsuba's llvm_ad_rgb variant needs the LLVM shared library "
                "(Debian: apt-get install libllvm19, or make sysdeps; or set DRJIT_LIBLLVM_PATH "
                f"to a libLLVM.so): {first}")  # fmt: skip
    return (f"final render: Mitsuba's {variant} variant needs an NVIDIA GPU and its driver "
            f"(libcuda); --variant llvm_ad_rgb renders on the CPU: {first}")  # fmt: skip


def choose_denoiser(requested: str, variant: str) -> str:
    """The denoiser to use: ``"optix"``, ``"oidn"`` or ``"none"``.

    Args:
        requested: ``"auto"``, ``"optix"``, ``"oidn"`` or ``"none"``.
        variant: The Mitsuba variant set (OptiX needs the CUDA one).

    Raises:
        RendererMissing: the requested denoiser is not there.
        ValueError: an unknown name.
    """
    if requested not in DENOISERS:
        raise ValueError(f"--denoise {requested}: expected one of {list(DENOISERS)}")
    optix = variant.startswith("cuda")
    oidn = _has_oidn()
    if requested == "optix" and not optix:
        raise RendererMissing(
            "final render: --denoise optix needs the GPU variant (cuda_ad_rgb, an NVIDIA GPU); "
            f"this run uses {variant}"
        )
    if requested == "oidn" and not oidn:
        raise RendererMissing(
            "final render: --denoise oidn needs Intel Open Image Denoise: pip install oidn "
            "(and its TBB library, Debian: apt-get install libtbb12)"
        )
    if requested != "auto":
        return requested
    return "optix" if optix else "oidn" if oidn else "none"


def _has_oidn() -> bool:
    """Whether the ``oidn`` package (Intel Open Image Denoise's Python binding) imports."""
    try:
        import oidn  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def denoise(mi: Any, image: Any, which: str) -> np.ndarray:
    """Denoise a linear RGB image.

    Args:
        mi: The mitsuba module (variant set).
        image: The render, a Mitsuba tensor or array, ``(h, w, 3)``.
        which: ``"optix"``, ``"oidn"`` or ``"none"``.

    Returns:
        ``(h, w, 3)`` float32, linear RGB.
    """
    if which == "optix":
        h, w = image.shape[0], image.shape[1]
        return np.asarray(mi.OptixDenoiser(input_size=[w, h])(image), dtype=np.float32)
    img = np.ascontiguousarray(np.asarray(image, dtype=np.float32)[:, :, :3])
    if which == "none":
        return img
    import oidn

    hdr = hasattr(oidn, "SetFilter1b")
    if not hdr:  # the binding cannot say "hdr": give OIDN what the PNG will show, 0..1 (linear)
        img = np.clip(np.nan_to_num(img, nan=0.0), 0.0, 1.0)
    out = np.zeros_like(img)
    device = oidn.NewDevice()
    oidn.CommitDevice(device)
    try:
        f = oidn.NewFilter(device, "RT")
        h, w = img.shape[:2]
        oidn.SetSharedFilterImage(f, "color", img, oidn.FORMAT_FLOAT3, w, h)
        oidn.SetSharedFilterImage(f, "output", out, oidn.FORMAT_FLOAT3, w, h)
        if hdr:
            oidn.SetFilter1b(f, "hdr", True)  # the render is linear radiance, not 0..1
        oidn.CommitFilter(f)
        oidn.ExecuteFilter(f)
        oidn.ReleaseFilter(f)
    finally:
        oidn.ReleaseDevice(device)
    return out


# --------------------------------------------------------------------------------------------------
# the scene in Mitsuba


def to_mitsuba(mi: Any, spec: Any, name: str = "scene") -> Any:
    """The Mitsuba form of a scene spec (:func:`vfbubbles.viz.final_scene.scene_spec`):
    :class:`MeshSpec` to ``mi.Mesh``, 4 x 4 matrices to transforms, images to bitmaps, the
    sensor's ``look_at`` to its ``to_world``."""
    if isinstance(spec, MeshSpec):
        return mitsuba_mesh(mi, name, spec)
    if isinstance(spec, np.ndarray):
        if spec.shape == (4, 4):
            if name == "to_uv":  # a texture transform is 2D (3 x 3) since Mitsuba 3.5
                return mi.ScalarTransform3f(spec[[0, 1, 3]][:, [0, 1, 3]].tolist())
            return mi.ScalarTransform4f(spec.tolist())
        if spec.ndim == 3:
            return mi.Bitmap(np.ascontiguousarray(spec, dtype=np.float32))
        return spec.tolist()
    if isinstance(spec, dict):
        out = {}
        for key, value in spec.items():
            if key == "look_at":
                origin, target, up = (list(map(float, p)) for p in value)
                out["to_world"] = mi.ScalarTransform4f().look_at(
                    origin=origin, target=target, up=up
                )
            else:
                out[key] = to_mitsuba(mi, value, key)
        return out
    return spec


def mitsuba_mesh(mi: Any, name: str, m: MeshSpec) -> Any:
    """A Mitsuba triangle mesh made in memory from a :class:`MeshSpec`."""
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(to_mitsuba(mi, m.bsdf))
    smooth = m.normals is not None or m.smooth
    if not smooth:
        props["face_normals"] = True
    mesh = mi.Mesh(name, len(m.vertices), len(m.faces), props=props, has_vertex_normals=smooth)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.asarray(m.vertices, dtype=np.float32).ravel())
    params["faces"] = mi.UInt32(np.asarray(m.faces, dtype=np.uint32).ravel())
    if m.normals is not None:
        params["vertex_normals"] = mi.Float(np.asarray(m.normals, dtype=np.float32).ravel())
    params.update()
    if m.normals is None and m.smooth:
        mesh.recompute_vertex_normals()
    return mesh


def bubbles_in_liquid(
    mi: Any, surface: tuple[np.ndarray, np.ndarray] | None, centres: np.ndarray
) -> np.ndarray | None:
    """Whether each bubble centre lies inside the liquid surface mesh.

    A ray from the centre (direction ``INSIDE_RAY``) leaves the liquid through the first face
    it meets when that face's normal (liquid to gas) points along the ray.

    Args:
        mi: The mitsuba module (variant set).
        surface: ``(vertices (m, 3), faces (k, 3))`` of the liquid, or None.
        centres: ``(n, 3)`` bubble centres, m.

    Returns:
        ``(n,)`` bool; None when there is no surface (then every bubble counts as in liquid).
    """
    if surface is None or not len(surface[1]):
        return None
    n = len(centres)
    if n == 0:
        return np.zeros(0, dtype=bool)
    import drjit as dr

    liquid = mitsuba_mesh(mi, LIQUID, MeshSpec(*surface, {"type": "null"}))
    scene = mi.load_dict({"type": "scene", LIQUID: liquid})
    c = np.asarray(centres, dtype=np.float32).reshape(-1, 3)
    origin = mi.Point3f(c[:, 0], c[:, 1], c[:, 2])
    d = mi.Vector3f(*(mi.Float(np.full(n, v, dtype=np.float32)) for v in INSIDE_RAY))
    si = scene.ray_intersect(mi.Ray3f(origin, d))
    inside = si.is_valid() & (dr.dot(si.n, d) > 0)
    return np.asarray(inside, dtype=bool).reshape(n)


# --------------------------------------------------------------------------------------------------
# frames


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear RGB radiance (1 = white) to 8-bit sRGB: clipped, the sRGB transfer curve."""
    x = np.clip(np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.rint(255.0 * srgb).astype(np.uint8)


def png_bytes(img: np.ndarray, software: str) -> bytes:
    """An RGB uint8 image as PNG bytes, with ``software`` (what made it) in a text chunk."""
    from PIL import Image, PngImagePlugin

    meta = PngImagePlugin.PngInfo()
    meta.add_text("Software", software)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", compress_level=PNG_COMPRESSION, pnginfo=meta)
    return buf.getvalue()


def read_geometry(
    out_dir: Path, index: int, obstacles: tuple[np.ndarray, np.ndarray] | None, thin: int = 1
) -> FrameGeometry:
    """The bubbles, surface and foam of one frame of a run folder.

    Args:
        out_dir: Run folder.
        index: Frame index (``OUT/bubbles/frame_NNNNNN.ply`` must exist).
        obstacles: Obstacle triangles ``(vertices, faces)`` (the same every frame), or None.
        thin: Keep one small bubble in ``thin`` (:func:`vfbubbles.viz.views.thinned`).

    Raises:
        FileNotFoundError: the frame has no bubble file.
    """
    frame = read_frame(out_dir, index, "final render")
    cols = frame.bubbles
    centres = np.column_stack([np.asarray(cols[a], dtype=np.float64) for a in AXIS_NAMES])
    ids = np.asarray(cols["id"], dtype=np.int64).reshape(-1)
    keep = thinned(ids, cols["kind"], thin)
    surface, foam = frame.surface, frame.foam
    if foam is not None:  # a thinned-out bubble's membranes go with it
        v, f, owner = foam
        drawn = np.isin(owner, ids[keep])
        foam = (v, f[drawn], owner[drawn])
    return FrameGeometry(
        centres=centres.reshape(-1, 3)[keep],
        radii=np.asarray(cols["radius"], dtype=np.float64).reshape(-1)[keep],
        ids=ids[keep],
        surface=surface,
        foam=foam,
        obstacles=obstacles,
    )


def obstacle_triangles(obstacles: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """Obstacle triangles ``(vertices (m, 3), faces (k, 3))`` from ``(grid, bool cell mask)`` or
    a pyvista mesh (:func:`vfbubbles.viz.meshes.obstacle_mesh`); None for none."""
    if obstacles is None:
        return None
    import pyvista as pv

    from vfbubbles.viz.meshes import obstacle_mesh

    mesh = obstacles if isinstance(obstacles, pv.DataSet) else obstacle_mesh(*obstacles)
    if not isinstance(mesh, pv.PolyData):
        mesh = mesh.extract_surface()
    if mesh.n_points == 0:
        return None
    tri = mesh.triangulate()
    return np.asarray(tri.points, dtype=np.float64), tri.faces.reshape(-1, 4)[:, 1:].copy()


def render_geometry(
    mi: Any,
    geometry: FrameGeometry,
    camera: Camera,
    lo: Sequence[float],
    hi: Sequence[float],
    settings: Settings,
    denoiser: str = "none",
) -> np.ndarray:
    """Render one frame's geometry.

    Args:
        mi: The mitsuba module (variant set, :func:`load_mitsuba`).
        geometry: Bubbles and meshes of the frame.
        camera: The camera, every field set.
        lo: Lower corner of the domain, m.
        hi: Upper corner of the domain, m.
        settings: Size, samples, path length, seed.
        denoiser: ``"optix"``, ``"oidn"`` or ``"none"``.

    Returns:
        uint8 sRGB picture, ``(height, width, 3)``.
    """
    inside = bubbles_in_liquid(mi, geometry.surface, geometry.centres)
    spec = scene_spec(geometry, camera, lo, hi, settings, inside)
    scene = mi.load_dict(to_mitsuba(mi, spec))
    image = accumulate(mi, scene, int(settings.samples), int(settings.seed))
    return to_srgb8(denoise(mi, mi.TensorXf(image.astype(np.float32)), denoiser))


def accumulate(mi: Any, scene: Any, samples: int, seed: int) -> np.ndarray:
    """The mean of ``samples`` passes of one sample per pixel, summed here in pass order, so the
    same scene gives the same picture: within one ``mi.render`` call the samples of a pixel are
    added by atomic scatters whose order the CPU backend's threads do not fix (two identical
    renders of 64 samples differed in the last bits, and a rounding to 8 bits now and then); with
    one sample per pixel (and the box filter) each pixel gets one addition. Pass ``k`` has seed
    ``seed * samples + k``.

    Returns:
        The linear RGB picture, ``(height, width, 3)`` float64.
    """
    total = None
    for k in range(samples):
        img = np.asarray(mi.render(scene, spp=1, seed=seed * samples + k), dtype=np.float64)
        total = img if total is None else total + img
    return total / samples


def _identity(settings: Settings, camera: Camera, variant: str, denoiser: str, mi: Any,
              box: tuple[np.ndarray, np.ndarray]) -> str:  # fmt: skip
    """A digest of what a final PNG is made with besides its files (the manifest's inputs): the
    settings, the camera, the renderer and the box the floor and sky are set by."""
    what = {"size": list(settings.size), "samples": settings.samples, "seed": settings.seed,
            "box": [np.asarray(b, np.float64).tolist() for b in box],
            "max_depth": settings.max_depth, "thin": settings.thin, "variant": variant,
            "denoiser": denoiser,
            "camera": [camera.position, camera.focal_point, camera.view_up, camera.zoom],
            "mitsuba": mi.__version__, "renderer": RENDERER_VERSION}  # fmt: skip
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()


def select_frames(
    available: Sequence[int], frames: Sequence[int] | None, last: int | None
) -> list[int]:
    """The frames to render: ``frames`` (each must be available), else all, then the ``last``
    of them.

    Raises:
        FileNotFoundError: a requested frame has no bubble file.
        ValueError: ``last`` is not a positive count.
    """
    indices = sorted(available) if frames is None else [int(i) for i in frames]
    missing = sorted(set(indices) - set(available))
    if missing:
        raise FileNotFoundError(f"final render: no bubble file for frame(s) {missing[:10]}")
    if last is not None:
        if isinstance(last, bool) or int(last) != last or last < 1:
            raise ValueError(f"--last {last}: expected a number of frames >= 1")
        indices = indices[-int(last) :]
    return indices


def render_final_frames(
    out_dir: str | os.PathLike,
    camera: Camera | None = None,
    up: str | None = None,
    settings: Settings | None = None,
    frames: Sequence[int] | None = None,
    last: int | None = None,
    denoise: str = "auto",
    variant: str = "auto",
    obstacles: Any = None,
    progress: Progress | None = None,
    force: bool = False,
) -> list[Path]:
    """Render frames of a run folder to ``OUT/final/frame_NNNNNN.png``.

    Args:
        out_dir: Run folder holding ``bubbles/`` (and optionally ``surfaces/``, ``foam/``,
            ``run.json``).
        camera: The camera; None or None fields: automatic (:func:`fit_camera`), as the previews.
        up: Up axis of the automatic camera (``"x"``, ``"y"``, ``"z"``); None: the longest side.
        settings: Size (pixels), samples per pixel, path length, seed; None: the defaults.
        frames: Frame indices; None: every bubble file.
        last: Only the last this many of those frames; None: all.
        denoise: ``"auto"``, ``"optix"``, ``"oidn"`` or ``"none"`` (:func:`choose_denoiser`).
        variant: ``"auto"``, ``"cuda_ad_rgb"`` or ``"llvm_ad_rgb"`` (:func:`load_mitsuba`).
        obstacles: ``(grid, bool cell mask)`` or a pyvista mesh; None: none (pass
            :func:`vfbubbles.viz.run_inputs.obstacles_of_run` for the run's).
        progress: Called with ``(done, total, seconds of that frame or None)``.
        force: Render frames that are up to date too.

    Returns:
        The PNG of every selected frame (rendered now or kept), in frame order.

    Raises:
        FileNotFoundError: no ``OUT/bubbles`` folder, or a requested frame has no bubble file.
        RendererMissing: Mitsuba, its variant, LLVM or the denoiser is missing.
    """
    out_dir = Path(out_dir)
    settings = settings or Settings()
    plys = dict(bubble_files(out_dir))
    indices = select_frames(list(plys), frames, last)
    w, h = settings.size
    if not (isinstance(settings.samples, int) and settings.samples >= 1):
        raise ValueError(f"--samples {settings.samples}: expected a whole number >= 1")
    # the box of the whole run (as the previews), not of the frames selected: the floor, the sky
    # and an automatic camera are then the same whichever frames are rendered
    lo, hi = domain_box(out_dir, None, obstacles, list(plys.values()))
    cam = fit_camera(lo, hi, camera, up, w / h)
    mi, chosen = load_mitsuba(variant)
    which = choose_denoiser(denoise, chosen)
    why = NO_CPU_DENOISER if denoise == "auto" and which == "none" else ""
    log.info("final render: Mitsuba %s, variant %s, denoiser %s%s, %d x %d, %d samples per "
             "pixel%s", mi.__version__, chosen, which, why, w, h, settings.samples,
             f", one small bubble in {settings.thin}" if settings.thin > 1 else "")  # fmt: skip
    identity = _identity(settings, cam, chosen, which, mi, (lo, hi))
    software = (f"vfbubbles final render (Mitsuba {mi.__version__} {chosen}, "
                f"{settings.samples} spp, max depth {settings.max_depth}, seed {settings.seed}, "
                f"denoiser {which})")  # fmt: skip
    pngs = [out_dir / FINAL / frame_name(i, PNG) for i in indices]
    manifest = RunFolder.of(out_dir).manifest
    todo = [(i, png) for i, png in zip(indices, pngs, strict=True)
            if force or not frame_up_to_date(png, out_dir, i)
            or not manifest.verified(FINAL, png, inputs=identity)]  # fmt: skip
    total, done = len(indices), len(indices) - len(todo)
    if progress:  # also with nothing done yet: the bar's clock starts before the first frame
        progress(done, total, None)
    tris = obstacle_triangles(obstacles) if todo else None
    for i, png in todo:
        t0 = time.perf_counter()
        geometry = read_geometry(out_dir, i, tris, settings.thin)
        img = render_geometry(mi, geometry, cam, lo, hi, settings, which)
        digest = atomic_write_bytes(png, png_bytes(img, software))
        manifest.record(FINAL, png, digest, inputs=identity)
        done += 1
        seconds = time.perf_counter() - t0
        log.debug("final render: frame %d in %.1f s", i, seconds)
        if progress:
            progress(done, total, seconds)
    return pngs


# --------------------------------------------------------------------------------------------------
# video, and the whole stage


def write_final_video(
    out_dir: str | os.PathLike, fps: float = 25.0, frames: Sequence[Path] | None = None
) -> Path:
    """Encode ``frames`` (the PNGs just rendered or kept, in frame order; None: every
    ``OUT/final/frame_N.png``, by frame number) to ``OUT/final.mp4``, as
    :func:`vfbubbles.viz.video.write_video` does the previews (H.264, yuv420p, even sides,
    through a temporary file renamed into place).

    Raises:
        RuntimeError: there are no final frames.
        ValueError: ``fps`` is not > 0.
    """
    from vfbubbles.viz.video import encode_video

    out_dir = Path(out_dir)
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"final video: fps must be > 0, got {fps}")
    if frames is None:
        frames = [p for _, p in frame_files(out_dir / FINAL, PNG)]
    frames = list(frames)
    if not frames:
        raise RuntimeError(
            f"final video: no frames in {out_dir / FINAL} (vfbubbles render --final)"
        )
    return encode_video(frames, out_dir / FINAL_VIDEO, fps)


def _render_table(
    out: Path, camera: dict | None, settings: Settings | None
) -> tuple[Camera, str | None, Settings]:
    """The camera, up axis and settings of a ``[render]`` table; None: ``OUT/render.json``
    (saved by a scene run) where it is there, else automatic.

    Of the view keys (:mod:`vfbubbles.viz.views`) the final render takes ``thin`` (the paper's
    Fig. 6 renders one bubble in 30); ``clip`` is not applied (a cut liquid surface is no longer
    closed, so what is inside and outside the liquid, and with it the refraction, is lost) and
    ``colour`` is the previews' only (bubbles are air here).
    """
    from vfbubbles.io.runfolder import RENDER_JSON
    from vfbubbles.viz.camera import camera_from_dict

    if camera is None and (out / RENDER_JSON).exists():
        camera = json.loads((out / RENDER_JSON).read_text())
    table = dict(camera or {})
    up = table.pop("up", None)
    view = view_from_dict(table, f"{out}: render")
    if view.clip is not None:
        log.info("final render: the view's clip plane is left out (a cut liquid would not refract "
                 "as liquid); the whole scene is rendered")  # fmt: skip
    settings = dataclasses.replace(settings or Settings(), thin=view.thin)
    return camera_from_dict(table, f"{out}: render"), up, settings


def final_frame(
    out: str | os.PathLike,
    index: int,
    camera: dict | None = None,
    settings: Settings | None = None,
    denoise: str = "auto",
    variant: str = "auto",
) -> np.ndarray:
    """Render one frame of a run folder finally and return the picture (no file is written).

    Args:
        out: The run folder.
        index: Frame index (``OUT/bubbles/frame_NNNNNN.ply`` must exist).
        camera: A ``[render]`` table (camera keys, ``up``, ``thin``); None: ``OUT/render.json``,
            else automatic.
        settings: Size, samples, path length, seed; None: the defaults (``thin`` is the
            table's).
        denoise: Denoiser (:func:`choose_denoiser`).
        variant: Mitsuba variant (:func:`load_mitsuba`).

    Returns:
        uint8 sRGB picture, ``(height, width, 3)``.
    """
    from vfbubbles.viz.run_inputs import obstacles_of_run

    out = Path(out)
    cam, up, settings = _render_table(out, camera, settings)
    ply = out / BUBBLES / frame_name(index, PLY)
    if not ply.is_file():
        raise FileNotFoundError(f"final render: no bubble file {ply}")
    obstacles = obstacles_of_run(out)
    lo, hi = domain_box(out, None, obstacles, [ply])
    cam = fit_camera(lo, hi, cam, up, settings.size[0] / settings.size[1])
    mi, chosen = load_mitsuba(variant)
    which = choose_denoiser(denoise, chosen)
    geometry = read_geometry(out, index, obstacle_triangles(obstacles), settings.thin)
    return render_geometry(mi, geometry, cam, lo, hi, settings, which)


def final_outputs(
    out: str | os.PathLike,
    camera: dict | None = None,
    settings: Settings | None = None,
    frames: Sequence[int] | None = None,
    last: int | None = None,
    denoise: str = "auto",
    variant: str = "auto",
    fps: float = 25.0,
    force: bool = False,
    progress: Progress | None = None,
) -> dict[str, Path]:
    """The final frames and their video of a run folder, holding the folder's lock.

    Args:
        out: The run folder (``bubbles/`` written).
        camera: A ``[render]`` table (camera keys, ``up``, ``thin``); None: the one a scene run
            saved in ``OUT/render.json``, else automatic.
        settings: Size, samples, path length, seed; None: the defaults (``thin`` is the
            table's).
        frames: Frame indices; None: all.
        last: Only the last this many frames.
        denoise: Denoiser (:func:`choose_denoiser`).
        variant: Mitsuba variant (:func:`load_mitsuba`).
        fps: Video frames per second.
        force: Render frames that are up to date too.
        progress: ``(done, total, seconds)`` callback.

    Returns:
        ``final`` (the folder) and ``final_video`` paths.

    Raises:
        FileNotFoundError: no such run folder or no ``bubbles/`` in it.
    """
    from vfbubbles.viz.run_inputs import obstacles_of_run
    from vfbubbles.workflow.run_modes import run_session

    out = Path(out)
    if not (out / BUBBLES).is_dir():
        raise FileNotFoundError(
            f"{out}: no {BUBBLES}/ folder; run 'vfbubbles bubbles' or 'simulate' first"
        )
    cam, up, settings = _render_table(out, camera, settings)
    with run_session(out) as folder:
        pngs = render_final_frames(folder.path, cam, up, settings, frames, last, denoise, variant,
                                   obstacles_of_run(folder.path), progress, force)  # fmt: skip
        # the video of the frames asked for: not older final frames of another selection
        video = write_final_video(folder.path, fps, pngs)
        return {"final": folder.path / FINAL, "final_video": video}


__all__ = [
    "DEMO_FRAMES",
    "DEMO_SIZE",
    "DENOISERS",
    "SAMPLES",
    "VARIANTS",
    "RendererMissing",
    "Settings",
    "choose_denoiser",
    "final_frame",
    "final_outputs",
    "load_mitsuba",
    "render_final_frames",
    "render_geometry",
    "to_mitsuba",
    "write_final_video",
]
