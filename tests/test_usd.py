"""The run's USD stage: what ``write_usd`` reads from the per-frame files must read back at each
time code (bubbles, liquid surface, foam), with the stage metadata and an atomic write."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData, PlyElement, PlyParseError
from pxr import Gf, Sdf, Usd, UsdGeom

from vfbubbles import __version__
from vfbubbles.core.categories import BubbleKind
from vfbubbles.geometry.foam import icosphere
from vfbubbles.geometry.surfaces import write_mesh_ply
from vfbubbles.io import usd
from vfbubbles.io.ply import (
    StatsCsv,
    frame_name,
    read_bubbles_ply,
    vertex_field_from_faces,
    write_bubbles_ply,
)
from vfbubbles.io.ply import write_mesh_ply as ply_write_mesh
from vfbubbles.io.usd import read_usd_bubbles, read_usd_mesh, write_usd

FPS = 25.0
FRAMES = (3, 4, 5, 6)  # not starting at 0: time codes are the frame indices
EMPTY_BUBBLES = 5  # a frame with zero bubbles
NO_SURFACE = 4  # a frame without surface and foam files


def random_bubbles(n: int, time: float, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "id": rng.choice(2**32 - 1, size=n, replace=False).astype(np.int64),
        "x": rng.uniform(-2.0, 2.0, (n, 3)),
        "v": rng.normal(0.0, 0.3, (n, 3)),
        "volume": 10.0 ** rng.uniform(-9, -5, n),
        "kind": rng.integers(0, 3, n).astype(np.int8),
        "birth": time - rng.uniform(0.0, 3.0, n),
    }


def write_foam_ply(path: Path, v: np.ndarray, f: np.ndarray, bubble_id: np.ndarray) -> None:
    """A foam mesh as the lead writes it: the surface layout plus a per-face ``bubble_id``."""
    vertex = np.empty(len(v), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    for a, name in enumerate("xyz"):
        vertex[name] = v[:, a]
    face = np.empty(len(f), dtype=[("vertex_indices", "<i4", (3,)), ("bubble_id", "<i4")])
    face["vertex_indices"] = f
    face["bubble_id"] = bubble_id
    path.parent.mkdir(parents=True, exist_ok=True)
    PlyData(
        [PlyElement.describe(vertex, "vertex"), PlyElement.describe(face, "face")],
        text=False,
        byte_order="<",
    ).write(str(path))


def make_run(out: Path, frames=FRAMES, n: int = 300, foam: bool = True) -> None:
    """Bubbles, surfaces and foam of a few frames, and their stats rows."""
    stats = StatsCsv(out / "stats.csv", ("frame", "time"))
    sv, sf = icosphere(2)
    for k, i in enumerate(frames):
        t = i / FPS
        m = 0 if i == EMPTY_BUBBLES else n + 17 * k
        write_bubbles_ply(out / "bubbles" / frame_name(i, "ply"), random_bubbles(m, t, i), t)
        stats.append({"frame": i, "time": t})
        if i == NO_SURFACE:
            continue
        # meshes of a different size each frame (the topology changes)
        v = np.concatenate([sv * (1.0 + 0.1 * k), sv[: 10 * k] + 3.0])
        write_mesh_ply(out / "surfaces" / frame_name(i, "ply"), v, sf)
        if foam:
            fv, ff = icosphere(1)
            reps = k + 1
            fv = np.concatenate([fv * 0.1 + j for j in range(reps)])
            ff = np.concatenate([ff + j * len(icosphere(1)[0]) for j in range(reps)])
            bid = np.repeat(np.arange(reps, dtype=np.int32) + 100 * i, len(icosphere(1)[1]))
            write_foam_ply(out / "foam" / frame_name(i, "ply"), fv, ff, bid)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    make_run(out)
    return out


@pytest.fixture(scope="module")
def scene(run_dir) -> Path:
    calls = []
    path = write_usd(run_dir, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(k + 1, len(FRAMES)) for k in range(len(FRAMES))]
    return path


def test_written_where_expected_no_temp_left(run_dir, scene):
    assert scene == run_dir / "scene.usdc"
    assert scene.is_file()
    assert Usd.Stage.Open(str(scene)).GetRootLayer().GetFileFormat().formatId == "usdc"
    assert [p.name for p in run_dir.iterdir() if "tmp" in p.name] == []


def test_stage_metadata(scene):
    stage = Usd.Stage.Open(str(scene))
    assert stage.GetTimeCodesPerSecond() == pytest.approx(FPS)
    assert stage.GetFramesPerSecond() == pytest.approx(FPS)
    assert stage.GetStartTimeCode() == FRAMES[0]
    assert stage.GetEndTimeCode() == FRAMES[-1]
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetPath() == "/World"
    info = stage.GetRootLayer().customLayerData["vfbubbles"]
    assert info["version"] == __version__
    assert list(info["frames"]) == list(FRAMES)
    np.testing.assert_allclose(list(info["times"]), np.array(FRAMES) / FPS)


def test_prototypes_one_per_kind(scene):
    stage = Usd.Stage.Open(str(scene))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Bubbles"))
    assert inst
    targets = inst.GetPrototypesRel().GetTargets()
    assert [t.name for t in targets] == [k.label for k in BubbleKind]
    colors = set()
    for t in targets:
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(t))
        pts = np.asarray(mesh.GetPointsAttr().Get())
        np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 1.0, rtol=1e-6)  # unit sphere
        colors.add(tuple(mesh.GetDisplayColorPrimvar().Get()[0]))
    assert len(colors) == len(BubbleKind)


def test_bubbles_read_back_at_each_time(run_dir, scene):
    stage = Usd.Stage.Open(str(scene))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Bubbles"))
    for i in FRAMES:
        cols, _ = read_bubbles_ply(run_dir / "bubbles" / frame_name(i, "ply"))
        order = np.argsort(cols["id"].astype(np.int64))  # the stage holds them by id
        cols = {k: v[order] for k, v in cols.items()}
        got = read_usd_bubbles(scene, i)
        for a, b in zip(got.values(), read_usd_bubbles(stage, i).values(), strict=True):
            np.testing.assert_array_equal(a, b)
        pos = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)
        vel = np.stack([cols["vx"], cols["vy"], cols["vz"]], axis=1)
        np.testing.assert_array_equal(got["positions"], pos.astype(np.float32))
        np.testing.assert_array_equal(got["velocities"], vel.astype(np.float32))
        np.testing.assert_array_equal(got["scales"], np.repeat(cols["radius"][:, None], 3, 1))
        np.testing.assert_array_equal(got["ids"], cols["id"].astype(np.int64))
        assert got["ids"].dtype == np.int64
        np.testing.assert_array_equal(got["proto_indices"], cols["kind"])
        if i == EMPTY_BUBBLES:
            assert all(len(a) == 0 for a in got.values())
            continue
        assert len(got["ids"]) > 0
        # the authored extent bounds every sphere
        lo, hi = (np.array(e) for e in inst.GetExtentAttr().Get(i))
        r = cols["radius"][:, None]
        assert np.all(pos - r >= lo - 1e-6) and np.all(pos + r <= hi + 1e-6)
        # and the whole ids attribute is int64 in the file
        assert inst.GetIdsAttr().GetTypeName() == "int64[]"


def test_velocities_are_units_per_second(run_dir, scene):
    """Between two samples USD moves instances by velocity * seconds, not by interpolation."""
    stage = Usd.Stage.Open(str(scene))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Bubbles"))
    i = FRAMES[0]
    got = read_usd_bubbles(scene, i)
    xf = inst.ComputeInstanceTransformsAtTime(Usd.TimeCode(i + 0.5), Usd.TimeCode(i))
    moved = np.array([np.array(Gf.Matrix4d(m).ExtractTranslation()) for m in xf])
    want = got["positions"] + got["velocities"] * (0.5 / FPS)
    np.testing.assert_allclose(moved, want, atol=1e-5)


def test_surface_and_foam_read_back_at_each_time(run_dir, scene):
    stage = Usd.Stage.Open(str(scene))
    for prim in ("/World/LiquidSurface", "/World/Foam"):
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(prim))
        assert mesh
        assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
        assert mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.rightHanded
    folders = {"/World/LiquidSurface": "surfaces", "/World/Foam": "foam"}
    for i in FRAMES:
        for prim, folder in folders.items():
            got = read_usd_mesh(scene, prim, i)
            ply_path = run_dir / folder / frame_name(i, "ply")
            if i == NO_SURFACE:
                assert not ply_path.exists()
                assert len(got["points"]) == len(got["face_vertex_counts"]) == 0
                assert len(got["face_vertex_indices"]) == 0
                continue
            ply = PlyData.read(str(ply_path))
            v = np.stack([ply["vertex"][a] for a in "xyz"], axis=1)
            f = np.stack(ply["face"]["vertex_indices"])
            np.testing.assert_array_equal(got["points"], v)
            np.testing.assert_array_equal(got["face_vertex_counts"], np.full(len(f), 3))
            np.testing.assert_array_equal(got["face_vertex_indices"], f.reshape(-1))
            if folder == "foam":
                np.testing.assert_array_equal(got["bubble_id"], ply["face"]["bubble_id"])
            else:
                assert "bubble_id" not in got


def test_mesh_normals_outward_unit(scene):
    """The liquid surface of the test run is a scaled icosphere: normals = points / |points|."""
    stage = Usd.Stage.Open(str(scene))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/LiquidSurface"))
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    i = FRAMES[0]
    pts = np.asarray(mesh.GetPointsAttr().Get(i))
    nrm = np.asarray(mesh.GetNormalsAttr().Get(i))
    assert nrm.shape == pts.shape
    unit = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    assert np.all(np.sum(nrm * unit, axis=1) > 0.99)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, rtol=1e-5)
    assert len(mesh.GetNormalsAttr().Get(NO_SURFACE)) == 0


def test_stage_validates(scene):
    """USD's own validators (schema types, stage metadata, material bindings) find nothing."""
    UsdValidation = pytest.importorskip("pxr.UsdValidation")
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(scene)))
    assert [e.GetMessage() for e in errors] == []


