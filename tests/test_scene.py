"""Scene files: every shipped scene loads at both qualities; every wrong key is named."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from vfbubbles.core.params import ParamError, from_table, help_text, param
from vfbubbles.models.eulerian.model import EulerianParams
from vfbubbles.models.lagrangian.model import LagrangianParams
from vfbubbles.workflow.scene import (
    Quality,
    SceneError,
    SolverKind,
    deep_merge,
    list_scenes,
    load_scene,
    scenes_dir,
)

SHIPPED = {"pipe": "grid", "column": "grid", "soap": "sph", "reaction": "sph", "dambreak": "sph"}


def test_shipped_scenes_listed():
    assert set(SHIPPED) <= set(list_scenes())


@pytest.mark.parametrize("name", sorted(SHIPPED))
@pytest.mark.parametrize("quality", ["preview", "full"])
def test_every_shipped_scene_loads(name, quality):
    sc = load_scene(name, quality)
    assert sc.name == name and sc.quality is Quality(quality)
    assert sc.solver is SolverKind(SHIPPED[name])
    want = EulerianParams if sc.solver is SolverKind.GRID else LagrangianParams
    assert isinstance(sc.bubble_params, want)
    assert sc.description and sc.fps > 0 and sc.frames >= 1
    assert type(sc.solver_params).__module__.startswith(sc.solver_module().__name__)


def test_preview_overrides_full():
    full, preview = load_scene("pipe", "full"), load_scene("pipe", "preview")
    assert preview.frames <= full.frames
    assert preview.solver_params != full.solver_params or preview.frames != full.frames


def test_deep_merge_merges_tables_and_copies():
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 1}
    over = {"a": {"b": 2}, "e": {"f": 3}}
    out = deep_merge(base, over)
    assert out == {"a": {"b": 2, "c": [1, 2]}, "d": 1, "e": {"f": 3}}
    out["a"]["c"].append(3)
    assert base["a"]["c"] == [1, 2]


def scene_file(tmp_path, text: str, name: str = "my.toml"):
    base = (scenes_dir() / "pipe.toml").read_text()
    path = tmp_path / name
    path.write_text(base + "\n" + text)
    return path


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("[extra]\na = 1", "unknown tables ['extra']"),
        ("[preview.camera]\na = 1", "[preview] has unknown tables ['camera']"),
        ("[outputs]\nfoam = 1", "outputs.foam = 1 is an int: expected true or false"),
        ("[outputs]\nsurface_threshold = 1.5", "outputs.surface_threshold = 1.5"),
        ("[outputs]\nshiny = true", "unknown key 'outputs.shiny'"),
    ],
)
def test_wrong_tables_and_keys_are_named(tmp_path, extra, message):
    with pytest.raises(
        SceneError, match=rf"my\.toml.*{message.replace('[', '.').replace(']', '.')}"
    ):
        load_scene(scene_file(tmp_path, extra))


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('solver = "grid"', 'solver = "lbm"', "scene.solver = 'lbm': expected one of"),
        ("fps = 25.0", "fps = -1.0", "scene.fps = -1.0"),
        (
            "fps = 25.0",
            'fps = "fast"',
            "scene.fps = 'fast' is a str: expected a finite number .float.",
        ),
        ("steps_per_frame = 5", "steps_per_frame = 0", "scene.steps_per_frame = 0"),
        ("steps_per_frame = 5", "steps = 5", "unknown key 'scene.steps'"),
        ("theta1 = 0.3", "theta1 = 3.0", "theta1 = 3.0"),
        ("theta1 = 0.3", "theta9 = 0.3", "unknown key 'theta9'"),
        ('face = "z-"', 'face = "q+"', "q\\+"),
    ],
)
def test_wrong_values_are_named(tmp_path, old, new, message):
    text = (scenes_dir() / "pipe.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(SceneError, match=rf"bad\.toml.*{message}"):
        load_scene(path, "full")


def test_unknown_scene_and_quality_and_bad_toml(tmp_path):
    with pytest.raises(SceneError, match=r"unknown scene 'nope'; shipped scenes: .*pipe"):
        load_scene("nope")
    with pytest.raises(SceneError, match="quality 'huge'"):
        load_scene("pipe", "huge")
    bad = tmp_path / "broken.toml"
    bad.write_text("[scene\n")
    with pytest.raises(SceneError, match=r"broken\.toml: not valid TOML"):
        load_scene(bad)
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene(tmp_path / "missing.toml")


# -- the parameter-table mechanism (vfbubbles.core.params) -----------------------------------------


@dataclass(frozen=True)
class Box:
    """A box.

    Attributes:
        lower: Lower corner.
        upper: Upper corner.
    """

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]


@dataclass(frozen=True)
class Inlet:
    """An inlet.

    Attributes:
        face: Domain face. More words.
        box: Part of the face.
        speed: Inflow speed.
        count: How many.
    """

    face: str = param(choices=("x-", "x+"))
    box: Box | None = param(None, inline=True)  # noqa: RUF009 (param is a field)
    speed: float = param(1.0, unit="m/s", bounds="> 0")
    count: int = param(2, bounds="[1, 4]")


@dataclass(frozen=True)
class Top:
    """Top.

    Attributes:
        inlets: The inlets.
    """

    inlets: tuple[Inlet, ...] = ()


def test_from_table_builds_nested_inline_and_defaults():
    top = from_table(Top, {"inlets": [{"face": "x-", "lower": [0, 0, 0], "upper": [1, 1, 1]}]}, "w")
    assert top.inlets[0] == Inlet("x-", Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)), 1.0, 2)
    assert isinstance(top.inlets[0].box.lower[0], float)
    assert from_table(Inlet, {"face": "x+", "speed": 3}, "w").box is None


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"inlets": [{"face": "y-"}]}, "w: inlets[0].face = 'y-': expected one of ['x-', 'x+']"),
        ({"inlets": [{}]}, "w: inlets[0].face is missing: expected one of"),
        ({"inlets": [{"face": "x-", "speed": 0}]}, "w: inlets[0].speed = 0: expected a number > 0"),
        ({"inlets": [{"face": "x-", "count": 5}]}, "inlets[0].count = 5: expected an integer in [1, 4]"),
        ({"inlets": [{"face": "x-", "count": 1.0}]}, "count = 1.0 is a float: expected an integer"),
        ({"inlets": [{"face": "x-", "lower": [0, 0]}]}, "inlets[0].lower = [0, 0]: expected a list of 3"),
        ({"inlets": [{"face": "x-", "lower": [0, 0, 0]}]}, "inlets[0].upper is missing"),
        ({"inlets": [{"face": "x-", "wide": 1}]}, "w: unknown key 'inlets[0].wide' (given 1); expected one of"),
        ({"inlets": 3}, "w: inlets = 3 is an int: expected an array of tables"),
    ],
)  # fmt: skip
def test_from_table_names_where_key_value_and_expectation(table, message):
    with pytest.raises(ParamError) as e:
        from_table(Top, table, "w")
    assert message in str(e.value), str(e.value)


def test_help_text_from_docstring_unit_and_default():
    assert help_text(Inlet, "speed") == "Inflow speed, m/s (default 1.0)"
    assert help_text(Inlet, "face") == "Domain face (required)"
    assert help_text(Top, "inlets") == "The inlets (default ())"
