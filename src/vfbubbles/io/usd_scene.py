"""What the run's USD stage holds besides the data: axes, camera, lights and materials.

:mod:`vfbubbles.io.usd` writes the bubbles and meshes; this module gives it

- :func:`up_rotation`: the rotation that stands the simulation up in the stage's up axis (a
  Z-up simulation in a Y-up stage: ``(x, y, z) -> (x, z, -y)``); its entries are 0 and +-1, so
  rotated float32 coordinates are exact;
- :func:`define_camera`: a ``UsdGeom.Camera`` for the view of the preview pictures
  (:mod:`vfbubbles.viz.camera`: the same position, focal point, up and vertical view angle);
- :func:`define_lights`: a ``UsdLux.DomeLight`` (sky) and a ``UsdLux.DistantLight`` (sun from
  above, over the camera's shoulder);
- :data:`LOOKS` and :func:`define_material`: one ``UsdPreviewSurface`` material per look, with
  the physical intent (transmission, index of refraction, thin film) also recorded on the
  material prim as ``userProperties:vfbubbles:*`` attributes, because no ``UsdPreviewSurface``
  input reaches a Principled BSDF's transmission in Blender's importer (Blender 5.0: ``opacity``
  becomes Alpha, ``ior`` IOR, nothing becomes Transmission). Blender imports those attributes as
  custom properties of the material; :mod:`vfbubbles.io.usd_blender` turns them into the
  Principled BSDF's inputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade

from vfbubbles.viz.camera import AXIS_NAMES, SIZE, VIEW_ANGLE, Camera

__all__ = [
    "CAMERA_PATH",
    "LOOKS",
    "USER_PREFIX",
    "Look",
    "define_camera",
    "define_lights",
    "define_material",
    "rotate",
    "up_rotation",
]

#: Up axes a USD stage can declare.
STAGE_UP_AXES = ("Y", "Z")
CAMERA_PATH = "/World/Camera"
DOME_PATH = "/World/Lights/Sky"
SUN_PATH = "/World/Lights/Sun"
#: Namespace of the attributes Blender imports as custom properties (its ``USER`` mode too).
USER_PREFIX = "userProperties:vfbubbles:"

#: Film width of the camera, in the stage's tenths of a unit (USD's convention for apertures
#: and focal length); only the ratios matter (the view angle), 36 reads as a full-frame back.
FILM_WIDTH = 36.0
#: Near and far clipping planes, as fractions / multiples of the eye's distance to the focal
#: point plus the domain's diagonal (everything in the domain lies between them).
NEAR_FRACTION = 1e-3
FAR_SPANS = 10.0
#: Sky (dome) and sun (distant light) intensity and colour; the sun's angular diameter (the
#: real sun's, degrees). Blender 5.0 imports a dome light's intensity as the world's background
#: strength and a distant light's, times 4, as the sun's strength (W/m^2): 1 gives a 4 W/m^2 sun.
SKY_INTENSITY = 0.6
SKY_COLOR = (0.80, 0.88, 1.00)
SUN_INTENSITY = 1.0
SUN_COLOR = (1.00, 0.97, 0.92)
SUN_ANGLE = 0.53
#: The sun's direction: down the up axis by this many parts for each part along the view.
SUN_STEEPNESS = 2.0

#: Index of refraction of water, and of air relative to water (a bubble's surface seen from the
#: liquid around it: renderers take a surface's IOR relative to the medium its normal leaves).
WATER_IOR = 1.33
AIR_IN_WATER_IOR = 1.0 / WATER_IOR
#: A soap film's thickness (nm, in the visible range: iridescent) and its liquid's IOR.
FILM_THICKNESS_NM = 500.0


@dataclass(frozen=True)
class Look:
    """A material's appearance.

    Attributes:
        color: Linear RGB base colour (the ``diffuseColor``; the tint of what is transmitted).
        opacity: ``UsdPreviewSurface`` opacity: what renderers without transmission show (Blender's
            importer: the Principled BSDF's Alpha; Storm: alpha blending).
        ior: Index of refraction of the surface, relative to the medium outside it.
        roughness: Microfacet roughness, 0 (mirror) to 1.
        transmission: Fraction of the light transmitted by refraction (1: clear dielectric).
        film_thickness_nm: Thin film on the surface, nm (0: none); a free-standing film
            (``ior`` 1) is a soap membrane.
        film_ior: Index of refraction of that film.
    """

    color: tuple[float, float, float]
    opacity: float
    ior: float
    roughness: float
    transmission: float
    film_thickness_nm: float = 0.0
    film_ior: float = WATER_IOR


#: The looks of the stage: bubbles are air in water (their IOR relative to the liquid that
#: surrounds them, so a refracting liquid surface and the bubbles inside it render right
#: together), the liquid surface water against air (large bubbles are inner components of that
#: mesh, normals into the gas, so they get the same material right), the foam a soap film.
LOOKS = {
    "bubble_small": Look((0.55, 0.80, 1.00), 0.3, AIR_IN_WATER_IOR, 0.0, 1.0),
    "bubble_medium": Look((0.20, 0.55, 0.95), 0.3, AIR_IN_WATER_IOR, 0.0, 1.0),
    "bubble_large": Look((0.05, 0.25, 0.75), 0.3, AIR_IN_WATER_IOR, 0.0, 1.0),
    "liquid": Look((0.10, 0.35, 0.60), 0.4, WATER_IOR, 0.02, 1.0),
    "foam": Look((0.92, 0.95, 0.97), 0.3, 1.0, 0.0, 1.0, FILM_THICKNESS_NM, WATER_IOR),
}


def up_rotation(data_up: str, stage_up: str) -> np.ndarray:
    """The rotation that takes the simulation's vertical axis onto the stage's up axis.

    A quarter turn about the third axis (right-handed, so handedness and winding are kept):
    ``data_up="z"``, ``stage_up="Y"`` gives ``(x, y, z) -> (x, z, -y)``, the inverse
    ``(x, y, z) -> (x, -z, y)``; the same axis gives the identity.

    Args:
        data_up: The simulation's vertical axis, ``"x"``, ``"y"`` or ``"z"`` (any case).
        stage_up: The stage's up axis, ``"Y"`` or ``"Z"`` (any case).

    Returns:
        (3, 3) float64 matrix ``R`` of 0 and +-1: a column vector ``v`` goes to ``R @ v``.

    Raises:
        ValueError: An axis that is not one of those.
    """
    d, s = data_up.lower(), stage_up.upper()
    if d not in AXIS_NAMES:
        raise ValueError(f"data_up must be one of {list(AXIS_NAMES)}, got {data_up!r}")
    if s not in STAGE_UP_AXES:
        raise ValueError(f"up_axis must be 'Y' or 'Z', got {stage_up!r}")
    ed, es = np.eye(3)[AXIS_NAMES.index(d)], np.eye(3)[AXIS_NAMES.index(s.lower())]
    if d == s.lower():
        return np.eye(3)
    k = np.cross(ed, es)  # a unit axis: ed and es are orthogonal unit vectors
    # Rodrigues at 90 degrees: R v = (k . v) k + k x v
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.outer(k, k) + cross


def rotate(rows: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Row vectors ``rows`` (n, 3) rotated by ``rotation`` (:func:`up_rotation`), same dtype;
    exact, the matrix being a signed permutation."""
    a = np.asarray(rows)
    if np.array_equal(rotation, np.eye(3)):
        return a
    return (a @ rotation.T.astype(a.dtype, copy=False)).astype(a.dtype, copy=False)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _frame_matrix(eye: np.ndarray, forward: np.ndarray, up: np.ndarray) -> Gf.Matrix4d:
    """Local-to-world matrix of a prim at ``eye`` whose -Z looks along ``forward`` with +Y
    towards ``up`` (USD's camera and distant-light convention; row vectors)."""
    f = _unit(forward)
    r = _unit(np.cross(f, up))
    u = np.cross(r, f)
    rows = [[*r, 0.0], [*u, 0.0], [*(-f), 0.0], [*eye, 1.0]]
    return Gf.Matrix4d([[float(x) for x in row] for row in rows])


def define_camera(
    stage: Usd.Stage,
    camera: Camera,
    rotation: np.ndarray,
    span: float,
    aspect: float = SIZE[0] / SIZE[1],
) -> UsdGeom.Camera:
    """The stage's camera at :data:`CAMERA_PATH`: the view of the preview pictures.

    Args:
        stage: The stage being written.
        camera: A camera with every field set (:func:`vfbubbles.viz.camera.fit_camera`), in the
            simulation's coordinates.
        rotation: :func:`up_rotation` of the stage (the camera turns with the data).
        span: Diagonal of the domain, m (the clipping range covers it).
        aspect: Picture width / height (the film back's shape).

    Returns:
        The camera: perspective, transform authored once (it does not move), vertical view
        angle ``VIEW_ANGLE / zoom`` as VTK zooms the pictures.
    """
    eye, focal, up = (
        rotation @ np.asarray(v, dtype=np.float64)
        for v in (camera.position, camera.focal_point, camera.view_up)
    )
    cam = UsdGeom.Camera.Define(stage, CAMERA_PATH)
    cam.AddTransformOp().Set(_frame_matrix(eye, focal - eye, up))
    cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    height = FILM_WIDTH / aspect
    angle = math.radians(VIEW_ANGLE / camera.zoom)
    cam.CreateHorizontalApertureAttr(FILM_WIDTH)
    cam.CreateVerticalApertureAttr(height)
    cam.CreateFocalLengthAttr(height / (2.0 * math.tan(angle / 2.0)))
    dist = float(np.linalg.norm(focal - eye))
    cam.CreateFocusDistanceAttr(dist)
    cam.CreateClippingRangeAttr(Gf.Vec2f(NEAR_FRACTION * dist, dist + FAR_SPANS * span))
    return cam


def define_lights(stage: Usd.Stage, camera: Camera, rotation: np.ndarray) -> None:
    """A sky (``DomeLight``) and a sun (``DistantLight``) at :data:`DOME_PATH`, :data:`SUN_PATH`.

    The sun shines down the stage's up axis and along the camera's view (from behind and
    above the camera), so the side the camera sees is lit.

    Args:
        stage: The stage being written.
        camera: The camera (every field set), simulation coordinates.
        rotation: :func:`up_rotation` of the stage.
    """
    UsdGeom.Scope.Define(stage, "/World/Lights")
    sky = UsdLux.DomeLight.Define(stage, DOME_PATH)
    sky.CreateIntensityAttr(SKY_INTENSITY)
    sky.CreateColorAttr(Gf.Vec3f(*SKY_COLOR))
    sun = UsdLux.DistantLight.Define(stage, SUN_PATH)
    sun.CreateIntensityAttr(SUN_INTENSITY)
    sun.CreateColorAttr(Gf.Vec3f(*SUN_COLOR))
    sun.CreateAngleAttr(SUN_ANGLE)
    up = np.eye(3)[1 if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y else 2]
    view = rotation @ np.subtract(camera.focal_point, camera.position)
    level = view - np.dot(view, up) * up  # the view's horizontal part
    if np.linalg.norm(level) <= 1e-9 * np.linalg.norm(view):  # looking straight down or up
        level = np.roll(up, 1)
    direction = _unit(level) - SUN_STEEPNESS * up
    sun.AddTransformOp().Set(_frame_matrix(np.zeros(3), direction, up))


def define_material(stage: Usd.Stage, path: str, look: Look) -> UsdShade.Material:
    """A ``UsdPreviewSurface`` material for ``look``, with its physical intent as attributes.

    The shader has ``diffuseColor``, ``roughness``, ``opacity`` and ``ior`` (what every
    ``UsdPreviewSurface`` reader understands); the material prim gets
    ``userProperties:vfbubbles:transmission``, ``ior``, ``roughness``, ``filmThickness`` (nm)
    and ``filmIor`` (float), which Blender imports as the material's custom properties and
    :func:`vfbubbles.io.usd_blender.apply_materials` maps to the Principled BSDF.

    Args:
        stage: The stage being written.
        path: The material's prim path.
        look: Its appearance.

    Returns:
        The material (its ``surface`` output connected).
    """
    mat = UsdShade.Material.Define(stage, path)
    sh = UsdShade.Shader.Define(stage, f"{path}/PreviewSurface")
    sh.CreateIdAttr("UsdPreviewSurface")
    inputs: Sequence[tuple[str, Sdf.ValueTypeName, object]] = (
        ("diffuseColor", Sdf.ValueTypeNames.Color3f, Gf.Vec3f(*look.color)),
        ("roughness", Sdf.ValueTypeNames.Float, look.roughness),
        ("opacity", Sdf.ValueTypeNames.Float, look.opacity),
        ("ior", Sdf.ValueTypeNames.Float, look.ior),
    )
    for name, type_name, value in inputs:
        sh.CreateInput(name, type_name).Set(value)
    mat.CreateSurfaceOutput().ConnectToSource(sh.ConnectableAPI(), "surface")
    prim = mat.GetPrim()
    physical = {
        "transmission": look.transmission,
        "ior": look.ior,
        "roughness": look.roughness,
        "filmThickness": look.film_thickness_nm,
        "filmIor": look.film_ior,
    }
    for name, value in physical.items():
        attr = prim.CreateAttribute(USER_PREFIX + name, Sdf.ValueTypeNames.Float, custom=True)
        attr.Set(float(value))
    return mat
