"""The Eulerian bubble model (paper Sec. 4.2 and Algorithm 1) on grid frame sequences.

Each substep, at time ``t`` with the stored fields interpolated linearly in time:

1. ``locate_and_scale``: every bubble finds its cell; its volume is scaled by Eq. 9,
   ``1 + alpha_g(t) - alpha_g(t-1)``; a bubble in a cell with ``c_g >= theta2`` or a solid cell
   is deleted (``Removal.REGION``), one with volume <= 0 too (``Removal.VOLUME``);
2. ``cell_corrections`` (Eq. 10): per permitted cell ``dV = alpha_g V - sum_b V_b``; an excess is
   taken from the cell's bubbles in equal shares (water filling where a bubble cannot give its
   share: it is deleted and the others share the rest, so Eq. 1 holds exactly); a deficit of at
   least ``min_volume`` spawns one bubble at a uniformly random point of the cell;
3. ``apply_and_compact`` and ``spawn``: volumes are updated, deleted bubbles dropped, new ones
   appended; ``eq1_residual`` is measured here;
4. ``advect``: bubbles move with the liquid or gas velocity, trilinearly interpolated; a bubble
   that leaves through an open face is deleted and counted (``Removal.OUTFLOW``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from enum import IntEnum, StrEnum

import numpy as np

from . import eulerian_kernels as k
from .bubbles import Bubbles
from .categories import BubbleKind, categorize
from .frames import FrameError, GridFrame, UniformGrid


class VelocitySource(StrEnum):
    """Which velocity advects the bubbles."""

    AUTO = "auto"  # the gas velocity where the data has one, else the liquid velocity
    LIQUID = "liquid"
    GAS = "gas"


class Removal(IntEnum):
    """Why a bubble was deleted (the integer is the kernels' status code)."""

    VOLUME = k.DEL_VOLUME  # its volume reached zero (dissolved / absorbed)
    REGION = k.DEL_REGION  # its cell has c_g >= theta2 (popped at the surface) or is solid
    OUTFLOW = k.DEL_OUTFLOW  # it left the domain through an open face


@dataclass(frozen=True)
class EulerianParams:
    """Parameters of the Eulerian bubble model (SI units).

    Attributes:
        theta1: Gas volume fraction below which bubbles are small, above which medium (Sec. 3.1).
            0.3 is the middle of the paper's range [0.1, 0.5].
        theta2: Gas mass fraction at and above which a cell is gas region / large bubble, where no
            bubble may live. 0.1 (paper's range [0.05, 0.5]) is reached at ``alpha_g`` of about
            0.99 for water and air, so bubbles live up to the free surface and pop there.
        velocity: ``"auto"`` (gas velocity when the data has it, else liquid), ``"liquid"`` or
            ``"gas"``. Bubbles are gas, so the gas velocity is the physical choice.
        substeps: Secondary steps per stored frame. 5, as the paper's Fig. 6.
        min_volume: Smallest bubble spawned, m^3. None means ``1e-4`` of the cell volume, a bubble
            about 6% of a cell across, below what a renderer shows at the grid's resolution.
            Smaller deficits are not spawned; they are not lost either: the deficit is recomputed
            from the gas field every step, so it stays in its cell until it reaches ``min_volume``
            and then one bubble carries all of it. Each permitted cell is thus short by less than
            ``min_volume``, which bounds ``eq1_residual`` by ``min_volume * cells / gas volume``.
            0 spawns every positive deficit and makes Eq. 1 hold to rounding.
        seed: Seed of the one random generator behind every spawn position.
    """

    theta1: float = 0.3
    theta2: float = 0.1
    velocity: VelocitySource = VelocitySource.AUTO
    substeps: int = 5
    min_volume: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", _enum(VelocitySource, self.velocity, "velocity"))
        if not 0.0 < self.theta1 <= 1.0:
            raise ValueError(f"theta1 = {self.theta1}: expected a gas volume fraction in (0, 1]")
        if not 0.0 < self.theta2 <= 1.0:
            raise ValueError(f"theta2 = {self.theta2}: expected a gas mass fraction in (0, 1]")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps = {self.substeps}: expected an integer >= 1")
        if self.min_volume is not None and not (
            self.min_volume >= 0 and math.isfinite(self.min_volume)
        ):
            raise ValueError(f"min_volume = {self.min_volume}: expected a volume >= 0 m^3")

    def resolved_min_volume(self, grid: UniformGrid) -> float:
        """``min_volume`` in m^3, with the default applied for ``grid``."""
        return 1e-4 * grid.cell_volume if self.min_volume is None else float(self.min_volume)

    def to_dict(self) -> dict:
        """Plain form for metadata."""
        d = asdict(self)
        d["velocity"] = str(self.velocity)
        return d


def _enum(cls, value, name: str):
    try:
        return cls(value)
    except ValueError:
        raise ValueError(f"{name} = {value!r}: expected one of {[e.value for e in cls]}") from None


@dataclass
class CellFields:
    """The grid fields at one substep time, flattened for the kernels.

    Attributes:
        time: s.
        cell_alpha: Gas volume fraction, (n_cells,) float64.
        cell_gas_volume: ``alpha_g V``, (n_cells,) float64, m^3.
        cell_permitted: May hold bubbles: not solid and ``c_g < theta2``, (n_cells,) bool.
        cell_kind: Category (``BubbleKind``), (n_cells,) int8.
        cell_solid: Solid flag, (n_cells,) bool.
        cell_u: Advecting velocity, (nx, ny, nz, 3) float64, m/s.
    """

    time: float
    cell_alpha: np.ndarray
    cell_gas_volume: np.ndarray
    cell_permitted: np.ndarray
    cell_kind: np.ndarray
    cell_solid: np.ndarray
    cell_u: np.ndarray


def blend_fields(
    a: GridFrame, b: GridFrame, s: float, grid: UniformGrid, params: EulerianParams, use_gas: bool
) -> CellFields:
    """Fields at ``(1 - s) a + s b`` (linear in time); a cell solid in either frame is solid."""
    alpha = a.cell_alpha_g if s == 0.0 else (1.0 - s) * a.cell_alpha_g + s * b.cell_alpha_g
    c_g = a.cell_c_g if s == 0.0 else (1.0 - s) * a.cell_c_g + s * b.cell_c_g
    ua = a.cell_u_gas if use_gas else a.cell_u_liquid
    ub = b.cell_u_gas if use_gas else b.cell_u_liquid
    u = ua if s == 0.0 else (1.0 - s) * ua + s * ub
    solid = np.zeros(grid.shape, bool)
    for f in (a, b) if s > 0.0 else (a,):
        if f.cell_solid is not None:
            solid |= f.cell_solid
    kind = categorize(alpha, c_g, params.theta1, params.theta2)
    permitted = (kind != BubbleKind.LARGE) & ~solid
    alpha = np.ascontiguousarray(alpha, dtype=np.float64).reshape(-1)
    return CellFields(
        time=(1.0 - s) * a.time + s * b.time,
        cell_alpha=alpha,
        cell_gas_volume=alpha * grid.cell_volume,
        cell_permitted=permitted.reshape(-1),
        cell_kind=kind.reshape(-1),
        cell_solid=solid.reshape(-1),
        cell_u=np.ascontiguousarray(u, dtype=np.float64),
    )


@dataclass
class StepCounts:
    """What happened to the bubbles over some steps."""

    spawned: int = 0
    deleted_volume: int = 0
    deleted_region: int = 0
    deleted_outflow: int = 0
    eq1_residual: float = 0.0  # worst residual right after a correction

    def add_removed(self, removed: np.ndarray) -> None:
        self.deleted_volume += int(removed[Removal.VOLUME])
        self.deleted_region += int(removed[Removal.REGION])


def eq1_residual(cell_bubble_volume: np.ndarray, fields: CellFields) -> float:
    """``sum |sum_b V_b - alpha_g V| / sum alpha_g V`` over the cells that may hold bubbles."""
    p = fields.cell_permitted
    gas = float(fields.cell_gas_volume[p].sum())
    if gas <= 0.0:
        return 0.0
    return float(np.abs(cell_bubble_volume[p] - fields.cell_gas_volume[p]).sum() / gas)


class EulerianBubbleModel:
    """The secondary simulation of Sec. 4.2 on one grid. State: the bubbles and the random generator.

    Use :meth:`correct` and :meth:`advect` directly for custom loops, or :func:`run_eulerian` for a
    frame sequence.
    """

    def __init__(self, grid: UniformGrid, params: EulerianParams) -> None:
        self.grid = grid
        self.params = params
        # A floor of 1e-12 of a cell keeps rounding noise in dV from spawning bubbles.
        self.min_volume = max(params.resolved_min_volume(grid), 1e-12 * grid.cell_volume)
        self.bubbles = Bubbles.empty()
        self.rng = np.random.default_rng(params.seed)
        self._origin = grid.origin.copy()
        self._dx = grid.cell_size.copy()
        self._inv_dx = 1.0 / grid.cell_size
        self._shape = np.asarray(grid.shape, dtype=np.int64)
        self._open = grid.open_faces
        n_cells = grid.n_cells
        self._share = np.zeros(n_cells)
        self._spawn = np.zeros(n_cells)

    def correct(self, f: CellFields, counts: StepCounts) -> np.ndarray:
        """Eq. 9, deletion, Eq. 10 and spawning at the time of ``f``.

        Returns:
            The bubble volume per cell after the correction, (n_cells,) m^3.
        """
        b = self.bubbles
        n = b.n
        k.locate_and_scale(
            b.bubble_x[:n], b.bubble_alpha_prev[:n], self._origin, self._inv_dx, self._shape,
            f.cell_alpha, f.cell_permitted, b.bubble_volume[:n], b.bubble_cell[:n],
            b.bubble_status[:n],
        )  # fmt: skip
        k.cell_corrections(
            b.bubble_volume[:n], b.bubble_cell[:n], b.bubble_status[:n], f.cell_gas_volume,
            f.cell_permitted, self.min_volume, self._share, self._spawn,
        )  # fmt: skip
        removed = np.zeros(4, np.int64)
        n, cell_after = k.apply_and_compact(
            n, b.bubble_cell, self._share, f.cell_alpha, f.cell_kind, f.cell_gas_volume,
            f.cell_permitted, b.bubble_x, b.bubble_v, b.bubble_volume, b.bubble_alpha_prev,
            b.bubble_id, b.bubble_birth, b.bubble_kind, b.bubble_status, removed,
        )  # fmt: skip
        b.n = n
        n_spawn = int(np.count_nonzero(self._spawn))
        b.reserve(n + n_spawn)
        uniform = self.rng.random((n_spawn, 3))
        b.n = k.spawn(
            n, self._spawn, uniform, self._origin, self._dx, self._shape, f.cell_alpha,
            f.cell_kind, b.next_id, f.time, b.bubble_x, b.bubble_v, b.bubble_volume,
            b.bubble_alpha_prev, b.bubble_id, b.bubble_birth, b.bubble_kind, cell_after,
        )  # fmt: skip
        b.next_id += n_spawn
        counts.spawned += n_spawn
        counts.add_removed(removed)
        counts.eq1_residual = max(counts.eq1_residual, eq1_residual(cell_after, f))
        return cell_after

    def advect(self, f: CellFields, dt: float, counts: StepCounts) -> None:
        """Move the bubbles for ``dt`` seconds with the velocity of ``f``."""
        b = self.bubbles
        out = k.advect(
            b.n, f.cell_u, self._origin, self._inv_dx, self._shape, self._open, f.cell_solid, dt,
            b.bubble_x, b.bubble_v, b.bubble_status,
        )  # fmt: skip
        if out:
            self._compact()
        counts.deleted_outflow += int(out)

    def remove_forbidden(self, f: CellFields, counts: StepCounts) -> None:
        """Delete bubbles that stand in cells of ``f`` that permit none (they popped)."""
        b = self.bubbles
        gone = k.mark_forbidden(
            b.n, b.bubble_x, self._origin, self._inv_dx, self._shape, f.cell_permitted, b.bubble_status
        )  # fmt: skip
        if gone:
            self._compact()
        counts.deleted_region += int(gone)

    def _compact(self) -> None:
        b = self.bubbles
        b.n = k.compact(
            b.n, b.bubble_status, b.bubble_x, b.bubble_v, b.bubble_volume, b.bubble_alpha_prev,
            b.bubble_id, b.bubble_birth, b.bubble_kind,
        )  # fmt: skip

    def cell_bubble_volume(self) -> np.ndarray:
        """Bubble volume per cell with the bubbles where they are now, (n_cells,) m^3."""
        b = self.bubbles
        return k.cell_bubble_volume(
            b.n, b.bubble_x, b.bubble_volume, self._origin, self._inv_dx, self._shape,
            self.grid.n_cells,
        )  # fmt: skip


@dataclass
class FrameResult:
    """The bubbles at one stored frame and the statistics of the steps that led to it.

    Attributes:
        index: Frame index in the source sequence.
        time: s.
        bubbles: Live bubbles: ``id, x, v, volume, kind, birth`` arrays (see ``Bubbles.view``).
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


def resolve_velocity(params: EulerianParams, frame: GridFrame, where: str) -> bool:
    """Whether the gas velocity advects the bubbles; raises when ``gas`` is asked but absent."""
    has_gas = frame.cell_u_gas is not None
    if params.velocity == VelocitySource.GAS and not has_gas:
        raise FrameError(
            f"{where}: velocity 'gas' was asked for but the data has no gas velocity "
            "(field cell_u_gas); use velocity 'liquid' or 'auto'"
        )
    return params.velocity == VelocitySource.GAS or (
        params.velocity == VelocitySource.AUTO and has_gas
    )


def run_eulerian(
    grid: UniformGrid,
    frames: Iterable[tuple[int, GridFrame]],
    params: EulerianParams,
    on_step: Callable[[CellFields, float], None] | None = None,
    model: EulerianBubbleModel | None = None,
    previous: tuple[int, GridFrame] | None = None,
) -> Iterator[FrameResult]:
    """Run the model over a frame sequence, yielding the bubbles at every stored frame.

    At the first frame the bubbles are spawned by one correction (no advection). Between frames
    ``f - 1`` and ``f`` there are ``params.substeps`` substeps of ``(t_f - t_{f-1}) / substeps``,
    each a correction at its start time followed by advection, so the bubbles are written where
    the last advection left them, at ``t_f``; those that it carried into a cell of ``t_f`` that
    permits no bubble are deleted first (counted in ``deleted_region``).

    Args:
        grid: The grid all frames live on.
        frames: ``(index, frame)`` pairs in time order; read lazily.
        params: Model parameters.
        on_step: Called after every correction with ``(fields, eq1_residual)`` of that step.
        model: A model to continue (resume); a new one when None.
        previous: With ``model``: the frame the model's bubbles stand at (resume).

    Yields:
        A ``FrameResult`` per frame.
    """
    model = model or EulerianBubbleModel(grid, params)
    use_gas: bool | None = None
    prev = previous
    for index, frame in frames:
        if use_gas is None:
            use_gas = resolve_velocity(params, frame, f"frame {index}")
        elif use_gas and frame.cell_u_gas is None:
            raise FrameError(f"frame {index}: field cell_u_gas is missing (earlier frames had it)")
        counts = StepCounts()
        if prev is None:
            f = blend_fields(frame, frame, 0.0, grid, params, use_gas)
            model.correct(f, counts)
            if on_step:
                on_step(f, counts.eq1_residual)
        else:
            p_index, p_frame = prev
            if not frame.time > p_frame.time:
                raise FrameError(
                    f"frame {index}: time {frame.time} s is not after frame {p_index} "
                    f"({p_frame.time} s); frames must be in increasing time"
                )
            dt = (frame.time - p_frame.time) / params.substeps
            for j in range(params.substeps):
                f = blend_fields(p_frame, frame, j / params.substeps, grid, params, use_gas)
                step = StepCounts()
                model.correct(f, step)
                if on_step:
                    on_step(f, step.eq1_residual)
                model.advect(f, dt, step)
                _accumulate(counts, step)
        end = blend_fields(frame, frame, 0.0, grid, params, use_gas)
        if prev is not None:
            # Bubbles that the last advection carried into the gas region or onto a solid pop now,
            # as the next correction would delete them, so no written bubble stands where none may.
            model.remove_forbidden(end, counts)
        yield FrameResult(
            index, frame.time, model.bubbles.view(), _stats(index, model, end, counts)
        )
        prev = (index, frame)


def _accumulate(total: StepCounts, step: StepCounts) -> None:
    total.spawned += step.spawned
    total.deleted_volume += step.deleted_volume
    total.deleted_region += step.deleted_region
    total.deleted_outflow += step.deleted_outflow
    total.eq1_residual = max(total.eq1_residual, step.eq1_residual)


def _stats(index: int, model: EulerianBubbleModel, f: CellFields, c: StepCounts) -> dict:
    b = model.bubbles
    kind = b.bubble_kind[: b.n]
    return {
        "frame": index,
        "time": f.time,
        "n_small": int(np.count_nonzero(kind == BubbleKind.SMALL)),
        "n_medium": int(np.count_nonzero(kind == BubbleKind.MEDIUM)),
        "bubble_volume": float(b.bubble_volume[: b.n].sum()),
        "gas_volume": float(f.cell_gas_volume[f.cell_permitted].sum()),
        "eq1_residual": c.eq1_residual,
        "eq1_residual_output": eq1_residual(model.cell_bubble_volume(), f),
        "spawned": c.spawned,
        "deleted_volume": c.deleted_volume,
        "deleted_region": c.deleted_region,
        "deleted_outflow": c.deleted_outflow,
    }
