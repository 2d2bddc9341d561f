"""The medium bubbles and large particles of a particle frame (paper Sec. 4.1, 3.1).

Medium bubbles are not simulated: every stored frame has one per medium particle, at the
particle, moving with its velocity, of volume ``alphabar_i V_i``, with id
``particle_id | MEDIUM_ID_BIT``; its birth is the first frame its particle was medium in a row.
Particles with ``c_g >= theta2`` are the large bubbles and the gas region.
"""

from __future__ import annotations

import numpy as np

from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.frames import FrameError
from vfbubbles.models.lagrangian import kernels as k
from vfbubbles.models.lagrangian.segment import FrameData

#: Bit set in a medium bubble's id: ``id = particle_id | MEDIUM_ID_BIT``.
MEDIUM_ID_BIT = 1 << 31


def medium_and_large(
    f: FrameData, kind: np.ndarray, medium_id: np.ndarray, medium_birth: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The medium bubbles of a frame and its large particles.

    Args:
        f: The frame.
        kind: Its particles' categories, (n,) int8 (the persistent correction's, with
            hysteresis, or ``f.kind``).
        medium_id: Sorted particle ids of the previous frame's medium bubbles, (m,) int64.
        medium_birth: Their birth times, (m,) s.

    Returns:
        ``(medium, large, medium_id, medium_birth)``: the medium bubbles (``id, x, v, volume,
        kind, birth``), the large particles (``index, id, x``), and this frame's sorted medium
        ids with their birth times (the next frame's ``medium_id``, ``medium_birth``).

    Raises:
        FrameError: a medium particle's id is outside ``[0, 2^31)``.
    """
    med = np.flatnonzero(kind == BubbleKind.MEDIUM)
    pid = f.ids[med]
    if pid.size and (pid.min() < 0 or pid.max() >= MEDIUM_ID_BIT):
        raise FrameError(
            f"frame {f.index}: medium-bubble particles need ids in [0, 2^31) (bubble id = "
            f"particle id | 2^31); got {int(pid.min())} .. {int(pid.max())}"
        )
    srt = np.argsort(pid)  # ids are unique within a frame
    pid_sorted = pid[srt]
    birth_sorted = np.empty(pid.size)
    k.medium_births(medium_id, medium_birth, pid_sorted, float(f.frame.time), birth_sorted)
    birth = np.empty(pid.size)
    birth[srt] = birth_sorted
    medium = {
        "id": pid | MEDIUM_ID_BIT,
        "x": f.x[med].copy(),
        "v": f.v[med].copy(),
        "volume": f.alpha_g[med] * f.volume[med],
        "kind": np.full(med.size, BubbleKind.MEDIUM, np.int8),
        "birth": birth,
    }
    big = np.flatnonzero(kind == BubbleKind.LARGE)
    large = {"index": big, "id": f.ids[big].copy(), "x": f.x[big].copy()}
    return medium, large, pid_sorted, birth_sorted
