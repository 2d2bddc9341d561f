"""Per-frame meshes beside the bubbles: PLY round trips, surfaces per frame, foam per frame."""

from __future__ import annotations

import numpy as np
import pytest

from vfbubbles.geometry.surfaces import is_closed_manifold, liquid_surface, mesh_volume
from vfbubbles.io.cache import FrameCache
from vfbubbles.io.ply import frame_name, read_mesh_ply, write_mesh_ply
from vfbubbles.solvers.synthetic import write_swirl_cache
from vfbubbles.workflow.outputs import write_surfaces


def test_mesh_ply_round_trip_with_face_fields(tmp_path):
    rng = np.random.default_rng(1)
    v = rng.normal(size=(10, 3))
    f = rng.integers(0, 10, size=(7, 3))
    ids = rng.integers(0, 2**32, size=7)
    path = tmp_path / "m.ply"
    write_mesh_ply(path, v, f, "test mesh", {"bubble_id": ids})
    v2, f2, fields = read_mesh_ply(path)
    np.testing.assert_allclose(v2, v.astype(np.float32))
    np.testing.assert_array_equal(f2, f)
    np.testing.assert_array_equal(fields["bubble_id"], ids)
    assert not list(tmp_path.glob("*.tmp*"))


def test_mesh_ply_empty_and_bad_fields(tmp_path):
    path = tmp_path / "e.ply"
    write_mesh_ply(path, np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    v, f, fields = read_mesh_ply(path)
    assert v.shape == (0, 3) and f.shape == (0, 3) and fields == {}
    with pytest.raises(ValueError, match="bubble_id"):
        write_mesh_ply(path, np.zeros((3, 3)), [[0, 1, 2]], face_fields={"bubble_id": [1, 2]})
    with pytest.raises(ValueError, match="face indices"):
        write_mesh_ply(path, np.zeros((3, 3)), [[0, 1, 3]])


@pytest.fixture(scope="module")
def swirl(tmp_path_factory):
    path = tmp_path_factory.mktemp("flow") / "flow.zarr"
    write_swirl_cache(path, n_frames=3)
    return FrameCache.open(path)


def test_surfaces_per_frame_are_the_frames_closed_liquid_surface(swirl, tmp_path):
    paths = write_surfaces(tmp_path, swirl, [0, 1, 2], threshold=0.5)
    assert [p.name for p in paths] == [frame_name(i, "ply") for i in (0, 1, 2)]
    for i, p in enumerate(paths):
        v, f, _ = read_mesh_ply(p)
        frame = swirl.frame(i)
        v_ref, f_ref = liquid_surface(swirl.grid, frame.cell_alpha_g, 0.5, frame.cell_solid)
        np.testing.assert_allclose(v, v_ref, atol=1e-6)
        np.testing.assert_array_equal(f, f_ref)
        assert len(f) > 0 and is_closed_manifold(f)
        # the liquid fills ~90% of the column below the gas layer, less the obstacle
        lo, hi = swirl.grid.origin, swirl.grid.upper
        assert 0.5 * np.prod(hi - lo) < mesh_volume(v, f) < np.prod(hi - lo)


def test_surfaces_resume_keeps_files_and_fresh_run_drops_stale(swirl, tmp_path):
    paths = write_surfaces(tmp_path, swirl, [0, 1])
    stamp = [p.stat().st_mtime_ns for p in paths]
    write_surfaces(tmp_path, swirl, [0, 1], resume=True)
    assert [p.stat().st_mtime_ns for p in paths] == stamp
    write_surfaces(tmp_path, swirl, [1])
    assert not paths[0].exists() and paths[1].exists()


def test_particle_surfaces_have_the_gas_pocket_as_a_cavity(tmp_path):
    from vfbubbles.core.frames import ParticleFrame
    from vfbubbles.core.phases import Phases
    from vfbubbles.geometry.surfaces import face_components
    from vfbubbles.io.cache import CacheWriter

    phases = Phases.two_phase("water", "air", 1000.0, 1.2)
    dx = 0.01
    g = (np.arange(16) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    alpha_g = np.where(np.linalg.norm(x - 0.08, axis=1) < 0.035, 1.0, 0.02)
    alpha = np.stack([1 - alpha_g, alpha_g], axis=1)
    rho0 = alpha @ phases.rest_density
    n = len(x)
    frame = ParticleFrame(0.0, np.arange(n), x, np.zeros((n, 3)), alpha, rho0 * dx**3, rho0, 2 * dx)
    with CacheWriter(tmp_path / "p.zarr", kind="particles", phases=phases) as w:
        w.write(0, frame)
    cache = FrameCache.open(tmp_path / "p.zarr")
    (path,) = write_surfaces(tmp_path / "out", cache, [0], theta2=0.1)
    v, f, _ = read_mesh_ply(path)
    assert is_closed_manifold(f)
    n_comp, label = face_components(f)
    volumes = sorted(mesh_volume(v, f[label == c]) for c in range(n_comp))
    assert n_comp == 2 and volumes[0] < 0 < volumes[1]  # the pocket is an inner, inverted shell
    pocket = (alpha_g == 1.0).sum() * dx**3
    assert abs(-volumes[0] - pocket) < 0.3 * pocket


def _bubbles(x, r, ids):
    x = np.asarray(x, float)
    n = len(x)
    return {"id": np.asarray(ids), "x": x, "v": np.zeros((n, 3)),
            "volume": 4 / 3 * np.pi * np.asarray(r, float) ** 3,
            "kind": np.zeros(n, np.uint8), "birth": np.zeros(n)}  # fmt: skip


def test_foam_is_the_bubbles_in_contact_at_the_free_surface(swirl, tmp_path):
    from vfbubbles.io.ply import write_bubbles_ply
    from vfbubbles.workflow.outputs import write_foam

    grid = swirl.grid
    top = grid.origin[2] + 0.9 * (grid.upper[2] - grid.origin[2])  # the swirl's free surface
    r = 0.002
    x = [[0.10, 0.10, top - 0.004], [0.10, 0.1035, top - 0.004],  # touching, at the surface
         [0.10, 0.10, 0.5], [0.10, 0.1035, 0.5],  # touching, deep in the liquid
         [0.0021, 0.10, 0.6], [0.0021, 0.1035, 0.6],  # touching, at a wall, deep
         [0.05, 0.05, top - 0.004]]  # alone at the surface  # fmt: skip
    ids = [10, 11, 20, 21, 30, 31, 40]
    out = tmp_path / "run"
    write_bubbles_ply(out / "bubbles" / frame_name(0, "ply"), _bubbles(x, [r] * 7, ids), 0.0)
    write_surfaces(out, swirl, [0])
    # the liquid surface is the large-category boundary, the top face of the last cells with
    # c_g < theta2 (z = 0.92, two cells above the swirl's alpha_g = 0.5 level): 0.024 above
    (path,) = write_foam(out, swirl, [0], depth=0.03)
    _, f, fields = read_mesh_ply(path)
    assert set(np.unique(fields["bubble_id"])) == {10, 11}
    for b in (10, 11):  # each piece closed: a sphere cut by the membrane
        assert is_closed_manifold(f[fields["bubble_id"] == b])
    # without surfaces every bubble in contact is foam
    (out / "surfaces" / frame_name(0, "ply")).unlink()
    (path,) = write_foam(out, swirl, [0])
    assert set(np.unique(read_mesh_ply(path)[2]["bubble_id"])) == {10, 11, 20, 21, 30, 31}


def stage_view(path) -> tuple[str, np.ndarray]:
    """A stage's up axis and its camera's position (stage axes)."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    cam = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    eye = cam.ComputeLocalToWorldTransform(Usd.TimeCode.Default()).ExtractTranslation()
    return str(UsdGeom.GetStageUpAxis(stage)), np.array(eye)


def test_stage_settings_are_its_identity_on_resume(swirl, tmp_path):
    """The stage is kept on resume only for the same data up, stage up and camera; another of
    any of them writes it again (the camera given in the simulation's axes, turned with it)."""
    from vfbubbles.viz.camera import Camera, camera_from_dict
    from vfbubbles.workflow.outputs import camera_identity, timed_outputs
    from vfbubbles.workflow.pipeline import add_bubbles
    from vfbubbles.workflow.scene import Outputs

    out = tmp_path / "out"
    add_bubbles(swirl.path, out, frames=slice(0, 2))
    only_usd = Outputs(surfaces=False, foam=False, usd=True)

    def stage(**settings):
        calls = []
        written = timed_outputs(out, swirl, only_usd, 0.1, None, "z", True,
                                lambda name: lambda d, t: calls.append((d, t)),
                                **settings)["usd"]  # fmt: skip
        return written, calls

    path, calls = stage()
    assert calls == [(1, 2), (2, 2)] and stage_view(path)[0] == "Z"
    assert stage()[1] == [(1, 1)]  # same settings: kept
    eye = (0.5, -2.0, 0.7)
    cam = Camera(position=eye)
    assert stage(camera=cam)[1] == [(1, 2), (2, 2)]
    np.testing.assert_allclose(stage_view(path)[1], eye)
    assert stage(camera=cam)[1] == [(1, 1)]
    assert stage(camera=cam, stage_up="y")[1] == [(1, 2), (2, 2)]
    up, turned = stage_view(path)
    assert up == "Y"
    np.testing.assert_allclose(turned, (eye[0], eye[2], -eye[1]))  # z up -> y up
    # a scene table with integers is the same camera as its floats
    assert camera_identity(camera_from_dict({"position": [0.5, -2, 0.7]})) == camera_identity(cam)
    assert camera_identity(None) == "null"
