"""OpenFOAM cases (shared/data): values as foamlib reads them, mapping by cell centres, the
bubble model on real data, resampling of graded meshes, and clear errors on bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from foamlib import FoamFile

from vfbubbles import EulerianParams, FrameError, run_eulerian
from vfbubbles.io.readers.mesh import BoxMesh, Resampler, resample_grid
from vfbubbles.io.readers.openfoam import OpenFOAMCase

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "openfoam"
CASES = ["bubbleColumn2D", "bubbleColumn3D"]
needs_data = pytest.mark.skipif(
    not DATA.is_dir(), reason="shared/data/openfoam is not beside the repo"
)


def internal(path: Path) -> np.ndarray:
    return np.asarray(FoamFile(path)["internalField"], dtype=np.float64)


@pytest.fixture(scope="module", params=CASES)
def case(request):
    return OpenFOAMCase(DATA / request.param)


@needs_data
def test_phases_solver_and_mapping_by_cell_centres(case):
    assert case.solver == "twoPhaseEulerFoam"
    assert case.phases.names == ("air", "water") and case.phases.gas_name == "air"
    assert case.mesh_kind == "uniform"
    assert case.grid.boundary["y+"] == "open" and case.grid.boundary["y-"] == "open"
    assert case.grid.boundary["x-"] == "wall"
    c = internal(case.path / "0" / "C")
    centres = case.grid.cell_centres().reshape(-1, 3)
    np.testing.assert_allclose(centres, c[case.cell_order], atol=1e-6)


@needs_data
def test_values_equal_foamlibs_own_reading(case):
    for index in (1, len(case) - 1):
        f = case.frame(index)
        d = case.time_dir(index)
        perm = case.cell_order
        air = internal(d / "alpha.air")
        np.testing.assert_array_equal(f.cell_alpha_g.reshape(-1), air[perm])
        np.testing.assert_array_equal(f.cell_u_gas.reshape(-1, 3), internal(d / "U.air")[perm])
        np.testing.assert_array_equal(f.cell_u_liquid.reshape(-1, 3), internal(d / "U.water")[perm])
        p = internal(d / "p")
        rho_w = 1027.0 + p / (3000.0 * internal(d / "T.water"))  # perfectFluid, constant/
        rho_a = p * 28.9 / (8314.47 * internal(d / "T.air"))  # perfectGas
        water = internal(d / "alpha.water") if (d / "alpha.water").is_file() else 1 - air
        c_g = air * rho_a / (air * rho_a + water * rho_w)
        np.testing.assert_allclose(f.cell_c_g.reshape(-1), c_g[perm], rtol=1e-12)
        assert f.time == pytest.approx(float(d.name))


@needs_data
def test_missing_water_fraction_is_derived_and_uniform_fields_broadcast():
    case = OpenFOAMCase(DATA / "bubbleColumn2D")
    assert not (case.path / "0" / "alpha.water").exists()
    f = case.frame(0)  # p and T.* are uniform in 0/
    assert np.all(np.isfinite(f.cell_c_g))


@needs_data
@pytest.mark.parametrize("name", CASES)
def test_bubble_model_on_frames_10_to_20(name):
    case = OpenFOAMCase(DATA / name)
    frames = [(i, case.frame(i)) for i in range(10, min(20, len(case)))]
    for params, bound in ((EulerianParams(), 1e-2), (EulerianParams(min_volume=0.0), 1e-9)):
        steps: list[float] = []
        results = list(
            run_eulerian(case.grid, frames, params, on_step=lambda f, r, s=steps: s.append(r))
        )
        assert max(steps) < bound
        assert all(r.stats["eq1_residual"] < bound for r in results)
        assert all(np.isfinite(r.stats["eq1_residual_output"]) for r in results)
        assert results[-1].stats["n_small"] + results[-1].stats["n_medium"] > 100


def test_resampling_a_graded_mesh_conserves_gas_volume():
    rng = np.random.default_rng(2)
    edges = [np.cumsum(np.r_[0, rng.uniform(0.5, 2.0, n)]) * 0.01 for n in (7, 9, 5)]  # graded
    lo = np.stack(np.meshgrid(*[e[:-1] for e in edges], indexing="ij"), -1).reshape(-1, 3)
    hi = np.stack(np.meshgrid(*[e[1:] for e in edges], indexing="ij"), -1).reshape(-1, 3)
    mesh = BoxMesh(lo, hi)
    alpha = rng.uniform(size=mesh.n_cells)
    for cell_size in (None, 0.007, 0.013):
        r = Resampler(mesh, resample_grid(mesh, cell_size))
        before = (alpha * mesh.volumes).sum()
        after = (r.volume_fraction(alpha) * r.grid.cell_volume).sum()
        assert after == pytest.approx(before, rel=1e-9)
        assert not r.solid.any()
        # a constant field stays constant
        np.testing.assert_allclose(r.volume_fraction(np.full(mesh.n_cells, 0.3)), 0.3, rtol=1e-12)
        np.testing.assert_allclose(r.mean(np.full((mesh.n_cells, 3), 2.0)), 2.0, rtol=1e-12)


def test_cells_outside_a_mesh_with_a_hole_are_solid():
    edges = np.arange(5) * 0.1
    lo = np.stack(np.meshgrid(edges[:-1], edges[:-1], edges[:1], indexing="ij"), -1).reshape(-1, 3)
    keep = ~((lo[:, 0] == 0.1) & (lo[:, 1] == 0.1))  # cut out one cell: an obstacle
    mesh = BoxMesh(lo[keep], lo[keep] + 0.1)
    r = Resampler(mesh, resample_grid(mesh))
    assert r.solid.sum() == 1 and r.solid[1, 1, 0]
    alpha = np.full(mesh.n_cells, 0.4)
    assert (r.volume_fraction(alpha) * r.grid.cell_volume).sum() == pytest.approx(
        (alpha * mesh.volumes).sum(), rel=1e-12
    )


@pytest.fixture
def small_case(tmp_path):
    """A writable copy of the 2D case with three times."""
    if not DATA.is_dir():
        pytest.skip("shared/data/openfoam is not beside the repo")
    src = DATA / "bubbleColumn2D"
    dst = tmp_path / "case"
    dst.mkdir()
    for name in ("constant", "system", "0", "5", "10"):
        shutil.copytree(src / name, dst / name)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst


@needs_data
def test_graded_openfoam_mesh_is_resampled_conservatively(small_case):
    f = FoamFile(small_case / "constant" / "polyMesh" / "points")
    p = np.asarray(f[None]).copy()
    p[:, 1] = p[:, 1] ** 1.5  # grade the cells along y; they stay boxes
    f[None] = p
    (small_case / "0" / "C").unlink()
    d_file = small_case / "5" / "d.air"  # a bubble diameter field, as IATE writes one
    shutil.copy(small_case / "5" / "alpha.air", d_file)
    d = np.random.default_rng(18).uniform(1e-3, 5e-3, internal(d_file).size)
    FoamFile(d_file)["internalField"] = d
    case = OpenFOAMCase(small_case)
    assert case.mesh_kind == "resampled"
    alpha = internal(small_case / "5" / "alpha.air")
    before = (alpha * case.mesh.volumes).sum()
    frame = case.frame(1)
    assert (frame.cell_alpha_g * case.grid.cell_volume).sum() == pytest.approx(before, rel=1e-9)
    # the diameter is a volume-weighted mean over each grid cell: its integral is kept
    got = frame.cell_diameter
    assert got.min() >= d.min() * (1 - 1e-12) and got.max() <= d.max() * (1 + 1e-12)
    assert (got * case.grid.cell_volume).sum() == pytest.approx((d * case.mesh.volumes).sum(),
                                                                rel=1e-9)  # fmt: skip


@needs_data
def test_bad_input_is_named(small_case):
    case = OpenFOAMCase(small_case)
    with pytest.raises(FrameError, match="no frame 7"):
        case.frame(7)
    with pytest.raises(FrameError, match="not a phase"):
        OpenFOAMCase(small_case, gas="nitrogen")
    (small_case / "5" / "U.water").unlink()
    with pytest.raises(FrameError, match=r"5/U.water: field U.water is missing"):
        OpenFOAMCase(small_case).frame(1)
    text = (small_case / "10" / "alpha.air").read_text()
    (small_case / "10" / "alpha.air").write_text(text[: len(text) // 2])  # truncated
    with pytest.raises(FrameError, match=r"10/alpha.air: truncated or corrupt"):
        OpenFOAMCase(small_case).frame(2)


@needs_data
def test_nan_and_out_of_range_fractions_say_where_and_how_many(small_case):
    path = small_case / "5" / "alpha.air"
    ff = FoamFile(path)
    a = np.asarray(ff["internalField"]).copy()
    a[[3, 9]] = np.nan
    ff["internalField"] = a
    with pytest.raises(FrameError, match=r"alpha.air has 2 non-finite values \(first at cell 3\)"):
        OpenFOAMCase(small_case).frame(1)
    a[[3, 9]] = 0.2
    a[[4, 5, 6]] = 1.5
    ff["internalField"] = a
    with pytest.raises(FrameError, match=r"alpha.air: 3 values outside \[0, 1\].*first at cell 4"):
        OpenFOAMCase(small_case).frame(1)


@needs_data
def test_a_mesh_that_is_not_boxes_is_resampled_conserving_gas(small_case):
    f = FoamFile(small_case / "constant" / "polyMesh" / "points")
    p = np.asarray(f[None]).copy()
    p[30, 0] += 0.002  # skew one interior point: its cells are no longer boxes
    f[None] = p
    (small_case / "0" / "C").unlink()
    case = OpenFOAMCase(small_case)  # io/readers/mesh.py resamples such cells (issue 18)
    assert case.mesh_kind == "resampled"
    alpha = internal(small_case / "5" / "alpha.air")
    gas = (alpha * case.mesh.volumes).sum()
    assert (case.frame(1).cell_alpha_g * case.grid.cell_volume).sum() == pytest.approx(
        gas, rel=1e-9
    )


@needs_data
def test_cli_on_an_openfoam_case_matches_the_api_and_info_describes_it(tmp_path, capsys):
    from vfbubbles.cli import main
    from vfbubbles.workflow.pipeline import add_bubbles

    src = DATA / "bubbleColumn2D"
    assert main(["bubbles", str(src), "--out", str(tmp_path / "cli"), "--times", "5:7", "-q"]) == 0
    add_bubbles(src, tmp_path / "api", times=slice(5.0, 7.0))
    names = sorted(p.name for p in (tmp_path / "cli" / "bubbles").iterdir())
    assert names == [f"frame_{i:06d}.ply" for i in (10, 11, 12, 13)]  # t = 5, 5.5, 6, 6.5
    for name in [*(f"bubbles/{n}" for n in names), "stats.csv"]:
        assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "api" / name).read_bytes()
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(tmp_path / "cli" / "scene.usdc"))
    # The column stands along OpenFOAM's y; the stage is Z-up (the default --usd-up, Blender's)
    # and the data is turned so that the column's height runs along the stage's z.
    assert UsdGeom.GetStageUpAxis(stage) == "Z"
    box = UsdGeom.BBoxCache(6.0, ["default"]).ComputeWorldBound(stage.GetPrimAtPath("/World"))
    size = np.asarray(box.ComputeAlignedRange().GetSize())
    assert size[2] > 5 * max(size[0], size[1])  # 1 m high, 0.15 m wide
    assert sorted(p.name for p in (tmp_path / "cli" / "surfaces").iterdir()) == names
    capsys.readouterr()
    assert main(["info", str(src)]) == 0
    text = capsys.readouterr().out
    for want in ("twoPhaseEulerFoam", "gas: air", "perfectGas", "perfectFluid", "(25, 75, 1)",
                 "41: 0 .. 20 s", "alpha.water"):  # fmt: skip
        assert want in text
    assert main(["bubbles", str(src), "--out", str(tmp_path / "bad"), "--gas", "helium", "-q"]) == 2
    assert "not a phase" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
    assert (
        main(["bubbles", str(src), "--out", str(tmp_path / "bad"), "--times", "30:40", "-q"]) == 2
    )
    assert "select no frame" in capsys.readouterr().err


def vof_case(small_case: Path, rho_line: str) -> Path:
    """An interFoam-style case on the 2D mesh: alpha.water and one mixture U."""
    (small_case / "constant" / "phaseProperties").unlink()
    (small_case / "constant" / "transportProperties").write_text(
        "FoamFile { version 2.0; format ascii; class dictionary; object transportProperties; }\n"
        "phases (water air);\n"
        f"water {{ transportModel Newtonian; nu 1e-06; {rho_line.format(1000)} }}\n"
        f"air {{ transportModel Newtonian; nu 1.48e-05; {rho_line.format(1)} }}\n"
        "sigma 0.07;\n"
    )
    cd = small_case / "system" / "controlDict"
    cd.write_text(cd.read_text().replace("twoPhaseEulerFoam", "interFoam"))
    for d in ("0", "5", "10"):
        t = small_case / d
        (t / "U.water").rename(t / "U")
        for name in ("alpha.air", "U.air", "T.air", "T.water", "p", "C"):
            (t / name).unlink(missing_ok=True)
        if not (t / "alpha.water").exists():
            (t / "alpha.water").write_text((small_case / "5" / "alpha.water").read_text())
    return small_case


@needs_data
@pytest.mark.parametrize("rho_line", ["rho {};", "rho [1 -3 0 0 0 0 0] {};"])
def test_interfoam_case_gas_is_one_minus_alpha_and_one_velocity(small_case, rho_line):
    case = OpenFOAMCase(vof_case(small_case, rho_line))
    assert case.phases.names == ("water", "air") and case.phases.gas_name == "air"
    np.testing.assert_allclose(case.phases.rest_density, [1000.0, 1.0])
    f = case.frame(1)
    water = internal(small_case / "5" / "alpha.water")[case.cell_order]
    np.testing.assert_allclose(f.cell_alpha_g.reshape(-1), 1 - water, atol=1e-15)
    c_g = (1 - water) * 1.0 / ((1 - water) * 1.0 + water * 1000.0)
    np.testing.assert_allclose(f.cell_c_g.reshape(-1), c_g, rtol=1e-12)
    assert f.cell_u_gas is None
    np.testing.assert_array_equal(
        f.cell_u_liquid.reshape(-1, 3), internal(small_case / "5" / "U")[case.cell_order]
    )
    assert "one mixture velocity" in dict(case.describe())["solver"]


@needs_data
def test_multiphase_case_with_three_phases(small_case):
    pp = small_case / "constant" / "phaseProperties"
    pp.write_text(pp.read_text().replace("phases (air water);", "phases (air water oil);"))
    th = small_case / "constant" / "thermophysicalProperties.water"
    (small_case / "constant" / "thermophysicalProperties.oil").write_text(
        th.read_text().replace("perfectFluid", "rhoConst").replace("rho0", "rho")
        .replace("R               3000;", "").replace("1027", "850")
    )  # fmt: skip
    for d in ("5", "10"):
        t = small_case / d
        air = internal(t / "alpha.air")
        for name, frac in (("alpha.water", 0.6), ("alpha.oil", 0.4)):
            ff = FoamFile(t / "alpha.water")
            text = (t / "alpha.water").read_text()
            (t / name).write_text(text)
            FoamFile(t / name)["internalField"] = (1 - air) * frac
            del ff
        (t / "U.oil").write_text((t / "U.water").read_text())
    case = OpenFOAMCase(small_case)
    assert case.phases.names == ("air", "water", "oil") and case.phases.gas_name == "air"
    f = case.frame(1)
    t = small_case / "5"
    air = internal(t / "alpha.air")
    p, temp = internal(t / "p"), internal(t / "T.air")
    rho_a = p * 28.9 / (8314.47 * temp)
    rho_w = 1027.0 + p / (3000.0 * internal(t / "T.water"))
    c_g = air * rho_a / (air * rho_a + 0.6 * (1 - air) * rho_w + 0.4 * (1 - air) * 850.0)
    np.testing.assert_allclose(f.cell_c_g.reshape(-1), c_g[case.cell_order], rtol=1e-9)
    with pytest.raises(FrameError, match="only one can be derived"):
        (t / "alpha.water").unlink()
        (t / "alpha.oil").unlink()
        case.frame(1)
