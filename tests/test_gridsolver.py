"""The liquid-gas grid solver: conservation, boundedness, projection, physics, I/O and resume."""

from __future__ import annotations

import tomllib
from importlib import resources

import numpy as np
import pytest
from scipy.optimize import brentq

from vfbubbles.io.cache import FrameCache
from vfbubbles.solvers.grid import (
    FluidParams,
    GridSolver,
    checkpoint_path,
    params_from_dict,
    simulate_grid,
    terminal_velocity,
)
from vfbubbles.solvers.grid import kernels as k
from vfbubbles.workflow.scene import deep_merge

WATER_AIR = {"liquid_density": 1000.0, "gas_density": 1.2, "liquid_viscosity": 1e-3}


def _scene(name: str) -> dict:
    text = resources.files("vfbubbles.workflow.scenes").joinpath(f"{name}.toml").read_text()
    return tomllib.loads(text)


def _flow_box() -> dict:
    """A small 3D box: inlet x- (7:3 mixture), outlet x+, an obstacle, a free surface."""
    return {
        "domain": {"size": [0.16, 0.06, 0.1], "cells": [16, 6, 10]},
        "fluids": {**WATER_AIR, "gravity": [0.0, 0.0, -9.81]},
        "obstacles": [{"lower": [0.05, 0.02, 0.02], "upper": [0.07, 0.04, 0.05]}],
        "inlets": [
            {
                "face": "x-",
                "lower": [0.0, 0.0, 0.0],
                "upper": [0.0, 0.06, 0.06],
                "gas_fraction": 0.3,
                "gas_velocity": 0.2,
                "liquid_velocity": 0.2,
            }
        ],
        "outlets": [{"face": "x+"}, {"face": "z+", "backflow_gas_fraction": 1.0}],
        "initial": {
            "liquid_level": 0.07,
            "gas_fraction": 0.1,
            "gas_regions": [
                {"lower": [0.1, 0.0, 0.01], "upper": [0.14, 0.06, 0.04], "gas_fraction": 0.6}
            ],
        },
    }


@pytest.fixture(scope="module")
def flow_run():
    """40 steps of the flow box, with the per-step records the tests look at."""
    solver = GridSolver(params_from_dict(_flow_box(), "test flow box"))
    records = []
    for _ in range(40):
        before = solver.gas_volume()
        dt = solver.stable_dt()
        rep = solver.step(dt)
        records.append(
            {
                "before": before,
                "after": solver.gas_volume(),
                "report": rep,
                "amin": float(solver.cell_alpha.min()),
                "amax": float(solver.cell_alpha.max()),
                "div": float(np.abs(solver.cell_divergence()).max()) * dt,
            }
        )
    return solver, records


# -- parameters ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["pipe", "column"])
def test_scene_files_build_params(name):
    scene = _scene(name)
    assert scene["scene"]["solver"] == "grid"
    params = params_from_dict(scene["solver"], f"{name}.toml [solver]")
    assert params.outlets, "every scene lets its gas out somewhere"
    preview = deep_merge(scene, scene.get("preview", {}))
    params_from_dict(preview["solver"], f"{name}.toml [preview]")
    if name == "pipe":
        assert params.domain.cells == (20, 20, 100)
        assert params.inlets[0].face == "z-" and params.inlets[0].gas_fraction == 0.3
        assert params.obstacles


@pytest.mark.parametrize(
    ("patch", "key", "expected"),
    [
        ({"domain": {"size": [1, 1, 1], "cells": [2, 2, 2], "colour": 3}}, "domain.colour", "unknown key"),
        ({"fluids": {"gas_density": "light"}}, "fluids.gas_density", "finite number"),
        ({"fluids": {"bubble_diameter": -1.0}}, "fluids.bubble_diameter", "> 0"),
        ({"fluids": {"gravity": [1.0, 0.0, -9.81]}}, "fluids.gravity", "one axis"),
        ({"numerics": {"cfl": 1.5}}, "numerics.cfl", "(0, 1]"),
        ({"inlets": [{"face": "w+"}]}, "inlets[0].face", "one of"),
        ({"inlets": [{"face": "x-", "gas_fraction": 2.0}], "outlets": [{"face": "x+"}]},
         "inlets[0].gas_fraction", "[0, 1]"),
        ({"obstacles": [{"lower": [0, 0, 0], "upper": [0, 1, 1]}]}, "obstacles[0].upper", "> lower"),
        ({"domain": {"size": [1, 1, 1], "cells": [2, 2.5, 2]}}, "domain.cells", "integers"),
        ({"initial": {"gas_regions": [{"lower": [0, 0, 0], "upper": [1, 1, 1]}]}},
         "initial.gas_regions[0].gas_fraction", "is missing"),
    ],
)  # fmt: skip
def test_params_errors_name_where_key_value_and_expectation(patch, key, expected):
    d = deep_merge({"domain": {"size": [1.0, 1.0, 1.0], "cells": [2, 2, 2]}}, patch)
    with pytest.raises(ValueError) as err:
        params_from_dict(d, "my.toml [solver]")
    msg = str(err.value)
    assert msg.startswith("my.toml [solver]: ") and key in msg and expected in msg, msg


