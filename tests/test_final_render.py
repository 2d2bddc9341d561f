"""Tests of the final render (vfbubbles.viz.final_render, viz.final_scene): Mitsuba 3 frames of a
tiny run made with the library's own writers, the scene's materials, the command line."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vfbubbles.cli import main
from vfbubbles.core.frames import UniformGrid
from vfbubbles.geometry.surfaces import liquid_surface, write_mesh_ply
from vfbubbles.io.ply import frame_name, write_bubbles_ply
from vfbubbles.io.runfolder import FINAL, FINAL_VIDEO, OWN_NAMES
from vfbubbles.viz import final_scene as fs
from vfbubbles.viz.camera import VIEW_ANGLE, Camera, fit_camera

#: a small tank, 0.2 x 0.2 x 0.3 m, z up
GRID = UniformGrid(origin=np.zeros(3), cell_size=np.full(3, 0.01), shape=(20, 20, 30))
LO, HI = GRID.origin, GRID.upper
#: tiny pictures: the tests stay quick on two cores
SIZE = (64, 36)
SAMPLES = 8
#: the liquid ball: centre and radius, m
BALL_C, BALL_R = np.array([0.1, 0.1, 0.1]), 0.07


def _mitsuba():
    """The mitsuba module with the CPU variant set, or a skip that says what is missing."""
    from vfbubbles.viz.final_render import RendererMissing, load_mitsuba

    try:
        mi, _ = load_mitsuba("llvm_ad_rgb")
    except RendererMissing as e:
        pytest.skip(str(e))
    return mi


def bubbles(x, radius) -> dict[str, np.ndarray]:
    """A bubble dict for write_bubbles_ply from centres and radii (all small)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    n = x.shape[0]
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    return {"id": np.arange(n, dtype=np.int64), "x": x, "v": np.zeros((n, 3)),
            "volume": 4.0 / 3.0 * np.pi * r**3, "kind": np.zeros(n, dtype=np.uint8),
            "birth": np.zeros(n)}  # fmt: skip


