"""Files ParaView and CFD tools take whole: the VTK PolyData series (``OUT/vtk/``, ``--vtk``) read
back by VTK with every array, value and dtype; the ``.pvd`` collections list exactly the written
frames with their times, also after an interrupted run is resumed; identical runs give identical
bytes; and every PLY file a run writes reads with plyfile and meshio, arrays included."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from plyfile import PlyData
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from vfbubbles import GridFrame, Phases, UniformGrid
from vfbubbles.cli import main
from vfbubbles.io import runfolder as rf
from vfbubbles.io.cache import CacheWriter
from vfbubbles.io.ply import (
    mesh_field_names,
    read_bubbles_ply,
    read_mesh_ply,
    read_mesh_ply_all,
    read_ply_time,
    vertex_field_from_faces,
    write_bubbles_ply,
    write_mesh_ply,
)
from vfbubbles.io.vtk_files import bubbles_vtp_bytes, mesh_vtp_bytes, polydata_bytes, pvd_bytes
from vfbubbles.workflow import pipeline
from vfbubbles.workflow.outputs import frame_times
from vfbubbles.workflow.scene import Outputs, load_scene, scenes_dir

N_FRAMES = 3
SERIES = (rf.BUBBLES, rf.SURFACES, rf.FOAM, rf.LARGE)  # large: its meshes, often empty
VELOCITY = ("vx", "vy", "vz")


# -- helpers -----------------------------------------------------------------------------------


def read_vtp(path: Path):
    """``vtkXMLPolyDataReader``'s output of a file (VTK itself, not our reader)."""
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    assert not reader.GetErrorCode(), path
    return reader.GetOutput()


def vtk_arrays(data) -> dict[str, np.ndarray]:
    """The arrays of a ``vtkPointData``/``vtkCellData``/``vtkFieldData`` by name."""
    return {data.GetArrayName(k): vtk_to_numpy(data.GetArray(k)) for k in range(data.GetNumberOfArrays())}  # fmt: skip


def triangles(poly) -> np.ndarray:
    """The polygons of a ``vtkPolyData`` as (k, 3), checking they are triangles."""
    offsets = vtk_to_numpy(poly.GetPolys().GetOffsetsArray())
    conn = vtk_to_numpy(poly.GetPolys().GetConnectivityArray())
    assert np.all(np.diff(offsets) == 3)
    return conn.reshape(-1, 3).astype(np.int64)


def random_bubbles(n: int, time: float, seed: int) -> dict[str, np.ndarray]:
    """Bubbles as the models hand them over, ids up to the PLY limit, every kind."""
    rng = np.random.default_rng(seed)
    return {
        "id": np.sort(rng.choice(2**32 - 1, size=n, replace=False)).astype(np.int64),
        "x": rng.uniform(-1.0, 1.0, (n, 3)),
        "v": rng.normal(0.0, 0.3, (n, 3)),
        "volume": 10.0 ** rng.uniform(-12, -6, n),
        "kind": rng.integers(0, 3, n),
        "birth": time - rng.uniform(0.0, 2.0, n),
    }


def pvd_rows(path: Path) -> list[tuple[float, str]]:
    """``(timestep, file)`` of each DataSet of a collection."""
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


def write_cache(path: Path, n_frames: int = N_FRAMES) -> Path:
    """A bubbly box with a gas layer on top and random flows: bubbles, a surface and foam."""
    grid = UniformGrid(np.zeros(3), np.full(3, 0.1), (8, 8, 10), {"z+": "open"})
    rng = np.random.default_rng(1)
    with CacheWriter(path, kind="grid", phases=Phases.two_phase(), grid=grid) as w:
        for i in range(n_frames):
            alpha = np.clip(0.3 + 0.1 * rng.standard_normal(grid.shape), 0.0, 1.0)
            alpha[:, :, -1] = 1.0
            u = 0.2 * rng.standard_normal((*grid.shape, 3))
            w.write(i, GridFrame.from_densities(0.05 * i, alpha, 1000.0, 1.2, u, u + 0.05))
    return path