def test_params_defaults_and_required_domain():
    p = params_from_dict({"domain": {"size": [1.0, 1.0, 1.0], "cells": [4, 4, 4]}}, "t")
    assert p.fluids == FluidParams() and p.up_axis == 2 and p.domain.cell_size == (0.25,) * 3
    with pytest.raises(ValueError, match="t: domain"):
        params_from_dict({}, "t")
    with pytest.raises(ValueError, match="outlets"):
        params_from_dict(
            {"domain": {"size": [1, 1, 1], "cells": [2, 2, 2]}, "inlets": [{"face": "x-"}]}, "t"
        )


# -- invariants ----------------------------------------------------------------------------------


def test_gas_volume_changes_only_by_inflow_minus_outflow(flow_run):
    _, records = flow_run
    total_in = sum(r["report"].gas_in for r in records)
    total_out = sum(r["report"].gas_out for r in records)
    assert total_in > 0 and total_out > 0, "the case must exercise both inflow and outflow"
    for r in records:
        rep = r["report"]
        err = abs((r["after"] - r["before"]) - (rep.gas_in - rep.gas_out))
        assert err / r["before"] < 1e-6
        assert abs(rep.clipped) / r["before"] < 1e-9


def test_inflow_is_the_prescribed_gas_flux():
    d = _flow_box()
    d["outlets"] = [{"face": "x+", "backflow_gas_fraction": 0.0}]  # only the inlet brings gas
    d["initial"] = {"gas_fraction": 0.1}
    solver = GridSolver(params_from_dict(d, "inflow"))
    area = 0.06 * 0.06  # the inlet box: y in [0, 0.06], z in [0, 0.06]
    for _ in range(5):
        rep = solver.step(solver.stable_dt())
        assert rep.gas_in == pytest.approx(0.3 * 0.2 * area * rep.dt, rel=1e-12)
        assert rep.gas_out > 0


def test_fractions_stay_in_unit_interval(flow_run):
    solver, records = flow_run
    for r in records:
        assert r["amin"] >= 0.0 and r["amax"] <= 1.0
    assert records[-1]["amax"] > 0.95 and records[-1]["amin"] < 0.2, "a gas region and liquid"
    assert np.all(solver.cell_alpha[solver.domain.cell_solid] == 0.0)


def test_projection_leaves_no_divergence(flow_run):
    solver, records = flow_run
    # |div j| dt: the volume fraction of a cell that a step would create or destroy.
    assert max(r["div"] for r in records) < 1e-8
    # the same from a plain NumPy divergence of the face velocities
    j0, j1, j2 = solver.face_j
    h = solver.domain.h
    div = np.diff(j0, axis=0) / h[0] + np.diff(j1, axis=1) / h[1] + np.diff(j2, axis=2) / h[2]
    div[solver.domain.cell_solid] = 0.0
    assert np.abs(div).max() * records[-1]["report"].dt < 1e-8
    # walls and solid faces carry no flow; the inlet carries its prescribed flux
    assert np.all(j2[:, :, 0] == 0.0) and np.all(j1[:, 0, :] == 0.0)
    assert np.allclose(j0[0, :, :6], 0.2) and np.all(j0[0, :, 6:] == 0.0)