def test_foam_bubble_id_is_uniform_int_primvar(scene):
    stage = Usd.Stage.Open(str(scene))
    pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/World/Foam")).GetPrimvar("bubble_id")
    assert pv
    assert pv.GetInterpolation() == UsdGeom.Tokens.uniform
    assert pv.GetTypeName() == "int[]"
    i = FRAMES[0]
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Foam"))
    assert len(pv.Get(i)) == len(mesh.GetFaceVertexCountsAttr().Get(i))


def test_foam_bubble_id_per_vertex_as_write_foam_writes_it(tmp_path):
    """``outputs.write_foam`` stores ``bubble_id`` per vertex (meshio reads no per-face PLY
    property): the stage still gets the foam's per-face ``bubble_id`` primvar, each face the id
    of the bubble whose piece it is."""
    fv, ff = icosphere(1)
    pieces = 3
    v = np.concatenate([fv * 0.1 + j for j in range(pieces)])
    f = np.concatenate([ff + j * len(fv) for j in range(pieces)])
    owner = np.repeat(np.arange(pieces, dtype=np.int64) + 700, len(ff))
    for i in (0, 1):
        write_bubbles_ply(tmp_path / "bubbles" / frame_name(i, "ply"), random_bubbles(4, i, i), i)
        path = tmp_path / "foam" / frame_name(i, "ply")
        bid = vertex_field_from_faces(f, owner + i, len(v))
        ply_write_mesh(path, v, f, "vfbubbles foam", vertex_fields={"bubble_id": bid})
        assert "bubble_id" not in PlyData.read(str(path))["face"].data.dtype.names
    stage = Usd.Stage.Open(str(write_usd(tmp_path)))
    pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/World/Foam")).GetPrimvar("bubble_id")
    assert pv and pv.GetInterpolation() == UsdGeom.Tokens.uniform
    for i in (0, 1):
        np.testing.assert_array_equal(
            read_usd_mesh(stage, "/World/Foam", i)["bubble_id"], owner + i
        )


