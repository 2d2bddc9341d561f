"""What a picture shows of a frame: thinning, a cut-away plane and the bubbles' colouring.

Pure NumPy (no pyvista), shared by the renderer and the scene checks. A scene's ``[render]``
table holds the camera (:mod:`vfbubbles.viz.camera`) and these view keys, checked by
:class:`View` (:func:`view_from_dict`)::

    thin = 30                                          # draw one small bubble in 30 (by id)
    clip = { origin = [0.1, 0.1, 0.5], normal = [0.0, -1.0, 0.0] }   # cut away y < 0.1
    colour = "speed"                                   # or "kind" (the default)
    speed_max = 0.8                                    # m/s, the top of the speed scale

- **Thinning** (the paper's Fig. 6, bottom: "only one out of every 30 bubbles is rendered")
  keeps the small bubbles whose ``id % thin == 0``: the id is the bubble's for its whole life,
  so the same bubbles stay drawn from frame to frame and each one's path can be followed.
  Medium and large bubbles are always drawn: they are few (in the pipe 74 of 41,000) and they
  are the resolved gas the eye reads the flow from. Foam membranes follow their bubble (a
  thinned-out small bubble's membranes are not drawn either).
- **Cut-away**: :class:`ClipPlane` removes what lies in front of a plane (on the side its
  normal points to, the camera's side): bubbles by their centre, foam membranes by their
  bubble, the liquid surface and the domain outline cut along the plane. Obstacles are never
  cut: they are what the cut-away is there to show.
- **Colouring** by kind (small yellow, medium orange, large magenta) or by speed (a colour ramp
  from 0 to ``speed_max``), which shows a wake: the bubbles behind an obstacle are slower.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.params import ParamError, from_table, param

#: Largest ``thin``: beyond it a picture of even a million bubbles shows a handful.
MAX_THIN = 100_000
#: Default top of the speed colour scale, m/s.
SPEED_MAX = 1.0
#: Keys of a ``[render]`` table that the view (not the camera) reads.
VIEW_KEYS = ("thin", "clip", "colour", "speed_max")
#: Keys of a ``[render]`` table that ask a scene run for final frames (:class:`FinalTable`).
FINAL_KEYS = ("final", "samples", "final_last")
#: Samples per pixel of a final frame unless asked otherwise (``vfbubbles render --final``).
FINAL_SAMPLES = 64


class ColourBy(StrEnum):
    """What the bubbles' colour says."""

    KIND = "kind"  # small, medium, large
    SPEED = "speed"  # |v|, a ramp from 0 to speed_max


