"""What every bubble model shares: its parameter checks, per-step counts, frame results and the
``stats.csv`` row, and the ``BubbleModel`` protocol the workflow drives both models through."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from vfbubbles.models import stats_kernels
from vfbubbles.models.time_steps import check_substeps


def check_model_params(
    theta1: float, theta2: float, substeps: int | str, min_volume: float | None
) -> None:
    """The checks both bubble models' parameters share (raises ``ValueError`` naming the field;
    ``substeps`` ``"auto"`` or at most ``core.failures.MAX_SUBSTEPS``)."""
    if not 0.0 < theta1 <= 1.0:
        raise ValueError(f"theta1 = {theta1}: expected a gas volume fraction in (0, 1]")
    if not 0.0 < theta2 <= 1.0:
        raise ValueError(f"theta2 = {theta2}: expected a gas mass fraction in (0, 1]")
    check_substeps(substeps)
    if min_volume is not None and not (min_volume >= 0 and math.isfinite(min_volume)):
        raise ValueError(f"min_volume = {min_volume}: expected a volume >= 0 m^3")


#: Hysteresis of the persistent correction at ``theta1``, relative to it (both models): a small
#: local volume turns medium at ``alpha_g >= theta1 (1 + band)``, a medium one small again below
#: ``theta1 (1 - band)``, so one that hovers at ``theta1`` does not merge and release its bubbles
#: step after step.
HYSTERESIS_BAND = 0.1


class Correction(StrEnum):
    """How each correction makes a local volume's bubbles follow its gas (both models)."""

    PAPER = "paper"  # the paper's: grid Eq. 10 (equal shares, a new bubble per deficit); Eqs. 5-8
    PERSISTENT = "persistent"  # bubbles grow and shrink together; only empty local volumes spawn


def parse_enum(cls, value, name: str):
    """``cls(value)``, or a ``ValueError`` naming the field and its choices."""
    try:
        return cls(value)
    except ValueError:
        raise ValueError(f"{name} = {value!r}: expected one of {[e.value for e in cls]}") from None


@dataclass
class StepCounts:
    """What happened to the bubbles over some steps.

    Every deleted bubble is counted once under its reason: ``deleted_volume`` (dissolved: its
    gas went away), ``deleted_popped`` (it reached the large-bubble / gas region, or left the
    liquid), ``deleted_solid`` (its local volume is solid), ``deleted_outflow`` (it left through
    an open face), ``deleted_merged`` (it merged into the medium bubble of its local volume);
    ``deleted_region`` is ``deleted_popped + deleted_solid`` (the paper's region rule).
    """

    spawned: int = 0
    deleted_volume: int = 0
    deleted_region: int = 0
    deleted_outflow: int = 0
    eq1_residual: float = 0.0  # worst residual right after a correction
    deleted_popped: int = 0
    deleted_solid: int = 0
    deleted_merged: int = 0
    eq5_l1: float = math.nan  # particles: L1 distance of the Eq. 5 estimate to the gas
    handed_over: int = 0  # bubbles moved to a neighbouring empty local volume instead of a spawn
    substeps: int = 0  # secondary steps taken (``substeps = "auto"``: chosen from the flow)


@dataclass
class FrameResult:
    """The bubbles at one stored frame and the statistics of the steps that led to it.

    Attributes:
        index: Frame index in the source sequence.
        time: s.
        bubbles: Live bubbles: ``id, x, v, volume, kind, birth`` arrays (see ``Bubbles.view``);
            views into the model's arrays, valid until the next frame is asked for, where
            :func:`run_eulerian` was called with ``copy=False``.
        stats: One ``stats.csv`` row (see ``STATS_COLUMNS``).
    """

    index: int
    time: float
    bubbles: dict[str, np.ndarray]
    stats: dict[str, float | int] = field(default_factory=dict)


STATS_COLUMNS = (
    "frame", "time", "n_small", "n_medium", "bubble_volume", "gas_volume", "eq1_residual",
    "eq1_residual_output", "spawned", "deleted_volume", "deleted_region", "deleted_outflow",
    "deleted_popped", "deleted_solid", "deleted_merged", "small_bubble_volume",
    "small_gas_volume", "median_age", "churn", "eq5_l1", "clipped_cells",
    "handed_over", "substeps", "n_large", "large_volume",
)  # fmt: skip


