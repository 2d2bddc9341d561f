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
- the large bubbles ``OUT/large/frame_NNNNNN.ply`` (when there is one): the gas regions inside the
  liquid, opaque in the large kind's colour, pushed back in depth behind the liquid surface's
  cavities they coincide with (the same triangles), so the liquid is drawn over them;
- obstacles (solid cells, or any mesh) as an opaque grey surface, and the domain box outline;
- a caption (frame, time, number of bubbles) and a legend with the number of bubbles of each kind
  (``large``: the large bubbles drawn, one per ``large_id``).

What of a frame is drawn is its :class:`vfbubbles.viz.views.View` (a scene's ``[render]``
``thin``, ``clip``, ``colour``, ``speed_max``): one small bubble in ``thin`` chosen by id (the
paper's Fig. 6, bottom), a cut-away plane in front of which bubbles, foam, liquid surface and
outline are not drawn (obstacles are), and the bubbles coloured by kind or by speed
(``SPEED_RAMP``); the caption says what the view leaves out.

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
(written atomically and recorded in the run folder's manifest; a PNG at least as new as all of
its inputs and with the bytes the manifest records is kept unless ``force``); the
video is :func:`vfbubbles.viz.video.write_video` of those frames. The camera is
:mod:`vfbubbles.viz.camera`'s, the files and box of a run come from :mod:`vfbubbles.viz.run_inputs`
and the obstacle walls from :mod:`vfbubbles.viz.meshes`.

Headless use needs an EGL-capable VTK (the PyPI wheels are) and an EGL driver (Mesa:
``libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1``). ``VTK_DEFAULT_OPENGL_WINDOW`` is set to
``vtkEGLRenderWindow`` before pyvista is imported, unless already set.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.frames import UniformGrid
from vfbubbles.io.ply import atomic_write_bytes
from vfbubbles.io.runfolder import BUBBLES, FRAMES, RunFolder, frame_name
from vfbubbles.viz.camera import (
    AXIS_NAMES,
    SIZE,
    VIEW_ANGLE,
    Camera,
    camera_from_dict,
    fit_camera,
)
from vfbubbles.viz.meshes import obstacle_mesh, polydata
from vfbubbles.viz.run_inputs import (
    PLY,
    PNG,
    bubble_files,
    domain_box,
    domain_of_run,
    frame_up_to_date,
    obstacles_of_run,
    read_frame,
)
from vfbubbles.viz.views import (
    ColourBy,
    View,
    caption_line,
    drawn_bubbles,
    view_from_dict,
    view_to_dict,
)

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
#: Multisampling (anti-aliasing) samples per pixel; 0: none (8 costs 2.5x the time on llvmpipe).
MULTI_SAMPLES = 0
#: Smallest drawn bubble radius, pixels at the focal distance.
MIN_RADIUS_PX = 0.75
#: Foam membranes: edges sharper than this (degrees) are drawn sharp (split normals).
FOAM_FEATURE_ANGLE = 50.0
#: Colour ramp of the bubbles' speed (``colour = "speed"``), stops at 0, 1/4, ... 1 of
#: ``speed_max``: dark violet (slow, still water) through magenta and orange to yellow (fast),
#: a ramp of rising lightness (matplotlib's "plasma") that neither the grey obstacles nor the
#: blue liquid take part in.
SPEED_RAMP: tuple[tuple[float, float, float], ...] = (
    (0.050, 0.030, 0.528),
    (0.494, 0.012, 0.658),
    (0.798, 0.280, 0.470),
    (0.973, 0.585, 0.252),
    (0.940, 0.975, 0.131),
)
#: Legend of the speed colours: entries at these fractions of ``speed_max``.
SPEED_LEGEND = (0.0, 0.5, 1.0)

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

Progress = Callable[[int, int], None]


def speed_rgb(speed: np.ndarray, speed_max: float) -> np.ndarray:
    """The colour of each bubble by its speed: ``(n,)`` m/s to ``(n, 3)`` uint8 RGB on
    ``SPEED_RAMP`` from 0 to ``speed_max`` (faster: the top colour)."""
    t = np.clip(np.asarray(speed, dtype=np.float64).reshape(-1) / speed_max, 0.0, 1.0)
    stops = np.linspace(0.0, 1.0, len(SPEED_RAMP))
    ramp = np.asarray(SPEED_RAMP)
    rgb = np.column_stack([np.interp(t, stops, ramp[:, c]) for c in range(3)])
    return np.rint(255 * rgb).astype(np.uint8).reshape(-1, 3)


def bubble_speed(bubbles: Mapping[str, np.ndarray]) -> np.ndarray:
    """``(n,)`` speed of each bubble, m/s, from its ``vx vy vz`` columns.

    Raises:
        ValueError: the columns have no velocity.
    """
    missing = [c for c in ("vx", "vy", "vz") if c not in bubbles]
    if missing:
        raise ValueError(f"render: colour = 'speed' needs the bubbles' velocity; no {missing}")
    v = np.column_stack([np.asarray(bubbles[c], dtype=np.float64) for c in ("vx", "vy", "vz")])
    return np.linalg.norm(v, axis=1)


def kind_rgb(kind: np.ndarray) -> np.ndarray:
    """The colour of each bubble by its kind: ``(n,)`` int kinds to ``(n, 3)`` uint8 RGB
    (``KIND_COLOURS``, ``OTHER_COLOUR`` for any other kind)."""
    table = np.array([KIND_COLOURS.get(k, OTHER_COLOUR) for k in range(3)] + [OTHER_COLOUR])
    slot = np.where((kind >= 0) & (kind < 3), kind, 3)
    return np.rint(255 * table[slot]).astype(np.uint8).reshape(-1, 3)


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
        view: What of each frame is drawn (thinning, cut-away, colours); None: all, by kind.
    """

    def __init__(
        self,
        lo: Sequence[float],
        hi: Sequence[float],
        camera: Camera | None = None,
        up: str | None = None,
        size: tuple[int, int] = SIZE,
        obstacles: Any = None,
        view: View | None = None,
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
        self.view = View() if view is None else view
        # no multisampling: pyvista's default (8 samples) makes software GL 2.5x slower
        p = pv.Plotter(off_screen=True, window_size=[w, h])
        p.ren_win.SetMultiSamples(MULTI_SAMPLES)  # before the first render creates the buffers
        self.plotter = p
        p.set_background(BACKGROUND[0], top=BACKGROUND[1])
        p.disable_depth_peeling()
        self.has_obstacles = self._add_box_and_obstacles(obstacles)
        self._bubbles, self._bubble_actor = self._add_spheres()
        self._foam, self._foam_actor = self._add_foam()
        self._surface, self._surface_actor = self._add_surface()
        self._large, self._large_actor = self._add_large()
        self._caption = p.add_text("", position="upper_left", font_size=11, color=TEXT_COLOUR)
        self._legend_key: tuple | None = None
        self._legend_actor: Any = None
        #: metres per pixel at the focal distance
        self._m_per_px = self._set_camera(h)

    def _add_box_and_obstacles(self, obstacles: Any) -> bool:
        """The domain box outline and the obstacles; whether there are obstacles to draw."""
        pv, p = self._pv, self.plotter
        outline = pv.Box(
            bounds=(self.lo[0], self.hi[0], self.lo[1], self.hi[1], self.lo[2], self.hi[2])
        ).outline()
        #: the domain's edges as drawn (cut by the view's plane)
        self.outline = clipped(self.view, outline)
        p.add_mesh(
            self.outline,
            color=OUTLINE_COLOUR,
            line_width=1.5,
            lighting=False,
        )
        mesh = obstacles_surface(obstacles)
        #: the obstacles as drawn (never cut away), None without any
        self.obstacles = mesh if mesh is not None and mesh.n_points else None
        if self.obstacles is None:
            return False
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
        return True

    def _add_spheres(self) -> tuple[pv.PolyData, Any]:
        """The bubbles' impostor spheres (placeholder data, replaced per frame): mesh, actor."""
        bubbles = self._pv.PolyData(np.zeros((1, 3), dtype=np.float32))
        bubbles["radius"] = np.ones(1, dtype=np.float32)
        bubbles["rgb"] = np.zeros((1, 3), dtype=np.uint8)
        actor = self.plotter.add_mesh(
            bubbles,
            style="points_gaussian",
            scalars="rgb",
            rgb=True,
            emissive=False,
            show_scalar_bar=False,
        )
        actor.mapper.scale_array = "radius"
        actor.mapper.SetSplatShaderCode(_SPHERE_SPLAT)
        actor.prop.opacity = 1.0
        # the mapper says "translucent" (it blends Gaussian splats by default); these are opaque
        # spheres, drawn in the opaque pass before the translucent liquid surface
        actor.SetForceOpaque(True)
        return bubbles, actor

    def _add_foam(self) -> tuple[pv.PolyData, Any]:
        """The foam membranes: opaque, coloured per face by the owning bubble's kind."""
        foam = self._placeholder_mesh()
        foam.cell_data["rgb"] = np.zeros((1, 3), dtype=np.uint8)
        actor = self.plotter.add_mesh(
            foam,
            scalars="rgb",
            rgb=True,
            show_scalar_bar=False,
            specular=0.4,
            specular_power=30.0,
        )
        return foam, actor

    def _add_large(self) -> tuple[pv.PolyData, Any]:
        """The large bubbles: opaque, the large kind's colour, behind the coincident liquid."""
        large = self._placeholder_mesh()
        actor = self.plotter.add_mesh(
            large,
            color=KIND_COLOURS[BubbleKind.LARGE],
            smooth_shading=True,
            specular=0.4,
            specular_power=30.0,
        )
        # the liquid surface's cavities are the same triangles: push these back in depth so the
        # translucent liquid is drawn over them instead of fighting them
        actor.mapper.SetResolveCoincidentTopologyToPolygonOffset()
        actor.mapper.SetRelativeCoincidentTopologyPolygonOffsetParameters(2.0, 8.0)
        actor.visibility = False
        return large, actor

    def _add_surface(self) -> tuple[pv.PolyData, Any]:
        """The liquid surface: translucent, specular."""
        surface = self._placeholder_mesh()
        actor = self.plotter.add_mesh(
            surface,
            color=LIQUID_COLOUR,
            opacity=LIQUID_OPACITY,
            ambient=0.15,
            diffuse=0.7,
            specular=LIQUID_SPECULAR,
            specular_power=LIQUID_SPECULAR_POWER,
        )
        # more opaque where the surface is seen edge-on (Fresnel-like), so its shape reads
        actor.GetShaderProperty().AddFragmentShaderReplacement(
            "//VTK::Light::Impl", True, _FRESNEL, False
        )
        return surface, actor

    def _set_camera(self, h: int) -> float:
        """Point the plotter's camera as ``self.camera``; the metres per pixel (of the picture
        height ``h``) at the focal distance."""
        p, cam = self.plotter, self.camera
        p.camera.position = cam.position
        p.camera.focal_point = cam.focal_point
        p.camera.up = cam.view_up
        p.camera.view_angle = VIEW_ANGLE
        if cam.zoom != 1.0:
            p.camera.zoom(cam.zoom)
        p.reset_camera_clipping_range()
        dist = float(np.linalg.norm(np.subtract(cam.position, cam.focal_point)))
        return 2.0 * dist * math.tan(math.radians(VIEW_ANGLE) / 2.0) / cam.zoom / h

    def _placeholder_mesh(self) -> pv.PolyData:
        return polydata(np.zeros((3, 3)) + self.lo, np.array([[0, 1, 2]]))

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
        large: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Draw one frame.

        Args:
            bubbles: Bubble columns (:func:`vfbubbles.io.ply.read_bubbles_ply`): ``x y z radius
                kind`` at least, ``id`` when ``foam`` is given.
            time: Frame time, s, for the caption.
            index: Frame index, for the caption.
            surface: Liquid surface ``(vertices (m, 3), faces (k, 3))``, or None.
            foam: Foam membranes ``(vertices, faces, face bubble_id)``, or None; those bubbles are
                drawn as their membranes instead of spheres.
            large: Large bubbles ``(vertices, faces, face large_id)``, or None.

        Returns:
            The picture, uint8 RGB, shape (height, width, 3).
        """
        pos = np.column_stack([np.asarray(bubbles[a], dtype=np.float32) for a in AXIS_NAMES])
        radius = np.asarray(bubbles["radius"], dtype=np.float32).reshape(-1)
        kind = np.asarray(bubbles["kind"], dtype=np.int64).reshape(-1)
        counts = {k: int(np.count_nonzero(kind == k)) for k in BubbleKind}
        n_other = int(kind.size - sum(counts.values()))
        view = self.view
        if view.colour is ColourBy.SPEED:
            rgb = speed_rgb(bubble_speed(bubbles), view.speed_max)
        else:
            rgb = kind_rgb(kind)
        drawn = drawn_bubbles(bubbles, view)
        spheres = self._show_foam(foam, bubbles, rgb, drawn)
        self._show_spheres(pos, radius, rgb, spheres)
        self._show_surface(surface)
        counts[BubbleKind.LARGE] += self._show_large(large)

        n_foam = int(np.count_nonzero(drawn & ~spheres))
        head = "frame" if index is None else f"frame {index}"
        if time is not None:
            head += f"    t = {time:.4f} s"
        total = int(kind.size)
        head += f"\n{total:,} bubbles" + (f" ({n_foam:,} drawn as foam)" if n_foam else "")
        extra = caption_line(view)
        if extra:
            head += f", {int(np.count_nonzero(drawn)):,} drawn\n{extra}"
        self._caption.SetText(2, head)  # 2: upper left corner of the corner annotation
        self._legend(counts, n_other, self._surface_actor.visibility)

        p = self.plotter
        p.reset_camera_clipping_range()
        p.render()
        img = p.screenshot(return_img=True)
        return np.ascontiguousarray(img[:, :, :3])

    def _show_foam(
        self,
        foam: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        bubbles: Mapping[str, np.ndarray],
        rgb: np.ndarray,
        drawn: np.ndarray,
    ) -> np.ndarray:
        """Show the foam membranes of the drawn bubbles (or hide them: none given, no face).

        A membrane is drawn when its bubble is (``drawn``); one of a bubble not in the frame
        when its centroid is not cut away.

        Args:
            foam: ``(vertices (m, 3), faces (k, 3), face bubble_id (k,))``, or None.
            bubbles: Bubble columns (``id`` is read when there are membranes).
            rgb: ``(n,)`` uint8 RGB colour of each bubble (:func:`kind_rgb`, :func:`speed_rgb`).
            drawn: ``(n,)`` bool, the bubbles the view draws.

        Returns:
            ``(n,)`` bool: the bubbles to draw as spheres (drawn, without membranes).
        """
        if foam is None or not len(foam[1]):
            self._foam_actor.visibility = False
            return drawn.copy()
        fv, ff, owner = foam
        ff = np.asarray(ff, dtype=np.int64).reshape(-1, 3)
        owner = np.asarray(owner, dtype=np.int64)
        ids = np.asarray(bubbles["id"], dtype=np.int64)
        # each face takes the colour of its bubble (grey for an id not in the frame)
        face_rgb = np.empty((ff.shape[0], 3), dtype=np.uint8)
        face_rgb[:] = np.rint(255 * np.asarray(OTHER_COLOUR))
        face_kept = np.ones(ff.shape[0], dtype=bool)
        found = np.zeros(ff.shape[0], dtype=bool)
        if ids.size:
            order = np.argsort(ids, kind="stable")
            at = np.minimum(np.searchsorted(ids[order], owner), ids.size - 1)
            found = ids[order][at] == owner
            face_rgb[found] = rgb[order[at[found]]]
            face_kept[found] = drawn[order[at[found]]]
        if self.view.clip is not None and not found.all():
            centroid = np.asarray(fv, dtype=np.float64)[ff[~found]].mean(axis=1)
            face_kept[~found] = ~self.view.clip.in_front(centroid)
        spheres = drawn & ~np.isin(ids, owner)
        if not face_kept.any():
            self._foam_actor.visibility = False
            return spheres
        mesh = polydata(fv, ff[face_kept])
        mesh.cell_data["rgb"] = face_rgb[face_kept]
        mesh = mesh.compute_normals(
            cell_normals=False,
            split_vertices=True,
            feature_angle=FOAM_FEATURE_ANGLE,
            consistent_normals=False,
        )
        self._foam.copy_from(mesh)
        self._foam_actor.visibility = True
        return spheres

    def _show_spheres(
        self, pos: np.ndarray, radius: np.ndarray, rgb: np.ndarray, keep: np.ndarray
    ) -> None:
        """Show the bubbles ``keep`` as spheres (or hide the spheres: none kept).

        Args:
            pos: ``(n, 3)`` float32 centres, m.
            radius: ``(n,)`` float32 radii, m (drawn at least ``MIN_RADIUS_PX`` pixels).
            rgb: ``(n, 3)`` uint8 colours.
            keep: ``(n,)`` bool, the bubbles to draw.
        """
        n = int(np.count_nonzero(keep))
        if not n:
            self._bubble_actor.visibility = False
            return
        sel = slice(None) if n == keep.size else keep
        pd = self._pv.PolyData(np.ascontiguousarray(pos[sel]))
        pd["radius"] = np.maximum(radius[sel], np.float32(MIN_RADIUS_PX * self._m_per_px))
        pd["rgb"] = rgb[sel]
        self._bubbles.copy_from(pd)
        self._bubble_actor.visibility = True

    def _show_surface(self, surface: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Show the liquid surface ``(vertices (m, 3), faces (k, 3))`` (or hide it: none, empty)."""
        if surface is None or not len(surface[1]):
            self._surface_actor.visibility = False
            return
        mesh = polydata(*surface).compute_normals(
            cell_normals=False, split_vertices=False, consistent_normals=False
        )
        mesh = clipped(self.view, mesh)
        if mesh.n_cells == 0:
            self._surface_actor.visibility = False
            return
        self._surface.copy_from(mesh)
        self._surface_actor.visibility = True

    def _show_large(self, large: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> int:
        """Show the large bubbles ``(vertices, faces, face large_id)`` less what the view cuts
        away (or hide them: none, empty); returns how many are drawn (ids with a face left)."""
        if large is None or not len(large[1]):
            self._large_actor.visibility = False
            return 0
        v, f, owner = large
        mesh = polydata(v, f)
        mesh.cell_data["large_id"] = np.asarray(owner, dtype=np.int64)
        mesh = clipped(
            self.view, mesh.compute_normals(cell_normals=False, consistent_normals=False)
        )
        if mesh.n_cells == 0:
            self._large_actor.visibility = False
            return 0
        self._large.copy_from(mesh)
        self._large_actor.visibility = True
        return int(np.unique(np.asarray(mesh.cell_data["large_id"])).size)

    @property
    def large(self) -> pv.PolyData | None:
        """The large bubbles the last :meth:`draw` showed (cell data ``large_id``), None when it
        showed none."""
        return self._large if self._large_actor.visibility else None

    @property
    def spheres(self) -> pv.PolyData | None:
        """The bubbles the last :meth:`draw` showed as spheres (points with ``radius`` and
        ``rgb``), None when it showed none."""
        return self._bubbles if self._bubble_actor.visibility else None

    @property
    def foam(self) -> pv.PolyData | None:
        """The foam membranes the last :meth:`draw` showed (cell data ``rgb``), None when it
        showed none."""
        return self._foam if self._foam_actor.visibility else None

    @property
    def surface(self) -> pv.PolyData | None:
        """The liquid surface the last :meth:`draw` showed, None when it showed none."""
        return self._surface if self._surface_actor.visibility else None

    def _legend(self, counts: dict[int, int], n_other: int, liquid: bool) -> None:
        """Legend: one entry per bubble kind with its count, liquid surface, obstacles.

        The legend actor is made again only when its entries change (not their counts: those are
        set in place), because adding a legend renders the scene.
        """
        entries = legend_entries(self.view, counts, n_other, liquid, self.has_obstacles)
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


def obstacles_surface(obstacles: Any) -> pv.PolyData | None:
    """The obstacles' surface: ``obstacles`` itself where it is a pyvista mesh (its surface
    where it is another dataset), ``obstacle_mesh`` of a ``(UniformGrid, solid cell mask)``
    pair, or None."""
    import pyvista as pv

    if obstacles is None:
        return None
    if isinstance(obstacles, pv.DataSet):
        return obstacles if isinstance(obstacles, pv.PolyData) else obstacles.extract_surface()
    try:
        grid, solid = obstacles
    except (TypeError, ValueError):
        raise TypeError(
            "render: obstacles must be (UniformGrid, bool cell mask) or a pyvista mesh, got "
            f"{type(obstacles).__name__}"
        ) from None
    return obstacle_mesh(grid, solid)


def clipped(view: View, mesh: pv.PolyData) -> pv.PolyData:
    """``mesh`` less what lies in front of the view's clip plane (cut along it), or ``mesh``."""
    clip = view.clip
    if clip is None or mesh.n_points == 0:
        return mesh
    # invert=True keeps the side the normal points away from: the half-space behind
    return mesh.clip(normal=clip.normal, origin=clip.origin, invert=True)


def legend_entries(
    view: View, counts: dict[int, int], n_other: int, liquid: bool, obstacles: bool
) -> list[tuple[str, tuple[float, float, float], int | None]]:
    """The legend's ``(name, colour, count or None)`` entries: the speed scale or one per bubble
    kind with its count (and ``other``), then the liquid surface and the obstacles where drawn."""
    if view.colour is ColourBy.SPEED:
        top = view.speed_max
        entries = [(f"{f * top:g} m/s", tuple(speed_rgb(np.array([f * top]), top)[0] / 255),
                    None) for f in SPEED_LEGEND]  # fmt: skip
    else:
        entries = [(BubbleKind(k).label, KIND_COLOURS[k], counts[k]) for k in BubbleKind]
        if n_other:
            entries.append(("other", OTHER_COLOUR, n_other))
    if liquid:
        entries.append(("liquid surface", LIQUID_COLOUR, None))
    if obstacles:
        entries.append(("obstacle", OBSTACLE_COLOUR, None))
    return entries


# --------------------------------------------------------------------------------------------------
# frames


def picture_settings(
    camera: Camera | None, up: str | None, size: tuple[int, int], view: View | None
) -> str:
    """A digest of what a preview picture is drawn with besides its files (the manifest's
    inputs of ``OUT/frames/``): the camera, the up axis, the size and the view."""
    what = {"camera": None if camera is None else dataclasses.asdict(camera), "up": up,
            "size": list(size), "view": None if view is None else view_to_dict(view)}  # fmt: skip
    return hashlib.sha256(json.dumps(what, sort_keys=True, default=list).encode()).hexdigest()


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
    view: View | None = None,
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
        view: What of each frame is drawn (:class:`vfbubbles.viz.views.View`: thinning,
            cut-away, colours); None: everything, coloured by kind. A picture drawn with another
            camera, up axis, size or view is drawn again (:func:`picture_settings`), so the
            pictures of a run never mix two views.

    Returns:
        The PNG of every selected frame (drawn now or kept), in frame order.

    Raises:
        FileNotFoundError: no ``OUT/bubbles`` folder, or a requested frame has no bubble file.
    """
    out_dir = Path(out_dir)
    plys = dict(bubble_files(out_dir))
    if frames is None:
        indices = sorted(plys)
    else:
        indices = [int(i) for i in frames]
        missing = [i for i in indices if i not in plys]
        if missing:
            raise FileNotFoundError(
                f"render: no bubble file for frame(s) {missing[:10]} in {out_dir / BUBBLES}"
            )
    pngs = [out_dir / FRAMES / frame_name(i, PNG) for i in indices]
    manifest = RunFolder.of(out_dir).manifest
    settings = picture_settings(camera, up, size, view)
    todo = [
        (i, png)
        for i, png in zip(indices, pngs, strict=True)
        if force
        or not frame_up_to_date(png, out_dir, i)
        # deleted, truncated or altered since drawn, or drawn with other settings
        or not manifest.verified(FRAMES, png, inputs=settings)
    ]
    total = len(indices)
    done = total - len(todo)
    if progress and done:
        progress(done, total)
    if not todo:
        return pngs
    lo, hi = domain_box(out_dir, domain, obstacles, [plys[i] for i in indices])
    with FrameRenderer(lo, hi, camera, up, size, obstacles, view) as r:
        for i, png in todo:
            digest = atomic_write_bytes(png, _encode_png(draw_frame(r, out_dir, i)))
            manifest.record(FRAMES, png, digest, inputs=settings)
            done += 1
            if progress:
                progress(done, total)
    return pngs


def draw_frame(r: FrameRenderer, out_dir: Path, index: int) -> np.ndarray:
    """Draw frame ``index`` of a run folder with ``r``: its bubbles, surface and foam files.

    Args:
        r: The renderer (its box and camera).
        out_dir: Run folder.
        index: Frame index (``OUT/bubbles/frame_NNNNNN.ply`` must exist).

    Returns:
        uint8 RGB picture, shape (height, width, 3).

    Raises:
        FileNotFoundError: the frame has no bubble file.
    """
    frame = read_frame(out_dir, index, "render")
    return r.draw(frame.bubbles, frame.time, index, frame.surface, frame.foam, frame.large)


def render_frame(
    out_dir: str | os.PathLike,
    index: int,
    camera: Camera | None = None,
    up: str | None = None,
    size: tuple[int, int] = SIZE,
    obstacles: Any = None,
    domain: UniformGrid | tuple[Sequence[float], Sequence[float]] | None = None,
    view: View | None = None,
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
        view: What of the frame is drawn (see :func:`render_frames`).

    Returns:
        uint8 RGB picture, shape (height, width, 3).
    """
    out_dir = Path(out_dir)
    ply = out_dir / BUBBLES / frame_name(index, PLY)
    if not ply.is_file():
        raise FileNotFoundError(f"render: no bubble file {ply}")
    lo, hi = domain_box(out_dir, domain, obstacles, [ply])
    with FrameRenderer(lo, hi, camera, up, size, obstacles, view) as r:
        return draw_frame(r, out_dir, index)


# Camera, camera_from_dict and fit_camera (viz.camera), View and view_from_dict (viz.views),
# domain_of_run and obstacles_of_run
# (viz.run_inputs), obstacle_mesh (viz.meshes) are the arguments render_frames takes and stay
# importable from here.
__all__ = [
    "KIND_COLOURS",
    "OTHER_COLOUR",
    "SIZE",
    "VIEW_ANGLE",
    "Camera",
    "ColourBy",
    "FrameRenderer",
    "View",
    "camera_from_dict",
    "domain_of_run",
    "draw_frame",
    "fit_camera",
    "kind_rgb",
    "obstacle_mesh",
    "obstacles_of_run",
    "render_frame",
    "render_frames",
    "speed_rgb",
    "view_from_dict",
]
