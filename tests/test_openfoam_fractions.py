"""Solver round-off in phase fractions (io/readers/openfoam/fractions.py): within the tolerance
clipped or renormalised and counted, beyond it refused with file, time, count and range; on
corrupt copies of real runs made here (the fixtures are never edited)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from foamlib import FoamFile

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.openfoam import OpenFOAMCase
from vfbubbles.io.readers.openfoam.fractions import (
    FLOAT_NOISE,
    check_tolerance,
    repair_fractions,
    write_slack,
)

FIXTURES = Path(__file__).resolve().parent / "data" / "openfoam"
DAMBREAK = FIXTURES / "interFoam_damBreak"
COLUMN = FIXTURES / "twoPhaseEulerFoam_bubbleColumnIATE"


def test_repair_keeps_fractions_in_range_sums_one_and_counts_what_it_changed():
    rng = np.random.default_rng(18)
    n, k, tol = 5000, 3, 1e-3
    alpha = rng.dirichlet(np.ones(k), n)
    slack = write_slack(k)
    noisy = alpha.copy()
    rows = rng.choice(n, 600, replace=False)
    under, scaled, tiny = rows[:200], rows[200:400], rows[400:]
    noisy[under, 0] = -rng.uniform(2 * FLOAT_NOISE, tol, 200)  # MULES-like undershoots, the
    noisy[under, 1] = 1 - noisy[under, 2]  # others summing to 1: clipped, not renormalised
    noisy[scaled] *= 1 + rng.uniform(10 * slack, 0.9 * tol, (200, 1)) * rng.choice(
        [-1, 1], (200, 1)
    )
    noisy[tiny] *= 1 + rng.uniform(-0.4, 0.4, (200, 1)) * slack / k  # written digits' rounding
    r = repair_fractions(noisy, ["a", "b", "c"], "0.1", tol, slack)
    assert r.alpha.min() >= 0 and r.alpha.max() <= 1
    assert np.abs(r.alpha.sum(axis=1) - 1).max() <= slack
    changed = np.any(r.alpha != noisy, axis=1)
    assert r.changed == changed.sum()
    assert set(np.flatnonzero(changed)) == set(under) | set(scaled)
    assert not changed[tiny].any()  # within the file's precision: left as written
    untouched = np.setdiff1d(np.arange(n), rows)
    np.testing.assert_array_equal(r.alpha[untouched], noisy[untouched])


def test_float_rounding_is_clipped_but_not_counted():
    a = np.array([[1 + 2.2e-16, -4e-18], [0.5, 0.5]])
    r = repair_fractions(a, ["a", "b"], "0", 1e-3, write_slack(2, None))
    assert r.changed == 0 and r.alpha.max() <= 1 and r.alpha.min() >= 0


def test_beyond_the_tolerance_is_refused_with_file_time_count_and_range():
    a = np.full((10, 2), 0.5)
    a[[2, 5], 0] = -0.1
    with pytest.raises(FrameError, match=r"^CASE/0.2/alpha.water: 2 values outside \[0, 1\] by more "
                                         r"than the tolerance 0.001 at time 0.2 \(range -0.1 .. 0.5, "
                                         r"first at cell 2\)"):  # fmt: skip
        repair_fractions(a, ["CASE/0.2/alpha.water", "CASE/0.2/alpha.air"], "0.2")
    a = np.full((10, 2), 0.5)
    a[[3, 4, 7], 1] = 1.0
    with pytest.raises(FrameError, match=r"CASE/0.2/a, CASE/0.2/b: the phase fractions sum to other "
                                         r"than 1 by more than the tolerance 0.001 in 3 cells at time "
                                         r"0.2 \(worst: cell 3, sum 1.5"):  # fmt: skip
        repair_fractions(a, ["CASE/0.2/a", "CASE/0.2/b"], "0.2")


@pytest.mark.parametrize("bad", [-1e-9, 0.6, float("nan"), "x"])
def test_a_tolerance_outside_0_to_half_is_refused(bad):
    with pytest.raises((ValueError, TypeError)):
        check_tolerance(bad)


def copy_times(src: Path, dst: Path, index: int) -> tuple[Path, str]:
    """A writable copy of a fixture with its first time and time ``index``: (case, time name)."""
    times = sorted((p for p in src.iterdir() if p.name[0].isdigit()), key=lambda p: float(p.name))
    name = times[index].name
    for part in ("constant", "system", times[0].name, name):
        shutil.copytree(src / part, dst / part)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst, name


def internal(path: Path) -> np.ndarray:
    return np.asarray(FoamFile(path)["internalField"], dtype=np.float64).copy()


def set_internal(path: Path, values: np.ndarray) -> None:
    FoamFile(path)["internalField"] = values


@pytest.mark.skipif(not DAMBREAK.is_dir(), reason="no interFoam_damBreak fixture")
def test_undershoots_of_a_real_run_are_clipped_and_counted_and_large_ones_refused(tmp_path, capsys):
    case, t = copy_times(DAMBREAK, tmp_path / "case", 5)
    before = OpenFOAMCase(case).frame(1).clipped_cells  # MULES undershoots the run holds
    water_file = case / t / "alpha.water"
    water = internal(water_file)
    cells = np.flatnonzero((water > 0.1) & (water < 0.9))[:3]
    water[cells] = -1e-5
    set_internal(water_file, water)
    c = OpenFOAMCase(case)
    assert c.frame(1).clipped_cells == before + 3
    alpha, _ = c.fractions(1)
    np.testing.assert_array_equal(alpha[cells], [[0.0, 1.0]] * 3)  # water 0, air 1
    water[cells] = -0.1
    set_internal(water_file, water)
    want = (rf"{t}/alpha.water: 3 values outside \[0, 1\] by more than the tolerance 0.001 at "
            rf"time {t} \(range -0.1 .. 1, first at cell {cells[0]}\)")  # fmt: skip
    with pytest.raises(FrameError, match=want):
        OpenFOAMCase(case).frame(1)
    info = dict(OpenFOAMCase(case).describe())["fractions"]  # info reads on, saying which
    assert f"1 refused, first: time {t}: " in info
    from vfbubbles.cli import main

    capsys.readouterr()
    assert main(["bubbles", str(case), "--out", str(tmp_path / "out"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(want, err) and "Traceback" not in err
    assert OpenFOAMCase(case, fraction_tolerance=0.2).frame(1).clipped_cells == before + 3


@pytest.mark.skipif(not COLUMN.is_dir(), reason="no bubbleColumnIATE fixture")
def test_fractions_summing_to_one_and_a_half_are_refused_and_small_sums_renormalised(tmp_path):
    case, t = copy_times(COLUMN, tmp_path / "case", 5)
    c = OpenFOAMCase(case)
    assert c.frame(1).clipped_cells == 0
    air, water_file = internal(case / t / "alpha.air"), case / t / "alpha.water"
    water = internal(water_file)
    near = np.flatnonzero((water > 0.2) & (water < 0.8))[:40]
    water[near] *= 1 + 5e-4  # sums 1.0001 .. 1.0004: within the tolerance
    set_internal(water_file, water)
    c = OpenFOAMCase(case)
    f = c.frame(1)
    assert f.clipped_cells == near.size
    want = air / (air + water)
    np.testing.assert_allclose(f.cell_alpha_g.reshape(-1)[np.argsort(c.cell_order)][near],
                               want[near], rtol=1e-12)  # fmt: skip
    gassy = np.flatnonzero(air >= 0.5)
    assert gassy.size > 10
    water[gassy] = 1.5 - air[gassy]  # each in [0, 1], their sum 1.5
    set_internal(water_file, water)
    with pytest.raises(FrameError) as err:
        OpenFOAMCase(case).frame(1)
    message = str(err.value)
    for part in (f"{t}/alpha.air, ", f"{t}/alpha.water: the phase fractions sum to other than 1",
                 f"in {gassy.size} cells at time {t}", "(worst: cell ", "sum 1.5"):  # fmt: skip
        assert part in message
