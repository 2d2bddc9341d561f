"""Every OpenFOAM fixture of tests/data/openfoam (real tutorial runs, issue 18): each opens, says
what it is, gives valid frames 5..7 that conserve the case's gas volume, and the bubble model
holds Eq. 1 on them; storage forms of one run give the same frames."""

from __future__ import annotations

import csv
import functools
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vfbubbles import EulerianParams, run_eulerian
from vfbubbles.io.readers import open_source
from vfbubbles.io.readers.openfoam import OpenFOAMCase

FIXTURES = Path(__file__).resolve().parent / "data" / "openfoam"

#: fixture -> (family, phases, gas, equations of state, storage words) that describe() must name.
EXPECTED = {
    "interFoam_damBreak": ("VOF", ("water", "air"), "air", ("rhoConst",), ("ascii",)),
    "interIsoFoam_damBreak": ("VOF", ("water", "air"), "air", ("rhoConst",), ("ascii",)),
    "multiphaseInterFoam_damBreak4phase": (
        "VOF", ("water", "oil", "mercury", "air"), "air", ("rhoConst",), ("ascii",)),
    "compressibleInterFoam_depthCharge2D": (
        "compressible VOF", ("water", "air"), "air", ("perfectFluid", "perfectGas"), ("binary",)),
    "compressibleMultiphaseInterFoam_damBreak4phase": (
        "compressible VOF", ("water", "oil", "mercury", "air"), "air",
        ("perfectFluid", "perfectGas"), ("ascii",)),
    "twoPhaseEulerFoam_bubbleColumnIATE": (
        "Euler-Euler", ("air", "water"), "air", ("perfectGas", "perfectFluid"), ("ascii",)),
    "reactingTwoPhaseEulerFoam_bubbleColumn": (
        "Euler-Euler", ("air", "water"), "air", ("perfectGas", "perfectFluid"), ("ascii",)),
    "reactingTwoPhaseEulerFoam_bubbleColumnEvaporating": (
        "Euler-Euler", ("gas", "liquid"), "gas", ("multiComponentMixture", "perfectGas",
                                                  "perfectFluid"), ("ascii",)),
    "multiphaseEulerFoam_bubbleColumn": (
        "Euler-Euler", ("air", "water"), "air", ("rhoConst",), ("ascii",)),
    "reactingMultiphaseEulerFoam_bubbleColumn": (
        "Euler-Euler", ("air", "water"), "air", ("perfectGas", "perfectFluid"), ("ascii",)),
    "interFoam_damBreak_binary": ("VOF", ("water", "air"), "air", ("rhoConst",), ("binary",)),
    "interFoam_damBreak_gz": ("VOF", ("water", "air"), "air", ("rhoConst",), ("compressed (.gz)",)),
    "interFoam_damBreak_decomposed": (
        "VOF", ("water", "air"), "air", ("rhoConst",), ("decomposed", "cellProcAddressing")),
    "interFoam_damBreak_both": ("VOF", ("water", "air"), "air", ("rhoConst",), ("reconstructed",)),
    "interFoam_damBreak_refined": ("VOF", ("water", "air"), "air", ("rhoConst",), ("ascii",)),
    "compressibleInterFoam_depthCharge3D_polyDual": (
        "compressible VOF", ("water", "air"), "air", ("rPolynomial", "perfectGas"), ("binary",)),
    "twoPhaseEulerFoam_bubbleColumn_binary": (
        "Euler-Euler", ("air", "water"), "air", ("perfectGas", "perfectFluid"), ("binary",)),
    "twoPhaseEulerFoam_bubbleColumn_gz": (
        "Euler-Euler", ("air", "water"), "air", ("perfectGas", "perfectFluid"),
        ("compressed (.gz)",)),
    "twoPhaseEulerFoam_bubbleColumn_decomposed": (
        "Euler-Euler", ("air", "water"), "air", ("perfectGas", "perfectFluid"),
        ("decomposed", "cellProcAddressing")),
    "twoPhaseEulerFoam_bubbleColumn_both": (
        "Euler-Euler", ("air", "water"), "air", ("perfectGas", "perfectFluid"), ("reconstructed",)),
    "compressibleInterFoam_depthCharge2D_gz": (
        "compressible VOF", ("water", "air"), "air", ("perfectFluid", "perfectGas"),
        ("compressed (.gz)",)),
    "compressibleInterFoam_depthCharge2D_decomposed": (
        "compressible VOF", ("water", "air"), "air", ("perfectFluid", "perfectGas"),
        ("binary", "decomposed", "cellProcAddressing")),
    "compressibleInterFoam_depthCharge2D_both": (
        "compressible VOF", ("water", "air"), "air", ("perfectFluid", "perfectGas"),
        ("binary", "reconstructed")),
}  # fmt: skip
PRESENT = sorted(n for n in EXPECTED if (FIXTURES / n / "system" / "controlDict").is_file())
#: Fixtures with d.<gas> from their first written time on (IATE, and the diameter models that
#: write it).
WITH_DIAMETER = ("twoPhaseEulerFoam_bubbleColumnIATE", "reactingTwoPhaseEulerFoam_bubbleColumn",
                 "reactingTwoPhaseEulerFoam_bubbleColumnEvaporating",
                 "reactingMultiphaseEulerFoam_bubbleColumn")  # fmt: skip
