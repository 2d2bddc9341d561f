"""The Eulerian bubble model (paper Sec. 4.2 and Algorithm 1) on grid frame sequences.

Each substep, at time ``t`` with the stored fields interpolated linearly in time
(``blend_fields``):

1. Eq. 9 and deletion: every bubble's volume is scaled by ``1 + alpha_g(t) - alpha_g(t-1)``,
   with ``alpha_g(t-1)`` the gas fraction its cell had at its previous correction
   (``bubble_alpha_prev``); a bubble in a cell with ``c_g >= theta2`` or a solid cell is deleted
   (``Removal.REGION``), one with volume <= 0 too (``Removal.VOLUME``);
2. Eq. 10: per permitted cell ``dV = alpha_g V - sum_b V_b``; an excess is taken from the cell's
   bubbles in equal shares (water filling where a bubble cannot give its share: it is deleted and
   the others share the rest, so Eq. 1 holds exactly); a deficit of at least ``min_volume``
   spawns one bubble at a uniformly random point of the cell, drawn from the model's one
   generator in cell order;
3. volumes are updated, deleted bubbles dropped, new ones added; ``eq1_residual`` is measured
   here;
4. ``advect``: bubbles move with the liquid or gas velocity, trilinearly interpolated (forward
   Euler); walls hold them, a bubble that leaves through an open face is deleted and counted
   (``Removal.OUTFLOW``), one whose step ends in a solid cell stays where it is.

Implementation (``kernels``; it changes nothing in the model): each correction works cell
by cell on the bubbles grouped by a stable counting sort on the cell that the last advection
recorded, so a cell's sum runs over its bubbles in their order in the arrays; a deleted bubble's
slot is reused by a spawned one (both in cell order) or left as a hole, and at the end of every
frame the holes are dropped and the bubbles ordered by cell, which keeps the arrays close to
cell order (memory locality). Float sums never depend on how the work is split, so results do
not depend on the number of threads.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass
from enum import IntEnum, StrEnum

import numba
import numpy as np

from vfbubbles.core.frames import FrameError, GridFrame, UniformGrid
from vfbubbles.models import base
from vfbubbles.models.base import HYSTERESIS_BAND, Correction, FrameResult, StepCounts, drive
from vfbubbles.models.bubbles import Bubbles
from vfbubbles.models.eulerian import kernels as k
from vfbubbles.models.eulerian.simd import simd_default
from vfbubbles.models.size_law import (
    DEFAULT_MEDIAN_DIAMETER,
    DEFAULT_SPREAD,
    SizeLaw,
    check_law,
    growth_cap,
    split,
)
from vfbubbles.models.time_steps import AUTO, grid_moves, steps_for

__all__ = [
    "CellFields", "Correction", "EulerianBubbleModel", "EulerianParams", "Removal", "VelocitySource",
    "blend_fields", "eq1_residual", "resolve_velocity", "run_eulerian",
]  # fmt: skip

#: Default ``min_volume``, as a fraction of the cell volume (see ``EulerianParams``).
DEFAULT_MIN_VOLUME_FRACTION = 1e-4
#: Floor of the spawn threshold, as a fraction of the cell volume: below it, a deficit is
#: rounding noise of ``dV`` and spawns nothing, even with ``min_volume = 0``.
SPAWN_FLOOR_FRACTION = 1e-12
#: Rows of the work arrays before the first bubbles come.
INITIAL_ROWS = 1024
#: Growth factor of the work arrays when they are too small (as ``Bubbles.reserve``).
GROWTH = 1.5
#: Checkpoint key of the cells the persistent correction holds medium (hysteresis state).
CELL_MEDIUM = "cell_medium"
#: Work chunks of cells per thread in the correction: more than one, so that a thread whose
#: chunk holds fewer bubbles takes another (the results do not depend on the split).
CHUNKS_PER_THREAD = 2


class VelocitySource(StrEnum):
    """Which velocity advects the bubbles."""

    AUTO = "auto"  # the gas velocity where the data has one, else the liquid velocity
    LIQUID = "liquid"
    GAS = "gas"


class Removal(IntEnum):
    """Why a bubble was deleted (the integer is the kernels' status code)."""

    VOLUME = k.DEL_VOLUME  # its volume reached zero (dissolved / absorbed)
    REGION = k.DEL_REGION  # its cell has c_g >= theta2 (popped at the surface)
    OUTFLOW = k.DEL_OUTFLOW  # it left the domain through an open face
    SOLID = k.DEL_SOLID  # its cell is solid
    MERGED = k.DEL_MERGED  # it merged into the medium bubble of its cell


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
        substeps: Secondary steps per stored frame: a count (5, as the paper's Fig. 6), or
            ``"auto"``: per frame interval, enough that no bubble moves more than a cell per
            step (``models.time_steps``).
        min_volume: Smallest bubble spawned, m^3. None means ``1e-4`` of the cell volume, a bubble
            about 6% of a cell across, below what a renderer shows at the grid's resolution.
            Smaller deficits are not spawned; they are not lost either: the deficit is recomputed
            from the gas field every step, so it stays in its cell until it reaches ``min_volume``
            and then one bubble carries all of it. Each permitted cell is thus short by less than
            ``min_volume``, which bounds ``eq1_residual`` by ``min_volume * cells / gas volume``.
            0 spawns every positive deficit and makes Eq. 1 hold to rounding.
        seed: Seed of the one random generator behind every spawn position.
        correction: ``"paper"``: Eq. 10 as the paper has it (an excess taken in equal shares,
            deleting the bubbles that cannot pay; a deficit spawns a new bubble), so bubbles that
            cross cells are replaced often. ``"persistent"``: a change of a cell's gas goes to the
            bubbles already there, weighted by volume; only a cell without bubbles spawns; a
            medium cell's bubbles merge into its largest, which keeps its id. Both hold Eq. 1 on
            every cell.
        size_law: ``"none"`` (the paper: a deficit spawns one bubble of its volume) or
            ``"lognormal"``: a deficit is split into bubbles whose diameters are drawn from a
            log-normal law (``models.size_law``), the last one taking what is left.
        bubble_diameter: The law's median diameter, m, where the source has no diameter field
            (``GridFrame.cell_diameter``, OpenFOAM's ``d.<gas>``). 3 mm: the air bubbles of
            OpenFOAM's bubbleColumn tutorials.
        diameter_spread: The law's sigma of ``ln d``. 0.35: a choice (no measurement behind it).
    """

    theta1: float = 0.3
    theta2: float = 0.1
    velocity: VelocitySource = VelocitySource.AUTO
    substeps: int | str = 5
    min_volume: float | None = None
    seed: int = 0
    correction: Correction = Correction.PAPER
    size_law: SizeLaw = SizeLaw.NONE
    bubble_diameter: float = DEFAULT_MEDIAN_DIAMETER
    diameter_spread: float = DEFAULT_SPREAD

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "velocity", base.parse_enum(VelocitySource, self.velocity, "velocity")
        )
        object.__setattr__(
            self, "correction", base.parse_enum(Correction, self.correction, "correction")
        )
        object.__setattr__(self, "size_law", base.parse_enum(SizeLaw, self.size_law, "size_law"))
        base.check_model_params(self.theta1, self.theta2, self.substeps, self.min_volume)
        check_law(self.bubble_diameter, self.diameter_spread)

    def resolved_min_volume(self, grid: UniformGrid) -> float:
        """``min_volume`` in m^3, with the default applied for ``grid``."""
        if self.min_volume is None:
            return DEFAULT_MIN_VOLUME_FRACTION * grid.cell_volume
        return float(self.min_volume)

    def to_dict(self) -> dict:
        """Plain form for metadata."""
        d = asdict(self)
        d["velocity"] = str(self.velocity)
        d["correction"] = str(self.correction)
        d["size_law"] = str(self.size_law)
        return d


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
        cell_u: Advecting velocity, (nx, ny, nz, 3) float64, m/s (a view of ``cell_u4``).
        cell_u4: The same velocity padded to four columns, (n_cells, 4) float64, m/s, as the
            advection kernel reads it.
        cell_diameter: The source's bubble diameter, (n_cells,) float64, m, or None.
    """

    time: float
    cell_alpha: np.ndarray
    cell_gas_volume: np.ndarray
    cell_permitted: np.ndarray
    cell_kind: np.ndarray
    cell_solid: np.ndarray
    cell_u: np.ndarray
    cell_u4: np.ndarray
    cell_diameter: np.ndarray | None = None


#: ``kernels.correct_cells``' cap for no size law: none.
_NO_CAP = np.zeros(0)


def _flat(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).reshape(-1)


def _flat_solid(f: GridFrame, n_cells: int) -> np.ndarray:
    if f.cell_solid is None:
        return np.zeros(n_cells, bool)
    return np.ascontiguousarray(f.cell_solid, dtype=bool).reshape(-1)


def blend_fields(
    a: GridFrame, b: GridFrame, s: float, grid: UniformGrid, params: EulerianParams, use_gas: bool
) -> CellFields:
    """Fields at ``(1 - s) a + s b`` (linear in time); a cell solid in either frame is solid.

    With ``s == 0`` the fields are those of ``a``. The categories are those of
    ``categories.categorize`` on the blended ``alpha_g`` and ``c_g``.
    """
    n = grid.n_cells
    s = float(s)
    ua = a.cell_u_gas if use_gas else a.cell_u_liquid
    ub = b.cell_u_gas if use_gas else b.cell_u_liquid
    a_solid = _flat_solid(a, n)
    a_u = _flat(ua).reshape(n, 3)
    if s == 0.0:
        b_alpha, b_c_g, b_solid, b_u = _flat(a.cell_alpha_g), _flat(a.cell_c_g), a_solid, a_u
    else:
        b_alpha, b_c_g, b_solid, b_u = (
            _flat(b.cell_alpha_g), _flat(b.cell_c_g), _flat_solid(b, n), _flat(ub).reshape(n, 3)
        )  # fmt: skip
    u4 = np.empty((n, 4))
    f = CellFields(
        time=(1.0 - s) * a.time + s * b.time,
        cell_alpha=np.empty(n),
        cell_gas_volume=np.empty(n),
        cell_permitted=np.empty(n, bool),
        cell_kind=np.empty(n, np.int8),
        cell_solid=np.empty(n, bool),
        cell_u=u4[:, :3].reshape(*grid.shape, 3),
        cell_u4=u4,
    )
    k.blend_fields(
        s, _flat(a.cell_alpha_g), b_alpha, _flat(a.cell_c_g), b_c_g, a_solid, b_solid, a_u, b_u,
        params.theta1, params.theta2, grid.cell_volume, f.cell_alpha, f.cell_gas_volume,
        f.cell_kind, f.cell_permitted, f.cell_solid, u4,
    )  # fmt: skip
    if a.cell_diameter is not None:
        d = _flat(a.cell_diameter)
        if s != 0.0 and b.cell_diameter is not None:
            d = (1.0 - s) * d + s * _flat(b.cell_diameter)
        f.cell_diameter = d
    return f


def hysteresis_categories(
    f: CellFields, medium_before: np.ndarray | None, theta1: float
) -> tuple[np.ndarray, np.ndarray]:
    """The cells' categories with hysteresis at ``theta1`` (:data:`HYSTERESIS_BAND`).

    Args:
        f: The fields (their plain categories ``cell_kind`` and gas fraction ``cell_alpha``).
        medium_before: Which cells the previous correction held medium, (n_cells,) bool; None
            at the first correction (the plain categories then).
        theta1: The small / medium threshold.

    Returns:
        ``(kind, medium)``: the categories, (n_cells,) int8, and the cells held medium now.
    """
    if medium_before is None:
        return f.cell_kind, f.cell_kind == k.MEDIUM
    a = f.cell_alpha
    medium = np.where(medium_before, a >= theta1 * (1 - HYSTERESIS_BAND),
                      a >= theta1 * (1 + HYSTERESIS_BAND))  # fmt: skip
    kind = f.cell_kind.copy()
    two = kind != k.LARGE
    kind[two] = np.where(medium[two], k.MEDIUM, k.SMALL)
    return kind, medium & two


def median_diameter(f: CellFields, default: float) -> np.ndarray:
    """The size law's median diameter per cell, m: the source's (``cell_diameter``) where it
    gives a positive one, else ``default``."""
    if f.cell_diameter is None:
        return np.full(f.cell_alpha.shape[0], default)
    d = f.cell_diameter
    return np.where(np.isfinite(d) & (d > 0), d, default)


def law_sizes(params: EulerianParams, f: CellFields) -> tuple[np.ndarray | None, np.ndarray]:
    """The size law's median diameter per cell (m; None without a law) and the persistent
    correction's growth cap per cell (m^3, ``size_law.growth_cap``; empty for none)."""
    if params.size_law is not SizeLaw.LOGNORMAL:
        return None, _NO_CAP
    d50 = median_diameter(f, params.bubble_diameter)
    if params.correction is not Correction.PERSISTENT:
        return d50, _NO_CAP
    return d50, growth_cap(d50, params.diameter_spread)


def eq1_residual(cell_bubble_volume: np.ndarray, fields: CellFields) -> float:
    """``sum |sum_b V_b - alpha_g V| / sum alpha_g V`` over the cells that may hold bubbles."""
    r, _ = k.eq1_residual(cell_bubble_volume, fields.cell_gas_volume, fields.cell_permitted)
    return float(r)


def _grown(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` if it holds at least ``n`` rows, else a new array with room to spare."""
    if a.shape[0] >= n:
        return a
    return np.empty((max(n, int(GROWTH * a.shape[0]) + 1), *a.shape[1:]), a.dtype)


class EulerianBubbleModel:
    """The secondary simulation of Sec. 4.2 on one grid. State: the bubbles and the random generator.

    A ``models.base.BubbleModel``: :meth:`advance` takes it from stored frame to stored frame
    (:func:`run_eulerian` loops over it), :meth:`begin_at`, :meth:`state` and :meth:`restore`
    resume it. For custom loops use :meth:`correct` and :meth:`advect` directly.

    Within a frame, deleted bubbles stay in the arrays as holes (status other than 0) until new
    ones take their slots; :attr:`bubbles` and :meth:`advance` drop the holes and order the
    bubbles by cell (see ``kernels``).

    Args:
        grid: The grid all frames live on.
        params: Model parameters.
        simd: Whether the advection uses its vector code (``simd``); False for scalar code only.
            The results are the same bit for bit. None: ``simd.simd_default()`` (on unless the
            environment has ``VFBUBBLES_SIMD=0``).
    """

    name = "eulerian"

    def __init__(self, grid: UniformGrid, params: EulerianParams, simd: bool | None = None) -> None:
        self.grid = grid
        self.params = params
        self.simd = simd_default() if simd is None else bool(simd)
        self.min_volume = max(
            params.resolved_min_volume(grid), SPAWN_FLOOR_FRACTION * grid.cell_volume
        )
        self.on_step: Callable[[CellFields, float], None] | None = None
        self._frames = _FrameCursor()
        self._bubbles = Bubbles.empty()
        self._spare = Bubbles.empty()  # target of the per-frame sort, then swapped in
        self._cells_valid = True  # bubble_cell holds the cell of every live bubble
        self._runs_valid = False  # _perm and _cell_start are the cell runs of the live bubbles
        self._counted: np.ndarray | None = None  # part bounds for which _part_count is valid
        self._has_dead = False  # some bubble in the arrays has a status other than 0
        self.rng = np.random.default_rng(params.seed)
        self._medium: np.ndarray | None = None  # persistent correction: medium cells, (n_cells,)
        self._origin = grid.origin.copy()
        self._dx = grid.cell_size.copy()
        self._inv_dx = 1.0 / grid.cell_size
        self._shape = np.asarray(grid.shape, dtype=np.int64)
        self._open = grid.open_faces
        n_cells = grid.n_cells
        threads = max(1, numba.get_num_threads())
        # Work splits (the results do not depend on them): chunks of cells, parts of the arrays.
        self._n_chunks = min(CHUNKS_PER_THREAD * threads, n_cells)
        self._part_count = np.zeros((threads, n_cells), np.int32)
        self._cell_start = np.zeros(n_cells + 1, np.int64)
        self._perm = np.zeros(INITIAL_ROWS, np.int32)
        self._holes = np.zeros(INITIAL_ROWS, np.int32)
        self._scaled = np.zeros(INITIAL_ROWS)
        self._work = np.zeros(INITIAL_ROWS)
        self._uniform = np.zeros((INITIAL_ROWS, 3))
        self._share = np.zeros(n_cells)
        self._spawn = np.zeros(n_cells)
        self._cell_count = np.zeros(n_cells, np.int32)  # persistent: bubbles per cell (fill_holes)
        # per chunk: spawned, deleted as volume, region, solid, merged (``correct_cells``)
        self._chunk_out = np.zeros((self._n_chunks, 5), np.int64)
        self._cell_volume = np.zeros(n_cells)  # bubble volume per cell, as of the last sort
        self._kind_counts = (0, 0)  # small, medium, as of the last sort
        self._all_permitted = np.ones(n_cells, bool)

    def advance(self, index: int, frame: GridFrame, copy: bool = True) -> FrameResult:
        """Take the bubbles to stored frame ``index`` and return them with the frame's statistics.

        The first frame (after construction or :meth:`start`) spawns the bubbles by one
        correction, without advection. Each later frame ``f`` takes ``params.substeps`` substeps
        of ``(t_f - t_{f-1}) / substeps`` from the previous one, each a correction at its start
        time followed by advection, so the bubbles stand where the last advection left them, at
        ``t_f``; those that it carried into a cell of ``t_f`` that permits no bubble are deleted
        first (counted in ``deleted_region``). :attr:`on_step`, when set, is called after every
        correction with ``(fields, eq1_residual)`` of that step.

        Args:
            index: Frame index in the source sequence.
            frame: The frame, on this model's grid, later in time than the previous one.
            copy: Whether ``FrameResult.bubbles`` holds copies. With False they are views into
                the model's arrays, valid only until the next call (for a caller that writes each
                frame before going on); it saves a copy of every bubble per frame.
        """
        cur = self._frames
        if cur.use_gas is None:
            cur.use_gas = resolve_velocity(self.params, frame, f"frame {index}")
        elif cur.use_gas and frame.cell_u_gas is None:
            raise FrameError(f"frame {index}: field cell_u_gas is missing (earlier frames had it)")
        counts = StepCounts()
        if cur.prev is None:
            end = self._spawn_first(frame, counts)
        else:
            end = self._substeps(index, frame, counts)
        stats = self._stats(index, end, counts, frame.clipped_cells)
        cur.prev = (index, frame)
        cur.prev_end = end
        return FrameResult(index, frame.time, self._bubbles.view(copy), stats)

    def start(self) -> None:
        """Make the next :meth:`advance` a first frame: it spawns at its frame without advection
        (the bubbles the model holds stay and are corrected there)."""
        self._frames = _FrameCursor()
        self._medium = None

    def begin_at(self, index: int, frame: GridFrame) -> None:
        """Resume: the (restored) bubbles stand at frame ``index``; the next :meth:`advance` takes
        the substeps from there."""
        self._frames = _FrameCursor(prev=(index, frame))

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """Checkpoint: the live bubbles' arrays (``Bubbles.state_arrays``) and ``{"next_id",
        "rng"}`` (the random generator's state), plain JSON; restoring them with
        :meth:`restore` and going on from the same frame gives the same bubbles as a run that
        never stopped."""
        # Between frames there are no holes: read the arrays as they are, without the
        # invalidation of the ``bubbles`` property (which allows for a caller moving them).
        b = self.bubbles if self._has_dead else self._bubbles
        arrays = b.state_arrays()
        if self._medium is not None:  # the persistent correction's categories (hysteresis)
            arrays[CELL_MEDIUM] = self._medium.copy()
        return arrays, {"next_id": b.next_id, "rng": self.rng.bit_generator.state}

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Load a checkpoint written by :meth:`state`."""
        arrays = dict(arrays)
        medium = arrays.pop(CELL_MEDIUM, None)
        self._medium = None if medium is None else np.asarray(medium, bool).copy()
        self.bubbles = Bubbles.from_state_arrays(arrays, meta["next_id"])
        self.rng.bit_generator.state = meta["rng"]

    def _blend(self, a: GridFrame, b: GridFrame, s: float) -> CellFields:
        return blend_fields(a, b, s, self.grid, self.params, self._frames.use_gas)

    def _spawn_first(self, frame: GridFrame, counts: StepCounts) -> CellFields:
        """The first frame: one correction at its fields, no advection; returns the fields."""
        end = self._blend(frame, frame, 0.0)
        self.correct(end, counts)
        if self.on_step:
            self.on_step(end, counts.eq1_residual)
        _count_popped(counts, self._settle(None))
        return end

    def _substeps(self, index: int, frame: GridFrame, counts: StepCounts) -> CellFields:
        """The substeps from the previous frame to ``frame``; returns the fields of ``frame``."""
        p_index, p_frame = self._frames.prev
        if not frame.time > p_frame.time:
            raise FrameError(
                f"frame {index}: time {frame.time} s is not after frame {p_index} "
                f"({p_frame.time} s); frames must be in increasing time"
            )
        n = step_count(self.params, self.grid, self._frames.use_gas, p_frame, frame)
        counts.substeps = n
        dt = (frame.time - p_frame.time) / n
        for j in range(n):
            if j == 0 and self._frames.prev_end is not None:
                f = self._frames.prev_end  # the blend at s = 0 is the previous frame's own fields
            else:
                f = self._blend(p_frame, frame, j / n)
            step = StepCounts()
            self.correct(f, step)
            if self.on_step:
                self.on_step(f, step.eq1_residual)
            self.advect(f, dt, step, velocity=j == n - 1)
            _accumulate(counts, step)
        end = self._blend(frame, frame, 0.0)
        # Bubbles that the last advection carried into the gas region or onto a solid pop now,
        # as the next correction would delete them, so no written bubble stands where none may.
        _count_popped(counts, self._settle(end.cell_permitted))
        if self.params.correction is Correction.PERSISTENT:
            # the written bubbles hold Eq. 1 where they are written, with the frame's categories
            # (the next frame's first correction, at the same fields, then changes nothing)
            step = StepCounts()
            self.correct(end, step)
            _accumulate(counts, step)
            self._settle(None)
        return end

    def _stats(
        self, index: int, f: CellFields, counts: StepCounts, clipped_cells: int
    ) -> dict[str, float | int]:
        """The ``stats.csv`` row of a frame, right after :meth:`_settle`."""
        b = self._bubbles
        residual, gas = k.eq1_residual(self._cell_volume, f.cell_gas_volume, f.cell_permitted)
        n_small, n_medium = self._kind_counts
        small = b.bubble_kind[: b.n] == k.SMALL
        small_cells = f.cell_permitted & (f.cell_kind == k.SMALL)
        if self._medium is not None:  # persistent: the categories its correction used
            small_cells = f.cell_permitted & (f.cell_kind != k.LARGE) & ~self._medium
        return base.stats_row(
            index, f.time, n_small, n_medium, float(b.bubble_volume[: b.n].sum()), float(gas),
            float(residual), counts, float(b.bubble_volume[: b.n][small].sum()),
            float(f.cell_gas_volume[small_cells].sum()),
            base.median_age(f.time, b.bubble_birth[: b.n], b.bubble_kind[: b.n]), clipped_cells,
        )  # fmt: skip

    @property
    def bubbles(self) -> Bubbles:
        """The live bubbles.

        Between frames (as :func:`run_eulerian` leaves the model) this is the model's own state.
        Within a frame, after a :meth:`correct` or :meth:`advect` that deleted bubbles, it is a
        copy without them (the model keeps their slots for reuse), so reading it never changes
        what the model computes next. Fetch it again after stepping.
        """
        b = self._bubbles
        if self._has_dead:
            live = b.bubble_status[: b.n] == k.ALIVE
            arrays = {name: a[live] for name, a in b.state_arrays().items()}
            return Bubbles.from_state_arrays(arrays, b.next_id)
        self._cells_valid = False  # the caller may move them
        self._runs_valid = False
        self._counted = None
        return b

    @bubbles.setter
    def bubbles(self, b: Bubbles) -> None:
        b.bubble_status[: b.n] = k.ALIVE
        self._bubbles = b
        self._cells_valid = False
        self._runs_valid = False
        self._counted = None
        self._has_dead = False

    def _parts(self, n: int) -> np.ndarray:
        parts = self._part_count.shape[0]
        return (n * np.arange(parts + 1)) // parts

    def _runs(self, permitted: np.ndarray | None) -> tuple[int, int]:
        """Bucket the live bubbles by cell (see ``bucket_by_cell``); ``(n_live, n_popped)``."""
        b = self._bubbles
        if not self._cells_valid:
            k.locate(b.n, b.bubble_x, self._origin, self._inv_dx, self._shape, b.bubble_cell)
            self._cells_valid = True
            self._counted = None
        self._perm = _grown(self._perm, b.n)
        check = permitted is not None
        counted = self._counted is not None
        bounds = self._counted if counted else self._parts(b.n)
        n_live, popped = k.bucket_by_cell(
            bounds, counted, check, permitted if check else self._all_permitted, b.bubble_cell,
            b.bubble_status, self._part_count, self._cell_start, self._perm,
        )  # fmt: skip
        self._counted = None
        self._runs_valid = True
        return int(n_live), int(popped)

    def correct(self, f: CellFields, counts: StepCounts) -> np.ndarray:
        """Eq. 9, deletion, Eq. 10 and spawning at the time of ``f``.

        Returns:
            The bubble volume per cell after the correction, (n_cells,) m^3.
        """
        if not self._runs_valid:
            self._runs(None)
        b = self._bubbles
        persistent = self.params.correction is Correction.PERSISTENT
        kind = self._categories(f) if persistent else f.cell_kind
        if persistent and self._hand_over(f, kind, counts):
            self._counted = None  # the bubbles per cell changed: bucket them again
            self._runs(None)
        n = b.n
        n_live = int(self._cell_start[-1])
        n_cells = self.grid.n_cells
        n_chunks = self._n_chunks
        targets = (n_live * np.arange(n_chunks + 1)) // n_chunks
        chunk_cells = np.minimum(np.searchsorted(self._cell_start, targets), n_cells)
        chunk_cells[0], chunk_cells[-1] = 0, n_cells
        self._scaled = _grown(self._scaled, n_live)
        self._work = _grown(self._work, n_live)
        cell_after = np.empty(n_cells)
        out = self._chunk_out
        self._holes = _grown(self._holes, n_live)
        d50, cap = law_sizes(self.params, f)
        k.correct_cells(
            self._perm, self._cell_start, f.cell_alpha, kind, f.cell_gas_volume,
            f.cell_permitted, f.cell_solid, self.min_volume, persistent, cap, chunk_cells,
            b.bubble_volume, b.bubble_alpha_prev, b.bubble_kind, b.bubble_status, self._scaled,
            self._work, self._share, self._spawn, cell_after, self._holes, out,
        )  # fmt: skip
        n_spawn, n_volume, n_region, n_solid, n_merged = (int(t) for t in out.sum(axis=0))
        first = np.zeros(n_chunks, np.int64)
        np.cumsum(out[:-1, 0], out=first[1:])
        starts = self._cell_start[chunk_cells[:-1]]
        holes = np.concatenate(
            [self._holes[a : a + m] for a, m in zip(starts, out[:, 1:].sum(axis=1), strict=True)]
        )
        items = None
        if d50 is not None and n_spawn:
            items = split(self.rng, self._spawn, d50, self.params.diameter_spread,
                          self.min_volume)  # fmt: skip
            n_spawn = items[0].shape[0]
        n_new = max(0, n_spawn - holes.shape[0])
        b.reserve(n + n_new)
        self._uniform = _grown(self._uniform, n_spawn)
        uniform = self._uniform[:n_spawn]
        self.rng.random(out=uniform)  # the same numbers as rng.random((n_spawn, 3))
        if items is None:
            k.spawn(
                n, holes, chunk_cells, first, self._spawn, uniform, self._origin, self._dx,
                self._inv_dx, self._shape, f.cell_alpha, kind, b.next_id, f.time, b.bubble_x,
                b.bubble_v, b.bubble_volume, b.bubble_alpha_prev, b.bubble_id, b.bubble_birth,
                b.bubble_kind, b.bubble_cell, b.bubble_status,
            )  # fmt: skip
        else:
            k.spawn_items(
                n, holes, items[1], items[0], uniform, self._origin, self._dx, self._inv_dx,
                self._shape, f.cell_alpha, kind, b.next_id, f.time, b.bubble_x, b.bubble_v,
                b.bubble_volume, b.bubble_alpha_prev, b.bubble_id, b.bubble_birth, b.bubble_kind,
                b.bubble_cell, b.bubble_status,
            )  # fmt: skip
        b.n = n + n_new
        b.next_id += n_spawn
        self._runs_valid = False
        self._has_dead = self._has_dead or holes.shape[0] > n_spawn
        residual, _ = k.eq1_residual(cell_after, f.cell_gas_volume, f.cell_permitted)
        counts.spawned += n_spawn
        counts.deleted_volume += n_volume
        counts.deleted_region += n_region + n_solid
        counts.deleted_popped += n_region
        counts.deleted_solid += n_solid
        counts.deleted_merged += n_merged
        counts.eq1_residual = max(counts.eq1_residual, float(residual))
        return cell_after

    def _hand_over(self, f: CellFields, kind: np.ndarray, counts: StepCounts) -> int:
        """``kernels.fill_holes`` on the bucketed bubbles; returns (and counts) those moved."""
        b = self._bubbles
        moved = int(k.fill_holes(
            self._perm, self._cell_start, kind, f.cell_gas_volume, f.cell_permitted,
            self.min_volume, self._shape, self._origin, self._dx, b.bubble_x, b.bubble_cell,
            b.bubble_volume, self._cell_count,
        ))  # fmt: skip
        counts.handed_over += moved
        return moved

    def _categories(self, f: CellFields) -> np.ndarray:
        """The cells' categories with hysteresis (:func:`hysteresis_categories`), from those of
        the previous correction; updates them."""
        kind, self._medium = hysteresis_categories(f, self._medium, self.params.theta1)
        return kind

    def advect(self, f: CellFields, dt: float, counts: StepCounts, velocity: bool = True) -> None:
        """Move the bubbles for ``dt`` seconds with the velocity of ``f``.

        Args:
            velocity: Whether to record the velocity each bubble moved with (``bubble_v``; else it
                keeps its last value). :func:`run_eulerian` asks for it in the last substep of a
                frame only, as only the written frames show it.
        """
        b = self._bubbles
        bounds = self._parts(b.n)
        out = int(
            k.advect(
                bounds, f.cell_u4, self._origin, self._inv_dx, self._shape, self._open,
                f.cell_solid, float(dt), bool(velocity), b.bubble_x, b.bubble_v, b.bubble_cell,
                b.bubble_status, self._part_count, self.simd,
            )
        )  # fmt: skip
        self._cells_valid = True  # every live bubble has its new cell
        self._runs_valid = False
        self._counted = bounds  # _part_count counts the bubbles per part and cell
        self._has_dead = self._has_dead or out > 0
        counts.deleted_outflow += out

    def remove_forbidden(self, f: CellFields, counts: StepCounts) -> None:
        """Delete bubbles that stand in cells of ``f`` that permit none (they popped)."""
        _count_popped(counts, self._settle(f.cell_permitted))

    def _settle(self, permitted: np.ndarray | None) -> int:
        """Drop the holes and order the bubbles by cell (and, given ``permitted``, delete those in
        cells where it is False). Sets the per-cell volume and the kind counts.

        Returns:
            The number of bubbles deleted by ``permitted``.
        """
        n_live, popped = self._runs(permitted)
        b = self._bubbles
        s = self._spare
        if s.capacity < n_live:
            s = Bubbles.empty(max(n_live, b.capacity))
        n_small, n_medium = k.gather_sorted(
            n_live, self._perm, self._cell_start,
            b.bubble_x, b.bubble_v, b.bubble_volume, b.bubble_alpha_prev, b.bubble_id,
            b.bubble_birth, b.bubble_kind, b.bubble_cell,
            s.bubble_x, s.bubble_v, s.bubble_volume, s.bubble_alpha_prev, s.bubble_id,
            s.bubble_birth, s.bubble_kind, s.bubble_cell, s.bubble_status, self._cell_volume,
        )  # fmt: skip
        s.n = n_live
        s.next_id = b.next_id
        self._bubbles, self._spare = s, b
        self._has_dead = False
        self._kind_counts = (int(n_small), int(n_medium))
        return popped

    def cell_bubble_volume(self) -> np.ndarray:
        """Bubble volume per cell with the bubbles where they are now, (n_cells,) m^3."""
        b = self._bubbles
        return k.cell_bubble_volume(
            b.n, b.bubble_x, b.bubble_volume, b.bubble_status, self._origin, self._inv_dx,
            self._shape, self.grid.n_cells,
        )  # fmt: skip


def step_count(
    params: EulerianParams, grid: UniformGrid, use_gas: bool, a: GridFrame, b: GridFrame
) -> int:
    """The substeps from frame ``a`` to the later frame ``b``: ``params.substeps``, or with
    ``"auto"`` enough that no bubble moves more than a cell per step (``models.time_steps``).

    Args:
        params: The model's parameters.
        grid: The frames' grid.
        use_gas: Whether the gas velocity advects the bubbles (else the liquid's).
        a, b: The two frames.
    """
    if params.substeps != AUTO:
        return int(params.substeps)
    u = [np.asarray(f.cell_u_gas if use_gas else f.cell_u_liquid, np.float64).reshape(-1, 3)
         for f in (a, b)]  # fmt: skip
    solid = _flat_solid(a, grid.n_cells) | _flat_solid(b, grid.n_cells)
    where = ((_flat(a.cell_alpha_g) > 0) | (_flat(b.cell_alpha_g) > 0)) & ~solid
    return steps_for(grid_moves(u[0], u[1], where, np.asarray(grid.cell_size), b.time - a.time))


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
    copy: bool = True,
) -> Iterator[FrameResult]:
    """Run the model over a frame sequence, yielding the bubbles at every stored frame.

    One :meth:`EulerianBubbleModel.advance` per frame: at the first frame the bubbles are spawned
    by one correction (no advection); between frames there are ``params.substeps`` substeps.

    Args:
        grid: The grid all frames live on.
        frames: ``(index, frame)`` pairs in time order; read lazily.
        params: Model parameters (those of ``model``, where one is given).
        on_step: Called after every correction with ``(fields, eq1_residual)`` of that step (set
            as the model's ``on_step`` for this run).
        model: A model to continue (resume); a new one when None.
        previous: With ``model``: the frame the model's bubbles stand at (resume); without it the
            first frame spawns.
        copy: Whether each ``FrameResult.bubbles`` holds copies. With False they are views into
            the model's arrays, valid only until the next frame is asked for (for a caller that
            writes each frame before going on); it saves a copy of every bubble per frame.

    Yields:
        A ``FrameResult`` per frame.
    """
    yield from drive(model or EulerianBubbleModel(grid, params), frames, on_step, previous, copy)


def _count_popped(counts: StepCounts, n: int) -> None:
    """Count ``n`` bubbles that the last advection carried into the gas region (a static solid
    holds bubbles out: advection never ends a step in it)."""
    counts.deleted_region += n
    counts.deleted_popped += n


def _accumulate(total: StepCounts, step: StepCounts) -> None:
    """Add the counts of one substep to a frame's."""
    total.spawned += step.spawned
    total.deleted_volume += step.deleted_volume
    total.deleted_region += step.deleted_region
    total.deleted_outflow += step.deleted_outflow
    total.deleted_popped += step.deleted_popped
    total.deleted_solid += step.deleted_solid
    total.deleted_merged += step.deleted_merged
    total.handed_over += step.handed_over
    total.substeps += step.substeps
    total.eq1_residual = max(total.eq1_residual, step.eq1_residual)


@dataclass
class _FrameCursor:
    """Where an :class:`EulerianBubbleModel` stands in its frame sequence.

    Attributes:
        prev: ``(index, frame)`` the bubbles stand at; None before the first frame.
        prev_end: The fields of ``prev`` at its own time, where the model computed them (the
            first substep's fields); None after a resume.
        use_gas: Whether the gas velocity advects, fixed at the first frame a run advances to.
    """

    prev: tuple[int, GridFrame] | None = None
    prev_end: CellFields | None = None
    use_gas: bool | None = None