def test_options_fps_up_axis_path(run_dir, tmp_path):
    dest = tmp_path / "other" / "run.usda"
    path = write_usd(run_dir, fps=60.0, up_axis="y", path=dest)
    assert path == dest and dest.is_file()
    stage = Usd.Stage.Open(str(dest))
    assert stage.GetTimeCodesPerSecond() == 60.0
    assert stage.GetFramesPerSecond() == 60.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert len(read_usd_bubbles(dest, FRAMES[0])["ids"]) > 0
    with pytest.raises(ValueError, match="up_axis"):
        write_usd(run_dir, up_axis="X", path=tmp_path / "bad.usdc")
    with pytest.raises(ValueError, match="fps"):
        write_usd(run_dir, fps=0.0, path=tmp_path / "bad.usdc")
    with pytest.raises(ValueError, match="usdc"):
        write_usd(run_dir, path=tmp_path / "bad.usdz")
    assert list(tmp_path.glob("bad*")) == []


def test_fps_from_frame_spacing_without_stats(tmp_path):
    """Every other frame of a 30 fps run, times from the PLY headers: 30 frames per second, not
    29.999999999999996."""
    for i in (0, 2, 4):
        t = 1.0 + i / 30
        b = random_bubbles(5, t, i)
        write_bubbles_ply(tmp_path / "bubbles" / frame_name(i, "ply"), b, t)
    stage = Usd.Stage.Open(str(write_usd(tmp_path)))
    assert stage.GetTimeCodesPerSecond() == 30.0
    assert stage.GetFramesPerSecond() == 30.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 4.0)
    # no surfaces or foam: no such prims
    assert not stage.GetPrimAtPath("/World/LiquidSurface")
    assert not stage.GetPrimAtPath("/World/Foam")