@dataclass(frozen=True)
class ClipPlane:
    """A cut-away half-space: what lies in front of the plane is not drawn.

    Attributes:
        origin: A point of the plane, m.
        normal: Direction out of the kept half-space, towards what is removed (the camera's
            side); any length but zero.
    """

    origin: tuple[float, float, float] = param(unit="m")
    normal: tuple[float, float, float] = param()

    def validate(self) -> None:
        """The normal must have a direction."""
        if not np.any(np.asarray(self.normal, dtype=np.float64)):
            raise ParamError("normal", list(self.normal), "a non-zero direction")

    def in_front(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the points ``(n, 3)`` (m) strictly in front of the plane (removed)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return (p - np.asarray(self.origin)) @ np.asarray(self.normal, dtype=np.float64) > 0.0


@dataclass(frozen=True)
class View:
    """What a picture shows of each frame (a ``[render]`` table's view keys).

    Attributes:
        thin: Draw one small bubble in ``thin``, those whose ``id % thin == 0`` (1: all);
            medium and large bubbles are always drawn.
        clip: Cut-away plane: bubbles, foam, liquid surface and outline in front of it are not
            drawn (obstacles are); None: nothing is cut away.
        colour: Bubble colours: ``"kind"`` (small yellow, medium orange, large magenta) or
            ``"speed"`` (a ramp from 0 to ``speed_max``).
        speed_max: Speed at the top of the ``"speed"`` colour ramp, m/s; faster bubbles take
            its top colour.
    """

    thin: int = param(1, bounds=f"[1, {MAX_THIN}]")
    clip: ClipPlane | None = None
    colour: ColourBy = ColourBy.KIND
    speed_max: float = param(SPEED_MAX, unit="m/s", bounds="> 0")


@dataclass(frozen=True)
class FinalTable:
    """A scene run's final render (``[render]`` keys; ``vfbubbles render OUT --final`` renders
    any run folder the same way by hand).

    Attributes:
        final: Render the final frames (Mitsuba 3, ``viz.final_render``) after the previews.
        samples: Samples per pixel.
        final_last: Only the last this many frames (0: all of them).
    """

    final: bool = False
    samples: int = param(FINAL_SAMPLES, bounds="[1, 65536]")
    final_last: int = param(0, bounds="[0, 1000000]")


def final_from_dict(d: Mapping[str, Any] | None, where: str = "render") -> FinalTable:
    """The :class:`FinalTable` of a ``[render]`` table (its other keys left to the camera and
    the view); a wrong value is a ``ValueError`` naming ``where`` and the key."""
    if not d:
        return FinalTable()
    return from_table(FinalTable, {k: v for k, v in d.items() if k in FINAL_KEYS}, where)


def view_from_dict(d: Mapping[str, Any] | None, where: str = "render") -> View:
    """The :class:`View` of a ``[render]`` table (its camera keys are left to the camera).

    Args:
        d: The table (camera keys included); None or empty: the whole frame, coloured by kind.
        where: What the table is, the start of error messages (``"pipe.toml: render"``).

    Raises:
        ValueError: a wrong type or value of a view key; one line naming ``where`` and the key.
    """
    if d is None:
        return View()
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: expected a table, got {type(d).__name__}")
    return from_table(View, {k: v for k, v in d.items() if k in VIEW_KEYS}, where)


def view_to_dict(view: View) -> dict[str, Any]:
    """The ``[render]`` keys of ``view`` that differ from the defaults (what
    :func:`view_from_dict` reads back to the same view)."""
    out: dict[str, Any] = {}
    default = View()
    if view.thin != default.thin:
        out["thin"] = view.thin
    if view.clip is not None:
        out["clip"] = {"origin": list(view.clip.origin), "normal": list(view.clip.normal)}
    if view.colour != default.colour:
        out["colour"] = view.colour.value
    if view.speed_max != default.speed_max:
        out["speed_max"] = view.speed_max
    return out


def thinned(ids: np.ndarray, kind: np.ndarray, thin: int) -> np.ndarray:
    """``(n,)`` bool: the bubbles thinning keeps, every non-small one and the small ones whose
    ``id % thin == 0``.

    Args:
        ids: ``(n,)`` int bubble ids (a bubble's for its whole life).
        kind: ``(n,)`` int kinds (``BubbleKind``).
        thin: One small bubble in ``thin`` is kept, >= 1.
    """
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    kind = np.asarray(kind, dtype=np.int64).reshape(-1)
    if thin <= 1:
        return np.ones(ids.size, dtype=bool)
    return (kind != BubbleKind.SMALL) | (ids % thin == 0)


def drawn_bubbles(cols: Mapping[str, np.ndarray], view: View) -> np.ndarray:
    """``(n,)`` bool: the bubbles of a frame that ``view`` draws (thinning, then the cut-away).

    Args:
        cols: Bubble columns (``x y z kind``, and ``id`` when ``view.thin > 1``).
        view: The view.
    """
    kind = np.asarray(cols["kind"]).reshape(-1)
    keep = np.ones(kind.size, dtype=bool)
    if view.thin > 1:
        keep &= thinned(cols["id"], kind, view.thin)
    if view.clip is not None and kind.size:
        pos = np.column_stack([np.asarray(cols[a], dtype=np.float64) for a in ("x", "y", "z")])
        keep &= ~view.clip.in_front(pos)
    return keep


def caption_line(view: View) -> str:
    """What the caption says of ``view`` ("" for the whole frame coloured by kind)."""
    parts = []
    if view.thin > 1:
        parts.append(f"1 in {view.thin} small bubbles drawn (all medium and large)")
    if view.clip is not None:
        parts.append("cut away in front of the plane")
    if view.colour is ColourBy.SPEED:
        parts.append(f"colour: speed, 0 to {view.speed_max:g} m/s")
    return "; ".join(parts)
