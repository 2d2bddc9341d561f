"""Bubble state: struct-of-arrays with spare capacity, shared by both bubble models."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Bubbles:
    """The live bubbles of a secondary simulation; the first ``n`` rows of each array are in use.

    Attributes:
        n: Number of live bubbles.
        bubble_id: Unique id, never reused within a run, (capacity,) int64.
        bubble_x: Position, (capacity, 3) float64, m.
        bubble_v: Velocity the bubble moved with over its last step, (capacity, 3) float64, m/s.
        bubble_volume: Volume, (capacity,) float64, m^3, > 0 for live bubbles.
        bubble_kind: ``BubbleKind`` (0 small, 1 medium), (capacity,) int8.
        bubble_birth: Time the bubble was spawned, (capacity,) float64, s.
        bubble_alpha_prev: Gas fraction of the bubble's cell at its last correction (Eq. 9),
            (capacity,) float64.
        bubble_cell: Cell index scratch used by the model, (capacity,) int64.
        bubble_status: Status scratch used by the model, (capacity,) int8.
        next_id: Id the next spawned bubble gets.
    """

    n: int
    bubble_id: np.ndarray
    bubble_x: np.ndarray
    bubble_v: np.ndarray
    bubble_volume: np.ndarray
    bubble_kind: np.ndarray
    bubble_birth: np.ndarray
    bubble_alpha_prev: np.ndarray
    bubble_cell: np.ndarray
    bubble_status: np.ndarray
    next_id: int = 0

    @classmethod
    def empty(cls, capacity: int = 1024) -> Bubbles:
        """No bubbles, room for ``capacity``."""
        return cls(
            n=0,
            bubble_id=np.zeros(capacity, np.int64),
            bubble_x=np.zeros((capacity, 3)),
            bubble_v=np.zeros((capacity, 3)),
            bubble_volume=np.zeros(capacity),
            bubble_kind=np.zeros(capacity, np.int8),
            bubble_birth=np.zeros(capacity),
            bubble_alpha_prev=np.zeros(capacity),
            bubble_cell=np.zeros(capacity, np.int64),
            bubble_status=np.zeros(capacity, np.int8),
        )

    _ARRAYS = (
        "bubble_id",
        "bubble_x",
        "bubble_v",
        "bubble_volume",
        "bubble_kind",
        "bubble_birth",
        "bubble_alpha_prev",
        "bubble_cell",
        "bubble_status",
    )

    @property
    def capacity(self) -> int:
        """Rows allocated."""
        return int(self.bubble_id.shape[0])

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

    def view(self) -> dict[str, np.ndarray]:
        """Copies of the live rows: id, x, v, volume, kind, birth (what writers need)."""
        n = self.n
        return {
            "id": self.bubble_id[:n].copy(),
            "x": self.bubble_x[:n].copy(),
            "v": self.bubble_v[:n].copy(),
            "volume": self.bubble_volume[:n].copy(),
            "kind": self.bubble_kind[:n].copy(),
            "birth": self.bubble_birth[:n].copy(),
        }

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The live rows of every persistent array, for checkpoints."""
        n = self.n
        keep = ("bubble_id", "bubble_x", "bubble_v", "bubble_volume", "bubble_kind", "bubble_birth",
                "bubble_alpha_prev")  # fmt: skip
        return {name: getattr(self, name)[:n].copy() for name in keep}

    @classmethod
    def from_state_arrays(cls, arrays: dict[str, np.ndarray], next_id: int) -> Bubbles:
        """Inverse of :meth:`state_arrays`."""
        n = int(arrays["bubble_id"].shape[0])
        b = cls.empty(max(1024, n))
        b.n = n
        for name, a in arrays.items():
            getattr(b, name)[:n] = a
        b.next_id = int(next_id)
        return b
