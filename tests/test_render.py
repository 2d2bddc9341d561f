"""Tests of the pyvista frame renderer (vfbubbles.viz.render) and its camera (viz.camera),
off-screen through EGL."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import imageio.v2 as iio
import numpy as np
import pytest

pytest.importorskip("pyvista")

from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.frames import UniformGrid
from vfbubbles.geometry.surfaces import liquid_surface, write_mesh_ply
from vfbubbles.io import ply as writers
from vfbubbles.io.ply import frame_name, write_bubbles_ply
from vfbubbles.viz import camera, render
from vfbubbles.viz.views import View

#: a small tank, 0.2 x 0.2 x 0.3 m (z is the longest side: up)
GRID = UniformGrid(origin=np.zeros(3), cell_size=np.full(3, 0.01), shape=(20, 20, 30))
SIZE = (480, 320)


def bubbles(x, radius, kind, ids=None) -> dict[str, np.ndarray]:
    """A bubble dict for write_bubbles_ply from centres, radii and kinds."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    n = x.shape[0]
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    return {
        "id": np.arange(n, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64),
        "x": x,
        "v": np.zeros((n, 3)),
        "volume": 4.0 / 3.0 * np.pi * radius**3,
        "kind": np.broadcast_to(np.asarray(kind, dtype=np.uint8), (n,)).copy(),
        "birth": np.zeros(n),
    }


