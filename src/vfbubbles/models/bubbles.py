"""Bubble state: struct-of-arrays with spare capacity, shared by both bubble models."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

#: Rows a new set of bubbles has room for, unless asked for more.
DEFAULT_CAPACITY = 1024


class GrowableRows:
    """Struct-of-arrays with spare rows: the first ``n`` rows of every array named in ``_ARRAYS``
    are in use; ``reserve`` grows them all geometrically, as a vector does.

    A subclass (a dataclass with the fields ``n``, the arrays and ``next_id``) lists its arrays in
    ``_LAYOUT``: name -> (shape of one row, dtype), in order; ``_ARRAYS`` is their names.
    """

    n: int
    next_id: int
    _LAYOUT: ClassVar[dict[str, tuple[tuple[int, ...], Any]]] = {}
    _ARRAYS: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def empty(cls, capacity: int = DEFAULT_CAPACITY):
        """No bubbles, room for ``capacity``: every array zero."""
        arrays = {
            name: np.zeros((capacity, *row), dtype) for name, (row, dtype) in cls._LAYOUT.items()
        }
        return cls(n=0, **arrays)

    @classmethod
    def from_state_arrays(cls, arrays: dict[str, np.ndarray], next_id: int):
        """The bubbles of a checkpoint: ``arrays`` (name -> live rows, as ``state_arrays`` gives
        them) and the id the next spawned bubble gets."""
        n = int(arrays["bubble_id"].shape[0])
        b = cls.empty(max(DEFAULT_CAPACITY, n))
        b.n = n
        for name, a in arrays.items():
            getattr(b, name)[:n] = a
        b.next_id = int(next_id)
        return b

    @property
    def capacity(self) -> int:
        """Rows allocated."""
        return int(getattr(self, self._ARRAYS[0]).shape[0])

    def reserve(self, capacity: int) -> None:
        """Grow the arrays (geometrically) so that at least ``capacity`` rows exist."""
        if capacity <= self.capacity:
            return
        new = max(capacity, int(self.capacity * 1.5) + 1)
        for name in self._ARRAYS:
            old = getattr(self, name)
            grown = np.zeros((new, *old.shape[1:]), dtype=old.dtype)
            grown[: self.n] = old[: self.n]
            setattr(self, name, grown)


@dataclass
class BubbleCore(GrowableRows):
    """The rows every bubble set has: count, id, position, velocity and volume.

    Attributes:
        n: Number of rows in use.
        bubble_id: Unique id, never reused within a run, (capacity,) int64.
        bubble_x: Position, (capacity, 3) float64, m.
        bubble_v: Velocity the bubble moved with over its last step, (capacity, 3) float64, m/s.
        bubble_volume: Volume, (capacity,) float64, m^3, > 0 for live bubbles.
    """

    n: int
    bubble_id: np.ndarray
    bubble_x: np.ndarray
    bubble_v: np.ndarray
    bubble_volume: np.ndarray


@dataclass
class Bubbles(BubbleCore):
    """The live bubbles of a secondary simulation; the first ``n`` rows of each array are in use.

    Attributes:
        n: Number of rows in use: the live bubbles (within a frame the Eulerian model also keeps
            deleted ones among them, with a status other than 0, until their rows are reused).
        bubble_id: Unique id, never reused within a run, (capacity,) int64.
        bubble_x: Position, (capacity, 3) float64, m.
        bubble_v: Velocity the bubble moved with over its last step, (capacity, 3) float64, m/s.
        bubble_volume: Volume, (capacity,) float64, m^3, > 0 for live bubbles.
        bubble_kind: ``BubbleKind`` (0 small, 1 medium), (capacity,) int8.
        bubble_birth: Time the bubble was spawned, (capacity,) float64, s.
        bubble_alpha_prev: Gas fraction of the bubble's cell at its last correction (Eq. 9),
            (capacity,) float64.
        bubble_cell: Cell index scratch used by the model, (capacity,) int32.
        bubble_status: Status scratch used by the model, (capacity,) int8: 0 for a live bubble.
        next_id: Id the next spawned bubble gets.
    """

    bubble_kind: np.ndarray
    bubble_birth: np.ndarray
    bubble_alpha_prev: np.ndarray
    bubble_cell: np.ndarray
    bubble_status: np.ndarray
    next_id: int = 0

    _LAYOUT: ClassVar[dict[str, tuple[tuple[int, ...], Any]]] = {
        "bubble_id": ((), np.int64),
        "bubble_x": ((3,), np.float64),
        "bubble_v": ((3,), np.float64),
        "bubble_volume": ((), np.float64),
        "bubble_kind": ((), np.int8),
        "bubble_birth": ((), np.float64),
        "bubble_alpha_prev": ((), np.float64),
        "bubble_cell": ((), np.int32),
        "bubble_status": ((), np.int8),
    }
    _ARRAYS = tuple(_LAYOUT)

    def view(self, copy: bool = True) -> dict[str, np.ndarray]:
        """The live rows: id, x, v, volume, kind, birth (what writers need).

        Args:
            copy: Copies when True; else views into these arrays, which the model overwrites when
                it steps on.
        """
        n = self.n
        rows = {
            "id": self.bubble_id[:n],
            "x": self.bubble_x[:n],
            "v": self.bubble_v[:n],
            "volume": self.bubble_volume[:n],
            "kind": self.bubble_kind[:n],
            "birth": self.bubble_birth[:n],
        }
        return {name: a.copy() for name, a in rows.items()} if copy else rows

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The live rows of every persistent array, for checkpoints."""
        n = self.n
        keep = ("bubble_id", "bubble_x", "bubble_v", "bubble_volume", "bubble_kind", "bubble_birth",
                "bubble_alpha_prev")  # fmt: skip
        return {name: getattr(self, name)[:n].copy() for name in keep}
