"""Tests of the liquid surface of grid data (vfbubbles.geometry.surfaces)."""

from __future__ import annotations

import numpy as np
import pytest
from plyfile import PlyData

from vfbubbles.core.frames import FrameError, UniformGrid
from vfbubbles.geometry.surfaces import (
    face_components,
    is_closed_manifold,
    liquid_surface,
    mesh_area,
    mesh_volume,
    write_mesh_ply,
)


def _grid(n: tuple[int, int, int] = (64, 64, 64), size: float | tuple = 1.0 / 64) -> UniformGrid:
    return UniformGrid(np.array([-0.2, 0.1, 0.3]), np.broadcast_to(size, 3), n)


def _sphere_alpha(
    grid: UniformGrid, centre: np.ndarray, r: float, liquid_inside: bool
) -> np.ndarray:
    """alpha_g as a linear ramp of the signed distance over one cell; alpha_g = 0.5 on the sphere."""
    d = np.linalg.norm(grid.cell_centres() - centre, axis=-1) - r
    h = float(grid.cell_size.max())
    s = d if liquid_inside else -d
    return np.clip(0.5 + s / h, 0.0, 1.0)


def _centre(grid: UniformGrid) -> np.ndarray:
    return 0.5 * (grid.origin + grid.upper)


def test_liquid_sphere_area_volume_closed_oriented():
    g = _grid()
    r = 0.3
    v, f = liquid_surface(g, _sphere_alpha(g, _centre(g), r, liquid_inside=True))
    assert v.dtype == np.float64 and v.shape[1] == 3
    assert f.dtype == np.int64 and f.shape[1] == 3
    assert mesh_area(v, f) == pytest.approx(4 * np.pi * r**2, rel=0.01)
    vol = mesh_volume(v, f)
    assert vol > 0
    assert vol == pytest.approx(4 / 3 * np.pi * r**3, rel=0.01)
    assert is_closed_manifold(f)
    assert face_components(f)[0] == 1
    # World coordinates: vertices lie on the sphere around the domain centre.
    rad = np.linalg.norm(v - _centre(g), axis=1)
    assert np.all(np.abs(rad - r) < 0.5 * g.cell_size[0])


def test_gas_bubble_in_liquid_box_is_a_cavity():
    g = _grid()
    r = 0.25
    v, f = liquid_surface(g, _sphere_alpha(g, _centre(g), r, liquid_inside=False))
    assert is_closed_manifold(f)
    n, labels = face_components(f)
    assert n == 2
    vols = sorted(mesh_volume(v, f[labels == c]) for c in range(n))
    bubble = 4 / 3 * np.pi * r**3
    box = float(np.prod(g.upper - g.origin))
    assert vols[0] < 0  # the inner component (cavity) points into the gas
    assert vols[0] == pytest.approx(-bubble, rel=0.01)
    assert vols[1] == pytest.approx(box, rel=0.01)
    assert mesh_volume(v, f) == pytest.approx(box - bubble, rel=0.01)


def test_all_liquid_gives_closed_box_on_domain_boundary():
    g = _grid((10, 12, 8), (0.1, 0.05, 0.2))
    v, f = liquid_surface(g, np.zeros(g.shape))
    assert is_closed_manifold(f)
    assert face_components(f)[0] == 1
    np.testing.assert_allclose(v.min(axis=0), g.origin, atol=1e-12)
    np.testing.assert_allclose(v.max(axis=0), g.upper, atol=1e-12)
    ext = g.upper - g.origin
    assert mesh_volume(v, f) == pytest.approx(np.prod(ext), rel=0.02)  # edges are chamfered
    assert mesh_volume(v, f) < np.prod(ext)


def test_anisotropic_cells_give_right_area():
    g = UniformGrid(np.zeros(3), np.array([1 / 64, 1 / 48, 1 / 80]), (64, 48, 80))
    r = 0.3
    d = np.linalg.norm(g.cell_centres() - 0.5, axis=-1) - r
    a = np.clip(0.5 + d / (1 / 64), 0.0, 1.0)
    v, f = liquid_surface(g, a)
    assert is_closed_manifold(f)
    assert mesh_area(v, f) == pytest.approx(4 * np.pi * r**2, rel=0.01)
    assert mesh_volume(v, f) == pytest.approx(4 / 3 * np.pi * r**3, rel=0.01)