def columns(b: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """What read_bubbles_ply gives for a bubble dict (the columns the renderer uses)."""
    r = np.cbrt(3.0 * b["volume"] / (4.0 * np.pi))
    return {
        "x": b["x"][:, 0],
        "y": b["x"][:, 1],
        "z": b["x"][:, 2],
        "radius": r,
        "id": b["id"],
        "kind": b["kind"],
    }


def liquid_ball() -> tuple[np.ndarray, np.ndarray]:
    """A closed liquid surface: a ball of radius 6 cm in the lower part of the tank."""
    c = GRID.origin + (np.indices(GRID.shape).transpose(1, 2, 3, 0) + 0.5) * GRID.cell_size
    d = np.linalg.norm(c - [0.1, 0.1, 0.08], axis=-1)
    alpha_g = np.clip(0.5 + (d - 0.06) / 0.01, 0.0, 1.0)
    return liquid_surface(GRID, alpha_g, 0.5)


def solid_block() -> np.ndarray:
    """A solid block in one corner of the tank."""
    s = np.zeros(GRID.shape, dtype=bool)
    s[14:19, 14:19, 0:8] = True
    return s


def scattered_bubbles(n_per_kind: int = 120, seed: int = 0) -> dict[str, np.ndarray]:
    """Bubbles of the three kinds in the upper (gas-side) part of the tank, kinds in layers."""
    rng = np.random.default_rng(seed)
    xs, rs, ks = [], [], []
    for k, (z0, z1, r) in enumerate([(0.16, 0.20, 3e-3), (0.20, 0.24, 4e-3), (0.24, 0.28, 6e-3)]):
        xs.append(rng.uniform([0.02, 0.02, z0], [0.18, 0.18, z1], (n_per_kind, 3)))
        rs.append(np.full(n_per_kind, r))
        ks.append(np.full(n_per_kind, k))
    return bubbles(np.concatenate(xs), np.concatenate(rs), np.concatenate(ks))


def write_out(out: Path, frames: dict[int, dict], surface: bool = True) -> None:
    """A run folder with bubble files (and the liquid ball as surface of every frame)."""
    for i, b in frames.items():
        write_bubbles_ply(out / "bubbles" / frame_name(i, "ply"), b, 0.04 * i)
        if surface:
            write_mesh_ply(out / "surfaces" / frame_name(i, "ply"), *liquid_ball())


def chroma_count(img: np.ndarray, rgb, tol: float = 0.04, min_sum: float = 60.0) -> int:
    """Pixels whose chromaticity (r, g, b) / (r + g + b) is within ``tol`` of ``rgb``'s."""
    p = img[:, :, :3].astype(np.float64)
    s = p.sum(axis=2)
    c = np.asarray(rgb, dtype=np.float64)
    target = c / c.sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        chroma = p / s[:, :, None]
    near = np.all(np.abs(chroma - target) < tol, axis=2) & (s > min_sum)
    return int(np.count_nonzero(near))


# --------------------------------------------------------------------------------------------------
# camera


def test_camera_from_dict_valid() -> None:
    assert render.camera_from_dict({}) == render.Camera()
    assert render.camera_from_dict(None) == render.Camera()
    cam = render.camera_from_dict(
        {
            "position": [1, -1, 1],
            "focal_point": [0.1, 0.1, 0.2],
            "view_up": [0, 0, 1],
            "zoom": 1.5,
            "up": "z",
        }
    )
    assert cam == render.Camera((1.0, -1.0, 1.0), (0.1, 0.1, 0.2), (0.0, 0.0, 1.0), 1.5)
    assert render.camera_from_dict({"focal_point": (0, 0, 0)}).position is None


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"posiiton": [1, 2, 3]}, r"scene\.toml: render: unknown key 'posiiton'"),
        ({"position": [1, 2]}, r"scene\.toml: render\.position = \[1, 2\]: expected 3 finite"),
        ({"position": "1 2 3"}, r"render\.position"),
        ({"focal_point": [0, 0, True]}, r"render\.focal_point"),
        ({"view_up": [0, 0, math.nan]}, r"render\.view_up"),
        ({"view_up": [0, 0, 0]}, r"render\.view_up = \[0\.0, 0\.0, 0\.0\]: must not be zero"),
        ({"zoom": 0}, r"render\.zoom = 0: expected a number > 0"),
        ({"zoom": "2"}, r"render\.zoom"),
        ({"up": "w"}, r"render\.up = 'w': expected one of"),
        ({"position": [1, 1, 1], "focal_point": [1, 1, 1]}, r"same point"),
        ({"position": [0, 0, 1], "focal_point": [0, 0, 0], "view_up": [0, 0, 2]}, r"parallel"),
    ],
)
def test_camera_from_dict_errors(table: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        render.camera_from_dict(table, "scene.toml: render")


def test_camera_from_dict_not_a_table() -> None:
    with pytest.raises(ValueError, match=r"cam: expected a table, got list"):
        render.camera_from_dict([1, 2, 3], "cam")  # type: ignore[arg-type]


def _project(cam: render.Camera, points: np.ndarray, aspect: float) -> np.ndarray:
    """Normalised picture coordinates (-1..1 inside) of ``points`` seen by ``cam`` (30 deg)."""
    pos, focal, up = (
        np.asarray(a, dtype=np.float64) for a in (cam.position, cam.focal_point, cam.view_up)
    )
    fwd = (focal - pos) / np.linalg.norm(focal - pos)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    vup = np.cross(right, fwd)
    rel = points - pos
    depth = rel @ fwd
    assert np.all(depth > 0), "a corner is behind the camera"
    t = math.tan(math.radians(render.VIEW_ANGLE) / 2.0)
    return np.column_stack([(rel @ right) / (depth * t * aspect), (rel @ vup) / (depth * t)])


@pytest.mark.parametrize(
    ("lo", "hi", "up"),
    [
        ((0, 0, 0), (0.2, 0.2, 1.0), None),
        ((0, 0, 0), (0.4, 0.3, 0.3), "z"),
        ((-1, 0, 2), (1, 3, 2.5), "y"),
        ((0, 0, 0), (1, 1, 1), "x"),
    ],
)
def test_auto_camera_shows_the_whole_domain(lo, hi, up) -> None:
    aspect = 16 / 9
    cam = render.fit_camera(lo, hi, None, up, aspect)
    corners = np.array(
        [[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])],
        dtype=np.float64,
    )
    xy = _project(cam, corners, aspect)
    assert np.all(np.abs(xy) <= 1.0)  # all inside ...
    assert np.abs(xy).max() > 0.85  # ... and tight (the margin is 6 %)
    np.testing.assert_allclose(cam.focal_point, 0.5 * (np.add(lo, hi)))
    # a 3/4 view: above the box centre and off every axis
    u = camera.view_axes(up, np.asarray(lo), np.asarray(hi))[2]
    view = np.subtract(cam.position, cam.focal_point)
    assert view[u] > 0 and np.count_nonzero(np.abs(view) > 1e-9) == 3


