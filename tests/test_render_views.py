"""Views of the pictures (vfbubbles.viz.views): thinning by id, the cut-away plane, colouring by
speed, and the checks of a scene's [render] view keys. Drawn off-screen through EGL."""

from __future__ import annotations

import os
import re
from pathlib import Path

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import numpy as np
import pytest

pytest.importorskip("pyvista")

from vfbubbles.cli import main
from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.frames import UniformGrid
from vfbubbles.geometry.surfaces import liquid_surface
from vfbubbles.viz import render, views
from vfbubbles.viz.views import ClipPlane, ColourBy, View
from vfbubbles.workflow.scene import SceneError, load_scene, scenes_dir

#: a small tank, 0.2 x 0.2 x 0.3 m, z up
GRID = UniformGrid(origin=np.zeros(3), cell_size=np.full(3, 0.01), shape=(20, 20, 30))
SIZE = (320, 240)
#: the cut-away of these tests: removes y < 0.1 (the camera's side of the automatic view)
CUT = ClipPlane(origin=(0.1, 0.1, 0.15), normal=(0.0, -1.0, 0.0))


def frame(ids, kind, seed: int = 0) -> dict[str, np.ndarray]:
    """Renderer columns of bubbles with the given ids and kinds, placed at random in the tank."""
    ids = np.asarray(ids, dtype=np.int64)
    rng = np.random.default_rng(seed)
    x = rng.uniform([0.02, 0.02, 0.02], [0.18, 0.18, 0.28], (ids.size, 3))
    v = rng.uniform(-0.5, 0.5, (ids.size, 3))
    return {"x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "vx": v[:, 0], "vy": v[:, 1],
            "vz": v[:, 2], "radius": np.full(ids.size, 2e-3), "id": ids,
            "kind": np.broadcast_to(np.asarray(kind, dtype=np.uint8), ids.shape).copy()}  # fmt: skip


def drawn_points(r: render.FrameRenderer) -> np.ndarray:
    """The centres of the spheres the last draw showed, (n, 3)."""
    return np.zeros((0, 3)) if r.spheres is None else np.asarray(r.spheres.points)


def ids_at(cols: dict[str, np.ndarray], points: np.ndarray) -> set[int]:
    """The ids of the bubbles of ``cols`` centred at ``points`` (float32 as drawn)."""
    pos = np.column_stack([cols[a] for a in "xyz"]).astype(np.float32)
    where = {tuple(p): int(i) for p, i in zip(pos.tolist(), cols["id"], strict=True)}
    return {where[tuple(p)] for p in np.asarray(points, dtype=np.float32).tolist()}


# --------------------------------------------------------------------------------------------------
# thinning


def test_thinned_keeps_small_bubbles_by_id_and_every_other_kind() -> None:
    ids = np.arange(100, 160)
    kind = np.where(ids % 4 == 1, BubbleKind.MEDIUM, BubbleKind.SMALL)
    keep = views.thinned(ids, kind, 7)
    assert np.array_equal(keep, (kind != BubbleKind.SMALL) | (ids % 7 == 0))
    assert views.thinned(ids, kind, 1).all()


def test_thinning_draws_the_same_bubbles_on_two_frames() -> None:
    """thin = 7 draws exactly the small bubbles with id % 7 == 0 and every medium one; a bubble
    drawn in one frame is drawn in the next (ids kept, order and neighbours changed)."""
    n = 7
    first = frame(np.arange(0, 400), BubbleKind.SMALL, seed=1)
    first["kind"][first["id"] % 50 == 3] = BubbleKind.MEDIUM
    # the next frame: some bubbles gone, new ones born, the rest moved and in another order
    ids2 = np.concatenate([np.arange(400, 470), np.arange(399, 30, -1)])
    second = frame(ids2, BubbleKind.SMALL, seed=2)
    second["kind"][second["id"] % 50 == 3] = BubbleKind.MEDIUM
    drawn = []
    with render.FrameRenderer(GRID.origin, GRID.upper, size=SIZE, view=View(thin=n)) as r:
        for cols in (first, second):
            r.draw(cols, 0.0, 0)
            got = ids_at(cols, drawn_points(r))
            small = cols["kind"] == BubbleKind.SMALL
            want = set(cols["id"][~small | (cols["id"] % n == 0)].tolist())
            assert got == want
            assert len(got) == drawn_points(r).shape[0]
            drawn.append(got)
    common = set(first["id"].tolist()) & set(second["id"].tolist())
    assert drawn[0] & common == drawn[1] & common
    assert len(drawn[0] & common) > 40


# --------------------------------------------------------------------------------------------------
# cut-away


