"""3D pictures of a run: every frame drawn headless with pyvista (VTK, off-screen EGL).

Each picture shows, in one perspective view of the domain:

- the bubbles of ``OUT/bubbles/frame_NNNNNN.ply`` as shaded spheres of their true radius, coloured
  by kind (``KIND_COLOURS``: small yellow, medium orange, large magenta; ``OTHER_COLOUR`` grey);
- the liquid surface ``OUT/surfaces/frame_NNNNNN.ply`` (when there is one), translucent blue with
  specular highlights and more opaque where it is seen edge-on, so that the bubbles inside the
  liquid show through it and its shape still reads;
- the foam ``OUT/foam/frame_NNNNNN.ply`` (when there is one): the clipped bubble membranes are
  drawn, opaque and coloured by their bubble's kind, **instead of** the spheres of the bubbles they
  belong to (face field ``bubble_id``); the other bubbles stay spheres;
- obstacles (solid cells, or any mesh) as an opaque grey surface, and the domain box outline;
- a caption (frame, time, number of bubbles) and a legend with the number of bubbles of each kind.

Spheres are drawn as sphere impostors: one camera-facing square per bubble (VTK's
``vtkPointGaussianMapper``, ``style="points_gaussian"``) whose half-size is the bubble's radius,
with a fragment shader that cuts the disc and shades it as a sphere (diffuse plus a highlight).
Measured on the 2-core build machine (Mesa llvmpipe, 1280 x 720, 100k bubbles, the same view):
0.24 s per frame for the impostors against 1.7 s for glyphs of a 6 x 5 sphere and 7 s for a
10 x 8 one, which is why impostors are used. Their depth is that of the bubble centre (two
overlapping bubbles cut each other along a flat disc, invisible at these sizes). Radii are drawn at
least ``MIN_RADIUS_PX`` pixels (at the focal distance) so that sub-pixel bubbles stay visible.
Multisampling is off (``MULTI_SAMPLES``): pyvista's default of 8 samples costs 2.5 times the time
on software GL. A whole frame (read, draw, PNG) takes about 0.45 s for 100k bubbles and 0.7 s for
190k at 1280 x 720 on that machine (shared, load ~5), plus about 1 s once per call to start.

The liquid surface is drawn without depth peeling (which can hang or crawl on software GL): the
surface is one colour, and "over" blending of equal colours and opacity does not depend on the
order, so the unsorted translucent triangles still read as one smooth translucent skin. The
obstacles are pushed back in depth (polygon offset) where the surface lies on their faces.

One off-screen ``pyvista.Plotter`` draws all the frames of a call (:class:`FrameRenderer`); the
per-frame data replaces the data of the same actors. Outputs: ``OUT/frames/frame_NNNNNN.png``
(written atomically; a PNG at least as new as all of its inputs is kept unless ``force``); the
video is :func:`vfbubbles.video.write_video` of those frames.

Headless use needs an EGL-capable VTK (the PyPI wheels are) and an EGL driver (Mesa:
``libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1``). ``VTK_DEFAULT_OPENGL_WINDOW`` is set to
``vtkEGLRenderWindow`` before pyvista is imported, unless already set.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.frames import UniformGrid
from vfbubbles.io.ply import atomic_write_bytes, frame_name, read_bubbles_ply, read_mesh_ply
from vfbubbles.viz.video import bubble_extent, ply_files, view_axes

if TYPE_CHECKING:
    import pyvista as pv

# headless: pick VTK's EGL window before pyvista / VTK create any render window
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

log = logging.getLogger("vfbubbles")

#: Colour (RGB, 0..1) of each bubble kind: small yellow (blue would vanish in the blue liquid),
#: medium orange, large magenta; other kinds (none are expected in bubble files) are grey.
KIND_COLOURS: dict[int, tuple[float, float, float]] = {
    BubbleKind.SMALL: (0.98, 0.82, 0.10),  # yellow
    BubbleKind.MEDIUM: (0.90, 0.38, 0.00),  # orange
    BubbleKind.LARGE: (0.80, 0.15, 0.55),  # magenta
}
OTHER_COLOUR = (0.35, 0.35, 0.35)
#: Liquid surface: colour, opacity and specular shading.
LIQUID_COLOUR = (0.30, 0.62, 0.92)
LIQUID_OPACITY = 0.3
LIQUID_SPECULAR = 0.7
LIQUID_SPECULAR_POWER = 40.0
#: Obstacles (opaque) and the domain box outline.
OBSTACLE_COLOUR = (0.62, 0.62, 0.62)
OUTLINE_COLOUR = (0.25, 0.25, 0.25)
#: Background: bottom and top of a vertical gradient.
BACKGROUND = ((0.97, 0.97, 0.98), (0.80, 0.85, 0.90))
TEXT_COLOUR = (0.1, 0.1, 0.1)
#: Default picture size, pixels (width, height).
SIZE = (1280, 720)
#: Multisampling (anti-aliasing) samples per pixel; 0: none (8 costs 2.5x the time on llvmpipe).
MULTI_SAMPLES = 0
#: Vertical view angle of the camera, degrees (VTK's default).
VIEW_ANGLE = 30.0
#: Smallest drawn bubble radius, pixels at the focal distance.
MIN_RADIUS_PX = 0.75
#: Automatic camera: azimuth from the -depth axis towards +horizontal, and elevation, degrees.
AUTO_AZIMUTH = 35.0
AUTO_ELEVATION = 22.0
#: Automatic camera: extra room around the domain (1.0: the box touches the picture's edges).
AUTO_MARGIN = 1.06

#: Fragment shader of a bubble impostor: offsetVCVSOutput is the position in the square, -1..1.
#: Cut the disc, shade it as a sphere lit from the upper left front (view coordinates).
_SPHERE_SPLAT = """//VTK::Color::Impl
float dist2 = dot(offsetVCVSOutput.xy, offsetVCVSOutput.xy);
if (dist2 > 1.0) { discard; }
vec3 sphereN = vec3(offsetVCVSOutput.xy, sqrt(1.0 - dist2));
vec3 sphereL = normalize(vec3(-0.4, 0.5, 0.77));
float sphereD = max(dot(sphereN, sphereL), 0.0);
float sphereS = pow(max(dot(reflect(-sphereL, sphereN), vec3(0.0, 0.0, 1.0)), 0.0), 24.0);
diffuseColor = diffuseColor * (0.3 + 0.7 * sphereD) + vec3(0.45 * sphereS);
ambientColor = vec3(0.0);
"""

#: Fragment shader addition of the liquid surface: opacity grows towards grazing view angles.
_FRESNEL = """//VTK::Light::Impl
  {
    vec3 fresnelV = normalize(-vertexVC.xyz);
    float fresnelC = 1.0 - abs(dot(normalVCVSOutput, fresnelV));
    gl_FragData[0].a = max(gl_FragData[0].a, opacity + (1.0 - opacity) * 0.8 * pow(fresnelC, 4.0));
  }