needs_fixtures = pytest.mark.skipif(not PRESENT, reason="tests/data/openfoam holds no fixture")


@functools.cache
def opened(name: str) -> OpenFOAMCase:
    return OpenFOAMCase(FIXTURES / name)


def test_every_fixture_folder_is_listed():
    folders = {p.name for p in FIXTURES.iterdir() if (p / "system" / "controlDict").is_file()}
    assert folders <= set(EXPECTED), f"fixtures without expectations: {folders - set(EXPECTED)}"


@needs_fixtures
@pytest.mark.parametrize("name", PRESENT)
def test_describe_names_family_phases_laws_densities_mesh_and_storage(name):
    family, phases, gas, laws, storage = EXPECTED[name]
    case = opened(name)
    assert case.family == family and case.phase_names == phases
    assert case.phases.gas_name == gas
    info = dict(case.describe())
    assert f"family {family} " in info["solver"] and case.solver in info["solver"]
    assert info["phases"].startswith(", ".join(phases)) and f"gas: {gas}" in info["phases"]
    for law in laws:
        assert law in info["equations of state"]
    for phase, rho in zip(case.phases.names, case.phases.rest_density, strict=True):
        assert f"{phase} {rho:.4g} kg/m3" in info["densities"]
    assert f"{case.mesh.n_cells} cells" in info["mesh"] and str(case.grid.shape) in info["mesh"]
    for word in storage:
        assert word in info["storage"]
    assert f"{len(case)}: " in info["times"]
    assert "tolerance 0.001" in info["fractions"] and "refused" not in info["fractions"]
    assert info["bubble diameter"].startswith(f"d.{gas} at") == (name in WITH_DIAMETER)
    rho = dict(zip(case.phases.names, case.phases.rest_density, strict=True))
    assert rho[gas] < 2.0 and all(r > 400 for n, r in rho.items() if n != gas)


@needs_fixtures
@pytest.mark.parametrize("name", PRESENT)
def test_frames_5_to_7_conserve_gas_and_the_model_holds_eq1(name):
    case = opened(name)
    frames = [(i, case.frame(i)) for i in range(5, 8)]
    g = case.phases.gas
    for i, f in frames:
        assert f.time == pytest.approx(case.times[i])
        alpha, changed = case.fractions(i)
        assert f.clipped_cells == changed
        # the grid holds the case's gas volume: exactly mapped, or resampled conservatively
        # (solid grid cells hold no gas); helper C's mesh module bounds the resampling error
        gas = (alpha[:, g] * case.mesh.volumes).sum()
        assert (f.cell_alpha_g * case.grid.cell_volume).sum() == pytest.approx(gas, rel=1e-6)
        assert 0 <= f.cell_c_g.min() and f.cell_c_g.max() <= 1
        assert (f.cell_diameter is not None) == (name in WITH_DIAMETER)
        if f.cell_diameter is not None:
            live = f.cell_solid is None or ~f.cell_solid
            assert np.all(f.cell_diameter[live] > 1e-4) and np.all(f.cell_diameter < 0.1)
            if case.cell_order is not None:  # a uniform mesh: the file's values, cell by cell
                d = case.cell_field(i, f"d.{case.phases.gas_name}", 1)
                np.testing.assert_array_equal(f.cell_diameter.reshape(-1), d[case.cell_order])
    results = list(run_eulerian(case.grid, frames, EulerianParams()))
    assert all(r.stats["eq1_residual"] < 1e-2 for r in results)
    assert results[-1].stats["n_small"] + results[-1].stats["n_medium"] > 100
    assert [r.stats["clipped_cells"] for r in results] == [f.clipped_cells for _, f in frames]


def frames_equal(a: OpenFOAMCase, b: OpenFOAMCase, indices) -> None:
    for i in indices:
        fa, fb = a.frame(i), b.frame(i)
        assert fa.time == fb.time and fa.clipped_cells == fb.clipped_cells
        for field in ("cell_alpha_g", "cell_c_g", "cell_u_liquid"):
            np.testing.assert_array_equal(getattr(fa, field), getattr(fb, field))