def stats_row(
    index: int,
    time: float,
    n_small: int,
    n_medium: int,
    bubble_volume: float,
    gas_volume: float,
    residual_output: float,
    counts: StepCounts,
    small_bubble_volume: float = math.nan,
    small_gas_volume: float = math.nan,
    median_age: float = math.nan,
    clipped_cells: int = 0,
) -> dict[str, float | int]:
    """One ``stats.csv`` row (``STATS_COLUMNS``) of a stored frame.

    Args:
        index: Frame index in the source sequence.
        time: Frame time, s.
        n_small: Live small (kind 0) bubbles.
        n_medium: Live medium (kind 1) bubbles.
        bubble_volume: Sum of the live bubbles' volumes, m^3.
        gas_volume: Gas volume of the local volumes that may hold bubbles, m^3.
        residual_output: Eq. 1 residual of the bubbles as written.
        counts: What happened over the steps that led to the frame.
        small_bubble_volume: Sum of the live small bubbles' volumes, m^3.
        small_gas_volume: Gas volume of the small region's local volumes, m^3.
        median_age: Median age (time since birth) of the live small bubbles, s; NaN for none.
        clipped_cells: Cells of the source frame whose fractions the reader clipped or
            renormalised (solver round-off; ``GridFrame.clipped_cells``).

    ``churn`` is the bubbles spawned since the previous frame over the live ones (0 when none
    live): near 0 for bubbles that last, 1 when every bubble is replaced every frame.
    """
    return {
        "frame": index,
        "time": time,
        "n_small": n_small,
        "n_medium": n_medium,
        "bubble_volume": bubble_volume,
        "gas_volume": gas_volume,
        "eq1_residual": counts.eq1_residual,
        "eq1_residual_output": residual_output,
        "spawned": counts.spawned,
        "deleted_volume": counts.deleted_volume,
        "deleted_region": counts.deleted_region,
        "deleted_outflow": counts.deleted_outflow,
        "deleted_popped": counts.deleted_popped,
        "deleted_solid": counts.deleted_solid,
        "deleted_merged": counts.deleted_merged,
        "small_bubble_volume": small_bubble_volume,
        "small_gas_volume": small_gas_volume,
        "median_age": median_age,
        "churn": counts.spawned / (n_small + n_medium) if n_small + n_medium else 0.0,
        "eq5_l1": counts.eq5_l1,
        "clipped_cells": clipped_cells,
        "handed_over": counts.handed_over,
        "substeps": counts.substeps,
        # the large bubbles are found from the frame by the writer (workflow.bubble_frames),
        # which fills these two; empty where none looks
        "n_large": "",
        "large_volume": "",
    }


def median_age(time: float, birth: np.ndarray, kind: np.ndarray) -> float:
    """Median of ``time - birth`` over the small (kind 0) bubbles, s; NaN when there are none.

    Args:
        time: The frame's time, s.
        birth: Birth time per bubble, (n,) s.
        kind: ``BubbleKind`` per bubble, (n,).
    """
    birth = np.ascontiguousarray(birth, dtype=np.float64)
    return float(stats_kernels.median_age(float(time), birth, np.ascontiguousarray(kind)))


class BubbleModel(Protocol):
    """A secondary bubble simulation the workflow drives, offline or coupled to a primary solver.

    The Eulerian model (grid frames, Sec. 4.2) and the Lagrangian model (particle frames,
    Sec. 4.1) both follow it; one loop (``workflow``) writes any model's outputs.
    """

    #: ``"eulerian"`` or ``"lagrangian"``: the name recorded in ``run.json`` and checkpoints.
    name: str
    #: Called after every correction with the step's fields and its Eq. 1 residual, or None.
    on_step: Callable[[Any, float], None] | None

    def start(self) -> None:
        """Forget the previous frame: the next ``advance`` is a first frame (spawn, no advection)."""
        ...

    def advance(self, index: int, frame: Any, copy: bool = True) -> FrameResult:
        """Advance the bubbles to stored (or primary-step) frame ``index`` and return them.

        The first call spawns the bubbles at ``frame`` by one correction, without advection; each
        later call takes the model's substeps from the previous frame to this one. With
        ``copy=False`` the result's arrays may be views valid until the next call.
        """
        ...

    def begin_at(self, index: int, frame: Any) -> None:
        """Resume: the (restored) bubbles stand at frame ``index``; the next ``advance`` goes on
        from there."""
        ...

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """Checkpoint: the bubble arrays and the plain-JSON rest (ids, random generator)."""
        ...

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Load a checkpoint written by :meth:`state`."""
        ...


def drive(
    model: BubbleModel,
    frames: Iterable[tuple[int, Any]],
    on_step: Callable[[Any, float], None] | None = None,
    previous: tuple[int, Any] | None = None,
    copy: bool = True,
) -> Iterator[FrameResult]:
    """Run ``model`` over a frame sequence, yielding its result at every frame.

    Args:
        model: The bubble model (fresh, or restored from a checkpoint).
        frames: ``(index, frame)`` pairs in increasing time; read lazily.
        on_step: Set as the model's ``on_step`` for the run.
        previous: The ``(index, frame)`` the model's bubbles stand at (a resumed run); None: the
            first frame spawns.
        copy: Whether results hold copies (False: views valid until the next frame).
    """
    model.on_step = on_step
    if previous is None:
        model.start()
    else:
        model.begin_at(*previous)
    for index, frame in frames:
        yield model.advance(index, frame, copy)