def liquid_ball() -> tuple[np.ndarray, np.ndarray]:
    """A closed liquid surface: a ball of radius 6 cm around (0.1, 0.1, 0.12)."""
    c = GRID.origin + (np.indices(GRID.shape).transpose(1, 2, 3, 0) + 0.5) * GRID.cell_size
    d = np.linalg.norm(c - [0.1, 0.1, 0.12], axis=-1)
    return liquid_surface(GRID, np.clip(0.5 + (d - 0.06) / 0.01, 0.0, 1.0), 0.5)


def solid_block() -> np.ndarray:
    """A solid block across the cut plane (y from 0.05 to 0.15)."""
    s = np.zeros(GRID.shape, dtype=bool)
    s[8:12, 5:15, 2:6] = True
    return s


def signed(points: np.ndarray, plane: ClipPlane) -> np.ndarray:
    """Signed distance of points in front of ``plane`` (> 0: in front), m."""
    n = np.asarray(plane.normal) / np.linalg.norm(plane.normal)
    return (np.asarray(points, dtype=np.float64) - plane.origin) @ n


def test_clip_removes_what_is_in_front_and_keeps_what_is_behind() -> None:
    cols = frame(np.arange(300), BubbleKind.SMALL, seed=3)
    v, f = liquid_ball()
    obstacles = (GRID, solid_block())
    with render.FrameRenderer(GRID.origin, GRID.upper, size=SIZE, obstacles=obstacles) as r:
        r.draw(cols, 0.0, 0, surface=(v, f))
        whole_surface = r.surface.n_cells
        whole_outline = r.outline.n_cells
        whole_obstacle = r.obstacles.n_cells
    with render.FrameRenderer(
        GRID.origin, GRID.upper, size=SIZE, obstacles=obstacles, view=View(clip=CUT)
    ) as r:
        img = r.draw(cols, 0.0, 0, surface=(v, f))
        pts = drawn_points(r)
        pos = np.column_stack([cols[a] for a in "xyz"])
        behind = signed(pos, CUT) <= 0
        # the bubbles: exactly those whose centre is not in front
        assert ids_at(cols, pts) == set(cols["id"][behind].tolist())
        assert 0 < behind.sum() < behind.size
        # the liquid surface is cut along the plane: nothing in front, the back half kept
        s = r.surface
        assert s is not None and np.all(signed(s.points, CUT) <= 1e-9)
        assert 0.3 * whole_surface < s.n_cells < 0.8 * whole_surface
        # the domain outline: the edges behind and the stubs of those crossing the plane
        assert np.all(signed(r.outline.points, CUT) <= 1e-9)
        assert 0 < r.outline.n_cells < whole_outline + 4
        # the obstacle stays whole, also the part in front of the plane
        assert r.obstacles.n_cells == whole_obstacle
        assert signed(r.obstacles.points, CUT).max() > 0.04
        assert img[:, :, :3].std() > 10.0


def test_clip_removes_the_foam_of_bubbles_in_front(tmp_path: Path) -> None:
    from vfbubbles.geometry.foam import foam_mesh

    # two bubbles in contact in front of the plane, two behind
    x = np.array([[0.1, 0.05, 0.2], [0.108, 0.05, 0.2], [0.1, 0.15, 0.2], [0.108, 0.15, 0.2]])
    ids = np.array([4, 5, 6, 7])
    fv, ff, owner = foam_mesh(x, np.full(4, 5e-3), ids, 1)
    cols = {"x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "radius": np.full(4, 5e-3), "id": ids,
            "kind": np.full(4, BubbleKind.MEDIUM, dtype=np.uint8)}  # fmt: skip
    with render.FrameRenderer(GRID.origin, GRID.upper, size=SIZE, view=View(clip=CUT)) as r:
        r.draw(cols, 0.0, 0, foam=(fv, ff, owner))
        assert r.spheres is None  # all four are foam
        kept = int(np.count_nonzero(np.isin(owner, [6, 7])))
        assert r.foam is not None and r.foam.n_cells == kept
        assert np.all(signed(r.foam.cell_centers().points, CUT) < 0)


def test_clip_plane_in_front() -> None:
    p = ClipPlane(origin=(1.0, 0.0, 0.0), normal=(2.0, 0.0, 0.0))
    got = p.in_front(np.array([[0.5, 9.0, 9.0], [1.0, 0.0, 0.0], [1.5, -3.0, 0.0]]))
    assert got.tolist() == [False, False, True]  # on the plane: kept


# --------------------------------------------------------------------------------------------------
# colour by speed