def liquid_ball(cavity: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The liquid surface of a ball (with a gas cavity of 2.5 cm at its centre: a large bubble)."""
    c = GRID.origin + (np.indices(GRID.shape).transpose(1, 2, 3, 0) + 0.5) * GRID.cell_size
    d = np.linalg.norm(c - BALL_C, axis=-1)
    alpha_g = np.clip(0.5 + (d - BALL_R) / 0.01, 0.0, 1.0)
    if cavity:
        alpha_g = np.maximum(alpha_g, np.clip(0.5 - (d - 0.025) / 0.01, 0.0, 1.0))
    return liquid_surface(GRID, alpha_g, 0.5)


def write_run(out: Path, b: dict[str, np.ndarray], surface: bool = True) -> Path:
    """A one-frame run folder: the bubbles, the liquid ball, a ``run.json`` naming the domain."""
    from vfbubbles.io.run_domain import DOMAIN, domain_record

    write_bubbles_ply(out / "bubbles" / frame_name(0, "ply"), b, 0.0)
    if surface:
        write_mesh_ply(out / "surfaces" / frame_name(0, "ply"), *liquid_ball())
    import json

    (out / "run.json").write_text(json.dumps({DOMAIN: domain_record(GRID)}))
    return out


def render(out: Path, **kw) -> np.ndarray:
    """Render frame 0 of a run folder finally at SIZE, SAMPLES; the picture, uint8 RGB."""
    import imageio.v2 as iio

    from vfbubbles.viz.final_render import Settings, render_final_frames

    (png,) = render_final_frames(
        out, up="z", settings=Settings(size=SIZE, samples=SAMPLES), denoise="none",
        variant="llvm_ad_rgb", **kw
    )  # fmt: skip
    return np.asarray(iio.imread(png))[:, :, :3]


def project(p: np.ndarray, cam: Camera, size: tuple[int, int]) -> tuple[float, float]:
    """Pixel (column, row) of the point ``p`` in the picture of ``cam`` (VTK's convention: the
    view angle is vertical; x right, y down)."""
    w, h = size
    d = np.subtract(cam.focal_point, cam.position)
    d /= np.linalg.norm(d)
    right = np.cross(d, cam.view_up)
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    q = np.asarray(p) - np.asarray(cam.position)
    t = math.tan(math.radians(VIEW_ANGLE / cam.zoom) / 2.0) * float(q @ d)
    return w / 2 + float(q @ right) / t * h / 2, h / 2 - float(q @ up) / t * h / 2


# --------------------------------------------------------------------------------------------------
# the scene (plain data: no Mitsuba needed)


def _geometry(n_in: int = 2) -> fs.FrameGeometry:
    """Bubbles (the first ``n_in`` in the liquid ball, one above it, one in the foam), the ball
    and a foam piece of bubble 3."""
    x = np.array([[0.1, 0.1, 0.1], [0.12, 0.1, 0.08], [0.1, 0.1, 0.25], [0.05, 0.05, 0.25]])
    fv, ff = liquid_ball()
    return fs.FrameGeometry(centres=x, radii=np.full(4, 0.01), ids=np.arange(4),
                            surface=(fv, ff),
                            foam=(fv[:3], np.array([[0, 1, 2]]), np.array([3])))  # fmt: skip


def test_scene_iors_per_shape_kind() -> None:
    """The liquid: 1.33 inside, 1 outside; a bubble in the liquid: 1 inside, 1.33 outside (nested
    dielectrics: each interface names its two media); a bubble in air and the foam: thin films."""
    cam = fit_camera(LO, HI, None, "z", SIZE[0] / SIZE[1])
    inside = np.array([True, True, False, False])
    spec = fs.scene_spec(_geometry(), cam, LO, HI, fs.Settings(size=SIZE), inside)
    iors = fs.shape_iors(spec)
    assert iors[fs.LIQUID] == ("dielectric", 1.33, 1.0)
    assert iors[fs.BUBBLES_IN_LIQUID] == ("dielectric", 1.0, 1.33)
    assert iors[fs.BUBBLES_IN_AIR] == ("thindielectric", 1.33, 1.0)
    assert iors[fs.FOAM] == ("thindielectric", 1.33, 1.0)
    # bubble 3 is drawn as its membrane: 2 spheres in the liquid, 1 (bubble 2) in the air
    per_sphere = {s: len(fs.icosphere(s)[0]) for s in range(4)}
    n_liquid = len(spec[fs.BUBBLES_IN_LIQUID].vertices)
    assert n_liquid in {2 * v for v in per_sphere.values()}
    assert len(spec[fs.BUBBLES_IN_AIR].vertices) == n_liquid // 2
    assert spec["integrator"]["max_depth"] >= 16  # dielectrics need long paths
    assert spec[fs.SKY]["type"] == "envmap" and spec[fs.FLOOR]["type"] == "rectangle"
    # without a liquid surface every bubble counts as in liquid (the model puts them there)
    spec = fs.scene_spec(_geometry(), cam, LO, HI, fs.Settings(size=SIZE), None)
    assert fs.BUBBLES_IN_AIR not in spec


def test_sphere_mesh_lies_on_the_spheres() -> None:
    """Every vertex on its sphere, the normals radial, the detail growing with the pixel size."""
    c = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [5.0, 5.0, 5.0]])
    r = np.array([0.5, 0.1, 2.0])
    m = fs.sphere_mesh(c, r, np.array([1.0, 4.0, 50.0]), fs.BUBBLE_BSDF)
    counts = [len(fs.icosphere(s)[0]) for s in (0, 1, fs.SPHERE_MAX_SUB)]
    assert len(m.vertices) == sum(counts)
    starts = np.cumsum([0, *counts])
    for i in range(3):
        v = m.vertices[starts[i] : starts[i + 1]]
        np.testing.assert_allclose(np.linalg.norm(v - c[i], axis=1), r[i], rtol=1e-12)
        np.testing.assert_allclose(m.normals[starts[i] : starts[i + 1]], (v - c[i]) / r[i],
                                   atol=1e-12)  # fmt: skip
    assert m.faces.max() == len(m.vertices) - 1 and m.faces.min() == 0
    assert len(fs.sphere_mesh(np.zeros((0, 3)), np.zeros(0), np.zeros(0), {}).faces) == 0


def test_floor_and_sky_face_the_pictures_up() -> None:
    """The floor lies under the domain on the side of the picture's down, facing up; the sky's
    up (+y of the environment map) is the picture's up: also for a camera on its side."""
    cam = Camera(position=(0.1, -1.6, 0.5), focal_point=(0.1, 0.1, 0.5), view_up=(-1.0, 0, 0))
    assert fs.picture_up(cam) == (0, -1.0)
    lo, hi = np.zeros(3), np.array([0.2, 0.2, 1.0])
    floor = fs.floor_spec(lo, hi, 0, -1.0)["to_world"]
    normal = floor[:3, 2] / np.linalg.norm(floor[:3, 2])
    np.testing.assert_allclose(normal, [-1, 0, 0])
    assert floor[0, 3] > hi[0]  # below the domain seen from the picture's up (-x)
    sky = fs.sky_spec(0, -1.0)["to_world"]
    np.testing.assert_allclose(sky[:3, 1], [-1, 0, 0])
    assert np.isclose(np.linalg.det(sky[:3, :3]), 1.0)
    bitmap = fs.sky_bitmap()
    assert bitmap.shape == (fs.SKY_HEIGHT, 2 * fs.SKY_HEIGHT, 3)
    # brighter sky than ground; blue at the zenith
    assert bitmap[0].mean() > bitmap[-1].mean()
    assert bitmap[0, 0, 2] > bitmap[0, 0, 0]


def test_obstacle_triangles_close_the_solid() -> None:
    """Solid cells become a closed triangle mesh wound outward (positive volume = the cells')."""
    pytest.importorskip("pyvista")
    from vfbubbles.geometry.surfaces import is_closed_manifold, mesh_volume
    from vfbubbles.viz.final_render import obstacle_triangles

    solid = np.zeros(GRID.shape, dtype=bool)
    solid[5:8, 5:9, 0:4] = True
    v, f = obstacle_triangles((GRID, solid))
    assert is_closed_manifold(f)
    assert mesh_volume(v, f) == pytest.approx(solid.sum() * np.prod(GRID.cell_size))
    assert obstacle_triangles((GRID, np.zeros(GRID.shape, dtype=bool))) is None
    assert obstacle_triangles(None) is None


def test_thin_keeps_one_small_bubble_in_n(tmp_path: Path) -> None:
    """The [render] table's thin: one small bubble in N by id, every medium one."""
    from vfbubbles.viz.final_render import _render_table, read_geometry

    b = bubbles(np.full((10, 3), 0.1), 0.005)
    b["kind"][8:] = 1
    out = write_run(tmp_path / "run", b, surface=False)
    _, up, settings = _render_table(out, {"thin": 3, "up": "z"}, None)
    assert settings.thin == 3 and up == "z"
    assert read_geometry(out, 0, None, settings.thin).ids.tolist() == [0, 3, 6, 8, 9]
    assert read_geometry(out, 0, None).ids.size == 10


def test_thin_drops_the_membranes_of_thinned_bubbles(tmp_path: Path) -> None:
    """Foam faces of a bubble that thinning leaves out are not rendered (as in the previews)."""
    from vfbubbles.viz.final_render import read_geometry

    b = bubbles(np.full((4, 3), 0.1), 0.005)
    out = write_run(tmp_path / "run", b, surface=False)
    v = np.zeros((9, 3))
    f = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    from vfbubbles.io.ply import write_mesh_ply as write_fields_ply

    owner = np.array([0, 0, 0, 1, 1, 1, 3, 3, 3], np.uint32)
    write_fields_ply(out / "foam" / frame_name(0, "ply"), v, f, vertex_fields={"bubble_id": owner})
    got = read_geometry(out, 0, None, 3).foam
    assert got[1].tolist() == [[0, 1, 2], [6, 7, 8]] and got[2].tolist() == [0, 3]
    assert read_geometry(out, 0, None).foam[1].shape[0] == 3


def test_video_holds_the_frames_asked_for(tmp_path: Path) -> None:
    """--last 1 after a render of both frames: the video has one frame, not the older two."""
    import imageio.v2 as iio

    _mitsuba()
    out = write_run(tmp_path / "run", bubbles([[0.1, 0.1, 0.1]], 0.02))
    write_bubbles_ply(out / "bubbles" / frame_name(1, "ply"), bubbles([[0.1, 0.1, 0.12]], 0.02),
                      0.04)  # fmt: skip
    args = ["--final", "--size", f"{SIZE[0]}x{SIZE[1]}", "--samples", "2", "--denoise", "none",
            "--variant", "llvm_ad_rgb", "-q"]  # fmt: skip
    assert main(["render", str(out), *args]) == 0
    assert main(["render", str(out), *args, "--last", "1"]) == 0
    assert sum(1 for _ in iio.get_reader(out / FINAL_VIDEO)) == 1


def test_srgb_curve() -> None:
    from vfbubbles.viz.final_render import to_srgb8

    x = np.linspace(-1.0, 2.0, 301)
    y = to_srgb8(x)
    assert y[0] == 0 and y[-1] == 255 and np.all(np.diff(y.astype(int)) >= 0)
    assert to_srgb8(np.array([0.5]))[0] == 188  # the sRGB curve, not a plain gamma
    assert to_srgb8(np.array([np.nan]))[0] == 0


def test_runfolder_knows_the_final_names() -> None:
    assert {FINAL, FINAL_VIDEO} <= OWN_NAMES


# --------------------------------------------------------------------------------------------------
# Mitsuba


def test_denoiser_choice() -> None:
    from vfbubbles.viz.final_render import RendererMissing, choose_denoiser

    assert choose_denoiser("auto", "cuda_ad_rgb") == "optix"
    assert choose_denoiser("auto", "llvm_ad_rgb") in {"oidn", "none"}
    assert choose_denoiser("none", "cuda_ad_rgb") == "none"
    with pytest.raises(RendererMissing, match="optix needs the GPU"):
        choose_denoiser("optix", "llvm_ad_rgb")
    with pytest.raises(ValueError, match="--denoise"):
        choose_denoiser("magic", "llvm_ad_rgb")


def test_oidn_denoiser_smooths_noise() -> None:
    """Where Intel OIDN is installed (the optional ``oidn`` package), it takes the noise out of a
    noisy grey picture and keeps its level."""
    from vfbubbles.viz.final_render import _has_oidn, denoise

    if not _has_oidn():
        pytest.skip("Intel OIDN (the optional 'oidn' package, with libtbb12) is not installed")
    noisy = np.random.default_rng(0).uniform(0.2, 0.6, (48, 64, 3)).astype(np.float32)
    out = denoise(None, noisy, "oidn")
    assert out.shape == noisy.shape and out.std() < 0.5 * noisy.std()
    assert abs(out.mean() - noisy.mean()) < 0.05


def test_bubbles_in_liquid() -> None:
    """Inside the ball: in liquid; outside it and inside its gas cavity (a large bubble): not."""
    from vfbubbles.viz.final_render import bubbles_in_liquid

    mi = _mitsuba()
    centres = np.array([[0.1, 0.1, 0.05], [0.06, 0.1, 0.12], [0.1, 0.1, 0.1], [0.1, 0.1, 0.25],
                        [0.01, 0.01, 0.01]])  # fmt: skip
    got = bubbles_in_liquid(mi, liquid_ball(cavity=True), centres)
    assert got.tolist() == [True, True, False, False, False]
    assert bubbles_in_liquid(mi, None, centres) is None


def test_picture_shows_the_bubble_where_it_projects(tmp_path: Path) -> None:
    """Not blank, not one colour; with a bubble (in air: no refraction moves it) the picture
    differs from the one without around the bubble's projection, and nowhere far from it."""
    _mitsuba()
    at = np.array([0.15, 0.08, 0.2])
    # the domain box pins the camera: both runs have the same (run.json's domain)
    with_b = render(write_run(tmp_path / "with", bubbles([at], 0.025), surface=False))
    without = render(write_run(tmp_path / "without", bubbles(np.zeros((0, 3)), 0.01), False))
    assert with_b.shape == (SIZE[1], SIZE[0], 3)
    assert with_b.std() > 5 and len(np.unique(with_b.reshape(-1, 3), axis=0)) > 50
    diff = np.abs(with_b.astype(int) - without.astype(int)).sum(axis=2)
    cam = fit_camera(LO, HI, None, "z", SIZE[0] / SIZE[1])
    col, row = project(at, cam, SIZE)
    rows, cols = np.nonzero(diff > 40)
    assert rows.size >= 4
    # the bubble's pixels: around its projection (it is about 5 pixels across)
    assert abs(np.median(cols) - col) < 2.0 and abs(np.median(rows) - row) < 2.0


def test_refraction_in_the_liquid(tmp_path: Path) -> None:
    """A bubble inside the liquid ball changes the pixels where it is seen through the liquid."""
    _mitsuba()
    with_b = render(write_run(tmp_path / "with", bubbles([BALL_C], 0.03)))
    without = render(write_run(tmp_path / "without", bubbles(np.zeros((0, 3)), 0.01)))
    cam = fit_camera(LO, HI, None, "z", SIZE[0] / SIZE[1])
    col, row = project(BALL_C, cam, SIZE)
    diff = np.abs(with_b.astype(int) - without.astype(int)).sum(axis=2)
    near = diff[int(row) - 2 : int(row) + 3, int(col) - 2 : int(col) + 3]
    assert near.mean() > 30  # the bubble at the ball's centre is magnified by the ball
    assert diff[:, :8].max() < 30  # the left edge of the picture (the floor) is untouched


def test_cli_final_is_deterministic_and_kept(tmp_path: Path) -> None:
    """Two identical runs give identical PNG bytes; a second call keeps the frame; a video."""
    _mitsuba()
    args = ["--final", "--size", f"{SIZE[0]}x{SIZE[1]}", "--samples", str(SAMPLES),
            "--denoise", "none", "--variant", "llvm_ad_rgb", "-q"]  # fmt: skip
    pngs = []
    for name in ("a", "b"):
        out = write_run(tmp_path / name, bubbles([[0.1, 0.1, 0.1], [0.08, 0.12, 0.2]], 0.02))
        assert main(["render", str(out), *args]) == 0
        pngs.append(out / FINAL / frame_name(0, "png"))
        assert (out / FINAL_VIDEO).stat().st_size > 0
    assert pngs[0].read_bytes() == pngs[1].read_bytes()
    mtime = pngs[0].stat().st_mtime_ns
    assert main(["render", str(tmp_path / "a"), *args]) == 0
    assert pngs[0].stat().st_mtime_ns == mtime  # up to date: kept


def test_cli_missing_run_folder(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["render", str(tmp_path / "nothing"), "--final"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no bubbles/ folder" in err[0]
    # a final-only option without --final
    write_run(tmp_path / "run", bubbles([[0.1, 0.1, 0.1]], 0.01))
    assert main(["render", str(tmp_path / "run"), "--samples", "8"]) == 2
    assert "add --final" in capsys.readouterr().err


def test_missing_llvm_is_one_line(tmp_path: Path) -> None:
    """Without the LLVM library the CPU variant cannot start: one line naming it, exit 2."""
    pytest.importorskip("mitsuba")
    out = write_run(tmp_path / "run", bubbles([[0.1, 0.1, 0.1]], 0.01), surface=False)
    env = {**os.environ, "DRJIT_LIBLLVM_PATH": str(tmp_path / "no" / "libLLVM.so")}
    code = ("import sys; from vfbubbles.cli import main; "
            f"sys.exit(main(['render', {str(out)!r}, '--final', '--variant', 'llvm_ad_rgb', "
            "'--size', '16x16', '--samples', '1', '-q']))")  # fmt: skip
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert p.returncode == 2, p.stderr
    ours = [line for line in p.stderr.splitlines() if line.startswith("vfbubbles")]
    assert len(ours) == 1 and "libllvm19" in ours[0] and "Traceback" not in p.stderr
