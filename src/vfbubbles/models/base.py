"""What every bubble model shares: its parameter checks, per-step counts, frame results and the
``stats.csv`` row, and the ``BubbleModel`` protocol the workflow drives both models through."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def check_model_params(
    theta1: float, theta2: float, substeps: int, min_volume: float | None
) -> None:
    """The checks both bubble models' parameters share (raises ``ValueError`` naming the field)."""
    if not 0.0 < theta1 <= 1.0:
        raise ValueError(f"theta1 = {theta1}: expected a gas volume fraction in (0, 1]")
    if not 0.0 < theta2 <= 1.0:
        raise ValueError(f"theta2 = {theta2}: expected a gas mass fraction in (0, 1]")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps = {substeps}: expected an integer >= 1")
    if min_volume is not None and not (min_volume >= 0 and math.isfinite(min_volume)):
        raise ValueError(f"min_volume = {min_volume}: expected a volume >= 0 m^3")


def parse_enum(cls, value, name: str):
    """``cls(value)``, or a ``ValueError`` naming the field and its choices."""
    try:
        return cls(value)
    except ValueError:
        raise ValueError(f"{name} = {value!r}: expected one of {[e.value for e in cls]}") from None


@dataclass
class StepCounts:
    """What happened to the bubbles over some steps."""

    spawned: int = 0
    deleted_volume: int = 0
    deleted_region: int = 0
    deleted_outflow: int = 0
    eq1_residual: float = 0.0  # worst residual right after a correction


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
)  # fmt: skip