def bubbles_cli(cache: Path, out: Path, *options: str) -> int:
    return main(["bubbles", str(cache), "--out", str(out), "-q", "--no-usd", *options])


def file_bytes(folder: Path) -> dict[str, bytes]:
    """Every output file of a run folder (not its state or lock) by relative path."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != rf.LOCK and rf.STATE not in p.parts}  # fmt: skip


# -- the files on their own ---------------------------------------------------------------------


@pytest.mark.parametrize("n", [0, 1, 257])
def test_bubble_vtp_keeps_every_ply_array_with_its_values_and_dtype(tmp_path, n):
    time = 0.125 + n
    write_bubbles_ply(tmp_path / "b.ply", random_bubbles(n, time, n), time)
    cols, t = read_bubbles_ply(tmp_path / "b.ply")
    path = tmp_path / "b.vtp"
    path.write_bytes(bubbles_vtp_bytes(cols, t))
    poly = read_vtp(path)
    assert poly.GetNumberOfPoints() == n and poly.GetNumberOfVerts() == n
    assert poly.GetNumberOfPolys() == 0
    if n:
        points = vtk_to_numpy(poly.GetPoints().GetData())
        assert points.dtype == np.float32
        np.testing.assert_array_equal(points, np.stack([cols[a] for a in "xyz"], axis=1))
        verts = vtk_to_numpy(poly.GetVerts().GetConnectivityArray())
        np.testing.assert_array_equal(verts, np.arange(n))
    got = vtk_arrays(poly.GetPointData())
    others = [name for name in cols if name not in ("x", "y", "z", *VELOCITY)]
    assert sorted(got) == sorted(["velocity", *others])
    assert set(others) >= {"radius", "volume", "id", "kind", "age"}
    assert got["velocity"].dtype == np.float32
    np.testing.assert_array_equal(
        got["velocity"].reshape(n, 3), np.stack([cols[a] for a in VELOCITY], axis=1)
    )
    for name in others:
        assert got[name].dtype == cols[name].dtype, name
        np.testing.assert_array_equal(got[name], cols[name], err_msg=name)
    assert poly.GetPointData().GetVectors().GetName() == "velocity"
    assert vtk_arrays(poly.GetFieldData())["TimeValue"].tolist() == [time]
    # pyvista (ParaView's reader underneath) sees the same
    m = pv.read(path)
    assert m.n_points == n and m.field_data["TimeValue"].tolist() == [time]
    assert m.point_data["id"].dtype == np.uint32


def test_mesh_vtp_keeps_triangles_and_fields(tmp_path):
    rng = np.random.default_rng(3)
    v = rng.normal(size=(40, 3))
    f = rng.integers(0, 40, size=(25, 3))
    per_vertex = rng.integers(0, 2**32, size=40).astype(np.uint32)
    per_face = rng.integers(0, 2**32, size=25).astype(np.uint32)
    path = tmp_path / "m.vtp"
    path.write_bytes(mesh_vtp_bytes(v, f, 2.5, "a mesh", {"a": per_vertex}, {"b": per_face}))
    poly = read_vtp(path)
    np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()), v.astype(np.float32))
    np.testing.assert_array_equal(triangles(poly), f)
    a, b = vtk_arrays(poly.GetPointData())["a"], vtk_arrays(poly.GetCellData())["b"]
    assert a.dtype == b.dtype == np.uint32
    np.testing.assert_array_equal(a, per_vertex)
    np.testing.assert_array_equal(b, per_face)
    assert vtk_arrays(poly.GetFieldData())["TimeValue"].tolist() == [2.5]
    path.write_bytes(mesh_vtp_bytes(np.zeros((0, 3)), np.zeros((0, 3), int), 0.0, "empty"))
    assert read_vtp(path).GetNumberOfPoints() == 0


def test_polydata_refuses_arrays_of_the_wrong_length_and_comments_xml_cannot_hold():
    with pytest.raises(ValueError, match="point array r has 2 tuples, expected 3"):
        polydata_bytes(np.zeros((3, 3)), "Verts", np.arange(3), np.arange(1, 4),
                       {"r": np.zeros(2)}, {}, 0.0, "c")  # fmt: skip
    with pytest.raises(ValueError, match="'--'"):
        polydata_bytes(np.zeros((0, 3)), "Verts", [], [], {}, {}, 0.0, "a -- b")


def test_pvd_lists_each_dataset_with_its_time():
    rows = [(0.0, "bubbles/frame_000000.vtp"), (0.1 + 0.2, "bubbles/frame_000007.vtp")]
    root = ET.fromstring(pvd_bytes(rows))
    got = [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]
    assert got == rows  # the time exactly (repr), not rounded


def test_foam_bubble_id_per_vertex_reads_back_per_face_too(tmp_path):
    # two pieces with their own vertices, as foam_mesh makes them
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    owner = np.array([7, 7, 2**32 - 1])
    per_vertex = vertex_field_from_faces(f, owner, 7)
    np.testing.assert_array_equal(per_vertex, [7, 7, 7, 7, 2**32 - 1, 2**32 - 1, 2**32 - 1])
    path = tmp_path / "foam.ply"
    write_mesh_ply(path, np.arange(21.0).reshape(7, 3), f, vertex_fields={"bubble_id": per_vertex})
    ply = PlyData.read(str(path))
    assert [p.name for p in ply["face"].properties] == ["vertex_indices"]  # what meshio reads
    np.testing.assert_array_equal(ply["vertex"]["bubble_id"], per_vertex)
    _, faces, fields = read_mesh_ply(path)
    np.testing.assert_array_equal(faces, f)
    np.testing.assert_array_equal(fields["bubble_id"], owner)
    assert mesh_field_names(path) == set(fields) == {"bubble_id"}
    # an older foam file, bubble_id per face: the same fields
    write_mesh_ply(path, np.arange(21.0).reshape(7, 3), f, face_fields={"bubble_id": owner})
    assert mesh_field_names(path) == set(read_mesh_ply(path)[2]) == {"bubble_id"}
    np.testing.assert_array_equal(read_mesh_ply(path)[2]["bubble_id"], owner)
    write_mesh_ply(path, np.zeros((3, 3)), [[0, 1, 2]])  # a surface: none
    assert mesh_field_names(path) == set(read_mesh_ply(path)[2]) == set()
    with pytest.raises(ValueError, match="different pieces"):
        vertex_field_from_faces([[0, 1, 2], [2, 3, 4]], [1, 2], 5)
    with pytest.raises(ValueError, match="vertex 3 is on no face"):
        vertex_field_from_faces([[0, 1, 2]], [1], 4)
    mixed = vertex_field_from_faces(f, [1, 1, 2], 7)
    mixed[0] = 5  # a file whose vertices of one face disagree is not a foam
    write_mesh_ply(path, np.zeros((7, 3)), f, vertex_fields={"bubble_id": mixed})
    with pytest.raises(ValueError, match=r"foam\.ply: vertex field bubble_id differs .* face 0"):
        read_mesh_ply(path)


def test_frame_time_read_from_the_header_and_missing_time_named(tmp_path):
    write_bubbles_ply(tmp_path / "bubbles" / "frame_000004.ply", random_bubbles(3, 0.3, 1), 0.3)
    assert read_ply_time(tmp_path / "bubbles" / "frame_000004.ply") == 0.3
    assert frame_times(tmp_path, [4]) == {4: 0.3}
    write_mesh_ply(tmp_path / "bubbles" / "frame_000005.ply", np.zeros((3, 3)), [[0, 1, 2]])
    with pytest.raises(ValueError, match=r"frame_000005\.ply: no frame time"):
        frame_times(tmp_path, [4, 5])
    (tmp_path / "x.ply").write_bytes(b"not a ply")
    with pytest.raises(ValueError, match=r"x\.ply: not a PLY file"):
        read_ply_time(tmp_path / "x.ply")


def test_vtk_is_off_by_default_and_a_scene_key_turns_it_on(tmp_path):
    assert Outputs().vtk is False
    path = tmp_path / "my.toml"
    path.write_text((scenes_dir() / "pipe.toml").read_text() + "\n[outputs]\nvtk = true\n")
    assert load_scene(path).outputs.vtk is True


# -- a run's files --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return write_cache(tmp_path_factory.mktemp("cache") / "flow.zarr")


@pytest.fixture(scope="module")
def run(cache, tmp_path_factory) -> Path:
    """An uninterrupted ``vfbubbles bubbles --vtk`` run."""
    out = tmp_path_factory.mktemp("run") / "out"
    assert bubbles_cli(cache, out, "--vtk") == 0
    return out


def test_every_frame_of_every_series_is_a_vtp_with_the_ply_data(run):
    times = {int(r["frame"]): float(r["time"]) for r in rf_stats(run)}
    assert sorted(times) == list(range(N_FRAMES))
    for series in SERIES:
        assert [i for i, _ in rf.frame_files(run / rf.VTK / series, rf.VTP)] == list(times)
        for i, t in times.items():
            poly = read_vtp(rf.RunFolder(run).vtk_frame_path(series, i))
            assert vtk_arrays(poly.GetFieldData())["TimeValue"].tolist() == [t]
            ply = run / series / rf.frame_name(i, "ply")
            if series == rf.BUBBLES:
                cols, _ = read_bubbles_ply(ply)
                got = vtk_arrays(poly.GetPointData())
                assert poly.GetNumberOfVerts() == len(cols["id"]) > 0
                np.testing.assert_array_equal(got["id"], cols["id"])
                np.testing.assert_array_equal(got["radius"], cols["radius"])
                continue
            mesh = read_mesh_ply_all(ply)
            np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()),
                                          mesh.vertices.astype(np.float32))  # fmt: skip
            np.testing.assert_array_equal(triangles(poly), mesh.faces)
            if series == rf.FOAM:
                assert len(mesh.faces) > 0
                owner = read_mesh_ply(ply)[2]["bubble_id"]
                cell = vtk_arrays(poly.GetCellData())["bubble_id"]
                point = vtk_arrays(poly.GetPointData())["bubble_id"]
                np.testing.assert_array_equal(cell, owner)
                np.testing.assert_array_equal(point, mesh.vertex_fields["bubble_id"])
                # every foam bubble is a bubble of the frame
                assert set(cell.tolist()) <= set(read_bubbles_ply(run / rf.BUBBLES /
                                                 rf.frame_name(i, "ply"))[0]["id"].tolist())  # fmt: skip


def rf_stats(out: Path) -> list[dict[str, str]]:
    from vfbubbles.io.ply import StatsCsv

    return StatsCsv.read(out / rf.STATS_CSV)


def test_each_pvd_lists_exactly_the_written_frames_with_their_times(run):
    times = [float(r["time"]) for r in rf_stats(run)]
    for series in SERIES:
        rows = pvd_rows(run / rf.VTK / f"{series}.pvd")
        assert rows == [(t, f"{series}/frame_{i:06d}.vtp") for i, t in enumerate(times)]
        assert all((run / rf.VTK / f).is_file() for _, f in rows)
        # ParaView's reader gives the series its times
        reader = pv.get_reader(run / rf.VTK / f"{series}.pvd")
        assert reader.time_values == times


def test_identical_runs_give_identical_bytes(cache, run, tmp_path):
    out = tmp_path / "again"
    assert bubbles_cli(cache, out, "--vtk") == 0
    a, b = file_bytes(run), file_bytes(out)
    assert sorted(a) == sorted(b)
    assert sum(name.endswith(".vtp") for name in a) == len(SERIES) * N_FRAMES
    for name in a:
        if name != rf.RUN_JSON:  # it names the folder it was written to
            assert a[name] == b[name], name


def test_a_killed_vtk_stage_lists_no_unwritten_frame_and_resumes_to_identical_files(
    cache, run, tmp_path
):
    out = tmp_path / "killed"

    def stop_vtk_after_first_frame(name: str):
        if name != "vtk":
            return None

        def bar(done: int, total: int) -> None:
            if done == 1:
                raise KeyboardInterrupt

        return bar

    outputs = Outputs(usd=False, vtk=True)
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_bubbles(cache, out, outputs, stage_progress=stop_vtk_after_first_frame)
    for series in SERIES:
        pvd = out / rf.VTK / f"{series}.pvd"
        assert not pvd.exists() or all((out / rf.VTK / f).is_file() for _, f in pvd_rows(pvd))
    assert (out / rf.VTK / rf.BUBBLES / "frame_000000.vtp").is_file()
    assert bubbles_cli(cache, out, "--vtk", "--resume") == 0
    a, b = file_bytes(run), file_bytes(out)
    assert sorted(a) == sorted(b)
    for name in a:
        if name != rf.RUN_JSON:
            assert a[name] == b[name], name
    # a lost frame: a run killed before making it again leaves no collection that lists it
    lost = out / rf.VTK / rf.FOAM / "frame_000002.vtp"
    lost.unlink()
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_bubbles(cache, out, outputs, stage_progress=stop_vtk_after_first_frame,
                             resume=True)  # fmt: skip
    assert not lost.exists()
    for series in SERIES:
        pvd = out / rf.VTK / f"{series}.pvd"
        assert not pvd.exists() or all((out / rf.VTK / f).is_file() for _, f in pvd_rows(pvd))
    # a damaged frame is made again on resume, the collection stays whole
    damaged = out / rf.VTK / rf.FOAM / "frame_000001.vtp"
    damaged.write_bytes(damaged.read_bytes()[:100])
    assert bubbles_cli(cache, out, "--vtk", "--resume") == 0
    assert file_bytes(out) == {**file_bytes(run), rf.RUN_JSON: file_bytes(out)[rf.RUN_JSON]}


def test_without_the_switch_no_vtk_files(cache, tmp_path):
    out = tmp_path / "plain"
    assert bubbles_cli(cache, out, "--frames", "0:1") == 0
    assert not (out / rf.VTK).exists()


# -- other tools read every PLY we write ----------------------------------------------------------


def test_plyfile_reads_every_ply_of_a_run_with_its_arrays(run):
    for series in SERIES:
        for _, path in rf.frame_files(run / series, "ply"):
            ply = PlyData.read(str(path))
            names = [p.name for p in ply["vertex"].properties]
            if series == rf.BUBBLES:
                assert names[:3] == ["x", "y", "z"] and {"radius", "id", "kind", "age"} <= set(
                    names
                )
                continue
            assert names[:3] == ["x", "y", "z"]
            assert ("bubble_id" in names) == (series == rf.FOAM)
            assert [p.name for p in ply["face"].properties] == ["vertex_indices"]
            assert ("large_id" in names) == (series == rf.LARGE)
            if ply["face"].count == 0:  # a frame without large bubbles: an empty mesh
                assert len(read_mesh_ply(path)[1]) == 0
                continue
            np.testing.assert_array_equal(np.stack(ply["face"]["vertex_indices"]),
                                          read_mesh_ply(path)[1])  # fmt: skip


def test_meshio_reads_every_ply_of_a_run_with_its_arrays(run):
    meshio = pytest.importorskip("meshio")  # in the test extra
    for series in SERIES:
        for _, path in rf.frame_files(run / series, "ply"):
            m = meshio.read(path)
            if series == rf.BUBBLES:
                cols, _ = read_bubbles_ply(path)
                np.testing.assert_array_equal(m.points, np.stack([cols[a] for a in "xyz"], 1))
                assert sorted(m.point_data) == sorted(set(cols) - {"x", "y", "z"})
                for name, values in m.point_data.items():
                    # meshio 5 reads a binary PLY 'uchar' as int8 (its table); kinds are 0..2
                    np.testing.assert_array_equal(values, cols[name], err_msg=name)
                continue
            v, f, fields = read_mesh_ply(path)
            np.testing.assert_array_equal(m.points, v.astype(np.float32))
            assert [c.type for c in m.cells] == (["triangle"] if len(f) else [])
            if len(f):
                np.testing.assert_array_equal(m.cells[0].data, f)
            if series == rf.FOAM:
                bid = m.point_data["bubble_id"]
                assert bid.dtype == np.uint32
                np.testing.assert_array_equal(bid[f[:, 0]], fields["bubble_id"])