def test_threshold_moves_the_surface():
    g = _grid((32, 32, 32), 1 / 32)
    d = np.linalg.norm(g.cell_centres() - _centre(g), axis=-1) - 0.3
    a = np.clip(0.5 + d / (4 / 32), 0.0, 1.0)  # ramp over 4 cells
    v1, f1 = liquid_surface(g, a, threshold=0.25)
    v2, f2 = liquid_surface(g, a, threshold=0.75)
    # alpha_g = 0.25 is one cell inside the 0.5 sphere, alpha_g = 0.75 one cell outside.
    assert mesh_volume(v1, f1) == pytest.approx(4 / 3 * np.pi * (0.3 - 1 / 32) ** 3, rel=0.02)
    assert mesh_volume(v2, f2) == pytest.approx(4 / 3 * np.pi * (0.3 + 1 / 32) ** 3, rel=0.02)


def test_solid_cells_hold_no_liquid():
    g = _grid((16, 16, 16), 1 / 16)
    solid = np.zeros(g.shape, dtype=bool)
    solid[:, :, :8] = True
    v, f = liquid_surface(g, np.zeros(g.shape), solid=solid)
    assert is_closed_manifold(f)
    assert mesh_volume(v, f) == pytest.approx(0.5 * np.prod(g.upper - g.origin), rel=0.05)
    assert v[:, 2].min() > g.origin[2] + 7 * g.cell_size[2]


def test_no_liquid_gives_empty_mesh_and_bad_input_raises():
    g = _grid((4, 4, 4), 0.25)
    v, f = liquid_surface(g, np.ones(g.shape))
    assert v.shape == (0, 3) and f.shape == (0, 3)
    assert mesh_area(v, f) == 0.0 and mesh_volume(v, f) == 0.0
    with pytest.raises(FrameError):
        liquid_surface(g, np.ones((4, 4, 3)))
    with pytest.raises(FrameError):
        liquid_surface(g, np.ones(g.shape), threshold=1.0)


def test_is_closed_manifold_detects_open_and_flipped():
    tet = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert is_closed_manifold(tet)
    assert mesh_volume(v, tet) == pytest.approx(1 / 6)
    assert mesh_area(v, tet) == pytest.approx(1.5 + np.sqrt(3) / 2)
    assert not is_closed_manifold(tet[:3])  # open
    flipped = tet.copy()
    flipped[0] = flipped[0, ::-1]
    assert not is_closed_manifold(flipped)  # inconsistent orientation
    assert mesh_volume(v, tet[:, ::-1]) == pytest.approx(-1 / 6)


def test_ply_round_trip(tmp_path):
    g = _grid((24, 24, 24), 1 / 24)
    v, f = liquid_surface(g, _sphere_alpha(g, _centre(g), 0.3, liquid_inside=True))
    path = tmp_path / "out" / "frame_000001.ply"
    write_mesh_ply(path, v, f)
    ply = PlyData.read(str(path))
    assert not ply.text
    vx = ply["vertex"]
    back = np.column_stack([vx["x"], vx["y"], vx["z"]])
    assert back.dtype == np.float32
    np.testing.assert_allclose(back, v, rtol=1e-6, atol=1e-6)
    faces = np.vstack(ply["face"]["vertex_indices"])
    assert faces.dtype == np.int32
    np.testing.assert_array_equal(faces, f)
    assert not list(path.parent.glob(".*.tmp"))


@pytest.mark.parametrize("fields", [(), ("bubble_id",), ("bubble_id", "large_id")])
@pytest.mark.parametrize("on", ["vertex", "face"])
def test_mesh_ply_bytes_are_plyfiles(fields, on):
    """Our packed writer gives the bytes plyfile writes for the same mesh and fields."""
    import io

    from plyfile import PlyElement

    from vfbubbles.io.ply import mesh_ply_bytes

    rng = np.random.default_rng(len(fields))
    v = rng.normal(size=(40, 3))
    f = rng.integers(0, 40, size=(70, 3))
    n = 40 if on == "vertex" else 70
    values = {name: rng.integers(0, 2**32, size=n, dtype=np.uint64) for name in fields}
    vertex = np.empty(40, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
                      + ([(k, "<u4") for k in fields] if on == "vertex" else []))  # fmt: skip
    for a, name in enumerate("xyz"):
        vertex[name] = v[:, a]
    face = np.empty(70, dtype=[("vertex_indices", "<i4", (3,))]
                    + ([(k, "<u4") for k in fields] if on == "face" else []))  # fmt: skip
    face["vertex_indices"] = f
    for name, a in values.items():
        (vertex if on == "vertex" else face)[name] = a
    buf = io.BytesIO()
    PlyData([PlyElement.describe(vertex, "vertex"), PlyElement.describe(face, "face")],
            text=False, byte_order="<", comments=["a mesh", "units x:m y:m z:m"]).write(buf)  # fmt: skip
    kw = {"vertex_fields": values} if on == "vertex" else {"face_fields": values}
    assert mesh_ply_bytes(v, f, "a mesh", **kw) == buf.getvalue()