"""

_AXIS_NAMES = ("x", "y", "z")
_CAMERA_KEYS = ("position", "focal_point", "view_up", "zoom", "up")

Progress = Callable[[int, int], None]


# --------------------------------------------------------------------------------------------------
# camera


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
    validates.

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
        if key not in _CAMERA_KEYS:
            raise ValueError(f"{where}: unknown key {key!r}; expected some of {list(_CAMERA_KEYS)}")
    vec = {k: _vec3(d[k], f"{where}.{k}") for k in ("position", "focal_point", "view_up") if k in d}
    zoom = d.get("zoom", 1.0)
    if isinstance(zoom, bool) or not isinstance(zoom, int | float) or not math.isfinite(zoom):
        raise ValueError(f"{where}.zoom = {zoom!r}: expected a number > 0")
    if zoom <= 0:
        raise ValueError(f"{where}.zoom = {zoom!r}: expected a number > 0")
    up = d.get("up")
    if up is not None and up not in _AXIS_NAMES:
        raise ValueError(f"{where}.up = {up!r}: expected one of {list(_AXIS_NAMES)}")
    if "view_up" in vec and np.linalg.norm(vec["view_up"]) == 0:
        raise ValueError(f"{where}.view_up = {list(vec['view_up'])}: must not be zero")
    if "position" in vec and "focal_point" in vec:
        view = np.subtract(vec["focal_point"], vec["position"])
        if np.linalg.norm(view) == 0:
            raise ValueError(f"{where}: position and focal_point are the same point")
        if "view_up" in vec and _parallel(view, vec["view_up"]):
            raise ValueError(f"{where}: view_up is parallel to the view direction")
    return Camera(**vec, zoom=float(zoom))


def _vec3(value: Any, where: str) -> tuple[float, float, float]:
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


def _parallel(a: np.ndarray, b: Sequence[float]) -> bool:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return bool(np.linalg.norm(np.cross(a, b)) <= 1e-9 * np.linalg.norm(a) * np.linalg.norm(b))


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
    axis, see :func:`vfbubbles.video.view_axes`), turned ``AUTO_AZIMUTH`` towards the horizontal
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
    if _parallel(direction, view_up):
        view_up = ed if camera.view_up is None else eu
        if _parallel(direction, view_up):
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
    return (float(a[0]), float(a[1]), float(a[2]))


# --------------------------------------------------------------------------------------------------
# inputs


def _run_source(out_dir: Path):
    """The source of a run (``run.json``'s ``source``), opened; None when it is not there."""
    from vfbubbles.core.frames import FrameError
    from vfbubbles.io.cache import FrameCache, is_cache
    from vfbubbles.io.readers import open_source

    try:
        source = json.loads((out_dir / "run.json").read_text())["source"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    try:
        return FrameCache.open(source) if is_cache(source) else open_source(source)
    except (FrameError, OSError, ValueError) as e:
        log.warning(
            "render: cannot open the run's source %s (%s); no obstacles or domain", source, e
        )
        return None


def domain_of_run(out_dir: str | os.PathLike) -> UniformGrid | None:
    """The grid of the source a run was made from (``OUT/run.json``), when it is still there."""
    src = _run_source(Path(out_dir))
    return None if src is None else getattr(src, "grid", None)


def obstacles_of_run(out_dir: str | os.PathLike) -> tuple[UniformGrid, np.ndarray] | None:
    """The solid cells of a run's source (first frame), for :func:`render_frames`' ``obstacles``.

    Args:
        out_dir: Run folder holding ``run.json``.

    Returns:
        ``(grid, cell_solid)`` (bool ``grid.shape``), or None when the source is gone, has no grid
        or no solid cell.
    """
    src = _run_source(Path(out_dir))
    grid = None if src is None else getattr(src, "grid", None)
    if grid is None or getattr(src, "kind", "grid") != "grid":  # particle data: no solid cells
        return None
    try:
        indices = np.asarray(src.indices)
        solid = src.frame(int(indices[0])).cell_solid if indices.size else None
    except (AttributeError, IndexError, OSError, ValueError) as e:
        log.warning("render: cannot read the solid cells of the run's source (%s)", e)
        return None
    if solid is None or not np.any(solid):
        return None
    return grid, np.asarray(solid, dtype=bool)


def obstacle_mesh(grid: UniformGrid, solid: np.ndarray) -> pv.PolyData:
    """The boundary of the solid cells of ``grid``: one quad per face between a solid cell and a
    fluid cell or the outside, wound so that its normal points out of the solid.

    Args:
        grid: The grid.
        solid: Bool per cell, ``grid.shape``.

    Returns:
        The surface (no points when there is no solid cell).

    Raises:
        ValueError: ``solid`` does not have the grid's shape.
    """
    import pyvista as pv

    solid = np.asarray(solid, dtype=bool)
    if solid.shape != grid.shape:
        raise ValueError(
            f"obstacles: solid has shape {solid.shape}, expected the grid's {grid.shape}"
        )
    if not solid.any():
        return pv.PolyData()
    n = np.asarray(grid.shape)
    quads = []
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        pad = [(0, 0)] * 3
        pad[a] = (1, 1)
        s = np.pad(solid, pad)
        lower = np.take(s, np.arange(n[a] + 1), axis=a)  # the cell below each plane of faces
        upper = np.take(s, np.arange(1, n[a] + 2), axis=a)
        for out_up, mask in ((True, lower & ~upper), (False, upper & ~lower)):
            base = np.argwhere(mask)  # point index of the face's low corner
            if base.size == 0:
                continue
            eb, ec = np.eye(3, dtype=np.int64)[b], np.eye(3, dtype=np.int64)[c]
            corners = [base, base + eb, base + eb + ec, base + ec]  # counter-clockwise around +a
            quads.append(np.stack(corners if out_up else corners[::-1], axis=1))
    q = np.concatenate(quads)  # (k, 4, 3) point indices
    flat = np.ravel_multi_index(q.reshape(-1, 3).T, tuple(n + 1))
    ids, inverse = np.unique(flat, return_inverse=True)
    points = grid.origin + np.column_stack(np.unravel_index(ids, tuple(n + 1))) * grid.cell_size
    cells = np.empty((q.shape[0], 5), dtype=np.int64)
    cells[:, 0] = 4
    cells[:, 1:] = inverse.reshape(-1, 4)
    return pv.PolyData(points.astype(np.float64), faces=cells.ravel())


def _polydata(v: np.ndarray, f: np.ndarray) -> pv.PolyData:
    import pyvista as pv

    cells = np.empty((f.shape[0], 4), dtype=np.int64)
    cells[:, 0] = 3
    cells[:, 1:] = f
    return pv.PolyData(np.asarray(v, dtype=np.float64), faces=cells.ravel())


# --------------------------------------------------------------------------------------------------
# drawing


class FrameRenderer:
    """One off-screen plotter that draws frame after frame of one run (same box and camera).

    Args:
        lo: Lower corner of the domain box, m.
        hi: Upper corner, m.
        camera: The camera; None fields are automatic (:func:`fit_camera`).
        up: Up axis of the automatic camera; None: the longest side of the box.
        size: Picture size, pixels (width, height).
        obstacles: Solid cells ``(grid, bool mask)`` or a pyvista mesh, drawn opaque grey.
    """

    def __init__(
        self,
        lo: Sequence[float],
        hi: Sequence[float],
        camera: Camera | None = None,
        up: str | None = None,
        size: tuple[int, int] = SIZE,
        obstacles: Any = None,
    ) -> None:
        import pyvista as pv

        self._pv = pv
        w, h = (int(size[0]), int(size[1]))
        if w < 16 or h < 16:
            raise ValueError(f"render: size must be at least 16 x 16 pixels, got {size}")
        self.size = (w, h)
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        self.camera = fit_camera(self.lo, self.hi, camera, up, w / h)
        # no multisampling: pyvista's default (8 samples) makes software GL 2.5x slower
        p = pv.Plotter(off_screen=True, window_size=[w, h])
        p.ren_win.SetMultiSamples(MULTI_SAMPLES)  # before the first render creates the buffers
        self.plotter = p
        p.set_background(BACKGROUND[0], top=BACKGROUND[1])
        p.disable_depth_peeling()

        p.add_mesh(
            pv.Box(
                bounds=(self.lo[0], self.hi[0], self.lo[1], self.hi[1], self.lo[2], self.hi[2])
            ).outline(),
            color=OUTLINE_COLOUR,
            line_width=1.5,
            lighting=False,
        )
        mesh = self._obstacle_mesh(obstacles)
        self.has_obstacles = mesh is not None and mesh.n_points > 0
        if self.has_obstacles:
            actor = p.add_mesh(
                mesh,
                color=OBSTACLE_COLOUR,
                smooth_shading=False,
                ambient=0.25,
                diffuse=0.75,
                specular=0.1,
            )
            # the liquid surface lies on the faces of solid cells it wets: push the obstacle back
            # in depth so that the two do not fight (the surface is drawn over it)
            actor.mapper.SetResolveCoincidentTopologyToPolygonOffset()
            actor.mapper.SetRelativeCoincidentTopologyPolygonOffsetParameters(2.0, 8.0)

        # bubbles: impostor spheres (placeholder data, replaced per frame)
        self._bubbles = pv.PolyData(np.zeros((1, 3), dtype=np.float32))
        self._bubbles["radius"] = np.ones(1, dtype=np.float32)
        self._bubbles["rgb"] = np.zeros((1, 3), dtype=np.uint8)
        self._bubble_actor = p.add_mesh(
            self._bubbles,
            style="points_gaussian",
            scalars="rgb",
            rgb=True,
            emissive=False,
            show_scalar_bar=False,
        )
        self._bubble_actor.mapper.scale_array = "radius"
        self._bubble_actor.mapper.SetSplatShaderCode(_SPHERE_SPLAT)
        self._bubble_actor.prop.opacity = 1.0
        # the mapper says "translucent" (it blends Gaussian splats by default); these are opaque
        # spheres, drawn in the opaque pass before the translucent liquid surface
        self._bubble_actor.SetForceOpaque(True)

        # foam membranes: opaque, coloured per face by the owning bubble's kind
        self._foam = self._placeholder_mesh()
        self._foam.cell_data["rgb"] = np.zeros((1, 3), dtype=np.uint8)
        self._foam_actor = p.add_mesh(
            self._foam,
            scalars="rgb",
            rgb=True,
            show_scalar_bar=False,
            specular=0.4,
            specular_power=30.0,
        )

        # liquid surface: translucent, specular
        self._surface = self._placeholder_mesh()
        self._surface_actor = p.add_mesh(
            self._surface,
            color=LIQUID_COLOUR,
            opacity=LIQUID_OPACITY,
            ambient=0.15,
            diffuse=0.7,
            specular=LIQUID_SPECULAR,
            specular_power=LIQUID_SPECULAR_POWER,
        )
        # more opaque where the surface is seen edge-on (Fresnel-like), so its shape reads
        self._surface_actor.GetShaderProperty().AddFragmentShaderReplacement(
            "//VTK::Light::Impl", True, _FRESNEL, False
        )
        self._caption = p.add_text("", position="upper_left", font_size=11, color=TEXT_COLOUR)
        self._legend_key: tuple | None = None
        self._legend_actor: Any = None

        cam = self.camera
        p.camera.position = cam.position
        p.camera.focal_point = cam.focal_point
        p.camera.up = cam.view_up
        p.camera.view_angle = VIEW_ANGLE
        if cam.zoom != 1.0:
            p.camera.zoom(cam.zoom)
        p.reset_camera_clipping_range()
        dist = float(np.linalg.norm(np.subtract(cam.position, cam.focal_point)))
        #: metres per pixel at the focal distance
        self._m_per_px = 2.0 * dist * math.tan(math.radians(VIEW_ANGLE) / 2.0) / cam.zoom / h

    def _placeholder_mesh(self) -> pv.PolyData:
        return _polydata(np.zeros((3, 3)) + self.lo, np.array([[0, 1, 2]]))

    def _obstacle_mesh(self, obstacles: Any) -> pv.PolyData | None:
        pv = self._pv
        if obstacles is None:
            return None
        if isinstance(obstacles, pv.DataSet):
            mesh = obstacles if isinstance(obstacles, pv.PolyData) else obstacles.extract_surface()
            return mesh
        try:
            grid, solid = obstacles
        except (TypeError, ValueError):
            raise TypeError(
                "render: obstacles must be (UniformGrid, bool cell mask) or a pyvista mesh, got "
                f"{type(obstacles).__name__}"
            ) from None
        return obstacle_mesh(grid, solid)

    def close(self) -> None:
        """Free the plotter and its GL context."""
        self.plotter.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def draw(
        self,
        bubbles: Mapping[str, np.ndarray],
        time: float | None = None,
        index: int | None = None,
        surface: tuple[np.ndarray, np.ndarray] | None = None,
        foam: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Draw one frame.

        Args:
            bubbles: Bubble columns (:func:`vfbubbles.writers.read_bubbles_ply`): ``x y z radius
                kind`` at least, ``id`` when ``foam`` is given.
            time: Frame time, s, for the caption.
            index: Frame index, for the caption.
            surface: Liquid surface ``(vertices (m, 3), faces (k, 3))``, or None.
            foam: Foam membranes ``(vertices, faces, face bubble_id)``, or None; those bubbles are
                drawn as their membranes instead of spheres.

        Returns:
            The picture, uint8 RGB, shape (height, width, 3).
        """
        pos = np.column_stack([np.asarray(bubbles[a], dtype=np.float32) for a in _AXIS_NAMES])
        radius = np.asarray(bubbles["radius"], dtype=np.float32).reshape(-1)
        kind = np.asarray(bubbles["kind"], dtype=np.int64).reshape(-1)
        counts = {k: int(np.count_nonzero(kind == k)) for k in BubbleKind}
        n_other = int(kind.size - sum(counts.values()))
        table = np.array([KIND_COLOURS.get(k, OTHER_COLOUR) for k in range(3)] + [OTHER_COLOUR])
        slot = np.where((kind >= 0) & (kind < 3), kind, 3)
        rgb = np.rint(255 * table[slot]).astype(np.uint8).reshape(-1, 3)

        n_foam = 0
        keep = np.ones(kind.size, dtype=bool)
        if foam is not None and len(foam[1]):
            fv, ff, owner = foam
            owner = np.asarray(owner, dtype=np.int64)
            ids = np.asarray(bubbles["id"], dtype=np.int64)
            # each face takes the colour of its bubble's kind (grey for an id not in the frame)
            face_rgb = np.empty((ff.shape[0], 3), dtype=np.uint8)
            face_rgb[:] = np.rint(255 * np.asarray(OTHER_COLOUR))
            if ids.size:
                order = np.argsort(ids, kind="stable")
                at = np.minimum(np.searchsorted(ids[order], owner), ids.size - 1)
                found = ids[order][at] == owner
                face_rgb[found] = rgb[order[at[found]]]
            keep = ~np.isin(ids, owner)
            mesh = _polydata(fv, ff)
            mesh.cell_data["rgb"] = face_rgb
            mesh = mesh.compute_normals(
                cell_normals=False,
                split_vertices=True,
                feature_angle=50.0,
                consistent_normals=False,
            )
            self._foam.copy_from(mesh)
            self._foam_actor.visibility = True
            n_foam = int(np.count_nonzero(~keep))
        else:
            self._foam_actor.visibility = False

        n = int(np.count_nonzero(keep))
        if n:
            sel = slice(None) if n == kind.size else keep
            pd = self._pv.PolyData(np.ascontiguousarray(pos[sel]))
            pd["radius"] = np.maximum(radius[sel], np.float32(MIN_RADIUS_PX * self._m_per_px))
            pd["rgb"] = rgb[sel]
            self._bubbles.copy_from(pd)
            self._bubble_actor.visibility = True
        else:
            self._bubble_actor.visibility = False

        if surface is not None and len(surface[1]):
            mesh = _polydata(*surface).compute_normals(
                cell_normals=False, split_vertices=False, consistent_normals=False
            )
            self._surface.copy_from(mesh)
            self._surface_actor.visibility = True
        else:
            self._surface_actor.visibility = False

        head = "frame" if index is None else f"frame {index}"
        if time is not None:
            head += f"    t = {time:.4f} s"
        total = int(kind.size)
        head += f"\n{total:,} bubbles" + (f" ({n_foam:,} as foam)" if n_foam else "")
        self._caption.SetText(2, head)  # 2: upper left corner of the corner annotation
        self._legend(counts, n_other, self._surface_actor.visibility)

        p = self.plotter
        p.reset_camera_clipping_range()
        p.render()
        img = p.screenshot(return_img=True)
        return np.ascontiguousarray(img[:, :, :3])

    def _legend(self, counts: dict[int, int], n_other: int, liquid: bool) -> None:
        """Legend: one entry per bubble kind with its count, liquid surface, obstacles.

        The legend actor is made again only when its entries change (not their counts: those are
        set in place), because adding a legend renders the scene.
        """
        entries = [(BubbleKind(k).label, KIND_COLOURS[k], counts[k]) for k in BubbleKind]
        if n_other:
            entries.append(("other", OTHER_COLOUR, n_other))
        if liquid:
            entries.append(("liquid surface", LIQUID_COLOUR, None))
        if self.has_obstacles:
            entries.append(("obstacle", OBSTACLE_COLOUR, None))
        labels = [name if n is None else f"{name} {n:,}" for name, _, n in entries]
        key = tuple(name for name, _, _ in entries)
        if key != self._legend_key:
            self._legend_key = key
            self._legend_actor = self.plotter.add_legend(
                labels=[
                    [label, colour] for label, (_, colour, _) in zip(labels, entries, strict=True)
                ],
                bcolor=(1.0, 1.0, 1.0),
                border=False,
                loc="upper right",
                face="circle",
                size=(0.17, 0.045 * len(entries)),
            )
        else:
            for i, label in enumerate(labels):
                self._legend_actor.SetEntryString(i, label)


# --------------------------------------------------------------------------------------------------
# frames


def _inputs(out_dir: Path, index: int) -> dict[str, Path]:
    """The input files of one frame that exist: ``bubbles``, ``surfaces``, ``foam``."""
    name = frame_name(index, "ply")
    found = {}
    for folder in ("bubbles", "surfaces", "foam"):
        p = out_dir / folder / name
        if p.is_file():
            found[folder] = p
    return found


def _up_to_date(png: Path, inputs: Iterable[Path]) -> bool:
    """The PNG exists and is at least as new as every input."""
    try:
        t = png.stat().st_mtime_ns
        return all(t >= p.stat().st_mtime_ns for p in inputs)
    except FileNotFoundError:
        return False


def _box(
    out_dir: Path,
    domain: UniformGrid | tuple[Sequence[float], Sequence[float]] | None,
    obstacles: Any,
    plys: list[Path],
) -> tuple[np.ndarray, np.ndarray]:
    """Domain box: ``domain``, else the obstacles' grid, else the run's source grid, else the box
    around the bubbles of ``plys`` (and an obstacle mesh)."""
    if isinstance(domain, UniformGrid):
        return domain.origin.copy(), domain.upper
    if domain is not None:
        lo, hi = (np.asarray(a, dtype=np.float64).reshape(3) for a in domain)
        if not np.all(hi > lo):
            raise ValueError(f"render: domain upper corner {hi} must be above the lower {lo}")
        return lo, hi
    if (
        isinstance(obstacles, tuple)
        and len(obstacles) == 2
        and isinstance(obstacles[0], UniformGrid)
    ):
        return obstacles[0].origin.copy(), obstacles[0].upper
    grid = domain_of_run(out_dir)
    if grid is not None:
        return grid.origin.copy(), grid.upper
    lo, hi = bubble_extent(plys)
    bounds = getattr(obstacles, "bounds", None)
    if bounds is not None and getattr(obstacles, "n_points", 0):
        b = np.asarray(bounds, dtype=np.float64)
        lo, hi = np.minimum(lo, b[0::2]), np.maximum(hi, b[1::2])
    return lo, hi


def _encode_png(img: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", compress_level=3)
    return buf.getvalue()


def render_frames(
    out_dir: str | os.PathLike,
    camera: Camera | None = None,
    up: str | None = None,
    size: tuple[int, int] = SIZE,
    frames: Iterable[int] | None = None,
    obstacles: Any = None,
    progress: Progress | None = None,
    force: bool = False,
    domain: UniformGrid | tuple[Sequence[float], Sequence[float]] | None = None,
) -> list[Path]:
    """Draw ``OUT/bubbles/frame_*.ply`` (with surfaces and foam) to ``OUT/frames/frame_NNNNNN.png``.

    Args:
        out_dir: Run folder holding ``bubbles/`` (and optionally ``surfaces/``, ``foam/``,
            ``run.json``).
        camera: The camera; None or None fields: automatic (see :func:`fit_camera`).
        up: Up axis (``"x"``, ``"y"``, ``"z"``) of the automatic camera; None: the longest side
            of the domain.
        size: Picture size, pixels (width, height).
        frames: Frame indices to draw; None: every bubble file.
        obstacles: ``(grid, bool cell mask)`` or a pyvista mesh, drawn opaque grey; None: none
            (:func:`obstacles_of_run` reads them from the run's source).
        progress: Called with ``(done, total)`` after each frame (kept frames included).
        force: Draw every frame, also those whose PNG is newer than its inputs.
        domain: Domain box, a grid or ``(lo, hi)``; None: the obstacles' grid, else the grid of
            the run's source (``run.json``), else the box around the bubbles of the frames.

    Returns:
        The PNG of every selected frame (drawn now or kept), in frame order.

    Raises:
        FileNotFoundError: no ``OUT/bubbles`` folder, or a requested frame has no bubble file.
    """
    out_dir = Path(out_dir)
    plys = dict(ply_files(out_dir))
    if frames is None:
        indices = sorted(plys)
    else:
        indices = [int(i) for i in frames]
        missing = [i for i in indices if i not in plys]
        if missing:
            raise FileNotFoundError(
                f"render: no bubble file for frame(s) {missing[:10]} in {out_dir / 'bubbles'}"
            )
    pngs = [out_dir / "frames" / frame_name(i, "png") for i in indices]
    todo = [
        (i, png)
        for i, png in zip(indices, pngs, strict=True)
        if force or not _up_to_date(png, _inputs(out_dir, i).values())
    ]
    total = len(indices)
    done = total - len(todo)
    if progress and done:
        progress(done, total)
    if not todo:
        return pngs
    lo, hi = _box(out_dir, domain, obstacles, [plys[i] for i in indices])
    with FrameRenderer(lo, hi, camera, up, size, obstacles) as r:
        for i, png in todo:
            atomic_write_bytes(png, _encode_png(_draw_index(r, out_dir, i)))
            done += 1
            if progress:
                progress(done, total)
    return pngs


def _draw_index(r: FrameRenderer, out_dir: Path, index: int) -> np.ndarray:
    files = _inputs(out_dir, index)
    if "bubbles" not in files:
        raise FileNotFoundError(
            f"render: no bubble file {out_dir / 'bubbles' / frame_name(index, 'ply')}"
        )
    cols, time = read_bubbles_ply(files["bubbles"])
    surface = foam = None
    if "surfaces" in files:
        v, f, _ = read_mesh_ply(files["surfaces"])
        surface = (v, f)
    if "foam" in files:
        v, f, fields = read_mesh_ply(files["foam"])
        owner = fields.get("bubble_id")
        if owner is None:
            log.warning("render: %s has no per-face bubble_id; drawn as spheres", files["foam"])
        else:
            foam = (v, f, owner)
    return r.draw(cols, time, index, surface, foam)


def render_frame(
    out_dir: str | os.PathLike,
    index: int,
    camera: Camera | None = None,
    up: str | None = None,
    size: tuple[int, int] = SIZE,
    obstacles: Any = None,
    domain: UniformGrid | tuple[Sequence[float], Sequence[float]] | None = None,
) -> np.ndarray:
    """Draw one frame of a run folder and return the picture (no file is written).

    Args:
        out_dir: Run folder (see :func:`render_frames`).
        index: Frame index (``OUT/bubbles/frame_NNNNNN.ply`` must exist).
        camera: The camera (see :func:`render_frames`).
        up: Up axis of the automatic camera.
        size: Picture size, pixels (width, height).
        obstacles: Obstacles (see :func:`render_frames`).
        domain: Domain box (see :func:`render_frames`).

    Returns:
        uint8 RGB picture, shape (height, width, 3).
    """
    out_dir = Path(out_dir)
    ply = out_dir / "bubbles" / frame_name(index, "ply")
    if not ply.is_file():
        raise FileNotFoundError(f"render: no bubble file {ply}")
    lo, hi = _box(out_dir, domain, obstacles, [ply])
    with FrameRenderer(lo, hi, camera, up, size, obstacles) as r:
        return _draw_index(r, out_dir, index)


__all__ = [
    "KIND_COLOURS",
    "OTHER_COLOUR",
    "Camera",
    "FrameRenderer",
    "camera_from_dict",
    "domain_of_run",
    "fit_camera",
    "obstacle_mesh",
    "obstacles_of_run",
    "render_frame",
    "render_frames",
]
