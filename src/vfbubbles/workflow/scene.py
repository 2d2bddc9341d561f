"""Scenes: TOML files that say what the built-in primary solvers simulate and how it is shown.

A scene file has these tables (the shipped ones are in ``vfbubbles/scenes/``)::

    [scene]
    description = "one line"
    solver = "grid"           # "grid" (vfbubbles.solvers.grid) or "sph" (vfbubbles.solvers.sph)
    fps = 25.0                # stored frames per simulated second
    frames = 100              # number of frames at --quality full
    steps_per_frame = 5       # grid solver: minimum solver steps per frame (optional)

    [solver]                  # the solver's parameters (its params_from_dict)
    [bubbles]                 # bubble-model parameters (EulerianParams / LagrangianParams fields)
    [outputs]                 # surfaces, foam, usd (true), vtk (false), surface_threshold
    [render]                  # camera: position, focal_point, view_up (m), zoom, up ("x"|"y"|"z");
                              # view: thin, clip = {origin, normal} (m), colour, speed_max (m/s)
    [preview]                 # the same tables again: values that replace the above at --quality preview

Every key is checked on load; a wrong key, type or value is a ``SceneError`` naming the file and
the dotted key.
"""

from __future__ import annotations

import copy
import importlib
import os
import tomllib
from dataclasses import dataclass, field
from enum import StrEnum
from importlib import resources
from pathlib import Path
from typing import Any

from vfbubbles.core.failures import MAX_FRAMES, MAX_SUBSTEPS
from vfbubbles.core.params import ParamError, from_table, param
from vfbubbles.workflow.config import ConfigError
from vfbubbles.workflow.config import params_from_dict as bubble_params_from_dict


class SceneError(ValueError):
    """A wrong scene file or name: the message names the file and the key."""


class Quality(StrEnum):
    """How big a scene is run."""

    PREVIEW = "preview"  # small and quick: minutes on a laptop
    FULL = "full"  # the paper's resolution


class SolverKind(StrEnum):
    """Which built-in primary solver a scene uses."""

    GRID = "grid"  # Eulerian liquid-gas mixture on a MAC grid; the Eulerian bubble model
    SPH = "sph"  # mixture-model multi-fluid SPH; the Lagrangian bubble model


# solver kind -> (module, bubble model of its output)
_SOLVERS = {SolverKind.GRID: ("vfbubbles.solvers.grid", "eulerian"),
            SolverKind.SPH: ("vfbubbles.solvers.sph", "lagrangian")}  # fmt: skip
_TABLES = ("scene", "solver", "bubbles", "outputs", "render", "preview")


@dataclass(frozen=True)
class SceneTable:
    """The ``[scene]`` table of a scene file.

    Attributes:
        solver: The primary solver.
        fps: Stored frames per simulated second, 1/s, > 0.
        frames: Number of frames at ``--quality full``, 1 to ``core.failures.MAX_FRAMES``.
        description: One line on what the scene shows.
        steps_per_frame: Minimum primary steps per frame, 1 to ``core.failures.MAX_SUBSTEPS``, or
            None for the solver's own.
    """

    solver: SolverKind
    fps: float = param(unit="1/s", bounds="> 0")
    frames: int = param(bounds=f"[1, {MAX_FRAMES}]")
    description: str = ""
    steps_per_frame: int | None = param(None, bounds=f"[1, {MAX_SUBSTEPS}]")


@dataclass(frozen=True)
class Outputs:
    """What is written beside the bubbles.

    Attributes:
        surfaces: Whether the liquid surface of each frame is written (``OUT/surfaces/``).
        surface_threshold: Gas volume fraction on the liquid surface (grid data, default 0.5) or
            colour-field level (particle data, default ``surfaces_sph.AnisotropicParams.iso``),
            in (0, 1); None for the default.
        foam: Whether bubbles in contact near the surface are meshed as foam (``OUT/foam/``).
        usd: Whether the USD stage of the run is written (``OUT/scene.usdc``).
        vtk: Whether the bubbles and the meshes of each frame are also written as VTK PolyData
            with a collection per series, for ParaView and CFD tools (``OUT/vtk/``); off by
            default: they repeat the PLY files' data (about as many bytes again).
    """

    surfaces: bool = True
    surface_threshold: float | None = param(None, bounds="(0, 1)")
    foam: bool = True
    usd: bool = True
    vtk: bool = False


@dataclass(frozen=True)
class Scene:
    """A loaded, validated scene.

    Attributes:
        name: Scene name (the file's stem).
        path: The TOML file.
        quality: The quality it was loaded at.
        description: One line on what it shows.
        solver: The primary solver.
        fps: Stored frames per simulated second, 1/s.
        frames: Number of frames to simulate (frame 0 is the initial state).
        steps_per_frame: Minimum primary steps per frame, or None for the solver's own choice.
        solver_params: The solver's parameter object (``GridSolverParams`` / ``SphParams``).
        bubble_params: ``EulerianParams`` or ``LagrangianParams``.
        outputs: What is written beside the bubbles.
        render: The ``[render]`` table, checked: the camera (``vfbubbles.viz.camera.camera_from_dict``
            keys) and the view (``vfbubbles.viz.views.View``: ``thin``, ``clip``, ``colour``,
            ``speed_max``).
    """

    name: str
    path: Path
    quality: Quality
    description: str
    solver: SolverKind
    fps: float
    frames: int
    steps_per_frame: int | None
    solver_params: Any
    bubble_params: Any
    outputs: Outputs = field(default_factory=Outputs)
    render: dict = field(default_factory=dict)

    @property
    def model(self) -> str:
        """The bubble model of this scene's output: ``"eulerian"`` or ``"lagrangian"``."""
        return _SOLVERS[self.solver][1]

    def solver_module(self):
        """The solver's module (imported on first use)."""
        return importlib.import_module(_SOLVERS[self.solver][0])


