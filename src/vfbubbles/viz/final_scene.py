"""The scene of a final (physically based) frame, as plain data: what :mod:`final_render` hands
to Mitsuba 3, and what the tests read.

Pure NumPy (no Mitsuba): :func:`scene_spec` turns one frame of a run (bubbles, liquid surface,
foam, obstacles), the camera and the settings into a dict in the shape of a Mitsuba scene
dictionary, in which every triangle mesh is a :class:`MeshSpec` (arrays, the BSDF as a plugin
dict) and every transform a 4 x 4 NumPy matrix; :func:`vfbubbles.viz.final_render.to_mitsuba`
makes the Mitsuba objects of them.

The materials (``dielectric``: the interface between two media of indices ``int_ior`` inside and
``ext_ior`` outside, the inside being where the normals point away from):

- the liquid surface: liquid (``LIQUID_IOR``) inside, air outside. Its normals point from the
  liquid into the gas, so the large bubbles, its cavities, are air inside the liquid with no
  special case;
- a bubble inside the liquid: air (``AIR_IOR``) inside, liquid outside; each interface is labelled
  with the media on its two sides, which is what nested dielectrics need (the renderer keeps no
  stack of media: a ray entering the liquid and then a bubble crosses 1 -> 1.33, then
  1.33 -> 1);
- a bubble outside the liquid (above the surface, in the spray): a soap bubble in air, a thin
  film (``thindielectric``, ``FILM_IOR``): it reflects and transmits without bending the ray;
- the foam membranes: thin films as well (a film between two bubbles has air on both sides);
- obstacles and the floor: diffuse (the floor a checkerboard, so that refraction shows).

The light is an environment map made here (:func:`sky_radiance`: a sky gradient over a darker
ground, brighter towards the zenith; no file is read or fetched), turned so that its up is the
picture's up, and the floor lies below the domain on that side.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfbubbles.geometry.foam import icosphere
from vfbubbles.viz.camera import VIEW_ANGLE, Camera

#: Refractive index of the liquid (water, soap solution) and of the gas (air).
LIQUID_IOR = 1.33
AIR_IOR = 1.0
#: Refractive index of a soap film (a thin film of the liquid).
FILM_IOR = LIQUID_IOR
#: Light through the liquid surface is scaled by this at each crossing: a faint blue that
#: stands in for the liquid's absorption (a participating medium costs a volumetric path
#: tracer) and lets the clear liquid read against the floor.
LIQUID_TINT = (0.88, 0.95, 1.0)
#: Path length: dielectric paths bounce many times (in and out of each bubble, total internal
#: reflection in the liquid); a path cut short is black, so too few bounces darken bubbles.
#: Measured at 640 x 360, 32 samples: the dense pipe flow (40,000 bubbles) is 13% brighter with
#: 48 than with 24 (the whiteness of a dense bubbly liquid is light that bounced many times)
#: for 14% more time; the soap scene does not change (and costs the same).
MAX_DEPTH = 48
#: Russian roulette from this depth on (unbiased; it ends the long paths cheaply).
RR_DEPTH = 10
#: Floor: reflectance of the two checker colours and the checker squares per domain span.
FLOOR_REFLECTANCE = ((0.72, 0.66, 0.56), (0.34, 0.31, 0.27))
FLOOR_CHECKS_PER_SPAN = 4.0
#: Floor: half-size in domain spans (large enough to reach far into the picture), and its gap
#: below the domain as a fraction of the span (the liquid must not touch it face to face).
FLOOR_HALF_SPANS = 12.0
FLOOR_GAP = 1e-3
#: Obstacles: diffuse reflectance.
OBSTACLE_REFLECTANCE = (0.55, 0.55, 0.55)
#: The sky: radiance (linear RGB) at the zenith, at the horizon and of the ground below it.
SKY_ZENITH = (0.55, 0.75, 1.25)
SKY_HORIZON = (1.05, 1.05, 1.05)
SKY_GROUND = (0.22, 0.21, 0.20)
#: Sky exponent of the gradient (< 1: the horizon's white stays close to the horizon).
SKY_EXPONENT = 0.45
#: Environment map resolution (latitude-longitude, width = 2 x height); the sky is smooth.
SKY_HEIGHT = 64
#: Bubble spheres: the icosphere subdivisions by the bubble's radius in pixels (at the focal
#: distance): (largest radius in pixels, subdivisions); larger ones get ``SPHERE_MAX_SUB``.
#: With the exact radial normals, 20 triangles shade as a sphere below 2 pixels.
SPHERE_LOD = ((2.0, 0), (6.0, 1), (20.0, 2))
SPHERE_MAX_SUB = 3

#: Keys of the shapes in the scene dict.
LIQUID = "liquid"
BUBBLES_IN_LIQUID = "bubbles_in_liquid"
BUBBLES_IN_AIR = "bubbles_in_air"
FOAM = "foam"
OBSTACLES = "obstacles"
FLOOR = "floor"
SKY = "sky"


@dataclass(frozen=True)
class Settings:
    """How a final frame is rendered.

    Attributes:
        size: Picture (width, height), pixels.
        samples: Samples per pixel.
        max_depth: Longest path, bounces (``MAX_DEPTH``).
        seed: Seed of the sampler (the same each frame: the noise does not crawl in a video).
        thin: Draw one small bubble in ``thin``, those with ``id % thin == 0`` (the ``[render]``
            table's ``thin``, :func:`vfbubbles.viz.views.thinned`); 1: all.
    """

    size: tuple[int, int] = (1280, 720)
    samples: int = 64
    max_depth: int = MAX_DEPTH
    seed: int = 0
    thin: int = 1


@dataclass
class MeshSpec:
    """A triangle mesh of the scene with its material.

    Attributes:
        vertices: ``(m, 3)`` float positions, m.
        faces: ``(k, 3)`` int vertex indices, counter-clockwise seen from outside.
        bsdf: The material, a Mitsuba plugin dict (``{"type": "dielectric", ...}``).
        normals: ``(m, 3)`` unit vertex normals, or None: ``smooth`` says which.
        smooth: Without ``normals``: True for normals averaged from the faces, False for the
            faces' own (flat).
    """

    vertices: np.ndarray
    faces: np.ndarray
    bsdf: dict
    normals: np.ndarray | None = None
    smooth: bool = False


@dataclass
class FrameGeometry:
    """What one frame puts in the scene.

    Attributes:
        centres: ``(n, 3)`` bubble centres, m.
        radii: ``(n,)`` bubble radii, m.
        ids: ``(n,)`` bubble ids.
        surface: Liquid surface ``(vertices (m, 3), faces (k, 3))``, or None.
        foam: Foam membranes ``(vertices, faces, face bubble_id (k,))``, or None.
        obstacles: Obstacle triangles ``(vertices, faces)`` (outward normals), or None.
    """

    centres: np.ndarray
    radii: np.ndarray
    ids: np.ndarray
    surface: tuple[np.ndarray, np.ndarray] | None = None
    foam: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    obstacles: tuple[np.ndarray, np.ndarray] | None = None


# --------------------------------------------------------------------------------------------------
# materials


def dielectric(int_ior: float, ext_ior: float, tint: Sequence[float] | None = None) -> dict:
    """A smooth dielectric interface: index ``int_ior`` inside (behind the normal), ``ext_ior``
    outside; ``tint`` (linear RGB, 0..1) scales the light transmitted through it."""
    d = {"type": "dielectric", "int_ior": float(int_ior), "ext_ior": float(ext_ior)}
    if tint is not None:
        d["specular_transmittance"] = {"type": "rgb", "value": [float(c) for c in tint]}
    return d


def thin_film(ior: float = FILM_IOR, ext_ior: float = AIR_IOR) -> dict:
    """A thin dielectric film of index ``ior`` in a medium of index ``ext_ior`` (no bending)."""
    return {"type": "thindielectric", "int_ior": float(ior), "ext_ior": float(ext_ior)}


def diffuse(rgb: Sequence[float]) -> dict:
    """A diffuse material of reflectance ``rgb`` (linear, 0..1)."""
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [float(c) for c in rgb]}}


LIQUID_BSDF = dielectric(LIQUID_IOR, AIR_IOR, LIQUID_TINT)
BUBBLE_BSDF = dielectric(AIR_IOR, LIQUID_IOR)
FILM_BSDF = thin_film()


# --------------------------------------------------------------------------------------------------
# spheres


def sphere_subdivisions(radius_px: float) -> int:
    """Icosphere subdivisions for a bubble of ``radius_px`` pixels (``SPHERE_LOD``)."""
    for most, sub in SPHERE_LOD:
        if radius_px <= most:
            return sub
    return SPHERE_MAX_SUB


def sphere_mesh(
    centres: np.ndarray, radii: np.ndarray, radius_px: np.ndarray, bsdf: dict
) -> MeshSpec:
    """One mesh of many spheres, each an icosphere with exact radial normals.

    One mesh of triangles renders faster than thousands of Mitsuba ``sphere`` shapes (measured
    on 2 cores, 640 x 360, 16 samples: 10,000 bubbles 16 s against 33-47 s, 1,000 9 s against
    12-14 s), and the radial normals shade even an icosahedron as a sphere.

    Args:
        centres: ``(n, 3)`` centres, m.
        radii: ``(n,)`` radii, m.
        radius_px: ``(n,)`` radii in pixels, for the level of detail (``SPHERE_LOD``).
        bsdf: The spheres' material.

    Returns:
        The mesh (empty arrays for no sphere).
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    subs = np.array([sphere_subdivisions(float(r)) for r in np.asarray(radius_px).reshape(-1)])
    vs, fs, ns = [], [], []
    offset = 0
    for sub in np.unique(subs):  # one unit icosphere per level; numpy does the copies
        sel = np.flatnonzero(subs == sub)
        uv, uf = icosphere(int(sub))
        v = (uv[None] * radii[sel, None, None] + centres[sel, None, :]).reshape(-1, 3)
        f = (uf[None] + offset + len(uv) * np.arange(sel.size)[:, None, None]).reshape(-1, 3)
        vs.append(v)
        fs.append(f)
        ns.append(np.broadcast_to(uv, (sel.size, *uv.shape)).reshape(-1, 3))
        offset += len(v)
    if not vs:
        empty = np.zeros((0, 3))
        return MeshSpec(empty, np.zeros((0, 3), dtype=np.int64), bsdf, empty)
    return MeshSpec(np.concatenate(vs), np.concatenate(fs), bsdf, np.concatenate(ns))


# --------------------------------------------------------------------------------------------------
# camera, floor, sky


def picture_up(camera: Camera) -> tuple[int, float]:
    """The world axis closest to the camera's up direction and its sign: where the sky is and
    which side of the domain the floor lies under (the picture's up, not necessarily gravity's:
    the pipe scene lies on its side)."""
    up = np.asarray(camera.view_up, dtype=np.float64)
    view = np.subtract(camera.focal_point, camera.position)
    view = view / np.linalg.norm(view)
    up = up - np.dot(up, view) * view  # the picture's up, orthogonal to the view
    axis = int(np.argmax(np.abs(up)))
    return axis, float(np.sign(up[axis]) or 1.0)


def frame_matrix(x: np.ndarray, y: np.ndarray, z: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """The 4 x 4 matrix that maps the local axes to ``x``, ``y``, ``z`` and 0 to ``origin``."""
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, origin
    return m


def up_frame(axis: int, sign: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A right-handed frame ``(a, b, up)`` whose third axis is ``sign`` times world ``axis``."""
    up = np.zeros(3)
    up[axis] = sign
    a = np.zeros(3)
    a[(axis + 1) % 3] = 1.0
    b = np.cross(up, a)
    return a, b, up


def floor_spec(lo: np.ndarray, hi: np.ndarray, axis: int, sign: float) -> dict:
    """The floor: a checkered diffuse square under the domain ``lo`` .. ``hi`` (m), facing up
    (``sign`` times world ``axis``), ``FLOOR_GAP`` spans below it."""
    span = float(np.linalg.norm(np.subtract(hi, lo)))
    a, b, up = up_frame(axis, sign)
    centre = 0.5 * (np.asarray(lo, dtype=np.float64) + np.asarray(hi, dtype=np.float64))
    centre[axis] = (lo[axis] if sign > 0 else hi[axis]) - sign * FLOOR_GAP * span
    half = FLOOR_HALF_SPANS * span
    # Mitsuba's rectangle spans [-1, 1]^2 in its local xy plane, normal +z
    to_world = frame_matrix(half * a, half * b, up, centre)
    checks = 2.0 * FLOOR_HALF_SPANS * FLOOR_CHECKS_PER_SPAN
    return {
        "type": "rectangle",
        "to_world": to_world,
        "bsdf": {
            "type": "diffuse",
            "reflectance": {
                "type": "checkerboard",
                "color0": {"type": "rgb", "value": list(FLOOR_REFLECTANCE[0])},
                "color1": {"type": "rgb", "value": list(FLOOR_REFLECTANCE[1])},
                "to_uv": np.diag([checks / 2.0, checks / 2.0, 1.0, 1.0]),
            },
        },
    }


def sky_radiance(cos_up: np.ndarray) -> np.ndarray:
    """Radiance (linear RGB) of the sky in directions of ``cos_up`` (the cosine of the angle
    to the up direction): the horizon's white to the zenith's blue above, the ground below.

    Args:
        cos_up: Any shape, in [-1, 1].

    Returns:
        ``cos_up.shape + (3,)`` float32.
    """
    c = np.asarray(cos_up, dtype=np.float64)[..., None]
    t = np.clip(c, 0.0, 1.0) ** SKY_EXPONENT
    sky = (1.0 - t) * np.asarray(SKY_HORIZON) + t * np.asarray(SKY_ZENITH)
    # the ground darkens quickly below the horizon (no hard edge: a hard one aliases)
    g = np.clip(-c / 0.05, 0.0, 1.0)
    return ((1.0 - g) * sky + g * np.asarray(SKY_GROUND)).astype(np.float32)


def sky_bitmap(height: int = SKY_HEIGHT) -> np.ndarray:
    """The sky as a latitude-longitude map in Mitsuba's environment frame (+y up; row 0 the
    zenith): ``(height, 2 height, 3)`` float32 linear RGB. It depends on the elevation only, so
    the map's azimuth convention does not matter."""
    theta = (np.arange(height) + 0.5) / height * math.pi
    rows = sky_radiance(np.cos(theta))
    return np.ascontiguousarray(np.broadcast_to(rows[:, None, :], (height, 2 * height, 3)))


def sky_spec(axis: int, sign: float) -> dict:
    """The environment light: :func:`sky_bitmap` turned so its up (+y) is ``sign`` times world
    ``axis``."""
    a, b, up = up_frame(axis, sign)
    # local (x, y, z) -> (a, up, -b) keeps the frame right-handed (a x up = -b)
    return {
        "type": "envmap",
        "bitmap": sky_bitmap(),
        "to_world": frame_matrix(a, up, -b, np.zeros(3)),
    }


def sensor_spec(camera: Camera, settings: Settings) -> dict:
    """A perspective camera as the preview's (:mod:`vfbubbles.viz.camera`): VTK's vertical view
    angle ``VIEW_ANGLE`` divided by the zoom (VTK's ``Zoom`` divides the angle).

    Args:
        camera: A camera with every field set (:func:`vfbubbles.viz.camera.fit_camera`).
        settings: Picture size and samples.
    """
    w, h = settings.size
    return {
        "type": "perspective",
        "fov_axis": "y",
        "fov": VIEW_ANGLE / camera.zoom,
        "look_at": (camera.position, camera.focal_point, camera.view_up),
        "film": {
            "type": "hdrfilm",
            "width": int(w),
            "height": int(h),
            # the box filter keeps each sample in its own pixel: no splat onto neighbours
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
        },
        "sampler": {"type": "independent", "sample_count": int(settings.samples)},
    }


def metres_per_pixel(camera: Camera, height: int) -> float:
    """Size of a pixel at the focal distance, m (``height`` pixels span the view angle)."""
    dist = float(np.linalg.norm(np.subtract(camera.position, camera.focal_point)))
    return 2.0 * dist * math.tan(math.radians(VIEW_ANGLE / camera.zoom) / 2.0) / height


# --------------------------------------------------------------------------------------------------
# the scene


def scene_spec(
    geometry: FrameGeometry,
    camera: Camera,
    lo: Sequence[float],
    hi: Sequence[float],
    settings: Settings,
    in_liquid: np.ndarray | None = None,
) -> dict[str, Any]:
    """The Mitsuba scene of one frame, as plain data (see the module's text).

    Args:
        geometry: The frame's bubbles and meshes.
        camera: The camera, every field set.
        lo: Lower corner of the domain, m.
        hi: Upper corner of the domain, m.
        settings: Size, samples, path length.
        in_liquid: ``(n,)`` bool: whether each bubble is inside the liquid; None: all are (the
            frame has no liquid surface; the bubble model puts bubbles in liquid).

    Returns:
        A dict in the shape of a Mitsuba scene dict; meshes are :class:`MeshSpec`.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    axis, sign = picture_up(camera)
    spec: dict[str, Any] = {
        "type": "scene",
        "integrator": {
            "type": "path",
            "max_depth": int(settings.max_depth),
            "rr_depth": min(RR_DEPTH, int(settings.max_depth)),
        },
        "sensor": sensor_spec(camera, settings),
        SKY: sky_spec(axis, sign),
        FLOOR: floor_spec(lo, hi, axis, sign),
    }
    n = geometry.radii.size
    keep = np.ones(n, dtype=bool)
    if geometry.foam is not None and len(geometry.foam[1]):
        fv, ff, owner = geometry.foam
        # a foam bubble is drawn as its membranes, not its sphere (as in the previews)
        keep &= ~np.isin(geometry.ids, np.asarray(owner))
        spec[FOAM] = MeshSpec(fv, ff, FILM_BSDF, smooth=False)
    inside = np.ones(n, dtype=bool) if in_liquid is None else np.asarray(in_liquid, dtype=bool)
    radius_px = geometry.radii / metres_per_pixel(camera, settings.size[1])
    for key, sel, bsdf in ((BUBBLES_IN_LIQUID, keep & inside, BUBBLE_BSDF),
                           (BUBBLES_IN_AIR, keep & ~inside, FILM_BSDF)):  # fmt: skip
        if sel.any():
            spec[key] = sphere_mesh(
                geometry.centres[sel], geometry.radii[sel], radius_px[sel], bsdf
            )
    if geometry.surface is not None and len(geometry.surface[1]):
        spec[LIQUID] = MeshSpec(*geometry.surface, LIQUID_BSDF, smooth=True)
    if geometry.obstacles is not None and len(geometry.obstacles[1]):
        spec[OBSTACLES] = MeshSpec(*geometry.obstacles, diffuse(OBSTACLE_REFLECTANCE))
    return spec


def shape_iors(spec: Mapping[str, Any]) -> dict[str, tuple[str, float, float]]:
    """``{shape key: (bsdf type, int_ior, ext_ior)}`` of the dielectric shapes of a scene spec
    (what the tests check)."""
    out = {}
    for key, value in spec.items():
        bsdf = value.bsdf if isinstance(value, MeshSpec) else None
        if bsdf is not None and "int_ior" in bsdf:
            out[key] = (bsdf["type"], bsdf["int_ior"], bsdf["ext_ior"])
    return out