def test_bubbles_only_surfaces_only_and_all_empty(tmp_path):
    # surfaces only: no instancer; reading bubbles gives empty arrays
    sv, sf = icosphere(1)
    write_mesh_ply(tmp_path / "a" / "surfaces" / frame_name(0, "ply"), sv, sf)
    write_mesh_ply(tmp_path / "a" / "surfaces" / frame_name(1, "ply"), sv * 2, sf)
    p = write_usd(tmp_path / "a")
    stage = Usd.Stage.Open(str(p))
    assert not stage.GetPrimAtPath("/World/Bubbles")
    assert stage.GetTimeCodesPerSecond() == 24.0  # no times anywhere: the USD default
    assert all(len(a) == 0 for a in read_usd_bubbles(p, 0).values())
    np.testing.assert_array_equal(
        read_usd_mesh(p, "/World/LiquidSurface", 1)["points"], (sv * 2).astype(np.float32)
    )
    # every frame without bubbles
    for i in range(3):
        write_bubbles_ply(
            tmp_path / "b" / "bubbles" / frame_name(i, "ply"), random_bubbles(0, i, i), i
        )
    p = write_usd(tmp_path / "b")
    for i in range(3):
        got = read_usd_bubbles(p, i)
        assert got["positions"].shape == (0, 3) and got["ids"].shape == (0,)
    # nothing at all
    with pytest.raises(FileNotFoundError):
        write_usd(tmp_path / "c")


def test_rewrite_replaces_and_failure_keeps_earlier_stage(tmp_path):
    out = tmp_path / "run"
    make_run(out, frames=(0, 1), n=20, foam=False)
    first = write_usd(out)
    assert len(read_usd_bubbles(first, 1)["ids"]) == 20 + 17
    # a second run into the same folder replaces the stage
    make_run(out, frames=(0, 1), n=50, foam=False)
    assert write_usd(out) == first
    assert len(read_usd_bubbles(first, 1)["ids"]) == 50 + 17
    before = first.read_bytes()
    # a broken frame file makes the write fail: the earlier stage stays, no temp file is left
    (out / "bubbles" / frame_name(2, "ply")).write_bytes(b"ply\nformat nonsense\n")
    for _ in range(2):  # and again: the failed stage does not block the next try
        with pytest.raises(PlyParseError):
            write_usd(out)
        assert first.read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == [
        "bubbles",
        "scene.usdc",
        "stats.csv",
        "surfaces",
    ]


def test_output_folder_created(tmp_path):
    make_run(tmp_path / "run", frames=(0,), n=3, foam=False)
    p = write_usd(tmp_path / "run", path=tmp_path / "new" / "deep" / "s.usdc")
    assert p.is_file()


def test_saved_as_it_goes_reads_back_the_same(run_dir, scene, tmp_path, monkeypatch):
    """Big runs save the layer every few million elements; saving after every frame changes
    nothing in what reads back."""
    monkeypatch.setattr(usd, "FLUSH_ELEMENTS", 1)
    saves = []
    real_save = Sdf.Layer.Save
    monkeypatch.setattr(Sdf.Layer, "Save", lambda self, *a: saves.append(1) or real_save(self, *a))
    flushed = write_usd(run_dir, path=tmp_path / "flushed.usdc")
    assert len(saves) >= len(FRAMES)
    for i in FRAMES:
        for a, b in zip(
            read_usd_bubbles(scene, i).values(), read_usd_bubbles(flushed, i).values(), strict=True
        ):
            np.testing.assert_array_equal(a, b)
        for prim in ("/World/LiquidSurface", "/World/Foam"):
            want, got = read_usd_mesh(scene, prim, i), read_usd_mesh(flushed, prim, i)
            assert want.keys() == got.keys()
            for k in want:
                np.testing.assert_array_equal(want[k], got[k])


def test_read_usd_mesh_missing_prim(tmp_path):
    make_run(tmp_path, frames=(0,), n=3, foam=False)
    p = write_usd(tmp_path)
    with pytest.raises(KeyError, match="/World/Foam"):
        read_usd_mesh(p, "/World/Foam", 0)