def scenes_dir() -> Path:
    """The folder of the shipped scene files."""
    return Path(str(resources.files("vfbubbles.workflow") / "scenes"))


def list_scenes() -> list[str]:
    """Names of the shipped scenes, sorted."""
    return sorted(p.stem for p in scenes_dir().glob("*.toml"))


def scene_path(name_or_path: str | os.PathLike) -> Path:
    """The file of a shipped scene name, or the given path to a scene file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise SceneError(f"{p}: no such scene file")
        return p
    shipped = scenes_dir() / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise SceneError(
            f"unknown scene {str(name_or_path)!r}; shipped scenes: {', '.join(list_scenes())} "
            "(or give the path of a .toml scene file)"
        )
    return shipped


def deep_merge(base: dict, over: dict) -> dict:
    """``base`` with ``over``'s values on top, tables merged key by key (neither is changed)."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _checked(cls: type, table: dict, where: str, name: str) -> Any:
    """``cls`` from the scene's table ``name``, or a SceneError naming the file and the key."""
    try:
        return from_table(cls, table, where, name)
    except ParamError as e:
        raise SceneError(str(e)) from None


def _table(where: str, data: dict, name: str) -> dict:
    t = data.get(name, {})
    if not isinstance(t, dict):
        raise SceneError(f"{where}: {name} = {t!r}; expected a [{name}] table")
    return t


def check_render(render: dict, where: str) -> None:
    """Check a ``[render]`` table: its camera keys (``viz.camera.camera_from_dict``: unknown keys,
    vectors, zoom, up) and its view keys (``viz.views.View``: ``thin`` an integer in
    [1, ``viz.views.MAX_THIN``], ``clip`` a table of ``origin`` and a non-zero ``normal``, 3
    numbers each in m, ``colour`` ``"kind"`` or ``"speed"``, ``speed_max`` a number > 0 in m/s)
    and its final-render keys (``viz.views.FinalTable``: ``final``, ``samples``, ``final_last``).
    Both modules are pure NumPy: a scene is checked whole without the renderer.

    Raises:
        SceneError: one line naming ``where`` and the key.
    """
    from vfbubbles.viz.camera import camera_from_dict
    from vfbubbles.viz.views import final_from_dict, view_from_dict

    try:
        camera_from_dict(render, where)
        view_from_dict(render, where)
        final_from_dict(render, where)
    except ValueError as e:
        raise SceneError(str(e)) from None


def load_scene(name_or_path: str | os.PathLike, quality: str | Quality = Quality.PREVIEW) -> Scene:
    """Load and validate a scene.

    Args:
        name_or_path: A shipped scene name (``vfbubbles scenes`` lists them) or a TOML file.
        quality: ``"preview"`` applies the file's ``[preview]`` tables; ``"full"`` ignores them.

    Raises:
        SceneError: unknown scene, unreadable file, unknown table or key, wrong type or value.
    """
    path = scene_path(name_or_path)
    try:
        q = Quality(quality)
    except ValueError:
        raise SceneError(
            f"quality {quality!r}: expected one of {[x.value for x in Quality]}"
        ) from None
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SceneError(f"{path}: not valid TOML: {e}") from None
    except OSError as e:
        raise SceneError(f"{path}: cannot read scene file ({e.strerror or e})") from None
    where = str(path)
    extra = sorted(set(data) - set(_TABLES))
    if extra:
        raise SceneError(f"{where}: unknown tables {extra}; expected some of {list(_TABLES)}")
    preview = _table(where, data, "preview")
    bad = sorted(set(preview) - (set(_TABLES) - {"preview"}))
    if bad:
        raise SceneError(f"{where}: [preview] has unknown tables {bad}")
    if q is Quality.PREVIEW:
        data = deep_merge(data, preview)
    sc = _checked(SceneTable, _table(where, data, "scene"), where, "scene")
    solver = sc.solver
    module_name, model = _SOLVERS[solver]
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:  # the solver is not part of this build
        raise SceneError(f"{where}: the {solver.value} solver is not available ({e})") from None
    try:
        solver_params = module.params_from_dict(_table(where, data, "solver"), f"{where}: solver")
    except SceneError:
        raise
    except (ValueError, TypeError) as e:
        msg = str(e)
        raise SceneError(msg if msg.startswith(where) else f"{where}: solver: {msg}") from None
    try:
        bubbles = bubble_params_from_dict(_table(where, data, "bubbles"), f"{where}: bubbles",
                                          model=model)  # fmt: skip
    except ConfigError as e:
        raise SceneError(str(e)) from None
    outputs = _checked(Outputs, _table(where, data, "outputs"), where, "outputs")
    render = _table(where, data, "render")
    check_render(render, f"{where}: render")
    return Scene(
        name=path.stem,
        path=path,
        quality=q,
        description=sc.description,
        solver=solver,
        fps=sc.fps,
        frames=sc.frames,
        steps_per_frame=sc.steps_per_frame,
        solver_params=solver_params,
        bubble_params=bubbles,
        outputs=outputs,
        render=render,
    )