def test_given_camera_fields_are_kept() -> None:
    cam = render.fit_camera((0, 0, 0), (1, 1, 1), render.Camera(focal_point=(0.2, 0.2, 0.2)), "z")
    assert cam.focal_point == (0.2, 0.2, 0.2)
    full = render.Camera((3.0, 0.5, 0.5), (0.5, 0.5, 0.5), (0.0, 0.0, 1.0), 2.0)
    assert render.fit_camera((0, 0, 0), (1, 1, 1), full) == full
    # a view_up along the view direction is replaced by the up axis
    cam = render.fit_camera((0, 0, 0), (1, 1, 1), render.Camera((0.5, 0.5, 5.0), None, None), "z")
    assert not camera.parallel(np.subtract(cam.focal_point, cam.position), cam.view_up)


# --------------------------------------------------------------------------------------------------
# pictures


def test_rendered_frame_is_not_blank_and_shows_each_kind(tmp_path: Path) -> None:
    out = tmp_path / "run"
    write_out(out, {0: scattered_bubbles()})
    pngs = render.render_frames(out, size=SIZE, obstacles=(GRID, solid_block()))
    assert pngs == [out / "frames" / "frame_000000.png"]
    img = iio.imread(pngs[0])
    assert img.shape[:2] == (SIZE[1], SIZE[0])
    assert img[:, :, :3].std() > 20.0
    for k in BubbleKind:
        n = chroma_count(img, render.KIND_COLOURS[k])
        assert n > 150, f"{k.label} bubbles: only {n} pixels of their colour"
    # no temporary file is left behind
    assert sorted(p.name for p in (out / "frames").iterdir()) == ["frame_000000.png"]


