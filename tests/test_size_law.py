"""The size law (``models.size_law``): deficits split into bubbles drawn from a log-normal law,
Eq. 1 kept exactly, the source's diameter field used where it has one."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from vfbubbles import EulerianParams, GridFrame, UniformGrid, run_eulerian
from vfbubbles.models.size_law import MAX_PER_VOLUME, LogNormalLaw, split, split_deficits

D50 = 3e-3
SIGMA = 0.35


def diameters(volume: np.ndarray) -> np.ndarray:
    return np.cbrt(6.0 * volume / np.pi)


def test_spawned_diameters_follow_the_law_kolmogorov_smirnov():
    """Deficits of about 30 median bubbles each: their first ten bubbles are draws of the law
    (drawn while they fit, which the first ones of so large a deficit always do; the last ones
    are those that fit what is left); a KS test accepts the law and rejects its neighbours."""
    rng = np.random.default_rng(7)
    v50 = np.pi / 6 * D50**3
    deficits = np.full(1000, 30 * v50)  # (< MAX_PER_VOLUME bubbles each)
    vol, owner = split(rng, deficits, np.full(1000, D50), SIGMA, 0.0)
    starts = np.searchsorted(owner, np.arange(1000))
    rank = np.arange(owner.size) - starts[owner]
    d = diameters(vol[rank < 10])
    assert d.size > 9500  # a few deficits hold fewer than ten
    law = stats.lognorm(s=SIGMA, scale=D50)
    assert stats.kstest(d, law.cdf).pvalue > 0.01
    np.testing.assert_allclose(LogNormalLaw(D50, SIGMA).cdf(d[:50]), law.cdf(d[:50]), rtol=1e-12)
    # the test has the power to see a law 10% off in median or spread
    assert stats.kstest(d, stats.lognorm(s=SIGMA, scale=1.1 * D50).cdf).pvalue < 1e-6
    assert stats.kstest(d, stats.lognorm(s=1.1 * SIGMA, scale=D50).cdf).pvalue < 1e-3


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.0, 1e-9]))
def test_each_volumes_bubbles_sum_to_its_deficit(seed, min_volume):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 50))
    deficit = rng.uniform(0, 1, n) ** 3 * 1e-6 * (rng.uniform(size=n) < 0.7)
    median = rng.uniform(0.5e-3, 10e-3, n)
    vol, owner = split(rng, deficit, median, float(rng.uniform(0, 1)), min_volume)
    np.testing.assert_allclose(np.bincount(owner, vol, minlength=n), deficit, rtol=1e-12, atol=0)
    assert np.all(vol > 0) and np.all(np.diff(owner) >= 0)
    assert np.all(np.bincount(owner, minlength=n) <= MAX_PER_VOLUME)
    assert np.all(np.bincount(owner, minlength=n)[deficit > 0] >= 1)
    # a leftover below min_volume is never spawned on its own
    last = np.r_[owner[1:] != owner[:-1], True]
    if min_volume and vol.size:
        first = np.r_[True, owner[1:] != owner[:-1]]
        assert np.all(vol[last & ~first] >= min_volume)


def test_split_reports_when_it_runs_out_of_normals():
    out_v, out_o = np.empty(10), np.empty(10, np.int64)
    k, used = split_deficits(np.array([1e-3]), np.array([1e-3]), 0.3, np.zeros(2), 0.0, 64,
                             out_v, out_o)  # fmt: skip
    assert k == -1 and used == 2


def grid_and_frames(diameter: np.ndarray | None, n_frames: int = 3):
    grid = UniformGrid(np.zeros(3), np.full(3, 0.01), (6, 6, 6), {})
    rng = np.random.default_rng(3)
    frames = []
    for i in range(n_frames):
        alpha = rng.uniform(0.0, 0.25, grid.shape)
        u = rng.normal(0, 0.02, (*grid.shape, 3))
        f = GridFrame.from_densities(0.1 * i, alpha, 1000.0, 1.2, u, u.copy())
        frames.append((i, dataclasses.replace(f, cell_diameter=diameter)))
    return grid, frames


@pytest.mark.parametrize("correction", ["paper", "persistent"])
def test_model_with_the_size_law_holds_eq1_after_every_correction(correction):
    grid, frames = grid_and_frames(None)
    params = EulerianParams(min_volume=0.0, substeps=3, size_law="lognormal",
                            correction=correction, seed=1)  # fmt: skip
    steps = []
    results = list(run_eulerian(grid, frames, params, on_step=lambda f, r: steps.append(r)))
    assert max(steps) < 1e-9
    ids = np.concatenate([r.bubbles["id"] for r in results[-1:]])
    assert np.unique(ids).size == ids.size
    # many bubbles per cell: about alpha V / (pi/6 d50^3) = 0.125e-6 / 1.4e-8 ~ 9 on average
    assert results[0].bubbles["id"].size > 3 * grid.n_cells


def test_the_sources_diameter_field_is_the_median():
    """Cells whose d.<gas> is 1 mm get bubbles of median about 1 mm; the others the law's 3 mm."""
    grid, _ = grid_and_frames(None)
    d = np.full(grid.shape, 3e-3)
    d[:3] = 1e-3
    _, frames = grid_and_frames(d, n_frames=1)
    params = EulerianParams(min_volume=0.0, size_law="lognormal", diameter_spread=0.1)
    (res,) = run_eulerian(grid, frames, params)
    b = res.bubbles
    small_side = b["x"][:, 0] < 0.03
    for side, want in ((small_side, 1e-3), (~small_side, 3e-3)):
        got = np.median(diameters(b["volume"][side]))
        assert abs(got / want - 1) < 0.1, (got, want)


def test_size_law_parameters_are_checked():
    with pytest.raises(ValueError, match="size_law"):
        EulerianParams(size_law="gaussian")
    with pytest.raises(ValueError, match="bubble_diameter"):
        EulerianParams(bubble_diameter=0.0)
    with pytest.raises(ValueError, match="diameter_spread"):
        EulerianParams(diameter_spread=-1.0)


IATE = Path(__file__).resolve().parent / "data" / "openfoam" / "twoPhaseEulerFoam_bubbleColumnIATE"


@pytest.mark.skipif(not IATE.is_dir(), reason="no IATE fixture")
def test_real_iate_case_d_air_is_the_median_of_the_spawned_bubbles():
    """twoPhaseEulerFoam bubbleColumnIATE writes d.air (3.0-3.2 mm): the bubbles spawned at its
    frame 5 follow it, not the law's own median (here 1 mm), and Eq. 1 holds."""
    from vfbubbles.io.readers import open_source

    src = open_source(IATE)
    f = src.frame(5)
    gas = f.cell_alpha_g > 0
    d_air = np.median(f.cell_diameter[gas])
    assert 2.9e-3 < d_air < 3.3e-3
    params = EulerianParams(min_volume=0.0, size_law="lognormal", correction="persistent",
                            bubble_diameter=1e-3)  # fmt: skip
    (res,) = run_eulerian(src.grid, [(5, f)], params)
    small = res.bubbles["kind"] == 0
    got = np.median(diameters(res.bubbles["volume"][small]))
    assert abs(got / d_air - 1) < 0.05, (got, d_air)
    assert res.stats["eq1_residual"] < 1e-9