def copy_case(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst


@pytest.mark.skipif(
    not (FIXTURES / "interFoam_damBreak_both").is_dir(), reason="no decomposed fixtures"
)
def test_decomposed_reconstructed_and_mixed_storage_give_identical_frames(tmp_path):
    whole = opened("interFoam_damBreak_both")  # every time reconstructed: read from the top
    parts = opened("interFoam_damBreak_decomposed")  # times 0.05 .. only in processor*/
    assert [t.storage for t in parts.storage.times[1:]] == ["decomposed"] * (len(parts) - 1)
    frames_equal(whole, parts, range(len(whole)))
    # both, with some reconstructed times gone: those are read from the processors
    mixed = copy_case(FIXTURES / "interFoam_damBreak_both", tmp_path / "mixed")
    for name in ("0.25", "0.3"):
        shutil.rmtree(mixed / name)
    case = OpenFOAMCase(mixed)
    assert [t.storage for t in case.storage.times].count("decomposed") == 2
    assert "0.25 .. 0.3 only in the 2 processor folders" in dict(case.describe())["storage"]
    frames_equal(whole, case, range(len(whole)))
    # no constant/polyMesh at all: the mesh is joined from the processors' meshes
    joined = copy_case(FIXTURES / "interFoam_damBreak_decomposed", tmp_path / "joined")
    shutil.rmtree(joined / "constant" / "polyMesh")
    case = OpenFOAMCase(joined)
    assert "joined" in dict(case.describe())["mesh"]
    assert case.grid.to_dict() == parts.grid.to_dict()
    frames_equal(parts, case, range(1, len(parts)))
    # a time one processor lacks (a run stopped while writing) is left out, and info says so
    shutil.rmtree(joined / "processor1" / "0.4")
    case = OpenFOAMCase(joined)
    assert len(case) == len(parts) - 1 and case.times[-1] == parts.times[-2]
    assert (
        "1 times only in some processor folders, not read (0.4)" in dict(case.describe())["storage"]
    )


@pytest.mark.skipif(not (FIXTURES / "interFoam_damBreak_gz").is_dir(), reason="no gz fixture")
def test_compressed_and_binary_runs_give_the_frames_of_the_ascii_run():
    ascii_run = opened("interFoam_damBreak")
    frames_equal(ascii_run, opened("interFoam_damBreak_gz"), (0, 5, 8))  # the same bytes, gzipped
    binary = opened("interFoam_damBreak_binary")  # full doubles where ascii has 6 digits
    for i in (5, 8):
        a, b = ascii_run.frame(i), binary.frame(i)
        np.testing.assert_allclose(b.cell_alpha_g, a.cell_alpha_g, atol=1e-4)
        np.testing.assert_allclose(b.cell_u_liquid, a.cell_u_liquid, atol=1e-4)


def storage_family(stem: str) -> list[str]:
    """The storage-form fixtures of one case (stem in the tutorial's format, stem_binary,
    stem_gz, ...) that are present."""
    names = [stem] + [f"{stem}_{form}" for form in ("binary", "gz", "decomposed", "both")]
    return [n for n in names if (FIXTURES / n / "system" / "controlDict").is_file()]


@pytest.mark.parametrize(
    "stem", ["twoPhaseEulerFoam_bubbleColumn", "compressibleInterFoam_depthCharge2D"]
)
def test_storage_forms_of_one_case_read_alike(stem):
    """Decomposed-only and decomposed + reconstructed come from identical parallel runs: the same
    frames. The serial runs (binary, gz) start from the same setFields state and mesh, read alike
    at time 0; later they part from each other and from the parallel runs (a bubble column is
    unsteady, and so is the depth charge's expansion: the ascii mesh's rounded points and the
    decomposition change alpha by 2e-3 at the last time), so only time 0 is compared across
    them."""
    names = storage_family(stem)
    if len(names) < 2:
        pytest.skip(f"fewer than two storage forms of {stem}")
    cases = {n.removeprefix(stem + "_"): opened(n) for n in names}
    first = next(iter(cases.values()))
    for case in cases.values():
        np.testing.assert_array_equal(case.times, first.times)
        np.testing.assert_allclose(case.mesh.volumes, first.mesh.volumes, rtol=1e-5)
        a, b = first.frame(0), case.frame(0)
        for field in ("cell_alpha_g", "cell_c_g", "cell_u_liquid"):
            np.testing.assert_allclose(getattr(b, field), getattr(a, field), atol=1e-4)
    if "decomposed" in cases and "both" in cases:
        frames_equal(cases["both"], cases["decomposed"], range(len(first)))


@pytest.mark.skipif(not (FIXTURES / "interFoam_damBreak").is_dir(), reason="no damBreak fixture")
def test_cli_bubbles_on_a_fixture_that_clips_fills_clipped_cells(tmp_path):
    case = opened("interFoam_damBreak")
    want = [case.frame(i).clipped_cells for i in (5, 6, 7)]
    assert sum(want) > 0  # MULES undershoots in this run (tests/data/openfoam/README.md)
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "vfbubbles", "bubbles", str(case.path), "--frames", "5:8",
         "--out", str(out), "-q"], capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (out / "bubbles").iterdir()) == [
        f"frame_{i:06d}.ply" for i in (5, 6, 7)
    ]
    with (out / "stats.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["clipped_cells"]) for r in rows] == want
    assert all(float(r["eq1_residual"]) < 1e-2 for r in rows)


@pytest.mark.skipif(not (FIXTURES / "interFoam_damBreak").is_dir(), reason="no damBreak fixture")
def test_open_source_passes_the_fraction_tolerance():
    path = FIXTURES / "interFoam_damBreak"
    assert open_source(path).fraction_tolerance == 1e-3
    assert open_source(path, fraction_tolerance=1e-6).fraction_tolerance == 1e-6
    with pytest.raises(ValueError, match="fraction_tolerance"):
        open_source(path, fraction_tolerance=-1.0)
