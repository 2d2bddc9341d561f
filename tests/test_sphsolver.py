"""The built-in mixture-model SPH solver: kernel moments, a tank at rest, conservation of every
phase with sources and escape, bounded fractions, heavy-below-light separation, reactions,
scene files, parameter validation, resume and the coupled-mode callback. Tiny particle counts."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

from vfbubbles.core import sph
from vfbubbles.core.failures import CheckpointError
from vfbubbles.io.cache import FrameCache
from vfbubbles.solvers.sph import (
    DomainParams,
    DriftParams,
    EscapeParams,
    FluidBlock,
    Nozzle,
    PhaseParams,
    Reaction,
    SphParams,
    SphSolver,
    dambreak_params,
    params_from_dict,
    simulate_sph,
)
from vfbubbles.solvers.sph import dfsph_kernels as D
from vfbubbles.solvers.sph import kernels as K
from vfbubbles.solvers.sph.scenes import SCENES, scene_path
from vfbubbles.workflow.scene import deep_merge


def tank(r=0.01, n=(8, 8, 8), top=1.6, phases=None, alpha=None, blocks=None, **kw) -> SphParams:
    """A closed box of side ``2 r n`` filled with liquid to ``n[2]`` layers, ``top`` x as tall."""
    s = 2 * r
    hi = (n[0] * s, n[1] * s, n[2] * s)
    phases = phases or PhaseParams(("water", "air"), (1000.0, 1.2), "air")
    alpha = alpha or (1.0,) + (0.0,) * (len(phases.names) - 1)
    blocks = blocks or (FluidBlock(lo=(0, 0, 0), hi=hi, alpha=alpha),)
    depth = hi[2]
    kw.setdefault(
        "sound_speed", max(10 * math.sqrt(2 * 9.81 * depth), math.sqrt(200 * 9.81 * depth))
    )
    return SphParams(
        phases=phases,
        particle_radius=r,
        domain=DomainParams(lo=(0, 0, 0), hi=(hi[0], hi[1], top * hi[2])),
        fluid_blocks=blocks,
        **kw,
    )


# -- kernels ------------------------------------------------------------------------------------


@pytest.mark.parametrize("kernel", ["cubic", "wendland2"])
def test_kernel_moments_on_the_solver_lattice(kernel):
    # the solver's lattice: spacing 2r, support h = 4r (two spacings), V = (2r)^3
    r = 0.01
    s, h = 2 * r, 4 * r
    g = np.arange(-4, 5) * s
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    for xi in (np.zeros(3), rng.uniform(-0.5 * s, 0.5 * s, 3)):
        d = x - xi  # x_j - x_i
        w = sph.kernel(np.linalg.norm(d, axis=1), h, kernel)
        grad_i = sph.kernel_gradient(-d, h, kernel)  # grad_i W_ij = grad W(x_i - x_j)
        v = s**3
        assert abs((w * v).sum() - 1.0) < 0.04  # lattice error at h = 2 spacings
        np.testing.assert_allclose((d * w[:, None] * v).sum(0), 0.0, atol=0.02 * s)
        m = v * np.einsum("ja,jb->ab", d, sph.kernel_gradient(d, h, kernel))
        np.testing.assert_allclose(m, -np.eye(3), atol=0.05)
        np.testing.assert_allclose(v * np.einsum("ja,jb->ab", d, grad_i), np.eye(3), atol=0.05)


def test_number_density_is_one_inside_and_at_walls_of_a_filled_box():
    p = tank(n=(8, 8, 8), top=1.0)
    solver = SphSolver(p)
    solver.find_neighbours()
    solver.step(dt_cap=1e-9)
    n = solver.particle_n
    x = solver.particle_x
    top = x[:, 2] > x[:, 2].max() - 1e-9
    # number density of walls (Akinci volumes) and fluid: 1 within a few per cent, top too (closed)
    assert np.abs(n[~top] - 1.0).max() < 1e-9
    # the kernel volume is the particle volume over the lattice's kernel sum (a few per cent off)
    assert abs(solver.model.vk / solver.model.v0 - 1) < 0.05


def test_number_density_and_neighbours_match_brute_force():
    p = tank(n=(5, 5, 5), top=2.0)
    solver = SphSolver(p)
    rng = np.random.default_rng(3)
    solver.particles.x += rng.normal(0, 0.2 * p.spacing, solver.particle_x.shape)
    solver.particles.x = np.clip(solver.particle_x, solver.model.clamp_lo, solver.model.clamp_hi)
    solver.invalidate_neighbours()
    solver.step(dt_cap=1e-12)
    x, h = solver.particle_x, solver.model.h
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    db = np.linalg.norm(x[:, None] - solver.model.boundary_x[None], axis=-1)
    n_ref = solver.model.vk * sph.kernel(d, h).sum(1) + solver.model.vk * sph.kernel(db, h).sum(1)
    np.testing.assert_allclose(solver.particle_n, n_ref, rtol=1e-12)
    lists = solver.neighbour_lists()
    for i in range(0, x.shape[0], 17):  # the lists hold every particle within h (and skin)
        listed = set(lists.nbr[lists.offsets[i] : lists.offsets[i + 1]].tolist())
        assert set(np.flatnonzero(d[i] < h).tolist()) <= listed


# -- statics and dynamics -----------------------------------------------------------------------


def test_tank_at_rest_stays_at_rest():
    p = tank(n=(6, 6, 10), viscosity=0.01)
    solver = SphSolver(p)
    x0 = solver.frame().particle_x
    solver.advance(0.5)
    speed = np.linalg.norm(solver.particle_v, axis=1)
    depth = solver.particle_x[:, 2].max() - solver.particle_x[:, 2]
    inner = depth > 2 * p.spacing  # below the free-surface layers (kernel deficit there)
    assert np.abs(solver.particle_n[inner] - 1.0).max() < 0.01
    assert speed.max() < 0.05 * math.sqrt(9.81 * 10 * p.spacing)
    x = solver.frame().particle_x
    # the initial cubic lattice rearranges locally (a column may drop by a spacing), but the
    # liquid as a whole stays put: its centre of mass moves less than half a spacing
    assert np.abs(x.mean(0) - x0.mean(0)).max() < 0.5 * p.spacing
    assert np.abs(x - x0).max() < 2 * p.spacing
    # hydrostatic pressure at the bottom within 20 %
    bottom = solver.particle_x[:, 2] < p.spacing
    p_expected = 1000 * 9.81 * (10 * p.spacing - 0.5 * p.spacing)
    assert abs(solver.particle_p[bottom].mean() / p_expected - 1) < 0.2


def test_heavy_liquid_settles_below_light_one():
    phases = PhaseParams(("heavy", "light", "air"), (2000.0, 1000.0, 1.2), "air")
    p = tank(
        n=(6, 6, 8),
        phases=phases,
        alpha=(0.5, 0.5, 0.0),
        drift=DriftParams(tau=1e-4, diffusion=0.0, max_speed=1.0),
        viscosity=0.01,
    )
    solver = SphSolver(p)
    vol0 = solver.phase_volumes_m3()

    def centroid(k):
        a = solver.particle_alpha[:, k]
        return (a * solver.particle_x[:, 2]).sum() / a.sum()

    assert abs(centroid(0) - centroid(1)) < 1e-9
    solver.advance(0.3)
    # the heavy phase's centroid is now clearly below the light one's
    assert centroid(0) < centroid(1) - 0.15 * 8 * p.spacing
    z = solver.particle_x[:, 2]
    low, high = z < np.quantile(z, 0.25), z > np.quantile(z, 0.75)
    assert solver.particle_alpha[low, 0].mean() > 0.6 > 0.4 > solver.particle_alpha[high, 0].mean()
    np.testing.assert_allclose(solver.phase_volumes_m3(), vol0, rtol=1e-12, atol=1e-18)
    a = solver.particle_alpha
    assert a.min() >= 0.0 and a.max() <= 1.0
    np.testing.assert_allclose(a.sum(1), 1.0, atol=1e-12)


def test_drift_velocities_point_gas_up_and_balance_volume():
    phases = PhaseParams(("water", "air"), (1000.0, 1.2), "air")
    alpha = np.array([[0.8, 0.2], [1.0, 0.0], [0.3, 0.7]])
    rho = alpha @ np.array([1000.0, 1.2])
    drift = np.zeros((3, 2, 3))
    K.drift_velocities(1e-5, 0.0, 10.0, np.array([0, 0, -9.81]), np.asarray(phases.rest_density),
                       alpha, rho, np.zeros(3), np.zeros((3, 3)), np.zeros((3, 2, 3)),
                       drift)  # fmt: skip
    assert drift[0, 1, 2] > 0 and drift[0, 0, 2] < 0  # gas up, water down
    assert np.allclose(alpha[1][:, None] * drift[1], 0.0)  # a pure particle has no phase flux
    np.testing.assert_allclose(np.einsum("ik,ikc->ic", alpha, drift), 0.0, atol=1e-15)
    # slip of dilute gas in water ~ tau (rho_w - rho_g) g
    assert abs(drift[0, 1, 2] - drift[0, 0, 2]) == pytest.approx(
        1e-5 * (1000 - 1.2) * 9.81, rel=0.05
    )


def test_phases_present_counts_every_phase_with_some_fraction():
    a = np.zeros((10, 3))
    a[:, 0] = 1.0
    assert K.phases_present(a) == 1
    a[7, 2] = 0.5
    assert K.phases_present(a) == 2
    a[9, 1] = 1e-300
    assert K.phases_present(a) == 3 == int((a.max(axis=0) > 0).sum())
    assert K.phases_present(np.zeros((0, 2))) == 0


def test_fraction_gradients_and_pressure_drift_against_numpy():
    rng = np.random.default_rng(3)
    n, h = 60, 0.02
    x = rng.random((n, 3)) * 0.05
    alpha = np.empty((n, 2))
    alpha[:, 1] = rng.random(n) * 0.5
    alpha[:, 0] = 1.0 - alpha[:, 1]
    dens = np.array([1000.0, 1.2])
    rho = alpha @ dens
    num = 1.0 + 0.1 * rng.random(n)
    off = np.arange(n + 1, dtype=np.int64) * n
    nbr = np.tile(np.arange(n, dtype=np.int64), n)
    grad = np.zeros((n, 2, 3))
    K.fraction_gradients(0, h, 1e-6, x, alpha, num, off, nbr, grad)
    d = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(d, axis=-1)
    dw = np.array([[sph.kernel_dw(0, rr, h) if 0 < rr < h else 0.0 for rr in row] for row in r])
    f = np.divide(1e-6 / num[None, :] * dw, r, out=np.zeros_like(r), where=r > 0)
    ref = np.einsum("ijk,ij,ijc->ikc", alpha[None, :, :] - alpha[:, None, :], f, d)
    np.testing.assert_allclose(grad, ref, rtol=1e-10, atol=1e-12)
    assert np.abs(grad).max() > 0
    # the pressure term: -tau_p p (grad alpha_k - sum c_k grad alpha_k), only where p > 0
    p = rng.random(n) * 2000.0 - 200.0
    drift = np.zeros((n, 2, 3))
    K.drift_velocities(0.0, 1e-6, 10.0, np.zeros(3), dens, alpha, rho, p, np.zeros((n, 3)),
                       grad, drift)  # fmt: skip
    c = alpha * dens / rho[:, None]
    u = -1e-6 * np.maximum(p, 0)[:, None, None] * (grad - np.einsum("ik,ikc->ic", c, grad)[:, None])
    u -= np.einsum("ik,ikc->ic", alpha, u)[:, None, :]
    np.testing.assert_allclose(drift, u, rtol=1e-10, atol=1e-15)


def test_solver_keeps_fraction_gradients_with_their_particles():
    p = tank(n=(4, 4, 4), alpha=(0.9, 0.1), drift=DriftParams(tau_pressure=1e-9))
    solver = SphSolver(p)
    solver.advance(0.01)
    solver.frame()
    assert solver.particles.galpha_valid
    grad, acc = solver.particles.galpha.copy(), solver.particles.a_mix.copy()
    assert np.abs(acc).max() > 0
    order = np.arange(solver.n_particles)[::-1]
    solver.reorder(order)
    np.testing.assert_array_equal(solver.particles.galpha, grad[order])
    np.testing.assert_array_equal(solver.particles.a_mix, acc[order])
    keep = np.arange(solver.n_particles) % 3 > 0
    solver.keep(keep)
    np.testing.assert_array_equal(solver.particles.galpha, grad[order][keep])


# -- sources, escape, conservation ---------------------------------------------------------------


def test_gas_injection_is_conserved_and_escapes_at_the_surface():
    # liquid : gas density ratio 1000 : 1
    p = tank(
        phases=PhaseParams(("water", "air"), (1000.0, 1.0), "air"),
        n=(6, 6, 5),
        top=2.5,
        nozzles=(
            Nozzle(
                position=(0.06, 0.06, 0.0),
                direction=(0, 0, 1),
                radius=0.02,
                gas_rate=2e-4,
                speed=0.3,
            ),
        ),
        drift=DriftParams(tau=2e-5, diffusion=1e-4, max_speed=0.5),
        escape=EscapeParams(enabled=True, alpha=0.4, surface_density=0.85),
        gas_stiffness=0.05,
        viscosity=0.005,
    )
    solver = SphSolver(p)
    liquid0 = solver.phase_volumes_m3()[0]
    ids_seen = set(solver.particle_id.tolist())
    solver.advance(1.0)
    assert solver.gas_injected_m3 > 0.8 * 2e-4 * 1.0  # the nozzle delivered its rate
    assert solver.gas_injected_m3 <= 2e-4 * 1.0 + 1e-12
    balance = solver.gas_injected_m3 - solver.gas_volume_m3() - solver.gas_escaped_m3
    assert abs(balance) <= 1e-6 * solver.gas_injected_m3
    assert solver.gas_escaped_m3 > 0  # gas reached the surface and left
    assert solver.phase_volumes_m3()[0] == pytest.approx(liquid0, rel=1e-12)
    a = solver.particle_alpha
    assert a.min() >= 0.0 and a.max() <= 1.0
    np.testing.assert_allclose(a.sum(1), 1.0, atol=1e-12)
    assert (
        np.isfinite(solver.particle_x).all() and np.linalg.norm(solver.particle_v, axis=1).max() < 5
    )
    ids = solver.particle_id
    assert np.unique(ids).size == ids.size and ids.max() >= max(ids_seen)
    # steady state: what comes in goes out at the surface; the gas held stops growing
    held, injected, escaped = solver.gas_volume_m3(), solver.gas_injected_m3, solver.gas_escaped_m3
    solver.advance(2.0)
    assert solver.gas_volume_m3() < 1.3 * held
    d_in, d_out = solver.gas_injected_m3 - injected, solver.gas_escaped_m3 - escaped
    assert d_out > 0.7 * d_in
    balance = solver.gas_injected_m3 - solver.gas_volume_m3() - solver.gas_escaped_m3
    assert abs(balance) <= 1e-6 * solver.gas_injected_m3


def test_reaction_turns_two_liquids_into_gas_and_product():
    phases = PhaseParams(("a", "b", "c", "gas"), (1000.0, 1100.0, 1050.0, 2.0), "gas")
    r = 0.01
    s = 2 * r
    blocks = (FluidBlock(lo=(0, 0, 0), hi=(6 * s, 6 * s, 3 * s), alpha=(0.6, 0.4, 0.0, 0.0)),)
    p = tank(r=r, n=(6, 6, 3), top=3.0, phases=phases, blocks=blocks,
             reactions=(Reaction(a="a", b="b", rate=5.0, product="c", gas_share=0.4),),
             escape=EscapeParams(enabled=False), gas_stiffness=0.05)  # fmt: skip
    solver = SphSolver(p)
    v0 = solver.phase_volumes_m3()
    solver.advance(0.1)
    v = solver.phase_volumes_m3()
    used_a, used_b = v0[0] - v[0], v0[1] - v[1]
    assert used_a > 0 and used_a == pytest.approx(used_b, rel=1e-9)
    assert v[3] == pytest.approx(0.4 * (used_a + used_b), rel=1e-9)
    assert v[2] == pytest.approx(0.6 * (used_a + used_b), rel=1e-9)
    assert solver.gas_produced_m3 == pytest.approx(v[3], rel=1e-9)
    # the rate follows k alpha_a alpha_b at first: d alpha_a / dt = -k alpha_a alpha_b
    a_mean = v[0] / v0.sum()
    # exact solution of da/dt = -k a (a - 0.2): a(t) = 0.2 a0 / (a0 - (a0 - 0.2) e^{-0.2 k t})
    a_exact = 0.2 * 0.6 / (0.6 - 0.4 * math.exp(-0.2 * 5.0 * 0.1))
    assert a_mean == pytest.approx(a_exact, rel=0.02)


# -- params, scenes ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SCENES)
def test_scene_files_load_at_both_qualities(name):
    with open(scene_path(name), "rb") as f:
        doc = tomllib.load(f)
    assert doc["scene"]["solver"] == "sph"
    full = params_from_dict(doc["solver"], f"{name}.toml [solver]")
    preview = params_from_dict(
        deep_merge(doc, doc.get("preview", {}))["solver"], f"{name}.toml [preview]"
    )
    assert preview.particle_radius > full.particle_radius
    assert params_from_dict(full.to_dict(), "round trip") == full
    if name == "dambreak":
        assert full == dambreak_params(0.0125)


def test_dambreak_matches_splishsplash_particle_count():
    solver = SphSolver(dambreak_params(0.0125))
    assert solver.n_particles == 39**3
    x = solver.particle_x
    assert x[:, 0].min() > -1.95 and x[:, 0].max() < -0.95 and x[:, 1].min() > 0.05


@pytest.mark.parametrize(
    "patch, key",
    [
        ({"particle_radiu": 0.1}, "particle_radiu"),
        ({"particle_radius": "big"}, "particle_radius"),
        ({"particle_radius": -1.0}, "particle_radius"),
        ({"cfl": 2.0}, "cfl"),
        ({"drift": {"tau": -1.0}}, "drift.tau"),
        ({"domain": {"lo": [0, 0]}}, "domain.lo"),
        ({"nozzles": [{"radius": 0.0}]}, "nozzles[0].radius"),
        (
            {"fluid_blocks": [{"lo": [0, 0, 0], "hi": [1, 1, 1], "alpha": [0.5, 0.6]}]},
            "fluid_blocks[0].alpha",
        ),
        ({"phases": {"gas": "steam"}}, "phases.gas"),
        ({"escape": {"enabled": 1}}, "escape.enabled"),
        ({"gas_viscosity": 1.5}, "gas_viscosity"),
        ({"reactions": [{"a": "water", "b": "water"}]}, "reactions[0].b"),
    ],
)
def test_params_from_dict_names_the_bad_key(patch, key):
    with pytest.raises(ValueError) as e:
        params_from_dict(patch, "scene.toml [solver]")
    msg = str(e.value)
    assert msg.startswith("scene.toml [solver]") and key in msg and "expected" in msg


# -- simulate: cache, resume, coupled mode --------------------------------------------------------


def small_injection() -> SphParams:
    return tank(
        r=0.01, n=(4, 4, 4), top=2.0,
        nozzles=(Nozzle(position=(0.04, 0.04, 0.0), radius=0.015, gas_rate=5e-4, speed=0.2),),
        gas_stiffness=0.05,
    )  # fmt: skip


@pytest.mark.parametrize("settled", [False, True])
def test_simulate_writes_frames_resumes_identically_and_calls_on_step(tmp_path, settled):
    p = small_injection()
    if settled:  # the settled start is in the checkpoint: a resumed run does not settle again
        p = dataclasses.replace(p, lattice_jitter=0.2, settle_time=0.02)
    seen = []
    summary = simulate_sph(p, tmp_path / "a", n_frames=4, fps=50.0, on_step=seen.append)
    cache = FrameCache.open(tmp_path / "a")
    assert list(cache.indices) == [0, 1, 2, 3]
    np.testing.assert_allclose(cache.times, np.arange(4) / 50.0, atol=1e-12)
    assert len(seen) == summary["steps"] and seen[-1].time == pytest.approx(3 / 50)
    assert summary["gas_balance_rel_error"] < 1e-6 and summary["gas_injected_m3"] > 0
    f3 = cache.frame(3)
    assert f3.n_particles > SphSolver(p).n_particles  # gas particles were added, with new ids
    np.testing.assert_allclose(f3.particle_mass, f3.particle_rest_density * p.particle_volume)

    simulate_sph(p, tmp_path / "b", n_frames=2, fps=50.0)
    resumed = simulate_sph(p, tmp_path / "b", n_frames=4, fps=50.0, resume=True)
    assert resumed["resumed_from"] == 2  # the first frame computed by this call
    assert (tmp_path / ".state" / "b.sphsolver.npz").exists()  # beside the cache, as the grid's
    g3 = FrameCache.open(tmp_path / "b").frame(3)
    for name in ("particle_id", "particle_x", "particle_v", "particle_alpha", "particle_mass"):
        np.testing.assert_array_equal(getattr(f3, name), getattr(g3, name))


def test_resume_refuses_a_checkpoint_that_does_not_fit(tmp_path):
    p = small_injection()
    out = tmp_path / "c"
    simulate_sph(p, out, n_frames=2, fps=50.0)
    attrs = FrameCache.open(out).attrs
    other = dataclasses.replace(p, viscosity=p.viscosity * 2)
    with pytest.raises(ValueError, match="other solver parameters"):
        simulate_sph(other, out, n_frames=3, fps=50.0, resume=True)
    assert FrameCache.open(out).attrs == attrs  # the cache is left as it was
    ckpt = tmp_path / ".state" / "c.sphsolver.npz"
    ckpt.write_bytes(b"not an npz")
    with pytest.raises(CheckpointError, match="corrupt solver checkpoint"):
        simulate_sph(p, out, n_frames=3, fps=50.0, resume=True)
    ckpt.unlink()
    with pytest.raises(ValueError, match="no solver checkpoint"):
        simulate_sph(p, out, n_frames=3, fps=50.0, resume=True)
    # resume of a run that never started is a fresh run
    fresh = simulate_sph(p, tmp_path / "new", n_frames=2, fps=50.0, resume=True)
    assert fresh["frames"] == 2 and list(FrameCache.open(tmp_path / "new").indices) == [0, 1]


def test_on_step_interval_calls_on_a_grid_and_at_every_frame(tmp_path):
    # 4 calls a frame, the last on the frame's time; the primary is the same as without calls
    p = small_injection()
    seen = []
    simulate_sph(p, tmp_path / "a", n_frames=3, fps=50.0, on_step=seen.append,
                 on_step_interval=1.0 / 200.0)  # fmt: skip
    times = np.array([f.time for f in seen])
    assert len(times) == 8 and np.all(np.diff(times) > 0)
    np.testing.assert_allclose(times[[3, 7]], [1 / 50, 2 / 50], atol=1e-12)
    # each call is the first step past its multiple of the interval
    grid = np.arange(1, 9) / 200.0
    assert np.all(times >= grid - 1e-12) and np.all(times < grid + p.max_dt)
    simulate_sph(p, tmp_path / "b", n_frames=3, fps=50.0)
    fa, fb = FrameCache.open(tmp_path / "a").frame(2), FrameCache.open(tmp_path / "b").frame(2)
    np.testing.assert_array_equal(fa.particle_x, fb.particle_x)


# -- DFSPH pressure solver ------------------------------------------------------------------------


def test_dfsph_tank_at_rest_stays_at_rest():
    p = tank(n=(6, 6, 10), viscosity=0.01, pressure="dfsph")
    solver = SphSolver(p)
    x0 = solver.frame().particle_x
    solver.advance(0.05)
    rms_early = np.sqrt((solver.particle_v**2).sum(1).mean())
    solver.advance(0.5)
    speed = np.linalg.norm(solver.particle_v, axis=1)
    depth = solver.particle_x[:, 2].max() - solver.particle_x[:, 2]
    inner = depth > 2 * p.spacing
    assert np.abs(solver.particle_n[inner] - 1.0).max() < 0.01
    assert speed.max() < 0.05 * math.sqrt(9.81 * 10 * p.spacing)
    assert np.sqrt((speed**2).mean()) < 0.5 * rms_early  # settling
    x = solver.frame().particle_x
    assert np.abs(x.mean(0) - x0.mean(0)).max() < 0.5 * p.spacing
    # no sound speed: the step is the largest allowed while the liquid is (nearly) at rest
    assert solver.time / solver.n_steps > 0.5 * p.max_dt
    bottom = solver.particle_x[:, 2] < p.spacing
    p_expected = 1000 * 9.81 * (10 * p.spacing - 0.5 * p.spacing)
    assert abs(solver.particle_p[bottom].mean() / p_expected - 1) < 0.25


def test_dfsph_pairs_density_factor_and_solver_sums_match_brute_force():
    p = tank(n=(5, 5, 5), top=2.0, pressure="dfsph")
    solver = SphSolver(p)
    rng = np.random.default_rng(4)
    solver.particles.x += rng.normal(0, 0.2 * p.spacing, solver.particle_x.shape)
    solver.particles.x = np.clip(solver.particle_x, solver.model.clamp_lo, solver.model.clamp_hi)
    solver.particle_x[7] = solver.particle_x[3]  # two particles on one spot: no pair, both W(0)
    solver.pressure.rows.cap = 4  # forces the rows to grow
    solver.find_neighbours()
    x, h, v0, n = solver.particle_x, solver.model.h, solver.model.vk, solver.n_particles
    xb = solver.model.boundary_x
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    db = np.linalg.norm(x[:, None] - xb[None], axis=-1)
    n_ref = v0 * sph.kernel(d, h).sum(1) + v0 * sph.kernel(db, h).sum(1)
    np.testing.assert_allclose(solver.particle_n, n_ref, rtol=1e-12)

    def grad(dx, r):  # V0 grad W(x_i - x_j), zero at r = 0 and beyond h
        return v0 * sph.kernel_gradient(dx, h)

    dx = x[:, None] - x[None]
    g_full = grad(dx, d)
    gb_ref = grad(x[:, None] - xb[None], db).sum(1)
    G_ref = g_full.sum(1) + gb_ref
    factor_ref = 1.0 / ((G_ref**2).sum(1) + (g_full**2).sum((1, 2)))
    np.testing.assert_allclose(
        solver.pressure.fields.gb, gb_ref, rtol=1e-5, atol=1e-6 * abs(gb_ref).max()
    )
    np.testing.assert_allclose(
        solver.pressure.fields.gsum, G_ref, rtol=1e-5, atol=1e-5 * abs(G_ref).max()
    )
    np.testing.assert_allclose(solver.pressure.fields.factor, factor_ref, rtol=1e-5)
    assert solver.pressure.rows.cap > 4
    seen = []
    for i in range(n):  # every pair within h once, at either end, with its gradient
        k0 = solver.pressure.rows.start[i]
        js = solver.pressure.rows.j[k0 : k0 + solver.pressure.fields.m[i]]
        gs = solver.pressure.rows.grad[k0 : k0 + solver.pressure.fields.m[i]]
        np.testing.assert_allclose(gs, g_full[i, js], rtol=1e-5, atol=1e-5 * abs(g_full).max())
        seen += [(min(i, int(j)), max(i, int(j))) for j in js]
    expected = [(i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] < h]
    assert sorted(seen) == expected  # the coincident pair (3, 7) too, with a zero gradient
    assert not solver.pressure.fields.acc.any()  # the accumulators are left clear
    # the CSR lists of the mixture kernels: self first, then every neighbour within h
    lists = solver.neighbour_lists()
    for i in range(n):
        row = lists.nbr[lists.offsets[i] : lists.offsets[i + 1]]
        assert row[0] == i
        assert sorted(row[1:].tolist()) == np.flatnonzero((d[i] < h) & (np.arange(n) != i)).tolist()
    # block sums of the solver = the full pair sums
    v = rng.normal(0, 0.1, x.shape)
    solver.particle_v[:] = v
    dt = 1e-3
    rows, f = solver.pressure.rows, solver.pressure.fields
    args = (solver.particle_n, rows.start, f.m, rows.j, rows.grad, f.gb, f.factor, f.count,
            solver.particle_v, *f.blocks)  # fmt: skip
    kappa = np.empty(n)
    D.dfsph_source(True, dt, 0, *args, kappa)
    div = (g_full * (v[:, None] - v[None])).sum((1, 2)) + (gb_ref * v).sum(1)
    s_ref = np.maximum(n_ref + dt * div - 1.0, 0.0)
    np.testing.assert_allclose(
        kappa, s_ref * factor_ref / dt**2, rtol=1e-4, atol=1e-8 * abs(kappa).max()
    )
    kappa = rng.normal(0, 1.0, n)
    lo, hi = np.full(3, -1e9), np.full(3, 1e9)
    D.dfsph_update(dt, lo, hi, x, rows.start, f.m, rows.j, rows.grad, f.gsum, kappa, *f.blocks,
                   solver.particle_v)  # fmt: skip
    dv_ref = -dt * (kappa[:, None] * G_ref + (kappa[None, :, None] * g_full).sum(1))
    np.testing.assert_allclose(
        solver.particle_v - v, dv_ref, rtol=1e-4, atol=1e-6 * abs(dv_ref).max()
    )


def test_dfsph_dambreak_takes_long_steps_and_the_front_keeps_its_speed():
    # T = t sqrt(2 g / a) = 1 with the column width a = 1 m
    t_end = 1.0 / math.sqrt(2 * 9.81)
    fronts, steps = {}, {}
    for pressure in ("wcsph", "dfsph"):
        p = dataclasses.replace(dambreak_params(0.05), pressure=pressure)
        solver = SphSolver(p)
        solver.advance(t_end)
        fronts[pressure] = float(solver.particle_x[:, 0].max()) + p.particle_radius + 1.95
        steps[pressure] = solver.n_steps
        assert np.isfinite(solver.particle_x).all()
    assert steps["wcsph"] >= 5 * steps["dfsph"]
    assert abs(fronts["dfsph"] / fronts["wcsph"] - 1) < 0.1
    assert fronts["dfsph"] > 1.05  # the front has moved (Martin & Moyce: Z = 1.11 at T = 0.41)


def test_dfsph_mixture_path_runs_and_conserves_gas():
    p = dataclasses.replace(small_injection(), pressure="dfsph")
    solver = SphSolver(p)
    solver.advance(0.05)
    assert np.isfinite(solver.particle_x).all() and np.isfinite(solver.particle_v).all()
    a = solver.particle_alpha
    assert a.min() >= -1e-12 and a.max() <= 1 + 1e-12
    gas = solver.gas_volume_m3() + solver.gas_escaped_m3
    assert gas == pytest.approx(
        solver.gas_initial_m3 + solver.gas_injected_m3 + solver.gas_produced_m3, rel=1e-9, abs=1e-15
    )


def test_pressure_solver_is_validated():
    assert params_from_dict({"pressure": "dfsph"}, "s").pressure == "dfsph"
    assert SphParams().pressure == "wcsph"
    with pytest.raises(ValueError) as e:
        params_from_dict({"pressure": "pcisph"}, "scene.toml [solver]")
    assert "pressure" in str(e.value) and "dfsph" in str(e.value)


def test_dfsph_simulate_resumes_identically(tmp_path):
    p = dataclasses.replace(small_injection(), pressure="dfsph")
    summary = simulate_sph(p, tmp_path / "a", n_frames=4, fps=50.0)
    assert summary["gas_balance_rel_error"] < 1e-6
    f3 = FrameCache.open(tmp_path / "a").frame(3)
    simulate_sph(p, tmp_path / "b", n_frames=2, fps=50.0)
    simulate_sph(p, tmp_path / "b", n_frames=4, fps=50.0, resume=True)
    g3 = FrameCache.open(tmp_path / "b").frame(3)
    for name in ("particle_id", "particle_x", "particle_v", "particle_alpha"):
        np.testing.assert_array_equal(getattr(f3, name), getattr(g3, name))


# -- hindered slip and the filtered slip acceleration ---------------------------------------------


def _lattice_pocket(n=5, s=0.01):
    """A cubic lattice of water with one pure-gas particle in its centre (index returned)."""
    g = np.arange(n) * s
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(np.float64)
    alpha = np.tile([1.0, 0.0], (x.shape[0], 1))
    c = int(np.argmin(np.linalg.norm(x - x.mean(0), axis=1)))
    alpha[c] = [0.0, 1.0]
    return x, alpha, c


def _fraction_step(x, alpha, hindrance, dt, h, hold=None, resolved=False):
    """One limited fraction update by slip only (no drift velocities, no diffusion), hindered by
    ``hold`` (default: the particles' own gas fractions), with ``resolved`` no slip where it
    says the gas is resolved."""
    n = x.shape[0]
    hold = np.ascontiguousarray(alpha[:, 1]) if hold is None else hold
    v0 = (0.5 * h) ** 3
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    rows = [np.flatnonzero(d[i] < h) for i in range(n)]
    off = np.concatenate([[0], np.cumsum([r.size for r in rows])]).astype(np.int64)
    nbr = np.concatenate(rows).astype(np.int64)
    rho = np.array([1000.0, 1.2])
    args = (0, h, v0, dt, 0.0, 2e-5, hindrance, False, rho, np.array([0.0, 0.0, -9.81]), x,
            alpha, np.zeros((n, 2, 3)), np.zeros((n, 2, 3)), np.zeros((n, 3)),
            hold, off, nbr, resolved)  # fmt: skip
    flux, tmp, lim, new = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2))
    f = K.FluxInputs(*args)
    K.fraction_outflow(f, flux, tmp, lim)
    K.fraction_update(f, lim, flux, tmp, new)
    return new, v0


def test_muscl_slip_carries_a_gas_layer_up_with_less_numerical_spread():
    # a layer of dispersed gas two spacings thick rising through still water at the slip speed
    # w = tau (rho_w - rho_g) g: both schemes conserve it and keep fractions bounded; the
    # first-order upwind flux smears it (numerical diffusion ~ w h), MUSCL far less
    s, nz = 0.02, 20
    hi = (4 * s, 4 * s, nz * s)
    blocks = (
        FluidBlock(lo=(0, 0, 0), hi=(hi[0], hi[1], 6 * s), alpha=(1.0, 0.0)),
        FluidBlock(lo=(0, 0, 6 * s), hi=(hi[0], hi[1], 8 * s), alpha=(0.98, 0.02)),
        FluidBlock(lo=(0, 0, 8 * s), hi=hi, alpha=(1.0, 0.0)),
    )
    t, tau = 0.3, 1e-5
    rise, spread = {}, {}
    for scheme in ("upwind", "muscl"):
        drift = DriftParams(tau=tau, diffusion=0.0, max_speed=0.5, slip_scheme=scheme)
        p = tank(n=(4, 4, nz), blocks=blocks, top=1.2, escape=EscapeParams(enabled=False),
                 drift=drift)  # fmt: skip
        solver = SphSolver(p)
        gas0 = solver.gas_volume_m3()

        def moments(sol=solver):
            ag, z = sol.particle_alpha[:, 1], sol.particle_x[:, 2]
            m = np.sum(ag * z) / np.sum(ag)
            return m, np.sum(ag * (z - m) ** 2) / np.sum(ag)

        m0, var0 = moments()
        solver.advance(t)
        m1, var1 = moments()
        a = solver.particle_alpha
        assert solver.gas_volume_m3() == pytest.approx(gas0, rel=1e-12)
        assert a.min() >= 0.0 and a.max() <= 1.0
        np.testing.assert_allclose(a.sum(1), 1.0, atol=1e-12)
        rise[scheme], spread[scheme] = m1 - m0, var1 - var0
    w = tau * (1000.0 - 1.2) * 9.81
    for scheme in rise:
        assert 0.7 * w * t < rise[scheme] < 1.1 * w * t
    assert 0 < spread["muscl"] < 0.65 * spread["upwind"]  # 0.53 measured


@pytest.mark.parametrize("hindrance", [0.0, 2.0, 4.0])
def test_hindered_slip_keeps_a_gas_pocket_and_conserves_each_phase(hindrance):
    h = 0.02
    x, alpha, c = _lattice_pocket(s=0.5 * h)
    new, _ = _fraction_step(x, alpha, hindrance, 1e-4, h)
    ref, _ = _fraction_step(x, alpha, 0.0, 1e-4, h)
    # each phase's volume is conserved exactly, fractions stay in [0, 1] and sum to 1
    np.testing.assert_allclose(new.sum(0), alpha.sum(0), rtol=1e-13, atol=1e-13)
    assert new.min() >= 0.0 and new.max() <= 1.0
    np.testing.assert_allclose(new.sum(1), 1.0, atol=1e-14)
    # the gas leaves the pocket only upwards, (1 - 1/2)^n as fast as unhindered (every pair of
    # the pure-gas particle with pure water has the mean gas fraction 1/2)
    lost, lost_ref = 1.0 - new[c, 1], 1.0 - ref[c, 1]
    assert lost_ref > 0.0
    assert lost == pytest.approx(0.5**hindrance * lost_ref, rel=1e-12)
    got = new[:, 1] > 0
    got[c] = False
    assert (x[got, 2] > x[c, 2]).all()
    # dilute gas slips almost unhindered: (1 - 0.005)^n of the unhindered transfer
    dil = np.tile([0.99, 0.01], (x.shape[0], 1))
    dil[: x.shape[0] // 2] = [1.0, 0.0]
    a, _ = _fraction_step(x, dil, hindrance, 1e-4, h)
    b, _ = _fraction_step(x, dil, 0.0, 1e-4, h)
    moved, moved_ref = np.abs(a - dil)[:, 1].sum(), np.abs(b - dil)[:, 1].sum()
    assert moved == pytest.approx(moved_ref, rel=4 * hindrance * 0.01 + 1e-12)


def test_kernel_hindrance_lets_an_unresolved_pocket_slip_and_keeps_a_resolved_one():
    h = 0.02
    x, alpha, c = _lattice_pocket(n=7, s=0.5 * h)
    n = x.shape[0]
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    off = np.arange(n + 1, dtype=np.int64) * n
    nbr = np.tile(np.arange(n, dtype=np.int64), n)

    w = sph.kernel(d, h)
    v0 = 1.0 / w.sum(1).max()  # number density 1 in the lattice's middle
    nd = v0 * w.sum(1)

    def smoothed(a):
        out = np.empty(n)
        K.smoothed_gas_fraction(0, h, v0, 1, x, a, nd, off, nbr, out)
        ref = np.minimum(v0 * (w * a[None, :, 1]).sum(1) / nd, 1.0)
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-15)
        return out

    # one gas particle among water: its smoothed fraction is the self weight, W(0) / sum_j W_ij
    hold = smoothed(alpha)
    assert 0.2 < hold[c] < 0.4  # 0.32 (cubic, h = two spacings)
    own, _ = _fraction_step(x, alpha, 2.0, 1e-4, h)
    kern, _ = _fraction_step(x, alpha, 2.0, 1e-4, h, hold)
    np.testing.assert_allclose(kern.sum(0), alpha.sum(0), rtol=1e-13)
    assert 1.0 - kern[c, 1] > 2.0 * (1.0 - own[c, 1])  # it slips far less hindered (2.7x)
    # a 3 x 3 x 3 pocket (the kernel's width): its core is gas at the kernel's resolution
    core = np.all(np.abs(x - x[c]) < 1.1 * 0.5 * h, axis=1)
    pocket = np.where(core[:, None], [0.0, 1.0], [1.0, 0.0])
    hold = smoothed(pocket)
    assert hold[c] > 0.6 and hold[core].min() > 0.3
    kern, _ = _fraction_step(x, pocket, 2.0, 1e-4, h, hold)
    own, _ = _fraction_step(x, pocket, 2.0, 1e-4, h)
    top = core & (x[:, 2] > x[c, 2] + 0.1 * h)
    # its top layer hands gas to the water above about as slowly as with the own fractions
    assert (1.0 - kern[top, 1]).sum() < 1.6 * (1.0 - own[top, 1]).sum()  # 1.48x


def test_resolved_hindrance_keeps_every_bit_of_a_pocket_and_lets_a_lone_gas_particle_slip():
    h = 0.02
    x, alpha, c = _lattice_pocket(n=7, s=0.5 * h)
    n = x.shape[0]
    off = np.arange(n + 1, dtype=np.int64) * n
    nbr = np.tile(np.arange(n, dtype=np.int64), n)
    w = sph.kernel(np.linalg.norm(x[:, None] - x[None], axis=-1), h)
    v0 = 1.0 / w.sum(1).max()
    nd = v0 * w.sum(1)

    def smoothed(a):
        out = np.empty(n)
        K.smoothed_gas_fraction(0, h, v0, 1, x, a, nd, off, nbr, out)
        return out

    # the share: 1 up to RESOLVED_FROM, 0 from RESOLVED_AT, symmetric, monotone between
    grid = np.linspace(0.0, 1.0, 41)
    share = np.array([[K.resolved_share(a, b) for b in grid] for a in grid])
    np.testing.assert_array_equal(share, share.T)
    assert share[grid <= K.RESOLVED_FROM][:, grid <= K.RESOLVED_FROM].min() == 1.0
    assert share[grid >= K.RESOLVED_AT].max() == 0.0
    assert (np.diff(share[0]) <= 0.0).all()
    # a lone gas particle (smoothed 0.32) slips exactly as with the kernel's fractions
    hold = smoothed(alpha)
    kern, _ = _fraction_step(x, alpha, 2.0, 1e-4, h, hold)
    res, _ = _fraction_step(x, alpha, 2.0, 1e-4, h, hold, resolved=True)
    assert 1.0 - kern[c, 1] > 0.0
    np.testing.assert_array_equal(res, kern)
    # a 3 x 3 x 3 pocket: the kernel's fractions let its top layer leak, "resolved" keeps all
    core = np.all(np.abs(x - x[c]) < 1.1 * 0.5 * h, axis=1)
    pocket = np.where(core[:, None], [0.0, 1.0], [1.0, 0.0])
    hold = smoothed(pocket)
    kern, _ = _fraction_step(x, pocket, 2.0, 1e-4, h, hold)
    res, _ = _fraction_step(x, pocket, 2.0, 1e-4, h, hold, resolved=True)
    assert (1.0 - kern[core, 1]).sum() > 0.0
    np.testing.assert_array_equal(res, pocket)  # no phase moved at all
    # dilute gas everywhere (smoothed 0.01) slips as with "kernel": conservation exact
    dil = np.tile([0.99, 0.01], (n, 1))
    dil[: n // 2] = [1.0, 0.0]
    a, _ = _fraction_step(x, dil, 2.0, 1e-4, h, smoothed(dil), resolved=True)
    b, _ = _fraction_step(x, dil, 2.0, 1e-4, h, smoothed(dil))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a.sum(0), dil.sum(0), rtol=1e-13)


def test_slip_acceleration_filter_is_exact_for_constant_acceleration_and_damps_ringing():
    def run(accel_time, velocity, steps, dt):
        p = tank(n=(3, 3, 3), drift=DriftParams(tau=2e-5, accel_time=accel_time))
        s = SphSolver(p)
        s.find_neighbours()
        s.particles.v_mix[:] = velocity(0.0)
        out = []
        for k in range(1, steps + 1):
            s.particle_v[:] = velocity(k * dt)
            s.mixture.transport(dt)
            out.append(s.particles.a_mix[0, 2])
        return np.array(out)

    dt = 1e-3
    ramp = run(0.02, lambda t: np.array([0.0, 0.0, -3.0 * t]), 400, dt)
    assert ramp[-1] == pytest.approx(-3.0, rel=1e-6)  # a constant acceleration passes
    assert ramp[0] == pytest.approx(-3.0 * dt / 0.02, rel=1e-9)  # with a lag of accel_time

    # a 10 m/s^2 ringing at a 4 ms period (acoustic noise): damped by about 2 pi T / P
    def ring(t):
        return np.array([0.0, 0.0, 10.0 * 4e-3 / (2 * math.pi) * math.sin(2 * math.pi * t / 4e-3)])

    raw = run(0.0, ring, 400, dt)
    filt = run(0.02, ring, 400, dt)
    assert np.abs(raw[200:]).max() > 5.0
    assert np.abs(filt[200:]).max() < 0.1 * np.abs(raw[200:]).max()
    # accel_time 0 (the default): the plain velocity change over the step
    np.testing.assert_allclose(raw[0], (ring(dt)[2] - ring(0.0)[2]) / dt, rtol=1e-12)


@pytest.mark.parametrize("layer, escapes", [(2, True), (1, False)])
def test_escape_needs_the_free_surface_above_not_a_gas_pocket(layer, escapes):
    """``kernels.escape`` on a 3 x 3 x 3 block whose every particle has a low number density and
    an upward normal (as the bottom of a gas pocket has): the gas-rich particle at the centre of
    the top layer escapes (its liquid swapped into its neighbours' gas, phase by phase); the same
    particle one layer down, with a particle above it, does not."""
    g = np.stack(np.meshgrid(*(np.arange(3.0),) * 3, indexing="ij"), -1).reshape(-1, 3)
    h = 1.5
    target = int(np.flatnonzero((g == (1.0, 1.0, layer)).all(1))[0])
    alpha = np.tile([0.5, 0.5], (len(g), 1))  # (liquid, gas)
    alpha[target] = (0.1, 0.9)
    d2 = ((g[:, None] - g[None]) ** 2).sum(-1)
    nbr_rows = [np.flatnonzero(row < h * h) for row in d2]
    offsets = np.concatenate([[0], np.cumsum([len(r) for r in nbr_rows])]).astype(np.int64)
    nbr = np.concatenate(nbr_rows).astype(np.int64)
    n = np.full(len(g), 0.5)
    normal = np.tile([0.0, 0.0, 1.0], (len(g), 1))
    flag = np.zeros(len(g), np.uint8)
    before = alpha.sum(0)
    count = K.escape(1, np.array([0.0, 0.0, 1.0]), 0.8, 0.8, h, g, alpha, n, normal, offsets,
                     nbr, flag)  # fmt: skip
    assert count == int(escapes)
    assert flag.sum() == count and flag[target] == count
    if escapes:
        np.testing.assert_allclose(alpha[target], (0.0, 1.0))
        kept = flag == 0
        np.testing.assert_allclose(alpha[kept].sum(0)[0], before[0], rtol=1e-12)  # no liquid lost
        np.testing.assert_allclose(alpha[kept].sum(0)[1], before[1] - 1.0, rtol=1e-12)
    else:
        np.testing.assert_array_equal(alpha.sum(0), before)
    np.testing.assert_allclose(alpha.sum(1), 1.0, atol=1e-12)


def test_hindered_filtered_injection_conserves_gas_and_escapes():
    p = tank(
        phases=PhaseParams(("water", "air"), (1000.0, 1.0), "air"),
        n=(6, 6, 5),
        top=2.5,
        nozzles=(Nozzle(position=(0.06, 0.06, 0.0), radius=0.02, gas_rate=2e-4, speed=0.3),),
        drift=DriftParams(tau=2e-5, diffusion=0.0, max_speed=0.5, hindrance=4.0, accel_time=0.02),
        escape=EscapeParams(enabled=True, alpha=0.4, surface_density=0.85),
        gas_stiffness=0.05,
        viscosity=0.005,
    )
    solver = SphSolver(p)
    liquid0 = solver.phase_volumes_m3()[0]
    solver.advance(1.5)
    balance = solver.gas_injected_m3 - solver.gas_volume_m3() - solver.gas_escaped_m3
    assert abs(balance) <= 1e-12 * solver.gas_injected_m3
    assert solver.gas_escaped_m3 > 0.2 * solver.gas_injected_m3  # the gas rose and left
    assert solver.phase_volumes_m3()[0] == pytest.approx(liquid0, rel=1e-12)
    a = solver.particle_alpha
    assert a.min() >= 0.0 and a.max() <= 1.0
    np.testing.assert_allclose(a.sum(1), 1.0, atol=1e-12)
    assert np.isfinite(solver.particle_x).all()
    assert np.linalg.norm(solver.particle_v, axis=1).max() < 5


# -- viscosity of a mixture ---------------------------------------------------------------------


def test_mixture_viscosity_is_the_pairs_harmonic_mean_against_numpy():
    """``kernels.accelerations``' viscosity with a viscosity per particle (pressure and gravity
    off) against the brute-force sum ``10 V0 sum_j nu_ij (v_ij . x_ij) / (n_j (r^2 + 0.01 h^2))
    grad W_ij``, ``nu_ij`` the harmonic mean; a particle of zero viscosity feels none."""
    rng = np.random.default_rng(5)
    n, h, v0 = 40, 0.02, 1e-6
    x = rng.uniform(0.0, 2.0 * h, (n, 3))
    v = rng.normal(0.0, 0.1, (n, 3))
    nu = rng.choice([1e-3, 4e-4, 0.0], n)
    inv_n = rng.uniform(0.8, 1.2, n)
    kind = sph.kernel_code("cubic")
    offsets = np.arange(n + 1, dtype=np.int64) * n
    nbr = np.tile(np.arange(n, dtype=np.int64), n)
    none = np.zeros(n + 1, dtype=np.int64)
    a = np.empty((n, 3))
    rho = np.full(n, 1000.0)
    K.accelerations(kind, h, v0, nu, np.zeros(3), x, v, np.zeros(n), inv_n, rho, rho,
                    offsets, nbr, np.zeros((0, 3)), none, np.zeros(0, dtype=np.int64),
                    np.zeros(0), a)  # fmt: skip
    xij = x[:, None] - x[None]
    vij = v[:, None] - v[None]
    s = nu[:, None] + nu[None]
    nuij = np.divide(2 * nu[:, None] * nu[None], s, out=np.zeros((n, n)), where=s > 0)
    r2 = (xij**2).sum(-1)
    f = nuij * (vij * xij).sum(-1) * inv_n[None] / (r2 + 0.01 * h * h)
    ref = 10 * v0 * (f[..., None] * sph.kernel_gradient(xij, h)).sum(1)
    np.testing.assert_allclose(a, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())
    assert np.abs(ref).max() > 0 and np.all(a[nu == 0.0] == 0.0)


def test_gas_viscosity_sets_the_mixture_viscosity_of_each_particle():
    p = tank(n=(4, 4, 4), viscosity=1e-3, gas_viscosity=0.1)
    solver = SphSolver(p)
    solver.particle_alpha[:8] = [0.4, 0.6]
    solver.model.update_rest_properties(solver.particles)
    np.testing.assert_allclose(solver.particles.nu[:8], 1e-3 * (1 - 0.6 * 0.9))
    np.testing.assert_allclose(solver.particles.nu[8:], 1e-3)


def _rise_of_a_small_pocket(jitter: float) -> float:
    """Rise in 0.25 s of the gas of the 8 particles nearest a point two spacings above the floor
    of a settled tank (a 1 cm pocket, one kernel wide, held in its particles: no slip)."""
    p = tank(r=0.0025, n=(12, 12, 12), viscosity=5e-4, gas_stiffness=0.02, sound_speed=14.0,
             lattice_jitter=jitter, settle_time=0.2, drift=DriftParams(tau=0.0, diffusion=0.0),
             escape=EscapeParams(enabled=False), seed=2)  # fmt: skip
    solver = SphSolver(p)  # settled, at rest at t = 0
    assert solver.time == 0.0 and solver.n_steps == 0 and not solver.particle_v.any()
    c = 6 * p.spacing
    near = np.argsort(np.linalg.norm(solver.particle_x - [c, c, 2.5 * p.spacing], axis=1))[:8]
    solver.particle_alpha[near] = [0.0, 1.0]
    solver.model.update_rest_properties(solver.particles)

    def z_gas():
        a = solver.particle_alpha[:, 1]
        return np.sum(a * solver.particle_x[:, 2]) / np.sum(a)

    z0 = z_gas()
    solver.advance(0.25)
    return z_gas() - z0


def test_a_small_gas_pocket_rises_in_a_jittered_fluid_and_crawls_in_a_cubic_lattice():
    p = tank(n=(4, 4, 4), lattice_jitter=0.2, seed=4)
    assert SphSolver(dataclasses.replace(p, settle_time=0.05)).particle_n.max() < 1.01
    x0 = SphSolver(dataclasses.replace(p, lattice_jitter=0.0)).particle_x
    x = SphSolver(p).particle_x
    np.testing.assert_array_equal(x, SphSolver(p).particle_x)  # the seed decides
    assert np.std(x - x0) == pytest.approx(0.2 * p.spacing, rel=0.25)
    # the lattice is a crystal the pocket hardly passes; the jittered fluid, settled, lets it rise
    # about as a 1 cm bubble at this viscosity
    crawl, rise = _rise_of_a_small_pocket(0.0), _rise_of_a_small_pocket(0.3)
    assert crawl < 0.015 and rise > 0.025 and rise > 2.5 * crawl, (crawl, rise)
