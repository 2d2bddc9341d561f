"""Large bubbles (geometry.large) and the grid liquid surface at the category boundary
(geometry.surfaces.category_surface): which gas regions are large bubbles, their ids over
frames, their meshes (the liquid surface's cavities), their files and stats columns, and that
no small or medium bubble lies outside the liquid mesh."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vfbubbles.core.frames import FrameError, GridFrame, ParticleFrame, UniformGrid
from vfbubbles.core.phases import Phases
from vfbubbles.geometry import large as lg
from vfbubbles.geometry.large_kernels import RAY, points_in_mesh
from vfbubbles.geometry.surfaces import (
    category_surface,
    face_components,
    is_closed_manifold,
    mesh_volume,
)
from vfbubbles.io import runfolder as rf
from vfbubbles.io.ply import StatsCsv, read_bubbles_ply, read_mesh_ply, read_mesh_ply_all

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "openfoam"
needs_data = pytest.mark.skipif(
    not DATA.is_dir(), reason="shared/data/openfoam is not beside the repo"
)
RHO_L, RHO_G, THETA2 = 1000.0, 1.2, 0.1


# -- point in mesh ----------------------------------------------------------------------------


def crossings_reference(points, a, b, c, d):
    """Ray parity by plain NumPy (Moller-Trumbore over every point-triangle pair)."""
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("kj,kj->k", e1, h)
    s = points[:, None, :] - a[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.einsum("pkj,kj->pk", s, h) / det
        q = np.cross(s, e1[None])
        v = np.einsum("j,pkj->pk", d, q) / det
        t = np.einsum("kj,pkj->pk", e2, q) / det
    hit = (det != 0) & (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1) & (t > 0)
    return hit.sum(axis=1) % 2 == 1


def sphere_mesh(r: float, centre, cells: int = 24):
    """A closed, outward sphere mesh by marching cubes of a distance field."""
    from skimage.measure import marching_cubes

    x = np.linspace(-1.5 * r, 1.5 * r, cells)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    v, f, _, _ = marching_cubes(r - np.sqrt(X**2 + Y**2 + Z**2), 0.0)
    return v * (x[1] - x[0]) + x[0] + np.asarray(centre), f[:, ::-1].astype(np.int64)


def test_points_in_mesh_matches_reference_and_the_sphere():
    v, f = sphere_mesh(1.0, [0.3, -0.2, 0.1])
    rng = np.random.default_rng(1)
    p = rng.uniform(-1.6, 1.6, (400, 3)) + np.array([0.3, -0.2, 0.1])
    a, b, c = (np.ascontiguousarray(v[f[:, k]]) for k in range(3))
    got = points_in_mesh(p, a, b, c, RAY)
    np.testing.assert_array_equal(got, crossings_reference(p, a, b, c, RAY))
    r = np.linalg.norm(p - [0.3, -0.2, 0.1], axis=1)
    clear = np.abs(r - 1.0) > 0.05  # away from the faceted surface
    np.testing.assert_array_equal(got[clear], r[clear] < 1.0)
    np.testing.assert_array_equal(lg.enclosed(p, v, f), got)


# -- grid regions -----------------------------------------------------------------------------


def grid_frame(alpha: np.ndarray, solid=None) -> GridFrame:
    u = np.zeros((*alpha.shape, 3))
    return GridFrame.from_densities(0.0, alpha, RHO_L, RHO_G, u, u, solid)


def ball(grid: UniformGrid, centre, radius: float) -> np.ndarray:
    c = grid.cell_centres().reshape((*grid.shape, 3))
    keep = [d for d in range(3) if grid.shape[d] > 1]
    return np.linalg.norm((c - np.asarray(centre))[..., keep], axis=-1) < radius


def column(shape=(20, 40, 20), h=0.01):
    """A tank of liquid below y = 0.3 with gas above: (grid, alpha_g)."""
    grid = UniformGrid(np.zeros(3), np.full(3, h), shape)
    c = grid.cell_centres().reshape((*shape, 3))
    return grid, np.where(c[..., 1] > 0.3, 1.0, 0.02)


def test_grid_regions_rule_open_filled_and_kept():
    grid, alpha = column()
    inside = ball(grid, [0.1, 0.12, 0.1], 0.04)  # a bubble in the liquid
    wall = ball(grid, [0.0, 0.2, 0.1], 0.03)  # at the x- wall: open
    tiny = ball(grid, [0.165, 0.055, 0.165], 0.006)  # one cell: below min_samples
    alpha = np.where(inside | wall | tiny, 1.0, alpha)
    solid = ball(grid, [0.05, 0.05, 0.05], 0.025)
    near_solid = ball(grid, [0.05, 0.05, 0.085], 0.015) & ~solid
    alpha = np.where(near_solid, 1.0, alpha)
    r = lg.grid_regions(grid, grid_frame(alpha, solid), THETA2)
    assert len(r) == 1
    cells = np.flatnonzero(inside.ravel())
    np.testing.assert_array_equal(r.samples, cells)
    assert r.n_samples[0] == inside.sum() and r.first_sample[0] == cells[0]
    np.testing.assert_allclose(r.volume, inside.sum() * grid.cell_volume, rtol=1e-12)
    np.testing.assert_allclose(r.centroid[0], [0.1, 0.12, 0.1], atol=1e-12)
    np.testing.assert_array_equal(r.filled, tiny)
    r5 = lg.grid_regions(grid, grid_frame(alpha, solid), THETA2, lg.LargeParams(min_samples=1))
    assert len(r5) == 2 and not r5.filled.any()  # the one cell counts now; the wall never


def test_category_surface_holds_every_non_large_cell_and_cavities_are_the_bubbles():
    grid, alpha = column()
    rng = np.random.default_rng(3)
    # a diffuse, ragged free surface and two bubbles, one touching the other's neighbourhood
    alpha = np.clip(alpha + rng.uniform(-0.3, 0.3, alpha.shape) * (alpha > 0.5), 0, 1)
    alpha[:, 29:31, :] = rng.uniform(0.0, 1.0, alpha[:, 29:31, :].shape)
    a = ball(grid, [0.1, 0.12, 0.1], 0.045)
    b = ball(grid, [0.06, 0.22, 0.07], 0.03)
    alpha = np.where(a | b, 1.0, alpha)
    frame = grid_frame(alpha)
    r = lg.grid_regions(grid, frame, THETA2)
    assert len(r) == 2
    inside = np.zeros(grid.n_cells, bool)
    inside[r.samples] = True
    v, f = category_surface(grid, frame.cell_alpha_g, frame.cell_c_g, THETA2, None, r.filled,
                            inside.reshape(grid.shape))  # fmt: skip
    assert is_closed_manifold(f)
    # every point of every cell that may hold bubbles is inside: its centre and near its corners
    liquid = np.flatnonzero((frame.cell_c_g < THETA2).ravel())
    centres = grid.cell_centres().reshape(-1, 3)[liquid]
    corners = centres + (rng.choice([-1, 1], (liquid.size, 3)) * 0.49 * grid.cell_size)
    assert lg.enclosed(np.concatenate([centres, corners]), v, f).all()
    # the cavities are the large bubbles, triangle for triangle
    ids = np.array([7, 3])
    mv, mf, owner = lg.large_meshes(v, f, r, ids)
    assert is_closed_manifold(mf) and set(owner.tolist()) == {3, 7}
    cav = lg.cavities(v, f)
    assert len(cav) == 2
    for comp in cav:
        cavity = -mesh_volume(v, f[comp])
        mine = [mesh_volume(mv, mf[np.all(owner[mf] == i, axis=1)]) for i in (3, 7)]
        assert min(abs(m - cavity) for m in mine) <= 1e-6 * cavity
    # each bubble's mesh encloses its first cell and holds most of its cells' gas
    for rid, region in ((7, 0), (3, 1)):
        faces = mf[owner[mf[:, 0]] == rid]
        assert lg.enclosed(r.points[region : region + 1], mv, faces).all()
        assert 0.6 * r.volume[region] < mesh_volume(mv, faces) <= 1.01 * r.volume[region]


def test_category_surface_2d_bubble_is_a_cavity():
    grid, alpha = column((30, 40, 1))
    a = ball(grid, [0.15, 0.15, 0.0], 0.05)
    frame = grid_frame(np.where(a, 1.0, alpha))
    r = lg.grid_regions(grid, frame, THETA2)
    assert len(r) == 1
    inside = np.zeros(grid.shape, bool).ravel()
    inside[r.samples] = True
    v, f = category_surface(grid, frame.cell_alpha_g, frame.cell_c_g, THETA2, None, r.filled,
                            inside.reshape(grid.shape))  # fmt: skip
    assert is_closed_manifold(f) and face_components(f)[0] == 2
    mv, mf, _ = lg.large_meshes(v, f, r, np.array([1]))
    assert 0.6 * r.volume[0] < mesh_volume(mv, mf) <= r.volume[0]
    # without the region it is a hole through the slab: no cavity, one component
    v2, f2 = category_surface(grid, frame.cell_alpha_g, frame.cell_c_g, THETA2)
    assert face_components(f2)[0] == 1 and not lg.cavities(v2, f2)


def test_category_surface_bad_input_names_the_field():
    grid, alpha = column((4, 4, 4))
    frame = grid_frame(alpha)
    with pytest.raises(FrameError, match="c_g has shape"):
        category_surface(grid, frame.cell_alpha_g, frame.cell_c_g[:2], THETA2)
    with pytest.raises(FrameError, match="theta2"):
        category_surface(grid, frame.cell_alpha_g, frame.cell_c_g, 0.0)


# -- tracking ---------------------------------------------------------------------------------


def test_tracking_moves_merges_splits_and_never_reuses_ids():
    grid, base = column((30, 40, 20))
    tracker = lg.LargeTracker(THETA2, grid=grid)

    def frame(*balls, t=0.0, u=(0.0, 0.0, 0.0)):
        alpha = base.copy()
        for centre, radius in balls:
            alpha = np.where(ball(grid, centre, radius), 1.0, alpha)
        vel = np.broadcast_to(np.asarray(u, float), (*alpha.shape, 3)).copy()
        return GridFrame.from_densities(t, alpha, RHO_L, RHO_G, vel, vel)

    big, small = ([0.1, 0.1, 0.1], 0.04), ([0.22, 0.1, 0.1], 0.03)
    _, ids0 = tracker.advance(frame(big, small, u=(0, 0.12, 0)), 0.0)
    assert ids0.tolist() == [1, 2]
    # both rise by 6 cells (the small one's size) at 0.12 m/s over 0.5 s: kept
    up = ([0.1, 0.16, 0.1], 0.04), ([0.22, 0.16, 0.1], 0.03)
    _, ids1 = tracker.advance(frame(*up, u=(0, 0.12, 0)), 0.5)
    assert ids1.tolist() == [1, 2]
    # merged into one: the larger's id
    _, ids2 = tracker.advance(frame(([0.15, 0.16, 0.1], 0.07)), 0.5)
    assert ids2.tolist() == [1]
    # split again: the larger part keeps 1, the other gets 3 (2 is never given again)
    state_arrays, state_meta = tracker.state()
    split = frame(([0.09, 0.16, 0.1], 0.035), ([0.2, 0.16, 0.1], 0.05))
    _, ids3 = tracker.advance(split, 0.5)
    assert ids3.tolist() == [3, 1]
    # a restored tracker gives the same ids
    again = lg.LargeTracker(THETA2, grid=grid)
    again.restore(json.loads(json.dumps(state_arrays, default=np.ndarray.tolist)), state_meta)
    assert again.advance(split, 0.5)[1].tolist() == [3, 1]


def test_assign_ids_greedy_order():
    # previous 10 (size 5) and 11 (size 9) both overlap current 0; 11 is larger: merged keeps 11
    pairs = (np.array([0, 1]), np.array([0, 0]), np.array([5, 1]))
    ids, nxt = lg.assign_ids(np.array([10, 11]), np.array([5, 9]), np.array([14]), pairs, 12)
    assert ids.tolist() == [11] and nxt == 12
    # previous 10 split into current 0 (size 3) and 1 (size 8): the larger keeps 10
    pairs = (np.array([0, 0]), np.array([0, 1]), np.array([3, 8]))
    ids, nxt = lg.assign_ids(np.array([10]), np.array([11]), np.array([3, 8]), pairs, 12)
    assert ids.tolist() == [12, 10] and nxt == 13


# -- particles --------------------------------------------------------------------------------


def pocket_frame(radius: float, n: int = 30, s: float = 0.01, jitter: float = 0.2, seed: int = 0):
    """A jittered lattice of liquid particles with a ball of gas particles (alpha_g = 1), a
    layer of gas particles above the liquid: (frame, spacing, gas mask of the ball)."""
    rng = np.random.default_rng(seed)
    lattice = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (lattice + 0.5 + rng.uniform(-jitter, jitter, lattice.shape)) * s
    centre = np.full(3, 0.5 * n * s)
    pocket = np.linalg.norm(x - centre, axis=1) < radius * s
    top = lattice[:, 2] >= n - 3
    alpha_g = np.where(pocket | top, 1.0, 0.0)
    alpha = np.stack([1.0 - alpha_g, alpha_g], axis=1)
    rho = alpha @ np.array([RHO_L, RHO_G])
    frame = ParticleFrame(0.0, np.arange(len(x)) * 3 + 5, x, np.zeros_like(x), alpha,
                          rho * s**3, rho, 2 * s)  # fmt: skip
    return frame, s, pocket


def test_particle_region_is_the_enclosed_pocket_not_the_top_gas():
    frame, s, pocket = pocket_frame(4.5)
    r = lg.particle_regions(frame, 1, RHO_G, THETA2)
    assert len(r) == 1
    np.testing.assert_array_equal(r.samples, np.sort(frame.particle_id[pocket]))
    np.testing.assert_allclose(r.volume, pocket.sum() * s**3, rtol=1e-12)
    assert not r.filled.any()


def particle_cache():
    """What ``workflow.outputs.frame_surface`` asks of a particle source."""
    from types import SimpleNamespace

    return SimpleNamespace(kind="particles", grid=None, phases=Phases.two_phase())


@pytest.mark.parametrize("radius", [1.5, 2.2, 4.0, 6.0])
def test_particle_large_mesh_encloses_its_gas_volume_within_10_percent(radius):
    from vfbubbles.workflow.outputs import frame_surface

    frame, _, pocket = pocket_frame(radius)
    r = lg.particle_regions(frame, 1, RHO_G, THETA2)
    assert len(r) == 1
    v, f = frame_surface(particle_cache(), frame, None, THETA2)
    assert is_closed_manifold(f)
    mv, mf, owner = lg.large_meshes(v, f, r, np.array([4]))
    assert is_closed_manifold(mf) and set(owner.tolist()) == {4}
    gas_volume = float(np.sum(frame.particle_alpha[pocket, 1] * frame.particle_volume()[pocket]))
    assert mesh_volume(mv, mf) == pytest.approx(gas_volume, rel=0.10)
    assert lg.enclosed(frame.particle_x[pocket], mv, mf).mean() > 0.8
    # the cavity of the liquid surface and the bubble's mesh are the same triangles
    (cav,) = lg.cavities(v, f)
    assert mesh_volume(mv, mf) == pytest.approx(-mesh_volume(v, f[cav]), rel=1e-12)
    # a pocket of a few particles, over which the kernels close, is a volume-true ellipsoid
    if radius < 3:
        assert mesh_volume(mv, mf) == pytest.approx(gas_volume, rel=1e-9)


def test_gas_ellipsoid_volume_and_moments():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(200, 3)) * [0.03, 0.01, 0.02] + [1.0, 2.0, 3.0]
    v, f = lg.gas_ellipsoid(x, np.ones(200), 1e-4)
    assert is_closed_manifold(f)
    assert mesh_volume(v, f) == pytest.approx(1e-4, rel=1e-12)
    np.testing.assert_allclose(v.mean(axis=0), x.mean(axis=0), atol=1e-12)
    extent = v.max(axis=0) - v.min(axis=0)
    assert extent[0] > extent[2] > extent[1]  # the axes follow the particles' spread


def test_small_particle_pocket_is_filled():
    frame, _, pocket = pocket_frame(1.2)  # 8 particles
    assert len(lg.particle_regions(frame, 1, RHO_G, THETA2)) == 1  # min_samples 8
    r = lg.particle_regions(frame, 1, RHO_G, THETA2, lg.LargeParams(min_samples=9))
    assert len(r) == 0
    np.testing.assert_array_equal(r.filled, pocket)


# -- files ------------------------------------------------------------------------------------


def test_csv_round_trip_and_bad_file(tmp_path):
    grid, alpha = column((20, 40, 20))
    alpha = np.where(ball(grid, [0.1, 0.12, 0.1], 0.04), 1.0, alpha)
    r = lg.grid_regions(grid, grid_frame(alpha), THETA2)
    data = lg.csv_bytes(r, np.array([5]))
    assert data == lg.csv_bytes(r, np.array([5]))
    path = tmp_path / "frame_000000.csv"
    path.write_bytes(data)
    rows = lg.read_csv(path)
    assert rows["id"].tolist() == [5] and rows["n_samples"].tolist() == r.n_samples.tolist()
    assert rows["volume"][0] == r.volume[0]
    assert rows["diameter"][0] == pytest.approx((6 * r.volume[0] / np.pi) ** (1 / 3))
    path.write_text("id,volume\n1,2\n")
    with pytest.raises(FrameError, match=r"frame_000000\.csv: not a large-bubble file"):
        lg.read_csv(path)


# -- the pipeline on a real case --------------------------------------------------------------


@needs_data
def test_column_2d_bubbles_inside_liquid_stats_and_resume(tmp_path):
    from vfbubbles.workflow.pipeline import run_bubbles
    from vfbubbles.workflow.scene import Outputs

    out = tmp_path / "out"
    outputs = Outputs(foam=False, usd=False)
    run_bubbles(DATA / "bubbleColumn2D", out, outputs, frames=slice(10, 13))
    rows = StatsCsv.read(out / rf.STATS_CSV)
    for row in rows:
        i = int(row["frame"])
        cols, _ = read_bubbles_ply(out / rf.BUBBLES / rf.frame_name(i, "ply"))
        v, f, _ = read_mesh_ply(out / rf.SURFACES / rf.frame_name(i, "ply"))
        assert is_closed_manifold(f)
        x = np.stack([cols["x"], cols["y"], cols["z"]], axis=1).astype(np.float64)
        assert len(x) > 1000 and lg.enclosed(x, v, f).all()
        table = lg.read_csv(out / rf.LARGE / rf.frame_name(i, "csv"))
        assert int(row["n_large"]) == len(table["id"])
        assert float(row["large_volume"]) == pytest.approx(table["volume"].sum(), abs=1e-15)
        mesh = read_mesh_ply_all(out / rf.LARGE / rf.frame_name(i, "ply"))
        assert set(np.unique(mesh.vertex_fields.get("large_id", []))) <= set(table["id"])
    first = {p.relative_to(out): p.read_bytes() for p in out.rglob("*")
             if p.is_file() and p.parent.name in (rf.LARGE, rf.SURFACES, rf.BUBBLES)}  # fmt: skip
    stats = (out / rf.STATS_CSV).read_bytes()
    # a lost table is made again (the ids run through the frames): the same bytes
    again = tmp_path / "again"
    shutil.copytree(out, again)
    (again / rf.LARGE / "frame_000012.csv").unlink()
    run_bubbles(DATA / "bubbleColumn2D", again, outputs, frames=slice(10, 13), resume=True)
    # continued from the checkpoint of a shorter run (the tracker's state restored)
    longer = tmp_path / "longer"
    run_bubbles(DATA / "bubbleColumn2D", longer, outputs, frames=slice(10, 12))
    run_bubbles(DATA / "bubbleColumn2D", longer, outputs, frames=slice(10, 13), extend=True)
    for folder in (again, longer):
        assert (folder / rf.STATS_CSV).read_bytes() == stats
        for name, data in first.items():
            assert (folder / name).read_bytes() == data, (folder, name)


# -- a run with a rising bubble: files, stage, VTK ---------------------------------------------


@pytest.fixture(scope="module")
def rising(tmp_path_factory) -> Path:
    """A frame cache of a tank with one bubble rising 3 cells a frame (gas velocity 0.06 m/s,
    frames 0.5 s apart), and a one-cell gas pocket (filled, no large bubble)."""
    from vfbubbles.io.cache import CacheWriter

    path = tmp_path_factory.mktemp("rising") / "flow.zarr"
    grid, base = column((16, 40, 16))
    phases = Phases.two_phase("water", "air", RHO_L, RHO_G)
    with CacheWriter(path, kind="grid", phases=phases, grid=grid, attrs={"fps": 2.0}) as w:
        for i in range(3):
            alpha = np.where(ball(grid, [0.08, 0.08 + 0.03 * i, 0.08], 0.035), 1.0, base)
            alpha = np.where(ball(grid, [0.025, 0.045, 0.025], 0.006), 1.0, alpha)
            u = np.zeros((*grid.shape, 3))
            ug = u.copy()
            ug[..., 1] = 0.06
            w.write(i, GridFrame.from_densities(0.5 * i, alpha, RHO_L, RHO_G, u, ug))
    return path


def test_rising_bubble_run_files_stage_and_vtk(rising, tmp_path):
    from vfbubbles.io.usd import LARGE_PATH, read_usd_mesh
    from vfbubbles.workflow.pipeline import run_bubbles
    from vfbubbles.workflow.scene import Outputs

    out = tmp_path / "out"
    run_bubbles(rising, out, Outputs(vtk=True))
    rows = StatsCsv.read(out / rf.STATS_CSV)
    assert [int(r["n_large"]) for r in rows] == [1, 1, 1]
    for i, row in enumerate(rows):
        table = lg.read_csv(out / rf.LARGE / rf.frame_name(i, "csv"))
        assert table["id"].tolist() == [1]  # the same bubble, tracked
        assert float(row["large_volume"]) == table["volume"][0] > 0
        assert table["y"][0] == pytest.approx(0.08 + 0.03 * i, abs=1e-9)
        mesh = read_mesh_ply_all(out / rf.LARGE / rf.frame_name(i, "ply"))
        assert is_closed_manifold(mesh.faces) and set(mesh.vertex_fields["large_id"]) == {1}
        volume = mesh_volume(mesh.vertices, mesh.faces)
        assert 0.6 * table["volume"][0] < volume < table["volume"][0]
        v, f, _ = read_mesh_ply(out / rf.SURFACES / rf.frame_name(i, "ply"))
        (cav,) = lg.cavities(v, f)  # the one-cell pocket is filled: one cavity, the bubble's
        assert -mesh_volume(v, f[cav]) == pytest.approx(volume, rel=1e-6)
        usd = read_usd_mesh(out / rf.USD_STAGE, LARGE_PATH, float(i))
        assert len(usd["large_id"]) == len(mesh.faces) and set(usd["large_id"]) == {1}
        assert (out / rf.VTK / rf.LARGE / rf.frame_name(i, rf.VTP)).is_file()
    assert "large/frame_000002.vtp" in (out / rf.VTK / "large.pvd").read_text()
    # identical runs give identical bytes
    again = tmp_path / "again"
    run_bubbles(rising, again, Outputs(vtk=True))
    for p in out.rglob("*"):
        if p.is_file() and rf.STATE not in p.parts:
            assert (again / p.relative_to(out)).read_bytes() == p.read_bytes(), p


def test_rising_bubble_is_drawn_with_its_count(rising, tmp_path):
    from vfbubbles.viz import render
    from vfbubbles.workflow.pipeline import run_bubbles
    from vfbubbles.workflow.scene import Outputs

    out = tmp_path / "out"
    run_bubbles(rising, out, Outputs(foam=False, usd=False), frames=slice(0, 1))
    grid = column((16, 40, 16))[0]
    with render.FrameRenderer(grid.origin, grid.upper, size=(320, 240)) as r:
        with_large = render.draw_frame(r, out, 0)
        assert r.large is not None and set(np.unique(r.large.cell_data["large_id"])) == {1}
        labels = [r._legend_actor.GetEntryString(i) for i in range(3)]
        assert "large 1" in labels
        shutil.rmtree(out / rf.LARGE)
        without = render.draw_frame(r, out, 0)
        assert r.large is None
        assert "large 0" in [r._legend_actor.GetEntryString(i) for i in range(3)]
    # the bubble shows (magenta under the translucent liquid, behind the small bubbles)
    changed = np.abs(with_large.astype(int) - without.astype(int)).max(axis=2) > 30
    assert np.count_nonzero(changed) > 100


def test_cli_large_min_samples(rising, tmp_path, capsys):
    from vfbubbles.cli import main
    from vfbubbles.core import failures

    out = tmp_path / "out"
    common = [str(rising), "--out", str(out), "--frames", "0:1", "--no-foam", "--no-usd", "-q"]
    assert main(["bubbles", *common, "--large-min-samples", "0"]) == failures.BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert "--large-min-samples 0" in err and "\n" not in err and "Traceback" not in err
    assert main(["bubbles", *common, "--large-min-samples", "1"]) == 0
    # the one-cell pocket is a large bubble now, and a cavity of the liquid surface
    assert [int(r["n_large"]) for r in StatsCsv.read(out / rf.STATS_CSV)] == [2]
    assert json.loads((out / rf.RUN_JSON).read_text())["large"]["min_samples"] == 1
    v, f, _ = read_mesh_ply(out / rf.SURFACES / "frame_000000.ply")
    assert len(lg.cavities(v, f)) == 2
    ids = read_mesh_ply_all(out / rf.LARGE / "frame_000000.ply").vertex_fields["large_id"]
    assert set(ids.tolist()) == {1, 2}


def test_particle_surface_cavities_are_the_large_bubbles_only():
    from vfbubbles.workflow.outputs import frame_surface

    frame, s, pocket = pocket_frame(4.5)
    # an empty void (no particle at all) beside the gas pocket: no large bubble, filled
    void = np.linalg.norm(frame.particle_x - [0.07, 0.07, 0.07], axis=1) < 3.5 * s
    keep = ~void
    frame = ParticleFrame(0.0, frame.particle_id[keep], frame.particle_x[keep],
                          frame.particle_v[keep], frame.particle_alpha[keep],
                          frame.particle_mass[keep], frame.particle_rest_density[keep],
                          frame.smoothing_length)  # fmt: skip
    v, f = frame_surface(particle_cache(), frame, None, THETA2)
    assert is_closed_manifold(f)
    (cavity,) = lg.cavities(v, f)
    inside = lg.enclosed(frame.particle_x[pocket[keep]], v, f[cavity])
    assert inside.mean() > 0.9


def test_obstacle_cavity_is_no_large_bubble_and_wet_cells_stay_inside():
    grid, alpha = column()
    solid = ball(grid, [0.1, 0.12, 0.1], 0.04)
    bubble = ball(grid, [0.1, 0.22, 0.1], 0.03)
    frame = grid_frame(np.where(bubble, 1.0, np.where(solid, 0.0, alpha)), solid)
    r = lg.grid_regions(grid, frame, THETA2)
    assert len(r) == 1 and r.first_sample[0] == np.flatnonzero(bubble.ravel())[0]
    inside = np.zeros(grid.n_cells, bool)
    inside[r.samples] = True
    v, f = category_surface(grid, frame.cell_alpha_g, frame.cell_c_g, THETA2, solid, r.filled,
                            inside.reshape(grid.shape))  # fmt: skip
    assert is_closed_manifold(f) and len(lg.cavities(v, f)) == 2  # the obstacle and the bubble
    wet = np.flatnonzero(((frame.cell_c_g < THETA2) & ~solid).ravel())
    assert lg.enclosed(grid.cell_centres().reshape(-1, 3)[wet], v, f).all()
    assert not lg.enclosed(grid.cell_centres().reshape(-1, 3)[solid.ravel()], v, f).any()
    mv, mf, owner = lg.large_meshes(v, f, r, np.array([1]))
    assert set(owner.tolist()) == {1} and len(lg.cavities(mv, mf[:, ::-1])) == 1
