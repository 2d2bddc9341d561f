"""The stage's axes, camera, lights, materials and bubble order (io/usd_scene.py, io/usd.py).

Invariants: a rotated stage holds the simulation's coordinates turned exactly by the quarter
turn that stands its vertical axis up; the camera is the pictures' camera (position, focal
point, up, vertical view angle) turned the same way; bubbles are in id order with their
primvars; the looks carry the physical intent Blender needs; the same run gives the same bytes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdLux, UsdShade

from vfbubbles.core.frames import UniformGrid
from vfbubbles.geometry.foam import icosphere
from vfbubbles.geometry.surfaces import write_mesh_ply
from vfbubbles.io.ply import StatsCsv, frame_name, read_bubbles_ply, write_bubbles_ply
from vfbubbles.io.run_domain import domain_record
from vfbubbles.io.usd import bubble_order, read_usd_bubbles, read_usd_mesh, write_usd
from vfbubbles.io.usd_scene import (
    AIR_IN_WATER_IOR,
    CAMERA_PATH,
    DOME_PATH,
    LOOKS,
    SUN_PATH,
    USER_PREFIX,
    WATER_IOR,
    rotate,
    up_rotation,
)
from vfbubbles.viz.camera import VIEW_ANGLE, Camera, camera_from_dict, fit_camera

FPS = 25.0


def bubbles(ids, x, time: float) -> dict[str, np.ndarray]:
    """Bubbles of the given ids at positions ``x`` (n, 3), radius growing with the id."""
    ids = np.asarray(ids, np.int64)
    n = len(ids)
    return {
        "id": ids,
        "x": np.asarray(x, np.float64).reshape(n, 3),
        "v": np.tile([0.1, 0.2, 0.3], (n, 1)) * (1 + ids[:, None] % 3),
        "volume": 4.0 / 3.0 * math.pi * (0.01 * (1 + ids % 5)) ** 3,
        "kind": (ids % 3).astype(np.int8),
        "birth": time - 0.01 * ids,
    }


def make_run(out: Path, frames: dict[int, tuple]) -> None:
    """A run whose frame ``i`` holds the bubbles ``frames[i] = (ids, positions)`` (written in
    the order given) and a small surface mesh."""
    stats = StatsCsv(out / "stats.csv", ("frame", "time"))
    sv, sf = icosphere(1)
    for i, (ids, x) in frames.items():
        t = i / FPS
        write_bubbles_ply(out / "bubbles" / frame_name(i, "ply"), bubbles(ids, x, t), t)
        write_mesh_ply(out / "surfaces" / frame_name(i, "ply"), sv * 0.2 + [0.5, 1.0, 2.0], sf)
        stats.append({"frame": i, "time": t})


@pytest.fixture
def run(tmp_path) -> Path:
    rng = np.random.default_rng(7)
    make_run(
        tmp_path / "run",
        {
            0: ([9, 3, 5, 1], rng.uniform(0, 1, (4, 3))),
            1: ([12, 3, 9, 5, 1, 10], rng.uniform(0, 1, (6, 3))),  # births 10, 12
            2: ([10, 5, 9, 12], rng.uniform(0, 1, (4, 3))),  # deaths 1, 3
        },
    )
    return tmp_path / "run"


def test_up_rotation_known_points():
    p = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(up_rotation("z", "Y") @ p, [1.0, 3.0, -2.0])
    np.testing.assert_array_equal(up_rotation("y", "Z") @ p, [1.0, -3.0, 2.0])
    np.testing.assert_array_equal(up_rotation("z", "z"), np.eye(3))
    for d in "xyz":
        for s in "YZ":
            r = up_rotation(d, s)
            up = np.eye(3)["xyz".index(s.lower())]
            np.testing.assert_array_equal(r @ np.eye(3)["xyz".index(d)], up)  # stands up
            np.testing.assert_array_equal(r @ r.T, np.eye(3))  # a rotation ...
            assert np.linalg.det(r) == pytest.approx(1.0)  # ... not a mirror
    # inverse pairs
    np.testing.assert_array_equal(up_rotation("y", "Z") @ up_rotation("z", "Y"), np.eye(3))
    with pytest.raises(ValueError, match="data_up"):
        up_rotation("w", "Y")
    with pytest.raises(ValueError, match="up_axis"):
        up_rotation("z", "X")


def test_rotate_exact_float32():
    a = np.random.default_rng(1).normal(size=(50, 3)).astype(np.float32)
    b = rotate(a, up_rotation("z", "Y"))
    assert b.dtype == np.float32
    np.testing.assert_array_equal(b, np.stack([a[:, 0], a[:, 2], -a[:, 1]], axis=1))


def test_z_up_data_stands_up_in_y_up_stage(run, tmp_path):
    flat = write_usd(run, up_axis="Z", data_up="z", path=tmp_path / "z.usdc")
    turned = write_usd(run, up_axis="Y", data_up="z", path=tmp_path / "y.usdc")
    stage = Usd.Stage.Open(str(turned))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert stage.GetRootLayer().customLayerData["vfbubbles"]["dataUp"] == "z"
    r = up_rotation("z", "Y")
    for i in (0, 1, 2):
        a, b = read_usd_bubbles(flat, i), read_usd_bubbles(turned, i)
        np.testing.assert_array_equal(b["positions"], rotate(a["positions"], r))
        np.testing.assert_array_equal(b["velocities"], rotate(a["velocities"], r))
        np.testing.assert_array_equal(b["ids"], a["ids"])
        ma = read_usd_mesh(flat, "/World/LiquidSurface", i)
        mb = read_usd_mesh(turned, "/World/LiquidSurface", i)
        np.testing.assert_array_equal(mb["points"], rotate(ma["points"], r))
        np.testing.assert_allclose(mb["normals"], rotate(ma["normals"], r), atol=1e-6)
        np.testing.assert_array_equal(mb["face_vertex_indices"], ma["face_vertex_indices"])
        # the extents bound the rotated data
        lo, hi = (np.array(e) for e in UsdGeom.Mesh(stage.GetPrimAtPath("/World/LiquidSurface"))
                  .GetExtentAttr().Get(i))  # fmt: skip
        np.testing.assert_allclose(lo, mb["points"].min(axis=0))
        np.testing.assert_allclose(hi, mb["points"].max(axis=0))
        inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Bubbles"))
        lo, hi = (np.array(e) for e in inst.GetExtentAttr().Get(i))
        rad = b["scales"][:, :1]
        assert np.all(b["positions"] - rad >= lo - 1e-6) and np.all(
            b["positions"] + rad <= hi + 1e-6
        )
    # a known point: the surface's centre (0.5, 1.0, 2.0) is at (0.5, 2.0, -1.0)
    pts = read_usd_mesh(turned, "/World/LiquidSurface", 0)["points"]
    np.testing.assert_allclose(pts.mean(axis=0), [0.5, 2.0, -1.0], atol=1e-6)
    # the camera turned with the data
    xf_z = _camera_frame(Usd.Stage.Open(str(flat)))
    xf_y = _camera_frame(stage)
    for k in ("eye", "forward", "up"):
        np.testing.assert_allclose(xf_y[k], r @ xf_z[k], atol=1e-9)


def test_default_up_axis_writes_the_data_as_it_is(run, tmp_path):
    """No ``data_up``: the stage's up axis is taken for the data's (no rotation), as before."""
    p = write_usd(run, up_axis="Y", path=tmp_path / "s.usdc")
    cols, _ = read_bubbles_ply(run / "bubbles" / frame_name(0, "ply"))
    order = np.argsort(cols["id"])
    got = read_usd_bubbles(p, 0)["positions"]
    np.testing.assert_array_equal(got[:, 0], cols["x"][order].astype(np.float32))
    np.testing.assert_array_equal(got[:, 2], cols["z"][order].astype(np.float32))


def _camera_frame(stage: Usd.Stage) -> dict[str, np.ndarray]:
    """Eye, unit view direction and unit up of the stage's camera (world axes)."""
    cam = UsdGeom.Camera(stage.GetPrimAtPath(CAMERA_PATH))
    assert cam
    m = cam.ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    eye = np.array(m.Transform(Gf.Vec3d(0, 0, 0)))
    forward = np.array(m.TransformDir(Gf.Vec3d(0, 0, -1)))
    up = np.array(m.TransformDir(Gf.Vec3d(0, 1, 0)))
    g = cam.GetCamera(Usd.TimeCode.Default())
    return {
        "eye": eye,
        "forward": forward / np.linalg.norm(forward),
        "up": up / np.linalg.norm(up),
        "fov_v": g.GetFieldOfView(Gf.Camera.FOVVertical),  # degrees
        "aspect": g.aspectRatio,
        "clip": g.clippingRange,
    }