def test_phase_velocities_recombine_to_the_mixture_flux(flow_run):
    solver, _ = flow_run
    u_l, u_g = solver.cell_velocities()
    a = solver.cell_alpha[..., None]
    j = np.stack(
        [0.5 * (solver.face_j[0][1:] + solver.face_j[0][:-1]),
         0.5 * (solver.face_j[1][:, 1:] + solver.face_j[1][:, :-1]),
         0.5 * (solver.face_j[2][:, :, 1:] + solver.face_j[2][:, :, :-1])], axis=-1,
    )  # fmt: skip
    fluid = ~solver.domain.cell_solid
    assert np.allclose((a * u_g + (1 - a) * u_l)[fluid], j[fluid], atol=1e-12)
    # gas rises relative to the liquid (buoyancy) in the bubbly liquid
    liquid = fluid & (solver.cell_alpha > 0.05) & (solver.cell_alpha < 0.5)
    assert np.all((u_g - u_l)[..., 2][liquid] > 0.05)


# -- physics -------------------------------------------------------------------------------------


def _column(level=0.2, cells=(6, 1, 16), gas=0.0, regions=(), gravity=-9.81, size=0.1):
    return {
        "domain": {"size": [size * cells[0] / cells[2] * 2, 0.01, 2 * size], "cells": list(cells)},
        "fluids": {**WATER_AIR, "gravity": [0.0, 0.0, gravity]},
        "outlets": [{"face": "z+", "backflow_gas_fraction": 1.0}],
        "initial": {"liquid_level": level, "gas_fraction": gas, "gas_regions": list(regions)},
    }


def test_still_water_stays_still_and_hydrostatic():
    d = _column(level=0.13, cells=(8, 4, 20))  # the level cuts a cell: a partly filled cell
    d["domain"]["size"][1] = 0.04
    solver = GridSolver(params_from_dict(d, "hydrostatic"))
    for _ in range(50):
        solver.step(0.01)
    speed = max(float(np.abs(f).max()) for f in solver.face_j)
    assert speed < 1e-8
    # the bottom pressure is the weight of the water above it (plus the air's)
    p_bottom = solver.cell_p[:, :, 0].mean()
    h = 0.01
    expected = 1000.0 * 9.81 * (0.13 - 0.5 * h) + 1.2 * 9.81 * (0.2 - 0.13)
    assert abs(p_bottom - expected) / expected < 1e-3
    assert np.allclose(solver.cell_p, solver.cell_p[:1, :1, :], rtol=1e-9, atol=1e-9)


def _gas_centroid(solver, up=2):
    a = np.where(solver.cell_alpha < 0.99, solver.cell_alpha, 0.0)  # gas inside the liquid
    z = solver.grid.cell_centres()[..., up]
    return float((a * z).sum() / a.sum()), float(a.sum())


@pytest.mark.parametrize("gravity", [-9.81, 9.81])
def test_a_gas_pocket_rises_against_gravity(gravity):
    level = 0.18 if gravity < 0 else 0.02  # with gravity +z the liquid sits at the top
    pocket = {"lower": [0.03, 0.0, 0.07], "upper": [0.06, 0.01, 0.12], "gas_fraction": 0.3}
    d = _column(level=level, cells=(10, 1, 20), regions=[pocket], gravity=gravity)
    if gravity > 0:
        d["outlets"] = [{"face": "z-", "backflow_gas_fraction": 1.0}]
        d["initial"]["liquid_level"] = 0.02
    solver = GridSolver(params_from_dict(d, "pocket"))
    z0, _ = _gas_centroid(solver)
    t_end = 0.15
    solver.advance_to(t_end, 10)
    z1, gas = _gas_centroid(solver)
    rise = (z1 - z0) * (-np.sign(gravity))
    v_t = terminal_velocity(params_from_dict(d, "pocket").fluids, 0.3)
    # rises at least at the slip speed (the buoyant plume adds its own upward flow) and not
    # faster than a few times it
    assert 0.8 * v_t * t_end < rise < 3.0 * v_t * t_end, (rise, v_t * t_end)
    assert gas > 0


