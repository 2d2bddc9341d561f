"""VTK and EnSight sources (``vfbubbles.io.readers.vtk.VTKSeries``): files written here from the real
OpenFOAM case in shared/data (its mesh as VTK hexahedra in OpenFOAM's cell order, its fields as
cell data) must give the frames the OpenFOAM reader gives; bad files must be named clearly."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from foamlib import FoamFile

from vfbubbles import FrameError
from vfbubbles.io.readers import open_source
from vfbubbles.io.readers.openfoam import OpenFOAMCase
from vfbubbles.io.readers.vtk import VTKSeries

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "openfoam"
needs_data = pytest.mark.skipif(
    not DATA.is_dir(), reason="shared/data/openfoam is not beside the repo"
)
PICK = (0, 10, 20)  # frames of bubbleColumn2D at t = 0, 5, 10 s
FIELDS = (("alpha.air", 1), ("alpha.water", 1), ("U.air", 3), ("U.water", 3))
# VTK_HEXAHEDRON corner order as (x, y, z) offsets in the cell's bounding box
HEX = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]


# -- writing VTK data from an OpenFOAM case -------------------------------------------------------


def hexahedra(case: OpenFOAMCase) -> tuple[np.ndarray, np.ndarray]:
    """The polyMesh points and, per cell in OpenFOAM's order, its 8 point ids as a VTK hexahedron."""
    points = np.asarray(FoamFile(case.path / "constant" / "polyMesh" / "points")[None], float)
    at = {tuple(np.round(p, 9)): i for i, p in enumerate(points)}
    m = case.mesh
    conn = np.array(
        [
            [at[tuple(np.round(np.where(c, m.cell_hi[i], m.cell_lo[i]), 9))] for c in HEX]
            for i in range(m.n_cells)
        ]
    )
    return points, conn


def openfoam_fields(case: OpenFOAMCase, index: int) -> dict[str, np.ndarray]:
    """The cell fields of one time as OpenFOAMCase reads them, and the phase densities it computes."""
    out = {}
    for name, k in FIELDS:
        v = case.cell_field(index, name, k, required=False)
        if v is not None:  # alpha.water is not written at t = 0
            out[name] = v
    for ph in case.phase_names:
        rho = case.phase_density(index, ph)
        out[f"rho.{ph}"] = np.broadcast_to(rho, (case.mesh.n_cells,)).astype(np.float64)
    return out


def unstructured(points, conn, fields: dict[str, np.ndarray]) -> pv.UnstructuredGrid:
    ug = pv.UnstructuredGrid({pv.CellType.HEXAHEDRON: conn}, points)
    for name, v in fields.items():
        ug.cell_data[name] = v
    return ug


def write_pvd(path: Path, entries: list[tuple[float, str]]) -> Path:
    sets = "".join(f'    <DataSet timestep="{t!r}" part="0" file="{f}"/>\n' for t, f in entries)
    path.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                    f"  <Collection>\n{sets}  </Collection>\n</VTKFile>\n")  # fmt: skip
    return path


def write_series(path: Path, entries: list[tuple[float, str]]) -> Path:
    files = [{"name": f, "time": t} for t, f in entries]
    path.write_text(json.dumps({"file-series-version": "1.0", "files": files}))
    return path


class Written:
    """VTK files of the three picked times of a case, beside the OpenFOAMCase they came from."""

    def __init__(self, case: OpenFOAMCase, folder: Path, rename: dict[str, str] | None = None,
                 pick: tuple[int, ...] = PICK):  # fmt: skip
        self.case = case
        self.folder = folder
        self.pick = pick
        self.points, self.conn = hexahedra(case)
        self.fields = [openfoam_fields(case, i) for i in pick]
        self.times = [float(case.times[i]) for i in pick]
        folder.mkdir(parents=True, exist_ok=True)
        self.entries = []
        for t, f in zip(self.times, self.fields, strict=True):
            f = {(rename or {}).get(k, k): v for k, v in f.items()}
            name = f"flow_{t:g}.vtu"
            unstructured(self.points, self.conn, f).save(folder / name)
            self.entries.append((t, name))
        self.pvd = write_pvd(folder / "flow.pvd", self.entries)
        self.series = write_series(folder / "flow.vtu.series", self.entries)

    def rewrite(self, k: int, **changes) -> Path:
        """Write picked frame k again with some fields changed (None drops a field)."""
        f = dict(self.fields[k])
        for name, v in changes.items():
            name = name.replace("_", ".")
            if v is None:
                f.pop(name)
            else:
                f[name] = v
        path = self.folder / self.entries[k][1]
        unstructured(self.points, self.conn, f).save(path)
        return path