def _check_camera(stage: Usd.Stage, want: Camera) -> None:
    got = _camera_frame(stage)
    np.testing.assert_allclose(got["eye"], want.position, atol=1e-9)
    view = np.subtract(want.focal_point, want.position)
    dist = np.linalg.norm(view)
    np.testing.assert_allclose(got["forward"], view / dist, atol=1e-9)
    # the picture's up is the asked view_up, made orthogonal to the view
    vu = np.asarray(want.view_up, float)
    vu = vu - np.dot(vu, view / dist) * view / dist
    np.testing.assert_allclose(got["up"], vu / np.linalg.norm(vu), atol=1e-9)
    assert got["fov_v"] == pytest.approx(VIEW_ANGLE / want.zoom, rel=1e-6)
    assert got["aspect"] == pytest.approx(16 / 9)
    assert got["clip"].min < 0.01 * dist and got["clip"].max > dist


def test_camera_from_render_table(run):
    table = {"position": [0.55, -0.45, 0.35], "focal_point": [0.1, 0.1, 0.12],
             "view_up": [0.0, 0.0, 1.0], "zoom": 2.0}  # fmt: skip
    p = write_usd(run, data_up="z", camera=camera_from_dict(table))
    _check_camera(Usd.Stage.Open(str(p)), camera_from_dict(table))