def test_slip_is_the_schiller_naumann_terminal_velocity():
    rho_l, mu, d = 1000.0, 1e-3, 3e-3

    def drag(s):
        re = rho_l * s * d / mu
        cd = 24 / re * (1 + 0.15 * re**0.687) if re <= 1000 else 0.44
        return 0.75 * cd * rho_l * s * s / d

    for force in [1e-2, 1.0, 50.0, 9810.0, 1e5]:
        ref = brentq(lambda s, f=force: drag(s) - f, 1e-12, 100.0, xtol=1e-15, rtol=1e-14)
        for start in (0.0, 1e-4, 0.25, 5.0):
            got = k.drag_balance_speed_from(force, start, d, rho_l, mu)
            assert abs(got - ref) <= 1e-9 * ref
    # in still, dilute water the solver's slip is that terminal velocity (about 0.3 m/s)
    solver = GridSolver(params_from_dict(_column(gas=0.02, cells=(4, 1, 12)), "slip"))
    v_t = terminal_velocity(FluidParams(**WATER_AIR), 0.02)
    slip = solver.face_slip[2][:, 0, 2:6]
    assert 0.25 < v_t < 0.35 and np.allclose(slip, v_t, rtol=1e-6)


def test_steady_column_holdup_matches_one_dimensional_drift_flux():
    """Gas through the bottom of a 1D water column: the holdup solves a (j + (1 - a) s(a)) = jg."""
    jg = 0.02
    d = _column(level=0.2, cells=(1, 1, 40), size=0.15)
    d["inlets"] = [{"face": "z-", "gas_fraction": 0.5, "gas_velocity": 2 * jg}]
    d["numerics"] = {"cfl": 0.9}
    params = params_from_dict(d, "1d column")
    solver = GridSolver(params)
    solver.advance_to(2.0, 1)
    a_mid = float(solver.cell_alpha[0, 0, 5:15].mean())

    def residual(a):
        return a * (jg + (1 - a) * terminal_velocity(params.fluids, a)) - jg

    a_ref = brentq(residual, 1e-6, 0.9)
    assert abs(a_mid - a_ref) < 0.02 * a_ref, (a_mid, a_ref)
    assert np.allclose(solver.cell_alpha[0, 0, 3:15], a_mid, rtol=0.02)


# -- output, determinism and resume ----------------------------------------------------------------


def _small_scene() -> dict:
    d = _flow_box()
    d["domain"] = {"size": [0.12, 0.04, 0.08], "cells": [12, 4, 8]}
    d["obstacles"] = [{"lower": [0.04, 0.01, 0.01], "upper": [0.06, 0.03, 0.04]}]
    d["inlets"][0]["upper"] = [0.0, 0.04, 0.05]
    d["initial"]["gas_regions"] = []
    return d


