"""The camera of the frame pictures: the axes of a view, a camera table, the automatic 3/4 view.

Pure NumPy (no pyvista): what ``vfbubbles render``, the scene settings and the renderer share.

- :func:`view_axes`: the (horizontal, depth, up) world axes of a view, up the longest side;
- :class:`Camera` and :func:`camera_from_dict`: a camera from a scene's ``[render]`` table;
- :func:`fit_camera`: the None fields of a camera filled for a domain box (the whole box in view).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfbubbles.viz.views import FINAL_KEYS, VIEW_KEYS

#: Names of the world axes.
AXIS_NAMES = ("x", "y", "z")
#: Keys of a camera table (``up`` is the renderer's, checked here so a whole table validates).
CAMERA_KEYS = ("position", "focal_point", "view_up", "zoom", "up")
#: Every key of a ``[render]`` table: the camera's, the view's and the final render's (checked by
#: ``viz.views``).
RENDER_KEYS = CAMERA_KEYS + VIEW_KEYS + FINAL_KEYS
#: Default picture size, pixels (width, height).
SIZE = (1280, 720)
#: Vertical view angle of the camera, degrees (VTK's default).
VIEW_ANGLE = 30.0
#: Automatic camera: azimuth from the -depth axis towards +horizontal, and elevation, degrees.
AUTO_AZIMUTH = 35.0
AUTO_ELEVATION = 22.0
#: Automatic camera: extra room around the domain (1.0: the box touches the picture's edges).
AUTO_MARGIN = 1.06
#: Two directions count as parallel when ``|a x b| <= PARALLEL_TOL |a| |b|``.
PARALLEL_TOL = 1e-9


#: Sides of a domain within this relative difference count as equally long (``view_axes``).
EQUAL_SIDES_RTOL = 1e-3


def view_axes(up: str | None, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int]:
    """World axes (horizontal, depth, up) of a view of the domain ``lo`` .. ``hi``.

    ``up`` names the vertical axis (``"x"``, ``"y"`` or ``"z"``); None picks the longest side of
    the domain (columns and tanks are taller than wide: OpenFOAM tutorials have y up, our scenes
    z up), the last of equally long ones (a square 2D case such as damBreak, x and y equal and z
    one cell thin, has y up: x is never up in the data we know). The horizontal axis is the
    first of the other two, the depth the second.
    """
    if up is None:
        size = np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64)
        u = int(np.flatnonzero(size >= size.max() * (1 - EQUAL_SIDES_RTOL))[-1])
    elif up in AXIS_NAMES:
        u = AXIS_NAMES.index(up)
    else:
        raise ValueError(f"up = {up!r}: expected one of {list(AXIS_NAMES)} or None")
    h, d = (a for a in range(3) if a != u)
    return h, d, u


@dataclass(frozen=True)
class Camera:
    """A camera; None fields are chosen automatically from the domain box (see :func:`fit_camera`).

    Attributes:
        position: Eye position, m; None: the automatic 3/4 view direction, at the distance that
            shows the whole domain.
        focal_point: Point looked at, m; None: the centre of the domain.
        view_up: Up direction of the picture; None: the up axis of the scene.
        zoom: Zoom factor applied last (> 1 narrows the view angle).
    """

    position: tuple[float, float, float] | None = None
    focal_point: tuple[float, float, float] | None = None
    view_up: tuple[float, float, float] | None = None
    zoom: float = 1.0


def camera_from_dict(d: Mapping[str, Any] | None, where: str = "camera") -> Camera:
    """A :class:`Camera` from a settings table (a scene's ``[render]`` table).

    Keys: ``position``, ``focal_point``, ``view_up`` (3 numbers each, m), ``zoom`` (a number > 0),
    all optional. ``up`` (``"x"``, ``"y"`` or ``"z"``) is checked and otherwise ignored here: it is
    the ``up`` argument of :func:`render_frames`, accepted so that a whole ``[render]`` table
    validates. The view keys (``thin``, ``clip``, ``colour``, ``speed_max``) are accepted and
    left to :func:`vfbubbles.viz.views.view_from_dict`.

    Args:
        d: The table; None or empty gives the automatic camera.
        where: What the table is, for error messages (e.g. ``"scene.toml: render"``).

    Returns:
        The camera.

    Raises:
        ValueError: an unknown key, a wrong type or value; the message starts with ``where`` and
            names the key.
    """
    if d is None:
        return Camera()
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: expected a table, got {type(d).__name__}")
    for key in d:
        if key not in RENDER_KEYS:
            raise ValueError(f"{where}: unknown key {key!r}; expected some of {list(RENDER_KEYS)}")
    vec = {k: vec3(d[k], f"{where}.{k}") for k in ("position", "focal_point", "view_up") if k in d}
    zoom = d.get("zoom", 1.0)
    if isinstance(zoom, bool) or not isinstance(zoom, int | float) or not math.isfinite(zoom):
        raise ValueError(f"{where}.zoom = {zoom!r}: expected a number > 0")
    if zoom <= 0:
        raise ValueError(f"{where}.zoom = {zoom!r}: expected a number > 0")
    up = d.get("up")
    if up is not None and up not in AXIS_NAMES:
        raise ValueError(f"{where}.up = {up!r}: expected one of {list(AXIS_NAMES)}")
    if "view_up" in vec and np.linalg.norm(vec["view_up"]) == 0:
        raise ValueError(f"{where}.view_up = {list(vec['view_up'])}: must not be zero")
    if "position" in vec and "focal_point" in vec:
        view = np.subtract(vec["focal_point"], vec["position"])
        if np.linalg.norm(view) == 0:
            raise ValueError(f"{where}: position and focal_point are the same point")
        if "view_up" in vec and parallel(view, vec["view_up"]):
            raise ValueError(f"{where}: view_up is parallel to the view direction")
    return Camera(**vec, zoom=float(zoom))


def vec3(value: Any, where: str) -> tuple[float, float, float]:
    """``value`` as 3 floats, or ValueError naming ``where`` (e.g. ``"scene.toml: render.zoom"``)."""
    ok = (
        isinstance(value, list | tuple)
        and len(value) == 3
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        and all(math.isfinite(v) for v in value)
    )
    if not ok:
        raise ValueError(
            f"{where} = {value!r}: expected 3 finite numbers (m), e.g. [0.5, -1.0, 0.8]"
        )
    return (float(value[0]), float(value[1]), float(value[2]))


def parallel(a: Sequence[float], b: Sequence[float]) -> bool:
    """Whether the 3-vectors ``a`` and ``b`` are parallel (or one is zero), to ``PARALLEL_TOL``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return bool(
        np.linalg.norm(np.cross(a, b)) <= PARALLEL_TOL * np.linalg.norm(a) * np.linalg.norm(b)
    )


def fit_camera(
    lo: Sequence[float],
    hi: Sequence[float],
    camera: Camera | None = None,
    up: str | None = None,
    aspect: float = SIZE[0] / SIZE[1],
    view_angle: float = VIEW_ANGLE,
) -> Camera:
    """Fill the None fields of ``camera`` for the domain box ``[lo, hi]``.

    The automatic view looks at the centre of the box from the front (the low side of the depth
    axis, see :func:`view_axes`), turned ``AUTO_AZIMUTH`` towards the horizontal
    axis and raised ``AUTO_ELEVATION`` above it: a 3/4 view. Without a position, the eye is on that
    line (or on the line from the given focal point) at the smallest distance at which all eight box
    corners are inside the picture, plus ``AUTO_MARGIN``.

    Args:
        lo: Lower corner of the domain, m.
        hi: Upper corner, m.
        camera: Given fields; None: all automatic.
        up: Up axis (``"x"``, ``"y"``, ``"z"``); None: the longest side of the box.
        aspect: Picture width / height.
        view_angle: Vertical view angle, degrees.

    Returns:
        A camera with every field set.
    """
    camera = camera or Camera()
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    h, d, u = view_axes(up, lo, hi)
    eh, ed, eu = np.eye(3)[h], np.eye(3)[d], np.eye(3)[u]
    centre = 0.5 * (lo + hi)
    focal = centre if camera.focal_point is None else np.asarray(camera.focal_point, dtype=float)
    if camera.position is not None:
        position = np.asarray(camera.position, dtype=np.float64)
        direction = position - focal
        if np.linalg.norm(direction) == 0:
            raise ValueError(f"camera: position {camera.position} is the focal point")
        direction /= np.linalg.norm(direction)
    else:
        az, el = math.radians(AUTO_AZIMUTH), math.radians(AUTO_ELEVATION)
        direction = math.cos(el) * (math.sin(az) * eh - math.cos(az) * ed) + math.sin(el) * eu
        position = None
    view_up = eu if camera.view_up is None else np.asarray(camera.view_up, dtype=np.float64)
    if parallel(direction, view_up):
        view_up = ed if camera.view_up is None else eu
        if parallel(direction, view_up):
            view_up = eh
    if position is None:
        # eye = focal + dist * direction; picture axes: right, up' (orthogonal to direction)
        right = np.cross(-direction, view_up)
        right /= np.linalg.norm(right)
        vup = np.cross(right, -direction)
        corners = (
            np.array(
                [[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]
            )
            - focal
        )
        tv = math.tan(math.radians(view_angle) / 2.0)
        th = tv * aspect
        x, y, z = corners @ right, corners @ vup, corners @ direction
        dist = float(np.max(np.maximum(z + np.abs(y) / tv, z + np.abs(x) / th)))
        span = float(np.linalg.norm(hi - lo))
        dist = AUTO_MARGIN * max(dist, 1e-6 * span, 1e-9)
        position = focal + dist * direction
    return Camera(
        position=_tuple3(position),
        focal_point=_tuple3(focal),
        view_up=_tuple3(view_up),
        zoom=camera.zoom,
    )


def _tuple3(a: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector as a tuple of Python floats."""
    return (float(a[0]), float(a[1]), float(a[2]))