def test_default_camera_frames_recorded_domain(run):
    """With ``run.json``'s domain, the camera is the pictures' automatic one for that box."""
    grid = UniformGrid(origin=np.array([-1.0, 0.0, 0.0]), cell_size=np.full(3, 0.1),
                       shape=(20, 10, 30))  # fmt: skip
    (run / "run.json").write_text(json.dumps({"domain": domain_record(grid)}))
    p = write_usd(run, data_up="z")
    _check_camera(Usd.Stage.Open(str(p)), fit_camera(grid.origin, grid.upper, None, up="z"))


def test_default_camera_frames_the_data_without_domain(run):
    """Without a recorded domain the camera frames what the preview pictures frame: the padded
    box of every bubble of the run (``viz.run_inputs.bubble_extent``)."""
    from vfbubbles.viz.run_inputs import bubble_extent

    p = write_usd(run, up_axis="Y", data_up="y")  # not turned: stage axes = simulation's
    lo, hi = bubble_extent(sorted((run / "bubbles").glob("frame_*.ply")))
    want = fit_camera(lo, hi, None, up="y")
    got = _camera_frame(Usd.Stage.Open(str(p)))
    np.testing.assert_allclose(got["eye"], want.position, rtol=1e-6, atol=1e-6)


def test_particle_runs_record_no_domain_and_frame_the_data(run):
    """A particle run's ``run.json`` has ``"domain": null``: the camera frames the data, as
    without a record (it used to refuse the record as malformed)."""
    without = write_usd(run, up_axis="Y", data_up="y")
    want = _camera_frame(Usd.Stage.Open(str(without)))
    (run / "run.json").write_text(json.dumps({"domain": None}))
    got = _camera_frame(Usd.Stage.Open(str(write_usd(run, up_axis="Y", data_up="y"))))
    np.testing.assert_allclose(got["eye"], want["eye"], rtol=1e-12)


def test_lights(run):
    stage = Usd.Stage.Open(str(write_usd(run, up_axis="Y", data_up="z")))
    assert UsdLux.DomeLight(stage.GetPrimAtPath(DOME_PATH))
    sun = UsdLux.DistantLight(stage.GetPrimAtPath(SUN_PATH))
    assert sun and sun.GetIntensityAttr().Get() > 0
    m = UsdGeom.Xformable(sun.GetPrim()).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    d = np.array(m.TransformDir(Gf.Vec3d(0, 0, -1)))  # a distant light shines down its -Z
    d /= np.linalg.norm(d)
    assert d[1] < -0.5  # from above (the stage is Y-up)
    view = _camera_frame(stage)["forward"]
    assert np.dot(d, view) > 0  # from the camera's side: what the camera sees is lit


