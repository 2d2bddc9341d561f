"""Phase densities of OpenFOAM cases (io/readers/openfoam/thermo.py, families.py): each equation
of state against its formula, species mixed by mass fraction, the solver families' layouts, and
one clear line for what is not read."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from foamlib import FoamFile

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.openfoam import R_UNIVERSAL, OpenFOAMCase
from vfbubbles.io.readers.openfoam.thermo import EQUATIONS_OF_STATE, read_phase_thermo

FIXTURES = Path(__file__).resolve().parent / "data" / "openfoam"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "openfoam" / "bubbleColumn2D"
HEADER = "FoamFile { version 2.0; format ascii; class dictionary; object d; }\n"
P = np.array([1.0e5, 1.2e5, 0.9e5])  # Pa
T = np.array([300.0, 350.0, 280.0])  # K


def thermo_file(case: Path, kind: str, coeffs: str, mixture: str = "pureMixture",
                body: str | None = None) -> Path:  # fmt: skip
    """A thermophysicalProperties.gas with one equation of state."""
    path = case / "constant" / "thermophysicalProperties.gas"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        HEADER + "thermoType { type heRhoThermo; mixture " + mixture + "; transport const; "
        "thermo hConst; equationOfState " + kind + "; specie specie; energy sensibleInternalEnergy; }\n"
        + (body if body is not None else
           '"(mixture|air)" { specie { molWeight 28.9; } equationOfState { ' + coeffs + " } }\n")
    )  # fmt: skip
    return path


#: kind -> (coefficients as written, the density OpenFOAM's formula gives at P, T)
LAWS = {
    "rhoConst": ("rho 998.2;", lambda p, t: 998.2),
    "perfectFluid": ("R 3000; rho0 1027;", lambda p, t: 1027 + p / (3000 * t)),
    "perfectGas": ("", lambda p, t: p * 28.9 / (R_UNIVERSAL * t)),
    "incompressiblePerfectGas": ("pRef 1e5;", lambda p, t: 1e5 * 28.9 / (R_UNIVERSAL * t)),
    "adiabaticPerfectFluid": ("p0 1e5; rho0 1000; gamma 7.15; B 3e8;",
                              lambda p, t: 1000 * ((p + 3e8) / (1e5 + 3e8)) ** (1 / 7.15)),
    "Boussinesq": ("rho0 1000; T0 300; beta 3e-4;", lambda p, t: 1000 * (1 - 3e-4 * (t - 300))),
    "rPolynomial": ("C (0.001278 -2.1055e-06 3.9689e-09 4.3772e-13 -2.0225e-16);",
                    lambda p, t: 1 / (0.001278 - 2.1055e-06 * t + 3.9689e-09 * t**2
                                      - 4.3772e-13 * p + 2.0225e-16 * p * t)),
}  # fmt: skip


def test_every_equation_of_state_is_tested():
    assert set(LAWS) == set(EQUATIONS_OF_STATE)


@pytest.mark.parametrize("kind", sorted(LAWS))
def test_each_equation_of_state_gives_openfoams_density(tmp_path, kind):
    coeffs, rho = LAWS[kind]
    th = read_phase_thermo(thermo_file(tmp_path, kind, coeffs), "gas", tmp_path)
    assert th.kind == kind and th.species == ()
    np.testing.assert_allclose(np.broadcast_to(th.density(P, T), P.shape), rho(P, T), rtol=1e-12)
    assert kind in th.text()


def test_a_missing_coefficient_names_file_and_entry(tmp_path):
    with pytest.raises(FrameError, match=r"thermophysicalProperties.gas: entry mixture/"
                                         r"equationOfState/rho0 is missing"):  # fmt: skip
        read_phase_thermo(thermo_file(tmp_path, "perfectFluid", "R 3000;"), "gas", tmp_path)


@pytest.mark.parametrize(
    ("kind", "mixture", "body", "match"),
    [
        ("PengRobinsonGas", "pureMixture", None,
         r"entry thermoType/equationOfState is 'PengRobinsonGas': not supported \(supported: "
         r"rhoConst, perfectFluid, perfectGas"),
        ("perfectGas", "egrMixture", None,
         r"entry thermoType/mixture is 'egrMixture': not supported \(supported: pureMixture, "
         r"multiComponentMixture, reactingMixture\)"),
    ],
)  # fmt: skip
def test_what_is_not_read_is_one_line_naming_file_entry_and_the_supported(tmp_path, kind, mixture,
                                                                          body, match):  # fmt: skip
    with pytest.raises(FrameError, match=match):
        read_phase_thermo(thermo_file(tmp_path, kind, "", mixture, body), "gas", tmp_path)


def test_liquid_properties_and_old_thermo_types_are_refused_clearly(tmp_path):
    path = tmp_path / "constant" / "thermophysicalProperties.water"
    path.parent.mkdir(parents=True)
    path.write_text(HEADER + "thermoType { type heRhoThermo; mixture pureMixture; properties "
                    "liquid; energy sensibleInternalEnergy; }\nmixture { H2O; }\n")  # fmt: skip
    with pytest.raises(FrameError, match=r"entry thermoType/properties \(liquid\): "
                                         "liquidProperties are not read"):  # fmt: skip
        read_phase_thermo(path, "water", tmp_path)
    path.write_text(HEADER + "thermoType hRhoThermo<pureMixture<constTransport<specieThermo<"
                    "hConstThermo<perfectGas>>>>>;\n")  # fmt: skip
    with pytest.raises(FrameError, match="the one-word form of old OpenFOAM versions"):
        read_phase_thermo(path, "water", tmp_path)


SPECIES = (
    "species (air H2O);\ninertSpecie air;\n"
    '"(mixture|air)" { specie { molWeight 28.9; } equationOfState { R 3000; rho0 1027; } }\n'
    "H2O { specie { molWeight 18.0153; } equationOfState { R 3000; rho0 1027; } }\n"
)


def test_species_are_mixed_by_mass_fraction(tmp_path):
    th = read_phase_thermo(thermo_file(tmp_path, "perfectGas", "", "multiComponentMixture",
                                       SPECIES), "gas", tmp_path)  # fmt: skip
    assert th.species == ("air", "H2O") and th.inert == "air"
    y = np.array([[1.0, 0.0], [0.3, 0.7], [0.0, 1.0]])
    w = 1 / (y[:, 0] / 28.9 + y[:, 1] / 18.0153)
    np.testing.assert_allclose(th.density(P, T, y), P * w / (R_UNIVERSAL * T), rtol=1e-12)
    liquid = read_phase_thermo(thermo_file(tmp_path, "perfectFluid", "", "multiComponentMixture",
                                           SPECIES), "gas", tmp_path)  # fmt: skip
    np.testing.assert_allclose(liquid.density(P, T, y), 1027 + P / (3000 * T), rtol=1e-12)
    different = SPECIES.replace('R 3000; rho0 1027; } }\n"', 'R 3000; rho0 1000; } }\n"', 1)
    different = different.replace(
        "H2O { specie { molWeight 18.0153; } equationOfState { R 3000;",
        "H2O { specie { molWeight 18.0153; } equationOfState { R 2000;",
    )
    with pytest.raises(FrameError, match="have different perfectFluid coefficients"):
        read_phase_thermo(thermo_file(tmp_path, "perfectFluid", "", "multiComponentMixture",
                                      different), "gas", tmp_path)  # fmt: skip


def test_a_reacting_mixture_reads_its_species_from_the_chemistry_files(tmp_path):
    const = tmp_path / "constant"
    const.mkdir()
    (const / "reactions.gas").write_text("species (N2 O2);\nreactions {}\n")
    (const / "thermo.gas").write_text("N2 { specie { molWeight 28.0134; } }\n"
                                      "O2 { specie { molWeight 31.9988; } }\n")  # fmt: skip
    body = ('inertSpecie N2;\nchemistryReader foamChemistryReader;\n'
            'foamChemistryFile "<constant>/reactions.gas";\n'
            'foamChemistryThermoFile "<constant>/thermo.gas";\n')  # fmt: skip
    th = read_phase_thermo(thermo_file(tmp_path, "perfectGas", "", "reactingMixture", body), "gas",
                           tmp_path)  # fmt: skip
    assert th.species == ("N2", "O2") and [e.molar_mass for e in th.eos] == [28.0134, 31.9988]
    outside = body.replace("<constant>/thermo.gas", "/etc/thermo.gas")
    with pytest.raises(FrameError, match="outside the case"):
        read_phase_thermo(thermo_file(tmp_path, "perfectGas", "", "reactingMixture", outside),
                          "gas", tmp_path)  # fmt: skip


EVAPORATING = FIXTURES / "reactingTwoPhaseEulerFoam_bubbleColumnEvaporating"


@pytest.mark.skipif(not EVAPORATING.is_dir(), reason="no bubbleColumnEvaporating fixture")
def test_a_multicomponent_gas_of_a_real_run_has_the_density_of_its_species(tmp_path):
    case = OpenFOAMCase(EVAPORATING)
    d = case.time_dir(5)

    def field(name, folder=d):
        return np.asarray(FoamFile(folder / name)["internalField"], dtype=np.float64)

    y_air, y_h2o = field("air.gas"), field("H2O.gas")
    w = (y_air + y_h2o) / (y_air / 28.9596 + y_h2o / 18.0153)  # thermophysicalProperties.gas
    rho = field("p") * w / (R_UNIVERSAL * field("T.gas"))
    np.testing.assert_allclose(case.phase_density(5, "gas"), rho, rtol=1e-12)
    assert 0.7 < rho.min() and rho.max() < 1.3  # moist air near 1 bar
    # a copy without the inert species' field: it is one minus the others, as in OpenFOAM
    copy = tmp_path / "case"
    for name in ("constant", "system", "0", d.name):
        shutil.copytree(EVAPORATING / name, copy / name)
    (copy / d.name / "air.gas").unlink()
    w = 1 / ((1 - y_h2o) / 28.9596 + y_h2o / 18.0153)
    rho = field("p") * w / (R_UNIVERSAL * field("T.gas"))
    np.testing.assert_allclose(OpenFOAMCase(copy).phase_density(1, "gas"), rho, rtol=1e-12)
    (copy / d.name / "H2O.gas").unlink()
    with pytest.raises(FrameError, match=r"air.gas: field air.gas is missing at time .*\(the mass "
                                         "fraction of species air of phase gas"):  # fmt: skip
        OpenFOAMCase(copy).phase_density(1, "gas")


def column_copy(tmp_path: Path, times=("0", "5")) -> Path:
    """A writable copy of the shared 2D column (mesh, three time folders)."""
    if not SHARED.is_dir():
        pytest.skip("shared/data/openfoam is not beside the repo")
    dst = tmp_path / "case"
    dst.mkdir()
    for name in ("constant", "system", *times):
        shutil.copytree(SHARED / name, dst / name)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst


def as_mixture_case(case: Path, application: str, transport: str) -> Path:
    """The column as a one-velocity case of ``application`` with ``transport`` properties."""
    (case / "constant" / "phaseProperties").unlink()
    (case / "constant" / "transportProperties").write_text(HEADER + transport)
    cd = case / "system" / "controlDict"
    cd.write_text(cd.read_text().replace("twoPhaseEulerFoam", application))
    for t in ("0", "5"):
        (case / t / "U.water").rename(case / t / "U")
    return case


def test_drift_flux_reads_a_gas_dispersed_phase_and_refuses_sludge(tmp_path):
    case = as_mixture_case(column_copy(tmp_path), "driftFluxFoam",
                           "phases (air water);\nair { rho 1.2; }\nwater { rho 996; }\n"
                           "relativeVelocityModel simple;\n")  # fmt: skip
    c = OpenFOAMCase(case)
    assert c.family == "drift-flux" and c.phases.gas_name == "air"
    f = c.frame(1)
    assert f.cell_u_gas is None
    air = np.asarray(FoamFile(case / "5" / "alpha.air")["internalField"])[c.cell_order]
    np.testing.assert_array_equal(f.cell_alpha_g.reshape(-1), air)
    tp = case / "constant" / "transportProperties"  # as the three v1912 tutorials: sludge in water
    tp.write_text(HEADER + "phases (air water);\nair { rho 1996; }\nwater { rho 996; }\n")
    with pytest.raises(FrameError, match=r"transportProperties: a driftFluxFoam case whose "
                                         r"dispersed phase air \(1996 kg/m3\) is not its gas"):  # fmt: skip
        OpenFOAMCase(case)


def test_an_unknown_application_is_read_by_its_files_and_says_so(tmp_path):
    case = as_mixture_case(
        column_copy(tmp_path),
        "myInterFoam",
        "phases (water air);\nwater { rho 1000; }\nair { rho 1; }\n",
    )
    c = OpenFOAMCase(case)
    assert c.family == "VOF" and "read as VOF" in dict(c.describe())["solver"]
    tp = case / "constant" / "transportProperties"  # two liquids (as twoLiquidMixingFoam's)
    tp.write_text(HEADER + "phases (water sludge);\nwater { rho 996; }\nsludge { rho 1996; }\n")
    with pytest.raises(FrameError, match=r"transportProperties: no phase is a gas: the lightest, "
                                         r"water, has 996 kg/m3"):  # fmt: skip
        OpenFOAMCase(case)
    assert OpenFOAMCase(case, gas="water").phases.gas_name == "water"  # named: taken as it is
    (case / "constant" / "transportProperties").unlink()
    with pytest.raises(FrameError, match=r"application 'myInterFoam' is not a solver vfbubbles "
                                         "reads"):  # fmt: skip
        OpenFOAMCase(case)


def test_a_phase_without_its_thermo_file_is_named(tmp_path):
    case = column_copy(tmp_path)
    (case / "constant" / "thermophysicalProperties.water").unlink()
    with pytest.raises(FrameError, match=r"thermophysicalProperties.water: no such file \(the "
                                         "density law of phase water\\)"):  # fmt: skip
        OpenFOAMCase(case)