def test_surface_and_obstacles_are_drawn(tmp_path: Path) -> None:
    cols = columns(scattered_bubbles(20))
    v, f = liquid_ball()
    box = (GRID.origin, GRID.upper)
    with render.FrameRenderer(*box, size=SIZE) as r:
        bare = r.draw(cols, 0.0, 0).astype(np.int64)
        wet = r.draw(cols, 0.0, 0, surface=(v, f)).astype(np.int64)
    with render.FrameRenderer(*box, size=SIZE, obstacles=(GRID, solid_block())) as r:
        solid = r.draw(cols, 0.0, 0).astype(np.int64)
    below = slice(SIZE[1] // 4, None)  # below the caption and legend
    changed = np.abs(wet - bare)[below].sum(axis=2) > 30
    assert changed.mean() > 0.03  # the ball covers a good part of the picture
    # the surface tints what is behind it blue
    assert (wet[below][changed][:, 2] - wet[below][changed][:, 0]).mean() > 20
    grey = np.abs(solid - bare)[below].sum(axis=2) > 30
    assert grey.mean() > 0.01
    px = solid[below][grey]
    assert np.abs(px - px.mean(axis=1, keepdims=True)).max(axis=1).mean() < 20  # grey: r = g = b


def test_bubbles_are_sized_and_placed() -> None:
    """A bubble at the focal point is in the picture's centre with its projected radius; one
    offset along the picture's right is where the perspective projection puts it."""
    w, h = 400, 300
    d, r = 1.0, 0.02
    cam = render.Camera(
        position=(0.5, 0.5, 0.5 + d), focal_point=(0.5, 0.5, 0.5), view_up=(0.0, 1.0, 0.0)
    )
    px_per_m = h / 2 / (d * math.tan(math.radians(render.VIEW_ANGLE) / 2))
    cols = columns(bubbles([[0.5, 0.5, 0.5], [0.65, 0.5, 0.5]], [r, r / 2], [1, 0]))
    with render.FrameRenderer((0, 0, 0), (1, 1, 1), cam, size=(w, h)) as rr:
        img = rr.draw(cols, 0.0, 0).astype(np.int64)
    for k, centre_x, radius in ((1, w / 2, r), (0, w / 2 + 0.15 * px_per_m, r / 2)):
        mask = _chroma_mask(img, render.KIND_COLOURS[k])
        mask[: h // 4] = False  # not the legend
        ys, xs = np.nonzero(mask)
        assert xs.size > 0
        assert abs(xs.mean() - centre_x) < 2.0
        assert abs(ys.mean() - h / 2) < 2.0
        width = xs.max() - xs.min() + 1
        assert abs(width - 2 * radius * px_per_m) <= 3.0, (k, width, 2 * radius * px_per_m)


def _chroma_mask(img: np.ndarray, rgb, tol: float = 0.06) -> np.ndarray:
    p = img[:, :, :3].astype(np.float64)
    s = p.sum(axis=2)
    c = np.asarray(rgb, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        chroma = p / s[:, :, None]
    return np.all(np.abs(chroma - c / c.sum()) < tol, axis=2) & (s > 40)


def test_empty_frame_renders(tmp_path: Path) -> None:
    out = tmp_path / "run"
    write_out(out, {3: bubbles(np.zeros((0, 3)), 1e-3, 0)}, surface=False)
    # an empty surface (no liquid) too
    write_mesh_ply(out / "surfaces" / "frame_000003.ply", np.zeros((0, 3)), np.zeros((0, 3), int))
    img = render.render_frame(out, 3, size=SIZE, domain=GRID)
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    assert img.std() > 1.0  # background gradient, box outline, caption
    (png,) = render.render_frames(out, size=SIZE, domain=GRID)
    assert png.name == "frame_000003.png" and png.stat().st_size > 0


def test_foam_replaces_the_spheres_of_its_bubbles(tmp_path: Path) -> None:
    from vfbubbles.geometry.foam import foam_mesh

    b = bubbles(
        [[0.1, 0.1, 0.2], [0.108, 0.1, 0.2], [0.05, 0.05, 0.25]], 5e-3, [1, 2, 0], ids=[9, 7, 8]
    )
    v, f, owner = foam_mesh(b["x"][:2], np.full(2, 5e-3), b["id"][:2], 1)
    out = tmp_path / "run"
    write_out(out, {0: b}, surface=False)
    writers.write_mesh_ply(out / "foam" / "frame_000000.ply", v, f, "vfbubbles foam",
                           {"bubble_id": owner})  # fmt: skip
    with render.FrameRenderer(GRID.origin, GRID.upper, size=SIZE) as r:
        img = render.draw_frame(r, out, 0)
        assert r.spheres.n_points == 1  # only bubble 8 is a sphere
        assert r.foam is not None and r.foam.n_cells == len(f)
        # the membranes have the colour of their bubbles' kind
        rgb = np.asarray(r.foam.cell_data["rgb"])
        assert set(owner.tolist()) == {7, 9}
        for bubble_id, k in ((9, BubbleKind.MEDIUM), (7, BubbleKind.LARGE)):
            assert np.all(
                rgb[owner == bubble_id] == np.rint(255 * np.asarray(render.KIND_COLOURS[k]))
            )
    assert chroma_count(img, render.KIND_COLOURS[BubbleKind.MEDIUM]) > 20
    assert chroma_count(img, render.KIND_COLOURS[BubbleKind.LARGE]) > 20


# --------------------------------------------------------------------------------------------------
# frames, obstacles and skipping


def test_up_to_date_pictures_are_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    write_out(out, {0: scattered_bubbles(10), 1: scattered_bubbles(10, seed=1)}, surface=False)
    calls: list[tuple[int, int]] = []
    pngs = render.render_frames(
        out, size=(160, 120), domain=GRID, progress=lambda d, n: calls.append((d, n))
    )
    assert calls == [(1, 2), (2, 2)]
    stamps = [p.stat().st_mtime_ns for p in pngs]

    drawn: list[int] = []
    real = render.draw_frame
    monkeypatch.setattr(render, "draw_frame", lambda r, o, i: drawn.append(i) or real(r, o, i))
    assert render.render_frames(out, size=(160, 120), domain=GRID) == pngs
    assert drawn == [] and [p.stat().st_mtime_ns for p in pngs] == stamps

    # a newer input (here a surface added to frame 1) draws that frame again
    later = stamps[1] + 10**9
    write_mesh_ply(out / "surfaces" / "frame_000001.ply", *liquid_ball())
    os.utime(out / "surfaces" / "frame_000001.ply", ns=(later, later))
    render.render_frames(out, size=(160, 120), domain=GRID)
    assert drawn == [1]
    drawn.clear()
    render.render_frames(out, size=(160, 120), domain=GRID, force=True, frames=[0])
    assert drawn == [0]
    # another view or size draws the frame again: the pictures of a run never mix two views
    # (frame 0: frame 1's surface is dated a second ahead, so it is drawn again until then)
    for view, size, again in ((View(thin=3), (160, 120), [0]), (View(thin=3), (160, 120), []),
                              (View(thin=3), (200, 120), [0]), (None, (200, 120), [0])):  # fmt: skip
        drawn.clear()
        render.render_frames(out, size=size, domain=GRID, view=view, frames=[0])
        assert drawn == again


def test_frame_selection_and_missing_frames(tmp_path: Path) -> None:
    out = tmp_path / "run"
    write_out(out, {0: scattered_bubbles(5), 2: scattered_bubbles(5)}, surface=False)
    assert render.render_frames(out, size=(160, 120), domain=GRID, frames=[2]) == [
        out / "frames" / "frame_000002.png"
    ]
    assert not (out / "frames" / "frame_000000.png").exists()
    with pytest.raises(FileNotFoundError, match=r"frame\(s\) \[1\]"):
        render.render_frames(out, frames=[1])
    with pytest.raises(FileNotFoundError, match="no bubble folder"):
        render.render_frames(tmp_path / "nothing")


def test_obstacle_mesh_is_the_closed_boundary_of_the_solid_cells() -> None:
    g = UniformGrid(origin=[1.0, 0.0, 0.0], cell_size=[1.0, 2.0, 3.0], shape=(4, 5, 6))
    s = np.zeros(g.shape, dtype=bool)
    s[1:3, 1:4, 2:5] = True
    s[0, 0, 0] = True  # on the domain boundary
    tri = render.obstacle_mesh(g, s).triangulate()
    assert tri.volume == pytest.approx(s.sum() * 6.0)  # outward normals: positive volume
    assert tri.area == pytest.approx(2 * (2 * 6 + 2 * 9 + 6 * 9) + 2 * (2 + 3 + 6))
    assert render.obstacle_mesh(g, np.zeros(g.shape, dtype=bool)).n_points == 0
    with pytest.raises(ValueError, match="expected the grid's"):
        render.obstacle_mesh(g, s[:-1])


def test_obstacles_and_domain_of_a_run(tmp_path: Path) -> None:
    from vfbubbles.solvers.synthetic import write_swirl_cache

    out = tmp_path / "run"
    out.mkdir()
    assert render.obstacles_of_run(out) is None and render.domain_of_run(out) is None
    cache = tmp_path / "flow.zarr"
    write_swirl_cache(cache, 1)
    (out / "run.json").write_text(json.dumps({"source": str(cache)}))
    grid, solid = render.obstacles_of_run(out)
    assert solid.shape == grid.shape and solid.any()
    np.testing.assert_allclose(render.domain_of_run(out).upper, grid.upper)
    (out / "run.json").write_text(json.dumps({"source": str(tmp_path / "gone")}))
    assert render.obstacles_of_run(out) is None


def test_bad_obstacles_argument() -> None:
    with pytest.raises(TypeError, match="obstacles must be"):
        render.FrameRenderer((0, 0, 0), (1, 1, 1), size=(64, 64), obstacles=42)


def test_video_of_rendered_frames(tmp_path: Path) -> None:
    from vfbubbles.viz.video import write_video

    out = tmp_path / "run"
    write_out(out, {0: scattered_bubbles(5), 1: scattered_bubbles(5, seed=2)}, surface=False)
    render.render_frames(out, size=(160, 120), domain=GRID)
    video = write_video(out, fps=10)
    assert video == out / "video.mp4" and video.stat().st_size > 0