def test_materials_carry_transmission_and_ior(run):
    stage = Usd.Stage.Open(str(write_usd(run)))
    for name, look in LOOKS.items():
        if name == "foam":  # no foam files in this run
            assert not stage.GetPrimAtPath(f"/World/Looks/{name}")
            continue
        mat = UsdShade.Material(stage.GetPrimAtPath(f"/World/Looks/{name}"))
        assert mat
        shader = mat.ComputeSurfaceSource()[0]
        assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
        assert shader.GetInput("ior").Get() == pytest.approx(look.ior)
        assert shader.GetInput("opacity").Get() == pytest.approx(look.opacity)
        prim = mat.GetPrim()
        for attr, value in (("transmission", look.transmission), ("ior", look.ior),
                            ("filmThickness", look.film_thickness_nm)):  # fmt: skip
            assert prim.GetAttribute(USER_PREFIX + attr).Get() == pytest.approx(value)
    assert LOOKS["liquid"].ior == WATER_IOR == pytest.approx(1.33)
    assert LOOKS["bubble_small"].ior == pytest.approx(1 / 1.33) == AIR_IN_WATER_IOR
    assert LOOKS["foam"].ior == 1.0 and LOOKS["foam"].film_thickness_nm > 0
    assert all(look.transmission == 1.0 for look in LOOKS.values())


def test_frame_rate_for_blender(run):
    stage = Usd.Stage.Open(str(write_usd(run)))
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == FPS
    attr = stage.GetPrimAtPath("/World").GetAttribute(USER_PREFIX + "framesPerSecond")
    assert attr.Get() == FPS


def test_bubbles_in_id_order_survivors_keep_their_index(run):
    p = write_usd(run)
    got = {i: read_usd_bubbles(p, i) for i in (0, 1, 2)}
    for g in got.values():
        assert np.all(np.diff(g["ids"]) > 0)
    np.testing.assert_array_equal(got[0]["ids"], [1, 3, 5, 9])
    # frame 1: births 10 and 12 come after the bubbles that live on, which keep their index
    np.testing.assert_array_equal(got[1]["ids"], [1, 3, 5, 9, 10, 12])
    np.testing.assert_array_equal(got[1]["ids"][:4], got[0]["ids"])
    # each instance is the bubble its id names: same position as in the PLY
    for i in (0, 1, 2):
        cols, _ = read_bubbles_ply(run / "bubbles" / frame_name(i, "ply"))
        where = {int(b): k for k, b in enumerate(cols["id"])}
        for k, b in enumerate(got[i]["ids"]):
            j = where[int(b)]
            np.testing.assert_array_equal(
                got[i]["positions"][k], np.float32([cols["x"][j], cols["y"][j], cols["z"][j]])
            )
    np.testing.assert_array_equal(bubble_order(np.array([7, 2, 9])), [1, 0, 2])


def test_bubble_primvars(run):
    stage = Usd.Stage.Open(str(write_usd(run)))
    pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/World/Bubbles"))
    for i in (0, 1, 2):
        cols, _ = read_bubbles_ply(run / "bubbles" / frame_name(i, "ply"))
        order = np.argsort(cols["id"])
        for name in ("radius", "age", "kind"):
            var = pv.GetPrimvar(name)
            assert var.GetInterpolation() == UsdGeom.Tokens.vertex  # one value per instance
            np.testing.assert_array_equal(
                np.asarray(var.Get(i)), cols[name][order].astype(np.asarray(var.Get(i)).dtype)
            )
    assert pv.GetPrimvar("kind").GetTypeName() == "int[]"
    np.testing.assert_array_equal(
        np.asarray(pv.GetPrimvar("kind").Get(1)), read_usd_bubbles(stage, 1)["proto_indices"]
    )


def test_same_run_same_bytes(run, tmp_path):
    cam = camera_from_dict({"position": [2.0, -1.0, 1.0], "zoom": 1.5})
    a = write_usd(run, up_axis="Y", data_up="z", camera=cam, path=tmp_path / "a.usdc")
    b = write_usd(run, up_axis="Y", data_up="z", camera=cam, path=tmp_path / "b.usdc")
    assert a.read_bytes() == b.read_bytes()


def test_bad_axes_refused_before_writing(run, tmp_path):
    with pytest.raises(ValueError, match="data_up"):
        write_usd(run, data_up="w", path=tmp_path / "bad.usdc")
    with pytest.raises(ValueError, match="up_axis"):
        write_usd(run, up_axis="X", path=tmp_path / "bad.usdc")
    assert not list(tmp_path.glob("*bad*"))