def test_simulate_writes_a_grid_cache_and_resumes_identically(tmp_path):
    params = params_from_dict(_small_scene(), "small")
    calls = []
    full = simulate_grid(
        params, tmp_path / "full.zarr", 6, 25.0, 2, progress=lambda i, n: calls.append((i, n))
    )
    assert calls[-1] == (6, 6) and len(calls) == 6
    cache = FrameCache.open(tmp_path / "full.zarr")
    assert list(cache.indices) == list(range(6))
    assert np.allclose(cache.times, np.arange(6) / 25.0)
    assert cache.grid.boundary["x+"] == "open" and cache.grid.boundary["z+"] == "open"
    assert cache.grid.boundary["x-"] == "wall"
    f0 = cache.frame(0)
    assert f0.cell_u_gas is not None and f0.cell_solid is not None and f0.cell_solid.any()
    assert np.allclose(
        f0.cell_c_g, 1.2 * f0.cell_alpha_g / (1.2 * f0.cell_alpha_g + 1000 * (1 - f0.cell_alpha_g))
    )
    assert all(s >= 2 for s in full["steps"][1:])
    # the summary's gas balance closes frame by frame
    vol = np.asarray(full["gas_volume"])
    change = np.diff(vol)
    net = np.asarray(full["gas_in"][1:]) - np.asarray(full["gas_out"][1:])
    assert np.all(np.abs(change - net) < 1e-6 * vol[1:])
    # a run stopped after 3 frames and resumed equals the uninterrupted one, to the byte
    simulate_grid(params, tmp_path / "part.zarr", 3, 25.0, 2)
    assert checkpoint_path(tmp_path / "part.zarr").is_file()
    resumed = simulate_grid(params, tmp_path / "part.zarr", 6, 25.0, 2, resume=True)
    assert resumed["resumed_from"] == 3 and resumed["gas_volume"] == full["gas_volume"]
    part = FrameCache.open(tmp_path / "part.zarr")
    for i in range(6):
        a, b = cache.frame(i), part.frame(i)
        for name in ("cell_alpha_g", "cell_u_liquid", "cell_u_gas"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (i, name)
    # resuming with other parameters is refused, and the cache is left as it was
    other = params_from_dict(deep_merge(_small_scene(), {"numerics": {"cfl": 0.4}}), "other")
    attrs = FrameCache.open(tmp_path / "part.zarr").attrs
    with pytest.raises(ValueError, match="other parameters"):
        simulate_grid(other, tmp_path / "part.zarr", 8, 25.0, 2, resume=True)
    assert FrameCache.open(tmp_path / "part.zarr").attrs == attrs


def test_a_bubbling_column_keeps_its_liquid_and_a_sharp_surface():
    """Gas through the bottom leaves at the free surface; the liquid stays below it."""
    d = _column(level=0.12, cells=(8, 1, 20), size=0.1)
    d["inlets"] = [{"face": "z-", "gas_fraction": 0.5, "gas_velocity": 0.06}]
    solver = GridSolver(params_from_dict(d, "bubbling column"))
    v_cell = float(np.prod(solver.domain.h))
    liquid0 = float((1.0 - solver.cell_alpha).sum()) * v_cell
    solver.advance_to(1.5, 1)
    liquid = float((1.0 - solver.cell_alpha).sum()) * v_cell
    assert abs(liquid - liquid0) < 1e-3 * liquid0
    profile = solver.cell_alpha[:, 0, :].mean(axis=0)
    # bubbly below (holdup of a few percent to tens of percent), gas above, a thin transition
    assert 0.03 < profile[2:8].mean() < 0.4
    assert np.all(profile[-4:] > 0.99)
    assert np.sum((profile > 0.5) & (profile < 0.99)) <= 2


def test_pipe_scene_gas_and_water_part_ways_behind_the_obstacle():
    """The pipe scene at its preview size: in the obstacle's wake the water slows (and turns),
    the gas keeps rising through it, so the two velocities differ there by more than the slip
    of the open pipe would suggest for the water alone."""
    scene = _scene("pipe")
    preview = deep_merge(scene, scene["preview"])
    params = params_from_dict(preview["solver"], "pipe.toml [preview]")
    solver = GridSolver(params)
    solver.advance_to(0.6, 15)
    frame = solver.frame()
    ix, iy, iz = np.nonzero(frame.cell_solid)
    wake = (
        slice(ix.min(), ix.max() + 1),
        slice(iy.min(), iy.max() + 1),
        slice(iz.max() + 1, iz.max() + 4),
    )
    u_l, u_g = frame.cell_u_liquid[wake][..., 2], frame.cell_u_gas[wake][..., 2]
    free_l = frame.cell_u_liquid[:, :, 5:8, 2]  # upstream, across the whole pipe
    assert u_l.mean() < 0.5 * free_l.mean(), "the water is slowed in the wake"
    assert u_g.mean() > u_l.mean() + 0.15, "the gas rises through the wake"
    assert np.all(u_g > u_l)


# -- kernels against plain NumPy / brute force -----------------------------------------------------


def test_godunov_flux_is_the_extremum_of_the_flux_function():
    rng = np.random.default_rng(7)
    a = np.linspace(0.0, 1.0, 20001)
    for _ in range(300):
        a_lo, a_hi = rng.random(2)
        j, s = rng.normal(scale=0.5, size=2)
        lo, hi = min(a_lo, a_hi), max(a_lo, a_hi)
        sel = (a >= lo) & (a <= hi)
        values = np.concatenate([(a * j + a * (1 - a) * s)[sel], [
            x * j + x * (1 - x) * s for x in (lo, hi)]])  # fmt: skip
        ref = values.min() if a_lo <= a_hi else values.max()
        got = k.godunov_gas_flux(a_lo, a_hi, j, s)
        assert abs(got - ref) < 1e-8
    # no slip: plain upwind; a free surface (gas above) lets through the liquid's gas flux only
    assert k.godunov_gas_flux(0.2, 0.7, 0.3, 0.0) == pytest.approx(0.2 * 0.3)
    assert k.godunov_gas_flux(0.2, 0.7, -0.3, 0.0) == pytest.approx(-0.7 * 0.3)
    f_liq = 0.2 * 0.06 + 0.2 * 0.8 * 0.27
    assert k.godunov_gas_flux(0.2, 1.0, 0.06, 0.27) == pytest.approx(min(f_liq, 0.06))


def test_face_average_hydrostatic_and_centre_velocity_kernels_match_numpy():
    rng = np.random.default_rng(3)
    shape = (4, 3, 5)
    q = rng.random(shape)
    for axis in range(3):
        fs = list(shape)
        fs[axis] += 1
        out = np.empty(fs)
        k.face_average(q, axis, out)
        qm = np.moveaxis(q, axis, 0)
        ref = np.concatenate([qm[:1], 0.5 * (qm[1:] + qm[:-1]), qm[-1:]])
        assert np.allclose(np.moveaxis(out, axis, 0), ref)
    rho = 1.0 + 1000.0 * rng.random(shape)
    p = np.empty(shape)
    k.hydrostatic_pressure(rho, 2, 9.81, 0.1, p)
    ref = np.empty(shape)
    ref[..., -1] = 0.5 * rho[..., -1] * 9.81 * 0.1
    for m in range(shape[2] - 2, -1, -1):
        ref[..., m] = ref[..., m + 1] + 0.5 * (rho[..., m] + rho[..., m + 1]) * 9.81 * 0.1
    assert np.allclose(p, ref, rtol=1e-13)
    j = [rng.normal(size=(5, 3, 5)), rng.normal(size=(4, 4, 5)), rng.normal(size=(4, 3, 6))]
    s = [rng.normal(size=f.shape) for f in j]
    alpha = rng.random(shape)
    solid = np.zeros(shape, dtype=bool)
    solid[1, 1, 1] = True
    u_l, u_g = np.empty((*shape, 3)), np.empty((*shape, 3))
    k.cell_centre_velocities(*j, *s, alpha, solid, u_l, u_g)
    jc = np.stack([0.5 * (j[0][1:] + j[0][:-1]), 0.5 * (j[1][:, 1:] + j[1][:, :-1]),
                   0.5 * (j[2][:, :, 1:] + j[2][:, :, :-1])], axis=-1)  # fmt: skip
    sc = np.stack([0.5 * (s[0][1:] + s[0][:-1]), 0.5 * (s[1][:, 1:] + s[1][:, :-1]),
                   0.5 * (s[2][:, :, 1:] + s[2][:, :, :-1])], axis=-1)  # fmt: skip
    a = alpha[..., None]
    ref_l, ref_g = jc - a * sc, jc + (1 - a) * sc
    ref_l[solid] = ref_g[solid] = 0.0
    assert np.allclose(u_l, ref_l) and np.allclose(u_g, ref_g)


def test_semi_lagrangian_advection_translates_a_linear_field_exactly():
    """The z velocity ``w + eps (x + 2 y)`` in a uniform (u, v) flow: each face gets the value one
    step upstream (trilinear interpolation is exact for a linear field; the RK2 back-trace of a
    velocity constant in x and y moves by exactly (u, v) dt there)."""
    nx, ny, nz = 8, 6, 7
    h = np.array([0.1, 0.1, 0.1])
    u, v, w = 0.3, -0.2, 0.1
    dt = 0.05
    j0 = np.full((nx + 1, ny, nz), u)
    j1 = np.full((nx, ny + 1, nz), v)
    x = (np.arange(nx) + 0.5) * h[0]
    y = (np.arange(ny) + 0.5) * h[1]
    eps = 1e-3
    lin = eps * (x[:, None, None] + 2.0 * y[None, :, None]) + np.zeros((1, 1, nz + 1))
    j2 = w + lin
    kind = np.zeros(j2.shape, dtype=np.int8)
    out = np.empty_like(j2)
    k.advect_faces(j0, j1, j2, kind, 2, h, dt, out)
    # interior faces whose departure point stays inside the sampled region
    inner = (slice(2, nx - 2), slice(2, ny - 2), slice(2, nz - 1))
    ref = w + eps * ((x[:, None, None] - u * dt) + 2.0 * (y[None, :, None] - v * dt))
    ref = ref + np.zeros((1, 1, nz + 1))
    assert np.allclose(out[inner], ref[inner], atol=1e-12)