@pytest.fixture(scope="module")
def case2d() -> OpenFOAMCase:
    if not DATA.is_dir():
        pytest.skip("shared/data/openfoam is not beside the repo")
    return OpenFOAMCase(DATA / "bubbleColumn2D")


@pytest.fixture(scope="module")
def written(case2d, tmp_path_factory) -> Written:
    return Written(case2d, tmp_path_factory.mktemp("vtu"))


@pytest.fixture
def scratch(case2d, tmp_path) -> Written:
    """Files a test may damage."""
    return Written(case2d, tmp_path / "vtu")


def assert_same_frame(a, b, rtol: float = 0.0, atol: float = 0.0) -> None:
    assert a.time == b.time
    for name in ("cell_alpha_g", "cell_c_g", "cell_u_liquid", "cell_u_gas"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            if rtol == 0 and atol == 0:
                np.testing.assert_array_equal(x, y, err_msg=name)
            else:
                np.testing.assert_allclose(x, y, rtol=rtol, atol=atol, err_msg=name)
    assert (a.cell_solid is None) == (b.cell_solid is None)


def assert_same_grid(g, h, rtol: float = 0.0) -> None:
    assert g.shape == h.shape
    np.testing.assert_allclose(g.origin, h.origin, rtol=rtol, atol=rtol * 1e-3)
    np.testing.assert_allclose(g.cell_size, h.cell_size, rtol=rtol)
    assert g.boundary == h.boundary


# -- the same frames as the OpenFOAM reader -------------------------------------------------------


@needs_data
@pytest.mark.parametrize("kind", ["pvd", "series"])
def test_vtu_collection_and_series_give_the_openfoam_frames(written, kind):
    case = written.case
    s = VTKSeries(getattr(written, kind), open_faces=["y-", "y+"])  # VTK has no patch types
    assert s.kind == "grid" and s.format == kind and s.mesh_kind == "uniform"
    assert_same_grid(s.grid, case.grid)
    np.testing.assert_array_equal(s.times, [0.0, 5.0, 10.0])
    np.testing.assert_array_equal(s.indices, [0, 1, 2])
    assert len(s) == 3
    assert s.phases.names == ("water", "air") and s.phases.gas_name == "air"
    for name in ("air", "water"):
        np.testing.assert_allclose(
            s.phases.rest_density[s.phases.names.index(name)],
            case.phases.rest_density[case.phases.names.index(name)],
            rtol=1e-12,
        )
    assert s.fields["alpha_g"] == "alpha.air" and s.fields["u_gas"] == "U.air"
    for k, i in enumerate(PICK):
        assert_same_frame(s.frame(k), case.frame(i))
    with pytest.raises(FrameError, match=r"no frame 3; frames are 0..2"):
        s.frame(3)


@needs_data
def test_open_source_chooses_the_vtk_reader_and_cell_size_resamples(written):
    s = open_source(written.pvd)
    assert isinstance(s, VTKSeries) and s.grid.boundary["y+"] == "wall"
    r = open_source(written.series, cell_size=0.02)
    assert r.mesh_kind == "resampled" and np.all(r.grid.cell_size <= 0.02 + 1e-12)
    before = (written.fields[1]["alpha.air"] * written.case.mesh.volumes).sum()
    assert (r.frame(1).cell_alpha_g * r.grid.cell_volume).sum() == pytest.approx(before, rel=1e-9)
    with pytest.raises(FrameError, match=r"gas='helium': no field alpha.helium"):
        open_source(written.pvd, gas="helium")


@needs_data
def test_legacy_vtk_file_with_cells_in_another_order_is_mapped_by_centres(written, tmp_path):
    rng = np.random.default_rng(0)
    cells = rng.permutation(len(written.conn))
    pts = rng.permutation(len(written.points))
    new_id = np.empty_like(pts)
    new_id[pts] = np.arange(pts.size)
    fields = {k: v[cells] for k, v in written.fields[1].items()}
    ug = unstructured(written.points[pts], new_id[written.conn[cells]], fields)
    ug.field_data["TimeValue"] = [5.0]
    for binary in (True, False):
        path = tmp_path / f"flow_{binary}.vtk"
        ug.save(path, binary=binary)
        s = VTKSeries(path)
        assert s.format == "file" and len(s) == 1 and s.times.tolist() == [5.0]
        if binary:
            assert_same_frame(s.frame(0), written.case.frame(PICK[1]))
        else:  # ASCII legacy files hold fewer digits
            assert_same_frame(s.frame(0), written.case.frame(PICK[1]), rtol=1e-5, atol=1e-9)
    ug.field_data.clear()
    ug.save(tmp_path / "plain.vtu")
    assert VTKSeries(tmp_path / "plain.vtu").times.tolist() == [0.0]


@needs_data
def test_multiblock_uses_the_internal_block_and_skips_patches(written, tmp_path):
    entries = []
    for k, (t, f) in enumerate(zip(written.times, written.fields, strict=True)):
        ug = unstructured(written.points, written.conn, f)
        patch = ug.extract_surface(algorithm=None).clip("y", origin=(0, 0.01, 0), invert=True)
        mb = pv.MultiBlock({"internal": ug, "boundary": pv.MultiBlock({"inlet": patch})})
        mb.save(tmp_path / f"case_{k}.vtm")
        entries.append((t, f"case_{k}.vtm"))
    s = VTKSeries(write_series(tmp_path / "case.vtm.series", entries))
    assert s.format == "series"
    for k, i in enumerate(PICK):
        assert_same_frame(s.frame(k), written.case.frame(i))
    text = dict(s.describe())["volume"]
    assert "'internal'" in text and "skipped: boundary/inlet" in text
    one = VTKSeries(tmp_path / "case_2.vtm")  # one file, no TimeValue: time 0
    assert one.times.tolist() == [0.0]
    assert_same_frame(replace(one.frame(0), time=10.0), written.case.frame(PICK[2]))


@needs_data
def test_image_data_series_maps_directly(written, tmp_path):
    case = written.case
    g = case.grid
    perm = case.cell_order
    entries = []
    for k, (t, f) in enumerate(zip(written.times, written.fields, strict=True)):
        img = pv.ImageData(dimensions=np.array(g.shape) + 1, spacing=g.cell_size, origin=g.origin)
        for name, v in f.items():
            on_grid = v[perm].reshape(*g.shape, *v.shape[1:])  # [ix, iy, iz]
            axes = (2, 1, 0) if v.ndim == 1 else (2, 1, 0, 3)  # VTK: x fastest
            img.cell_data[name] = on_grid.transpose(axes).reshape(v.shape)
        img.save(tmp_path / f"img_{k}.vti")
        entries.append((t, f"img_{k}.vti"))
    s = VTKSeries(write_series(tmp_path / "img.vti.series", entries), open_faces=["y-", "y+"])
    assert s.mesh_kind == "uniform" and "image cells" in dict(s.describe())["mesh"]
    assert_same_grid(s.grid, g, rtol=1e-15)
    for k, i in enumerate(PICK):
        assert_same_frame(s.frame(k), case.frame(i), rtol=1e-15)
    r = VTKSeries(tmp_path / "img_1.vti", cell_size=0.01)
    assert r.mesh_kind == "resampled"
    before = (written.fields[1]["alpha.air"] * case.mesh.volumes).sum()
    assert (r.frame(0).cell_alpha_g * r.grid.cell_volume).sum() == pytest.approx(before, rel=1e-9)


@needs_data
def test_graded_mesh_is_resampled_like_openfoams_and_conserves_gas(case2d, tmp_path):
    dst = tmp_path / "case"
    for name in ("constant", "system", "0", "5", "10"):
        shutil.copytree(case2d.path / name, dst / name)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    f = FoamFile(dst / "constant" / "polyMesh" / "points")
    p = np.asarray(f[None]).copy()
    p[:, 1] = p[:, 1] ** 1.5  # grade the cells along y; they stay boxes
    f[None] = p
    (dst / "0" / "C").unlink()
    graded = OpenFOAMCase(dst)
    assert graded.mesh_kind == "resampled"
    points, conn = hexahedra(graded)
    entries = []
    for i in range(3):
        unstructured(points, conn, openfoam_fields(graded, i)).save(tmp_path / f"g{i}.vtu")
        entries.append((float(graded.times[i]), f"g{i}.vtu"))
    s = VTKSeries(write_pvd(tmp_path / "g.pvd", entries))
    assert s.mesh_kind == "resampled" and s.grid.shape == graded.grid.shape
    for i in range(3):
        a = s.frame(i)
        assert_same_frame(a, graded.frame(i), rtol=1e-12, atol=1e-15)
        alpha = openfoam_fields(graded, i)["alpha.air"]
        before = (alpha * graded.mesh.volumes).sum()
        assert (a.cell_alpha_g * s.grid.cell_volume).sum() == pytest.approx(before, rel=1e-9)


# -- EnSight -------------------------------------------------------------------------------------


def write_ensight_gold(folder: Path, points, conn, frames, times) -> Path:
    """An EnSight Gold ASCII case: part 1 the hexahedra (per-element variables), part 2 a few
    boundary quads (no variables), as Fluent and CFX exports hold volume and boundary parts."""
    folder.mkdir(parents=True, exist_ok=True)

    def column(v):
        return "\n".join(f"{x:.9e}" for x in v)

    quads = conn[:5, :4]  # the bottom faces of a few cells
    geo = ["vfbubbles test", "geometry", "node id off", "element id off"]
    for part, (name, kind, cells) in enumerate(
        (("internalMesh", "hexa8", conn), ("walls", "quad4", quads)), start=1
    ):
        geo += ["part", str(part), name, "coordinates", str(len(points))]
        geo += [column(points[:, a]) for a in range(3)]
        geo += [kind, str(len(cells))]
        geo += [" ".join(str(int(i) + 1) for i in row) for row in cells]
    (folder / "flow.geo").write_text("\n".join(geo) + "\n")
    names = list(frames[-1])
    for k, f in enumerate(frames):
        for name in names:  # EnSight has each variable at every time: alpha.water at t = 0 too
            v = f[name] if name != "alpha.water" else f.get(name, 1.0 - f["alpha.air"])
            body = ["per element values", "part", "1", "hexa8"]
            body += [column(v)] if v.ndim == 1 else [column(v[:, a]) for a in range(3)]
            (folder / f"flow.{name}.{k:04d}").write_text("\n".join(body) + "\n")
    var = [
        f"{'scalar' if frames[-1][n].ndim == 1 else 'vector'} per element: 1 {n} flow.{n}.****"
        for n in names
    ]
    case = [
        "FORMAT", "type: ensight gold", "", "GEOMETRY", "model: flow.geo", "", "VARIABLE", *var,
        "", "TIME", "time set: 1", f"number of steps: {len(times)}", "filename start number: 0",
        "filename increment: 1", "time values: " + " ".join(f"{t:g}" for t in times),
    ]  # fmt: skip
    (folder / "flow.case").write_text("\n".join(case) + "\n")
    return folder / "flow.case"


@needs_data
def test_ensight_gold_case_gives_the_openfoam_frames_in_single_precision(written, tmp_path):
    path = write_ensight_gold(tmp_path / "ens", written.points, written.conn, written.fields,
                              written.times)  # fmt: skip
    s = open_source(path)
    assert isinstance(s, VTKSeries) and s.format == "ensight"
    assert s.times.tolist() == [0.0, 5.0, 10.0]
    assert s.mesh_kind == "uniform"  # single-precision points are mapped, not resampled
    case = written.case
    g = case.grid
    assert s.grid.shape == g.shape
    np.testing.assert_allclose(s.grid.cell_size, g.cell_size, rtol=1e-6)
    d = dict(s.describe())
    assert "'internalMesh'" in d["volume"] and "skipped: walls" in d["volume"]
    for k, i in enumerate(PICK):
        a, b = s.frame(k), case.frame(i)
        assert a.time == b.time
        np.testing.assert_allclose(a.cell_alpha_g, b.cell_alpha_g, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(a.cell_c_g, b.cell_c_g, rtol=1e-5, atol=1e-12)
        np.testing.assert_allclose(a.cell_u_liquid, b.cell_u_liquid, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(a.cell_u_gas, b.cell_u_gas, rtol=1e-6, atol=1e-9)
    (tmp_path / "ens" / "flow.U.water.0002").unlink()
    with pytest.raises(FrameError, match=r"flow.case \(frame 2, time 10\): an EnSight file"):
        VTKSeries(path).frame(2)


@needs_data
def test_ensight_written_by_vtk_reads_with_map(written, tmp_path):
    from vtkmodules.vtkIOParallel import vtkEnSightWriter

    w = vtkEnSightWriter()
    w.SetPath(str(tmp_path))
    w.SetBaseName("vtkflow")
    for k, f in enumerate(written.fields):
        ug = unstructured(written.points, written.conn, {n: v for n, v in f.items()
                                                          if n != "alpha.water"})  # fmt: skip
        with pv.vtk_verbosity("off"):
            w.SetInputData(ug)
            w.SetTimeStep(k)
            w.Write()
    w.WriteCaseFile(3)
    path = tmp_path / "vtkflow.0.case"  # the writer names variables NAME_c and times 0, 1, 2
    with pytest.raises(FrameError, match="no gas volume fraction found"):
        VTKSeries(path)
    names = {"alpha_g": "alpha.air_c", "u_liquid": "U.water_c", "u_gas": "U.air_c",
             "rho_gas": "rho.air_c", "rho_liquid": "rho.water_c"}  # fmt: skip
    s = VTKSeries(path, gas="air", field_map=names)
    assert s.times.tolist() == [0.0, 1.0, 2.0]
    b = written.case.frame(PICK[2])
    np.testing.assert_allclose(s.frame(2).cell_alpha_g, b.cell_alpha_g, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(s.frame(2).cell_u_gas, b.cell_u_gas, rtol=1e-6, atol=1e-9)


# -- field names ---------------------------------------------------------------------------------


@needs_data
def test_map_names_renamed_fields_and_unknown_or_missing_names_are_clear(case2d, tmp_path):
    rename = {"alpha.air": "gasfrac", "U.water": "vel_liquid", "U.air": "vel_gas",
              "rho.air": "dens_gas", "rho.water": "dens_liquid"}  # fmt: skip
    w = Written(case2d, tmp_path / "renamed", rename, pick=(10, 20, 30))  # alpha.water at each
    with pytest.raises(FrameError, match=r"no liquid velocity found \(tried U.water, U.liquid, "
                       r"water.Velocity, U, Velocity\); vector fields: vel_gas, vel_liquid; name it "
                       "with field_map u_liquid=FIELD"):  # fmt: skip
        VTKSeries(w.pvd)  # alpha.water alone: read as interFoam's liquid fraction
    fmap = {"alpha_g": "gasfrac", "u_liquid": "vel_liquid", "u_gas": "VEL_GAS",  # any case
            "rho_gas": "dens_gas", "rho_liquid": "dens_liquid"}  # fmt: skip
    s = VTKSeries(w.pvd, gas="air", field_map=fmap)
    assert s.phases.names == ("water", "air")  # water from alpha.water, air from gas=
    assert s.fields["alpha_l"] == "alpha.water"  # the other phase fraction, as written
    for k, i in enumerate(w.pick):
        assert_same_frame(s.frame(k), case2d.frame(i))
    with pytest.raises(FrameError, match=r"field_map alpha_g=nope: no field 'nope'; fields: "):
        VTKSeries(w.pvd, field_map={**fmap, "alpha_g": "nope"})
    with pytest.raises(FrameError, match=r"field_map u_liquid=gasfrac: field has 1 components"):
        VTKSeries(w.pvd, field_map={**fmap, "u_liquid": "gasfrac"})
    with pytest.raises(FrameError, match="unknown name 'alpha'"):
        VTKSeries(w.pvd, field_map={"alpha": "gasfrac"})
    no_rho = {k: v for k, v in fmap.items() if not k.startswith("rho")}
    with pytest.raises(FrameError, match=r"densities.*field_map rho_gas=FIELD,rho_liq"):
        VTKSeries(w.pvd, field_map=no_rho)
    c = VTKSeries(w.pvd, gas="air", field_map=no_rho, densities={"air": 1.2, "water": 1000.0})
    f = c.frame(2)
    a = f.cell_alpha_g
    alpha_w = w.fields[2]["alpha.water"][case2d.cell_order].reshape(a.shape)
    np.testing.assert_allclose(f.cell_c_g, 1.2 * a / (1.2 * a + 1000.0 * alpha_w), rtol=1e-12)
    assert c.phases.rest_density.tolist() == [1000.0, 1.2]
    assert "constant" in dict(c.describe())["densities"]


def test_point_data_is_averaged_over_each_cells_corners(tmp_path):
    img = pv.ImageData(dimensions=(5, 4, 3), spacing=(0.1, 0.2, 0.3), origin=(1.0, 2.0, 3.0))
    x = img.points
    img.point_data["alpha.air"] = 0.1 + 0.5 * (
        x[:, 0] - 1.0
    )  # linear: its cell mean is at the centre
    img.point_data["U"] = np.stack([x[:, 2], -x[:, 1], x[:, 0]], axis=1)
    img.cell_data["rho.air"] = np.full(img.n_cells, 1.2)
    img.cell_data["rho.water"] = np.full(img.n_cells, 998.0)
    img.save(tmp_path / "p.vti")
    s = VTKSeries(tmp_path / "p.vti")
    assert s.phases.names == ("water", "air")  # the liquid name from rho.water
    f = s.frame(0)
    c = s.grid.cell_centres()
    np.testing.assert_allclose(f.cell_alpha_g, 0.1 + 0.5 * (c[..., 0] - 1.0), rtol=1e-12)
    np.testing.assert_allclose(f.cell_u_liquid, np.stack([c[..., 2], -c[..., 1], c[..., 0]], -1),
                               rtol=1e-12)  # fmt: skip
    assert f.cell_u_gas is None
    uses = dict(s.describe())["bubble model uses"]
    assert "alpha.air (point data, averaged)" in uses and "u_liquid U (point data" in uses
    # the same points as an unstructured grid of hexahedra
    u = img.cast_to_unstructured_grid()
    u.save(tmp_path / "p.vtu")
    np.testing.assert_allclose(VTKSeries(tmp_path / "p.vtu").frame(0).cell_alpha_g,
                               f.cell_alpha_g, rtol=1e-12)  # fmt: skip


def test_interfoam_style_liquid_fraction_and_mixture_velocity(tmp_path):
    img = pv.ImageData(dimensions=(4, 4, 4), spacing=(0.1, 0.1, 0.1))
    rng = np.random.default_rng(3)
    water = rng.uniform(size=img.n_cells)
    img.cell_data["alpha.water"] = water
    img.cell_data["U"] = rng.normal(size=(img.n_cells, 3))
    img.save(tmp_path / "vof.vti")
    with pytest.raises(FrameError, match="needs the phase densities"):
        VTKSeries(tmp_path / "vof.vti")
    s = VTKSeries(tmp_path / "vof.vti", gas="air", densities={"water": 1000.0, "air": 1.0})
    assert s.phases.names == ("water", "air")
    f = s.frame(0)
    w = water.reshape(3, 3, 3).transpose(2, 1, 0)
    np.testing.assert_allclose(f.cell_alpha_g, 1 - w, rtol=0, atol=1e-15)
    np.testing.assert_allclose(f.cell_c_g, (1 - w) / ((1 - w) + 1000 * w), rtol=1e-12)
    assert "alpha_g = 1 - alpha.water" in dict(s.describe())["bubble model uses"]
    img.cell_data["vof"] = img.cell_data.pop("alpha.water")
    img.save(tmp_path / "vof.vti")
    with pytest.raises(FrameError, match=r"vof.vti \(frame 0, time 0\): no gas volume fraction "
                       r"found .*fields: U, vof; name it with field_map alpha_g=FIELD"):  # fmt: skip
        VTKSeries(tmp_path / "vof.vti")
    s = VTKSeries(tmp_path / "vof.vti", field_map={"alpha_g": "vof"}, densities={"gas": 1.0,
                  "liquid": 1000.0})  # fmt: skip
    assert s.phases.names == ("liquid", "gas")
    np.testing.assert_array_equal(s.frame(0).cell_alpha_g, w)


# -- bad input -----------------------------------------------------------------------------------


@needs_data
def test_nan_and_out_of_range_name_the_file_frame_and_field(scratch):
    alpha = scratch.fields[1]["alpha.air"].copy()
    alpha[[3, 9]] = np.nan
    scratch.rewrite(1, alpha_air=alpha)
    s = VTKSeries(scratch.pvd)
    s.frame(0)
    with pytest.raises(FrameError, match=r"flow_5.vtu: field alpha.air has 2 non-finite values at "
                       r"frame 1 \(time 5\) \(first at cell 3\)"):  # fmt: skip
        s.frame(1)
    alpha[[3, 9]] = 0.2
    alpha[[4, 5, 6]] = 1.5
    scratch.rewrite(1, alpha_air=alpha)
    with pytest.raises(FrameError, match=r"flow_5.vtu: field alpha.air has 3 values outside "
                       r"\[0, 1\] at frame 1 \(time 5\) \(range .*first at cell 4\)"):  # fmt: skip
        VTKSeries(scratch.pvd).frame(1)
    scratch.rewrite(1, U_water=None)
    with pytest.raises(FrameError, match=r"flow_5.vtu: field U.water \(u_liquid\) is missing at "
                       r"frame 1 \(time 5\)"):  # fmt: skip
        VTKSeries(scratch.pvd).frame(1)


@needs_data
def test_missing_truncated_and_broken_files_are_named(scratch):
    s = VTKSeries(scratch.pvd)
    last = scratch.folder / "flow_10.vtu"
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 2])
    with pytest.raises(FrameError, match=r"flow_10.vtu \(frame 2, time 10\): truncated or "
                       "corrupt; VTK: Error parsing XML"):  # fmt: skip
        s.frame(2)
    last.write_bytes(b"")
    with pytest.raises(FrameError, match=r"flow_10.vtu \(frame 2, time 10\): truncated or corr"):
        VTKSeries(scratch.series).frame(2)
    last.unlink()
    with pytest.raises(FrameError, match=r"flow.pvd: entry 2 \(time 10\) names .*flow_10.vtu, "
                       "which does not exist"):  # fmt: skip
        VTKSeries(scratch.pvd)
    with pytest.raises(FrameError, match=r"flow.vtu.series: entry 2 \(time 10\) names"):
        VTKSeries(scratch.series)
    with pytest.raises(FrameError, match=r"flow.pvd \(frame 2, time 10\)|does not exist"):
        s.frame(2)  # opened before the file went
    scratch.pvd.write_text(scratch.pvd.read_text()[:60])
    with pytest.raises(FrameError, match=r"flow.pvd: not a readable ParaView collection"):
        VTKSeries(scratch.pvd)
    scratch.series.write_text('{"files": [{"time": 1}]}')
    with pytest.raises(FrameError, match=r"flow.vtu.series: not a readable ParaView file series"):
        VTKSeries(scratch.series)


@needs_data
def test_cells_that_are_not_boxes_are_refused(written, tmp_path):
    p = written.points.copy()
    p[30, 0] += 0.002  # skew one interior point: its cells are no longer boxes
    unstructured(p, written.conn, written.fields[1]).save(tmp_path / "skew.vtu")
    with pytest.raises(FrameError, match=r"skew.vtu \(frame 0, time 0\): 4 of 1875 cells are not "
                       "axis-aligned boxes.*only box \\(hex\\) meshes can be read yet"):  # fmt: skip
        VTKSeries(tmp_path / "skew.vtu")


def test_tetrahedra_surfaces_and_flat_images_are_refused(tmp_path):
    img = pv.ImageData(dimensions=(3, 3, 3), spacing=(0.1, 0.1, 0.1))
    tet = img.triangulate()
    tet.cell_data["alpha.air"] = np.zeros(tet.n_cells)
    tet.save(tmp_path / "tet.vtu")
    with pytest.raises(FrameError, match=r"cells are not axis-aligned boxes.*VTK cell type 10"):
        VTKSeries(tmp_path / "tet.vtu")
    pv.MultiBlock({"wall": pv.Sphere()}).save(tmp_path / "surf.vtm")
    with pytest.raises(FrameError, match=r"surf.vtm.*no 3D cells \(only PolyData\)"):
        VTKSeries(tmp_path / "surf.vtm")
    flat = pv.ImageData(dimensions=(4, 4, 1), spacing=(0.1, 0.1, 0.1))
    flat.cell_data["alpha.air"] = np.zeros(flat.n_cells)
    flat.save(tmp_path / "flat.vti")
    with pytest.raises(FrameError, match=r"flat.vti.*no 3D cells"):
        VTKSeries(tmp_path / "flat.vti")
    (tmp_path / "junk.vtk").write_text("not a vtk file\n")
    with pytest.raises(FrameError, match=r"junk.vtk \(frame 0, time 0\): truncated or corrupt"):
        VTKSeries(tmp_path / "junk.vtk")
    (tmp_path / "junk.case").write_text("FORMAT\ntype: nothing\n")
    with pytest.raises(FrameError, match=r"junk.case: not a readable EnSight case"):
        VTKSeries(tmp_path / "junk.case")


def test_two_unnamed_phases_the_lighter_is_the_gas_and_parts_are_joined(tmp_path):
    rng = np.random.default_rng(5)
    img = pv.ImageData(dimensions=(5, 6, 4), spacing=(0.1, 0.1, 0.1))
    a = rng.uniform(size=img.n_cells)
    u = img.cast_to_unstructured_grid()
    fields = {"alpha.phase1": 1 - a, "alpha.phase2": a, "rho.phase1": np.full(a.size, 800.0),
              "rho.phase2": np.full(a.size, 2.0), "U": rng.normal(size=(a.size, 3))}  # fmt: skip
    for name, v in fields.items():
        u.cell_data[name] = v
    whole = VTKSeries(save_vtk(u, tmp_path / "whole.vtu"))
    assert whole.phases.names == ("phase1", "phase2") and whole.phases.gas_name == "phase2"
    assert whole.phases.rest_density.tolist() == [800.0, 2.0]
    # two volume parts and a surface part of one time in a collection: the volumes are joined
    low = u.extract_cells(np.flatnonzero(u.cell_centers().points[:, 2] < 0.15))
    high = u.extract_cells(np.flatnonzero(u.cell_centers().points[:, 2] >= 0.15))
    skin = u.extract_surface(algorithm=None)
    names = [save_vtk(d, tmp_path / f"part{i}.{x}").name
             for i, (d, x) in enumerate(((high, "vtu"), (skin, "vtp"), (low, "vtu")))]  # fmt: skip
    sets = "".join(f'<DataSet timestep="2.5" part="{i}" file="{n}"/>' for i, n in enumerate(names))
    (tmp_path / "parts.pvd").write_text(f'<VTKFile type="Collection"><Collection>{sets}'
                                        "</Collection></VTKFile>")  # fmt: skip
    s = VTKSeries(tmp_path / "parts.pvd")
    assert s.times.tolist() == [2.5] and s.grid.shape == (4, 5, 3)
    assert "skipped: part1.vtp" in dict(s.describe())["volume"]
    assert_same_frame(s.frame(0), replace(whole.frame(0), time=2.5))


def test_graded_rectilinear_grid_mass_fraction_and_solid_from_the_map(tmp_path):
    rng = np.random.default_rng(7)
    edges = [np.cumsum(np.r_[0, rng.uniform(0.5, 2.0, n)]) * 0.01 for n in (7, 9, 5)]  # graded
    r = pv.RectilinearGrid(*edges)
    n = r.n_cells
    alpha = rng.uniform(size=n)
    solid = np.zeros(n)
    solid[:5] = 1.0
    r.cell_data["vof"] = alpha
    r.cell_data["massfrac"] = alpha * 0.01
    r.cell_data["obstacle"] = solid
    r.cell_data["Velocity"] = rng.normal(size=(n, 3))
    r.save(tmp_path / "graded.vtr")
    fmap = {"alpha_g": "vof", "c_g": "massfrac", "solid": "obstacle"}
    s = VTKSeries(tmp_path / "graded.vtr", field_map=fmap)
    assert s.mesh_kind == "resampled" and "voxel" in dict(s.describe())["mesh"]
    assert "unknown (nominal" in dict(s.describe())["densities"]  # c_g given, no densities
    f = s.frame(0)
    vols = np.prod(np.stack(np.meshgrid(*[np.diff(e) for e in edges], indexing="ij"), -1), -1)
    before = (alpha * vols.transpose(2, 1, 0).ravel()).sum()  # VTK cell order: x fastest
    assert (f.cell_alpha_g * s.grid.cell_volume).sum() == pytest.approx(before, rel=1e-9)
    assert f.cell_solid is not None and f.cell_solid.any() and not f.cell_solid.all()
    np.testing.assert_allclose(f.cell_c_g, 0.0, atol=0.0101)
    u = VTKSeries(tmp_path / "graded.vtr", field_map=fmap, cell_size=0.05)
    assert u.grid.shape == tuple(int(np.ceil(e[-1] / 0.05 - 1e-9)) for e in edges)


def save_vtk(ds, path: Path) -> Path:
    ds.save(path)
    return path


# -- end to end ----------------------------------------------------------------------------------


@needs_data
def test_cli_bubbles_and_info_on_a_pvd(written, tmp_path, capsys):
    from vfbubbles.cli import main

    out = tmp_path / "out"
    assert main(["bubbles", str(written.pvd), "--out", str(out), "-q"]) == 0
    names = sorted(p.name for p in (out / "bubbles").iterdir())
    assert names == [f"frame_{i:06d}.ply" for i in range(3)]
    assert (out / "stats.csv").is_file()
    assert json.loads((out / "run.json").read_text())["source_kind"] == "VTKSeries"
    capsys.readouterr()
    assert main(["info", str(written.pvd)]) == 0
    text = capsys.readouterr().out
    for want in ("ParaView collection", "gas: air", "1875 box cells (hexahedron)", "(25, 75, 1)",
                 "3: 0 .. 10 s", "alpha_g alpha.air", "u_gas U.air", "rho.water"):  # fmt: skip
        assert want in text, want
    assert main(["info", str(written.pvd), "--map", "alpha_g=nothing"]) == 2
    assert "field_map alpha_g=nothing: no field 'nothing'" in capsys.readouterr().err
    assert main(["info", str(written.pvd), "--map", "u_liquid=U.air,u_gas=U.water"]) == 0
    assert "u_liquid U.air, u_gas U.water" in capsys.readouterr().out


def test_cli_densities_and_open_faces_reach_the_reader(case2d, tmp_path, capsys):
    from vfbubbles.cli import main

    w = Written(case2d, tmp_path / "vtu")
    for k in range(len(w.entries)):  # no density fields: the constants must come from the CLI
        w.rewrite(k, rho_air=None, rho_water=None)
    out = tmp_path / "out"
    assert main(["bubbles", str(w.pvd), "--out", str(out), "-q"]) == 2
    assert "densities" in capsys.readouterr().err
    assert not out.exists()
    args = ["--densities", "water=1027,air=1.16", "--open", "y-,y+"]
    assert main(["bubbles", str(w.pvd), "--out", str(out), "-q", *args]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["densities"] == {"water": 1027.0, "air": 1.16} and run["open_faces"] == ["y-", "y+"]
    capsys.readouterr()
    assert main(["info", str(w.pvd), *args]) == 0
    text = capsys.readouterr().out
    assert "y-, y+" in text
    assert main(["info", str(w.pvd), "--open", "top"]) == 2
    assert "unknown faces ['top']" in capsys.readouterr().err
    assert main(["info", str(w.pvd), "--densities", "water=heavy"]) == 2
    assert "NAME=KG_PER_M3" in capsys.readouterr().err
    # options that do not apply to a source say so
    assert main(["info", str(DATA / "bubbleColumn2D"), "--densities", "water=1000,air=1"]) == 2
    assert "does not apply to an OpenFOAM case" in capsys.readouterr().err