def test_speed_colours_follow_the_ramp() -> None:
    rgb = render.speed_rgb(np.array([0.0, 0.5, 1.0, 3.0]), 1.0)
    ramp = np.rint(255 * np.asarray(render.SPEED_RAMP))
    assert np.array_equal(rgb[0], ramp[0]) and np.array_equal(rgb[2], ramp[-1])
    assert np.array_equal(rgb[3], ramp[-1])  # faster than speed_max: the top colour
    assert np.array_equal(rgb[1], ramp[len(ramp) // 2])
    lightness = rgb.astype(float).sum(axis=1)
    assert lightness[0] < lightness[1] < lightness[2]


def test_colour_by_speed_colours_each_sphere_by_its_speed() -> None:
    cols = frame(np.arange(50), BubbleKind.SMALL, seed=4)
    view = View(colour=ColourBy.SPEED, speed_max=0.8)
    with render.FrameRenderer(GRID.origin, GRID.upper, size=SIZE, view=view) as r:
        r.draw(cols, 0.0, 0)
        speed = np.linalg.norm(np.column_stack([cols[c] for c in ("vx", "vy", "vz")]), axis=1)
        assert np.array_equal(np.asarray(r.spheres["rgb"]), render.speed_rgb(speed, 0.8))
        del cols["vx"]
        with pytest.raises(ValueError, match="colour = 'speed' needs the bubbles' velocity"):
            r.draw(cols, 0.0, 0)


# --------------------------------------------------------------------------------------------------
# the [render] view keys


def test_view_from_dict_reads_the_view_keys_and_round_trips() -> None:
    table = {"position": [0, -1, 0], "thin": 30, "colour": "speed", "speed_max": 0.8,
             "clip": {"origin": [0.1, 0.1, 0.5], "normal": [0, -1, 0]}}  # fmt: skip
    v = views.view_from_dict(table, "t")
    assert v == View(thin=30, clip=ClipPlane((0.1, 0.1, 0.5), (0.0, -1.0, 0.0)),
                     colour=ColourBy.SPEED, speed_max=0.8)  # fmt: skip
    assert views.view_from_dict(views.view_to_dict(v)) == v
    assert views.view_from_dict({}) == View() and views.view_from_dict(None) == View()
    assert render.camera_from_dict(table) == render.Camera(position=(0.0, -1.0, 0.0))


def scene_with_render(tmp_path: Path, render_table: str) -> Path:
    """The pipe scene with its [render] table (and [preview.render]) replaced."""
    text = (scenes_dir() / "pipe.toml").read_text()
    text = re.sub(r"\n\[render\]\n(?:[^\[\n][^\n]*\n|\n)*", "\n", text)
    text = re.sub(r"\n\[preview\.render\]\n(?:[^\[\n][^\n]*\n|\n)*", "\n", text)
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n[render]\n" + render_table + "\n")
    return path


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("thin = 0", "render: thin = 0: expected an integer in [1, 100000]"),
        ("thin = 2.5", "render: thin = 2.5 is a float: expected an integer"),
        ('thin = "all"', "render: thin = 'all' is a str: expected an integer"),
        ("clip = [1, 2]", "render: clip = [1, 2] is a list: expected a table"),
        ("clip = { origin = [0, 0, 0] }", "render: clip.normal is missing"),
        ("clip = { origin = [0, 0], normal = [0, 0, 1] }", "render: clip.origin = [0, 0]"),
        ("clip = { origin = [0, 0, 0], normal = [0, 0, 0] }", "clip.normal = [0.0, 0.0, 0.0]: "),
        ("clip = { origin = [0, 0, 0], normal = [0, 0, 1], side = 1 }", "key 'clip.side'"),
        ('colour = "red"', "render: colour = 'red': expected one of ['kind', 'speed']"),
        ("speed_max = 0", "render: speed_max = 0: expected a number > 0"),
        ("thinning = 3", "render: unknown key 'thinning'"),
    ],
)
def test_bad_view_keys_are_one_line_errors_naming_the_key(tmp_path, table, message) -> None:
    path = scene_with_render(tmp_path, table)
    with pytest.raises(SceneError) as e:
        load_scene(path, "full")
    text = str(e.value)
    assert "\n" not in text and text.startswith(str(path)) and message in text


def test_bad_view_key_exits_2_with_one_line(tmp_path, capsys) -> None:
    path = scene_with_render(tmp_path, "thin = -3")
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "thin = -3: expected an integer in [1, 100000]" in err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--thin", "0"], "thin = 0: expected an integer in [1, 100000]"),
        (["--clip", "1,2,3"], "--clip '1,2,3': expected six numbers"),
        (["--clip", "0,0,0,0,0,0"], "clip.normal = [0.0, 0.0, 0.0]: expected a non-zero"),
    ],
)
def test_bad_render_options_exit_2_with_one_line(tmp_path, capsys, options, message) -> None:
    assert main(["render", str(tmp_path), *options, "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err


@pytest.mark.parametrize("name", ["pipe", "soap", "reaction", "column", "dambreak"])
def test_shipped_views_load(name) -> None:
    for quality in ("preview", "full"):
        views.view_from_dict(load_scene(name, quality).render)
