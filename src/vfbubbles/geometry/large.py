"""Large bubbles: the gas regions inside the liquid (paper Sec. 3.1, 4.3), found, tracked, meshed.

A sample (a cell of grid data, a particle of SPH data) is *large* when its gas mass fraction is
``c_g >= theta2`` (``core.categories``). A **large bubble** of a frame is a connected region of
large samples that lies inside the liquid, of at least ``LargeParams.min_samples`` samples:

- **grids** (:func:`grid_regions`): the 6-connected components of the large cells and the solid
  cells together; a component is inside the liquid when it holds no solid cell and touches no
  face of the domain along an axis of more than one cell (the two faces of a one-cell axis, the
  sides of 2D data, do not count). A component that reaches a domain face (the gas above the
  liquid, gas at a wall or an inlet) or an obstacle is open to the gas outside the liquid mesh:
  its boundary is part of the liquid surface's outer sheet, not a closed bubble.
- **particles** (:func:`particle_regions`): the connected components of the large particles
  linked within ``LargeParams.link`` particle spacings; a component is inside the liquid when
  the liquid particles enclose it: on voxels of one spacing, the voxels of the liquid particles
  dilated by one voxel, less the voxels of the large particles, leave empty space; a component
  is inside when some of its particles lie in empty space that is not connected to the border
  of the voxel box and none in empty space that is (the gas above the liquid, or the space
  around it).

Smaller inside regions are no resolved bubbles (sampling noise of a few gas samples): the
liquid surface fills them (``geometry.surfaces.category_surface`` on grids, the particle
surface's gas mask in ``workflow.outputs``), so every cavity of the liquid surface is one large
bubble.

**Ids** (:class:`LargeTracker`): a region keeps the id of the previous frame's region it
overlaps, counted in shared samples: particle ids on particles; on grids cells, after moving
the previous region by its mean velocity over the time between the frames (rounded to whole
cells), since a bubble may move more than its size between stored frames. Overlapping pairs are
taken greedily, the larger previous region first (a merger keeps the id of the larger), then the
larger current region (a split gives the larger part the old id); a region left without a
previous one gets the next new id. Ids start at 1 and are never reused. The tracker's state
travels in the bubble model's checkpoint, so a resumed run gives the same ids.

**Files**: ``OUT/large/frame_NNNNNN.csv`` (one row per large bubble, by id: :data:`CSV_COLUMNS`;
a header alone for a frame without one) is written with the bubbles, since ``stats.csv`` counts
them (``n_large``, ``large_volume``). ``OUT/large/frame_NNNNNN.ply`` (:func:`large_meshes`) is
written with the liquid surfaces: every large bubble's mesh is the liquid surface's cavity that
encloses its samples, the same triangles turned to face out of the gas, with the bubble's id per
vertex (``large_id``; each bubble's piece has its own vertices), all the frame's bubbles in one
file (empty without one). So the liquid surface's cavities and the large bubbles' meshes agree
exactly; a cavity that encloses no large bubble's samples (an obstacle inside the liquid) is no
large bubble.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from vfbubbles.core.frames import FrameError, GridFrame, ParticleFrame, UniformGrid
from vfbubbles.geometry.large_kernels import RAY, points_in_mesh
from vfbubbles.geometry.surfaces import component_volumes, mesh_volume, used_vertices_only

#: 6-connectivity of cells (faces shared), for ``scipy.ndimage.label``.
FACE_NEIGHBOURS = ndimage.generate_binary_structure(3, 1)
#: The columns of ``OUT/large/frame_NNNNNN.csv``: id; gas volume ``sum alpha_g V`` (m^3);
#: gas-volume-weighted centroid (m); samples (cells or particles); equivalent diameter
#: ``(6 V / pi)^(1/3)`` (m); the region's first sample (smallest flat cell index or particle
#: id), which names the region within its frame.
CSV_COLUMNS = ("id", "volume", "x", "y", "z", "n_samples", "diameter", "first_sample")
#: First header comment of a large-bubble mesh PLY.
LARGE_PLY_COMMENT = "vfbubbles large bubbles"


@dataclass(frozen=True)
class LargeParams:
    """How large bubbles are found.

    Attributes:
        min_samples: Fewest samples (cells or particles) of a large bubble, >= 1; smaller gas
            regions inside the liquid are filled by the liquid surface (the issue's figure
            counts regions of at least 8 particle volumes).
        link: Particles only: two large particles closer than this many particle spacings
            (``cbrt`` of the median particle volume) belong to the same region, > 0 (1.5 links
            a lattice's face and edge neighbours but not particles across one liquid particle).
    """

    min_samples: int = 8
    link: float = 1.5

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field out of range."""
        if not (isinstance(self.min_samples, int | np.integer) and self.min_samples >= 1):
            raise ValueError(f"large min_samples = {self.min_samples}: expected an integer >= 1")
        if not (self.link > 0 and math.isfinite(self.link)):
            raise ValueError(f"large link = {self.link}: expected > 0 particle spacings")

    def to_dict(self) -> dict:
        """As ``run.json`` records it."""
        return {"min_samples": int(self.min_samples), "link": float(self.link)}


@dataclass
class Regions:
    """The large bubbles of one frame, in their canonical order (by first sample).

    Attributes:
        samples: The regions' samples one after the other, each region's sorted: flat cell
            indices (C order) on grids, particle ids on particles, (s,) int64.
        offsets: Region ``r`` holds ``samples[offsets[r]:offsets[r + 1]]``, (R + 1,) int64.
        volume: Gas volume ``sum alpha_g V``, (R,) float64, m^3.
        centroid: Gas-volume-weighted centre, (R, 3) float64, m.
        velocity: Gas-volume-weighted mean velocity, (R, 3) float64, m/s.
        filled: Samples of the inside regions smaller than ``min_samples``: a (nx, ny, nz) bool
            mask of cells on grids, an (n,) bool mask of particles on particles.
        points: One point per region strictly inside its gas (grids: the first cell's centre),
            or the region's particles (particles), with ``point_region`` their region, m.
        point_region: Region of each of ``points``, int64.
        point_weight: Gas volume of each of ``points`` (particles), or the region's (grids),
            m^3.
    """

    samples: np.ndarray
    offsets: np.ndarray
    volume: np.ndarray
    centroid: np.ndarray
    velocity: np.ndarray
    filled: np.ndarray
    points: np.ndarray
    point_region: np.ndarray
    point_weight: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.offsets.size - 1)

    @property
    def n_samples(self) -> np.ndarray:
        """Samples per region, (R,) int64."""
        return np.diff(self.offsets)

    @property
    def first_sample(self) -> np.ndarray:
        """Each region's first (smallest) sample key, (R,) int64."""
        return self.samples[self.offsets[:-1]] if len(self) else np.zeros(0, np.int64)


def _regions_from_labels(
    labels: np.ndarray, keys: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples grouped by region: ``labels`` (region 0..n-1 per sample, -1 for none) and
    ``keys`` (sample keys) -> ``(samples, offsets, order)``, ``order`` the sample positions in
    the order of ``samples``; each region's keys sorted."""
    keep = np.flatnonzero(labels >= 0)
    order = keep[np.lexsort((keys[keep], labels[keep]))]
    counts = np.bincount(labels[keep], minlength=n)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return keys[order].astype(np.int64), offsets, order


def _weighted(
    region: np.ndarray, weight: np.ndarray, values: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per region: the sum of ``weight`` and the ``weight``-weighted mean of ``values`` (m, 3)
    (the plain mean where the weights sum to 0)."""
    total = np.bincount(region, weights=weight, minlength=n)
    count = np.bincount(region, minlength=n).astype(np.float64)
    mean = np.empty((n, 3))
    for d in range(3):
        s = np.bincount(region, weights=weight * values[:, d], minlength=n)
        plain = np.bincount(region, weights=values[:, d], minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean[:, d] = np.where(total > 0, s / np.where(total > 0, total, 1), plain / count)
    return total, mean


def grid_regions(
    grid: UniformGrid,
    frame: GridFrame,
    theta2: float,
    params: LargeParams | None = None,
) -> Regions:
    """The large bubbles of a grid frame (rule in the module docstring).

    Args:
        grid: The frame's grid.
        frame: The frame (``cell_alpha_g``, ``cell_c_g``, ``cell_solid``, velocities).
        theta2: Gas mass fraction at and above which a cell is large.
        params: How regions are found (default :class:`LargeParams`).

    Returns:
        The regions; ``points`` one per region, the centre of its first cell.
    """
    p = LargeParams() if params is None else params
    p.validate()
    shape = grid.shape
    large = np.asarray(frame.cell_c_g) >= theta2
    solid = np.zeros(shape, bool) if frame.cell_solid is None else np.asarray(frame.cell_solid)
    labels, n = ndimage.label(large | solid, structure=FACE_NEIGHBOURS)
    # ndimage numbers components by their first cell in C order: the canonical order
    open_ = np.zeros(n + 1, bool)
    open_[0] = True
    for axis, size in enumerate(shape):
        if size > 1:
            open_[np.take(labels, 0, axis=axis)] = True
            open_[np.take(labels, size - 1, axis=axis)] = True
    open_[labels[solid]] = True
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    inside = ~open_
    kept = inside & (sizes >= p.min_samples)
    filled = (inside & ~kept)[labels]
    new = np.full(n + 1, -1, np.int64)
    new[kept] = np.arange(int(kept.sum()))
    nr = int(kept.sum())
    flat = new[labels.ravel()]
    samples, offsets, order = _regions_from_labels(flat, np.arange(flat.size), nr)
    alpha = np.asarray(frame.cell_alpha_g, dtype=np.float64).ravel()[order]
    centres = (
        grid.origin + (np.stack(np.unravel_index(order, shape), axis=1) + 0.5) * grid.cell_size
    )
    region = flat[order]
    volume, centroid = _weighted(region, alpha * grid.cell_volume, centres, nr)
    # the gas moves the bubble (its own velocity where the source has one)
    u_cells = frame.cell_u_liquid if frame.cell_u_gas is None else frame.cell_u_gas
    u = np.asarray(u_cells, dtype=np.float64).reshape(-1, 3)[order]
    _, velocity = _weighted(region, alpha, u, nr)
    first = samples[offsets[:-1]] if nr else np.zeros(0, np.int64)
    points = grid.origin + (np.stack(np.unravel_index(first, shape), axis=1).reshape(-1, 3)
                            + 0.5) * grid.cell_size  # fmt: skip
    return Regions(samples, offsets, volume, centroid, velocity, filled, points,
                   np.arange(nr, dtype=np.int64), volume.copy())  # fmt: skip


def particle_spacing(volume: np.ndarray) -> float:
    """The particle spacing of a frame, ``cbrt`` of the median particle volume, m (as the
    liquid surface's, ``workflow.outputs.frame_surface``)."""
    return float(np.cbrt(np.median(volume))) if len(volume) else 0.0


def enclosed_particles(x: np.ndarray, liquid: np.ndarray, spacing: float) -> np.ndarray:
    """Where each particle lies in the empty space of the liquid's voxels (module docstring).

    Args:
        x: Particle positions, (n, 3), m.
        liquid: Which particles are liquid (``c_g < theta2``), (n,) bool.
        spacing: Particle spacing, m (the voxel size).

    Returns:
        (n,) int8: 1 in empty space enclosed by the liquid, -1 in empty space connected to the
        border of the voxel box, 0 in a liquid voxel (dilated by one voxel; liquid particles
        only: a voxel with a particle that is not liquid is empty).
    """
    x = np.asarray(x, dtype=np.float64)
    state = np.zeros(x.shape[0], np.int8)
    if x.shape[0] == 0:
        return state
    lo = x.min(axis=0) - 2.0 * spacing
    cell = np.floor((x - lo) / spacing).astype(np.int64)
    dims = cell.max(axis=0) + 3
    if float(np.prod(dims.astype(np.float64))) > 1 << 28:
        raise FrameError(f"large bubbles: a voxel box of {tuple(dims)} voxels is too large")
    occupied = np.zeros(tuple(dims), bool)
    lc = cell[liquid]
    occupied[lc[:, 0], lc[:, 1], lc[:, 2]] = True
    # one voxel of dilation closes the gaps of an irregular particle set (a voxel of one
    # spacing holds about one particle); the voxels of the other particles stay empty, so that
    # a pocket of a few gas particles is not covered by the liquid around it
    occupied = ndimage.binary_dilation(occupied, np.ones((3, 3, 3), bool))
    gc = cell[~liquid]
    occupied[gc[:, 0], gc[:, 1], gc[:, 2]] = False
    empty, _ = ndimage.label(~occupied, structure=FACE_NEIGHBOURS)
    border = np.zeros(int(empty.max()) + 1, bool)
    for axis in range(3):
        border[np.take(empty, 0, axis=axis)] = True
        border[np.take(empty, -1, axis=axis)] = True
    lab = empty[cell[:, 0], cell[:, 1], cell[:, 2]]
    state[(lab > 0) & ~border[lab]] = 1
    state[(lab > 0) & border[lab]] = -1
    return state


def particle_regions(
    frame: ParticleFrame,
    gas: int,
    gas_density: float,
    theta2: float,
    params: LargeParams | None = None,
) -> Regions:
    """The large bubbles of a particle frame (rule in the module docstring).

    Args:
        frame: The frame.
        gas: Index of the gas phase in ``frame.particle_alpha``.
        gas_density: Rest density of the gas phase, kg/m^3 (``c_g = alpha_g rho_g / rho_i``).
        theta2: Gas mass fraction at and above which a particle is large.
        params: How regions are found (default :class:`LargeParams`).

    Returns:
        The regions; ``points`` every region particle's position.
    """
    p = LargeParams() if params is None else params
    p.validate()
    x = np.asarray(frame.particle_x, dtype=np.float64)
    n = x.shape[0]
    alpha_g = np.asarray(frame.particle_alpha, dtype=np.float64)[:, gas] if n else np.zeros(0)
    c_g = alpha_g * gas_density / np.asarray(frame.particle_rest_density) if n else np.zeros(0)
    large = c_g >= theta2
    big = np.flatnonzero(large)
    ids = np.asarray(frame.particle_id, dtype=np.int64)
    empty = Regions(np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0), np.zeros((0, 3)),
                    np.zeros((0, 3)), np.zeros(n, bool), np.zeros((0, 3)),
                    np.zeros(0, np.int64))  # fmt: skip
    if big.size == 0:
        return empty
    volume = frame.particle_volume()
    spacing = particle_spacing(volume)
    pairs = cKDTree(x[big]).query_pairs(p.link * spacing, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(big.size, big.size)
    )
    nc, comp = connected_components(graph, directed=False)
    state = enclosed_particles(x, ~large, spacing)[big]
    outer = np.bincount(comp, weights=(state == -1), minlength=nc) > 0
    enclosed = np.bincount(comp, weights=(state == 1), minlength=nc) > 0
    sizes = np.bincount(comp, minlength=nc)
    inside = enclosed & ~outer
    kept = inside & (sizes >= p.min_samples)
    filled = np.zeros(n, bool)
    filled[big[(inside & ~kept)[comp]]] = True
    # canonical order: by each component's smallest particle id
    first = np.full(nc, np.iinfo(np.int64).max)
    np.minimum.at(first, comp, ids[big])
    kc = np.flatnonzero(kept)
    rank = np.full(nc, -1, np.int64)
    rank[kc[np.argsort(first[kc], kind="stable")]] = np.arange(kc.size)
    region = rank[comp]
    nr = kc.size
    samples, offsets, order = _regions_from_labels(region, ids[big], nr)
    members = big[order]
    reg = region[order]
    vol, centroid = _weighted(reg, alpha_g[members] * volume[members], x[members], nr)
    _, velocity = _weighted(reg, alpha_g[members], np.asarray(frame.particle_v)[members], nr)
    return Regions(samples, offsets, vol, centroid, velocity, filled, x[members].copy(), reg,
                   alpha_g[members] * volume[members])  # fmt: skip


# -- tracking -------------------------------------------------------------------------------


@dataclass
class TrackState:
    """What the tracker keeps of the previous frame.

    Attributes:
        next_id: The id the next new region gets.
        time: The previous frame's time, s (NaN before the first).
        ids: Its regions' ids, (R,) int64.
        samples, offsets: Its regions' samples (:class:`Regions`).
        velocity: Its regions' mean velocities, (R, 3), m/s.
    """

    next_id: int = 1
    time: float = math.nan
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    samples: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def _moved_cells(
    grid: UniformGrid, samples: np.ndarray, owner: np.ndarray, shift: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Flat cells ``samples`` moved by whole cells ``shift[owner]``; those leaving the grid are
    dropped. Returns ``(cells, owner)``."""
    idx = np.stack(np.unravel_index(samples, grid.shape), axis=1) + shift[owner]
    ok = np.all((idx >= 0) & (idx < np.asarray(grid.shape)), axis=1)
    return np.ravel_multi_index(tuple(idx[ok].T), grid.shape), owner[ok]


def overlaps(
    prev_samples: np.ndarray, prev_owner: np.ndarray, regions: Regions
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shared samples between previous regions and the current ones.

    Args:
        prev_samples: The previous regions' samples (moved, on grids), (s,) int64.
        prev_owner: The previous region of each, (s,) int64.
        regions: The current regions.

    Returns:
        ``(previous, current, count)``: every overlapping pair and its shared samples, (m,)
        int64 each, sorted by pair.
    """
    none = (np.zeros(0, np.int64),) * 3
    if regions.samples.size == 0 or prev_samples.size == 0:
        return none
    cur_owner = np.repeat(np.arange(len(regions)), regions.n_samples)
    order = np.argsort(regions.samples, kind="stable")
    keys = regions.samples[order]
    pos = np.minimum(np.searchsorted(keys, prev_samples), keys.size - 1)
    match = keys[pos] == prev_samples
    if not match.any():
        return none
    pairs = np.stack([prev_owner[match], cur_owner[order][pos[match]]], axis=1)
    uniq, count = np.unique(pairs, axis=0, return_counts=True)
    return uniq[:, 0].astype(np.int64), uniq[:, 1].astype(np.int64), count.astype(np.int64)


def assign_ids(
    prev_ids: np.ndarray,
    prev_size: np.ndarray,
    cur_size: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray, np.ndarray],
    next_id: int,
) -> tuple[np.ndarray, int]:
    """Ids of the current regions from their overlaps with the previous ones (module docstring).

    Args:
        prev_ids: The previous regions' ids, (P,) int64.
        prev_size: Their sample counts, (P,).
        cur_size: The current regions' sample counts, (R,).
        pairs: ``(previous, current, shared)`` of :func:`overlaps`.
        next_id: The first new id.

    Returns:
        ``(ids (R,) int64, next_id)``.
    """
    prev, cur, shared = pairs
    ids = np.full(cur_size.size, -1, np.int64)
    taken = np.zeros(prev_ids.size, bool)
    # larger previous first (mergers), then larger current (splits), then more shared, then
    # the smaller previous id and the current region's canonical order
    order = np.lexsort((cur, prev_ids[prev] if prev.size else prev, -shared, -cur_size[cur],
                        -prev_size[prev]))  # fmt: skip
    for j in order:
        p, c = prev[j], cur[j]
        if not taken[p] and ids[c] < 0:
            ids[c] = prev_ids[p]
            taken[p] = True
    for c in np.flatnonzero(ids < 0):  # canonical order
        ids[c] = next_id
        next_id += 1
    return ids, next_id


class LargeTracker:
    """Finds the large bubbles of each frame and gives them ids (module docstring).

    Args:
        theta2: Gas mass fraction at and above which a sample is large.
        params: How regions are found (default :class:`LargeParams`).
        grid: The grid of grid frames (None for particle frames).
        phases: The phases of particle frames (``core.phases.Phases``; None for grid frames).
    """

    def __init__(
        self, theta2: float, params: LargeParams | None = None, grid: UniformGrid | None = None,
        phases=None,
    ) -> None:  # fmt: skip
        self.theta2 = float(theta2)
        self.params = LargeParams() if params is None else params
        self.params.validate()
        self.grid = grid
        self.phases = phases
        self.track = TrackState()

    @classmethod
    def of(cls, cache, theta2: float, params: LargeParams | None = None) -> LargeTracker:
        """The tracker of the frames of a source (``io.readers.open_source``)."""
        grid = cache.grid if cache.kind == "grid" else None
        return cls(theta2, params, grid, cache.phases)

    def regions(self, frame) -> Regions:
        """The large bubbles of ``frame``, without ids."""
        if isinstance(frame, GridFrame):
            if self.grid is None:
                raise FrameError("large bubbles: a grid frame without its grid")
            return grid_regions(self.grid, frame, self.theta2, self.params)
        if self.phases is None:
            raise FrameError("large bubbles: a particle frame without its phases")
        ph = self.phases
        return particle_regions(frame, ph.gas, ph.gas_density, self.theta2, self.params)

    def advance(self, frame, time: float) -> tuple[Regions, np.ndarray]:
        """The regions of ``frame`` (at ``time``, s) and their ids; the tracker moves on."""
        regions = self.regions(frame)
        t = self.track
        prev_owner = np.repeat(np.arange(t.ids.size), np.diff(t.offsets))
        samples = t.samples
        if self.grid is not None and t.ids.size and math.isfinite(t.time):
            shift = np.rint(t.velocity * (time - t.time) / self.grid.cell_size).astype(np.int64)
            samples, prev_owner = _moved_cells(self.grid, samples, prev_owner, shift)
        pairs = overlaps(samples, prev_owner, regions)
        ids, next_id = assign_ids(t.ids, np.diff(t.offsets), regions.n_samples, pairs, t.next_id)
        self.track = TrackState(next_id, float(time), ids, regions.samples.copy(),
                                regions.offsets.copy(), regions.velocity.copy())  # fmt: skip
        return regions, ids

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """Checkpoint: arrays (names prefixed ``large_``) and plain-JSON rest."""
        t = self.track
        arrays = {"large_ids": t.ids, "large_samples": t.samples, "large_offsets": t.offsets,
                  "large_velocity": t.velocity}  # fmt: skip
        return arrays, {"next_id": int(t.next_id), "time": t.time}

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Load what :meth:`state` wrote."""
        self.track = TrackState(int(meta["next_id"]), float(meta["time"]),
                                np.asarray(arrays["large_ids"], np.int64),
                                np.asarray(arrays["large_samples"], np.int64),
                                np.asarray(arrays["large_offsets"], np.int64),
                                np.asarray(arrays["large_velocity"], np.float64).reshape(-1, 3))  # fmt: skip


# -- files ----------------------------------------------------------------------------------


def csv_bytes(regions: Regions, ids: np.ndarray) -> bytes:
    """``OUT/large/frame_NNNNNN.csv``: one row per region by id (:data:`CSV_COLUMNS`); floats
    as ``repr`` (shortest round trip), so the bytes are the same on every run."""
    buf = io.StringIO()
    buf.write(",".join(CSV_COLUMNS) + "\n")
    first = regions.first_sample
    n = regions.n_samples
    for r in np.argsort(ids, kind="stable"):
        v = float(regions.volume[r])
        d = float(np.cbrt(6.0 * v / math.pi))
        x, y, z = (float(c) for c in regions.centroid[r])
        buf.write(f"{int(ids[r])},{v!r},{x!r},{y!r},{z!r},{int(n[r])},{d!r},{int(first[r])}\n")
    return buf.getvalue().encode()


def read_csv(path) -> dict[str, np.ndarray]:
    """The columns of a large-bubble CSV file (:func:`csv_bytes`), ints as int64.

    Raises:
        FrameError: the file is not such a file (the message names it).
    """
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise FrameError(f"{path}: cannot read ({e})") from None
    if not lines or tuple(lines[0].split(",")) != CSV_COLUMNS:
        raise FrameError(f"{path}: not a large-bubble file (header {','.join(CSV_COLUMNS)})")
    try:
        rows = [[float(c) for c in line.split(",")] for line in lines[1:] if line]
        table = np.asarray(rows, dtype=np.float64).reshape(-1, len(CSV_COLUMNS))
    except ValueError as e:
        raise FrameError(f"{path}: a row is not {len(CSV_COLUMNS)} numbers ({e})") from None
    ints = {"id", "n_samples", "first_sample"}
    return {c: table[:, j].astype(np.int64) if c in ints else table[:, j]
            for j, c in enumerate(CSV_COLUMNS)}  # fmt: skip


def stats_of(regions: Regions) -> dict[str, float | int]:
    """The ``stats.csv`` columns of a frame's large bubbles: ``n_large`` and ``large_volume``
    (their gas volume, m^3)."""
    return {"n_large": len(regions), "large_volume": float(np.sum(regions.volume))}


# -- meshes ---------------------------------------------------------------------------------


def cavities(v: np.ndarray, f: np.ndarray) -> list[np.ndarray]:
    """The cavities of a closed liquid mesh: its components of negative signed volume, each as
    its face indices, in the order of their first face.

    Args:
        v: Vertices, (m, 3), m.
        f: Triangles, (k, 3), oriented with normals from the liquid into the gas.
    """
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    if f.shape[0] == 0:
        return []
    n, labels, vols = component_volumes(v, f)
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(n + 1))
    comps = [order[starts[j] : starts[j + 1]] for j in range(n)]
    comps = [c for j, c in enumerate(comps) if vols[j] < 0.0]
    return sorted(comps, key=lambda c: int(c[0]))


def enclosed(points: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Which ``points`` (n, 3) the closed mesh ``(v, f)`` encloses, (n,) bool (ray parity,
    ``large_kernels.points_in_mesh``; points outside its bounding box are outside)."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    out = np.zeros(points.shape[0], bool)
    if f.shape[0] == 0 or points.shape[0] == 0:
        return out
    used = v[np.unique(f)]
    box = np.all((points >= used.min(axis=0)) & (points <= used.max(axis=0)), axis=1)
    if box.any():
        tri = [np.ascontiguousarray(v[f[:, k]]) for k in range(3)]
        out[box] = points_in_mesh(np.ascontiguousarray(points[box]), *tri, RAY)
    return out


def cavity_owners(v: np.ndarray, f: np.ndarray, regions: Regions) -> list[tuple[np.ndarray, int]]:
    """Each cavity of a closed liquid mesh (:func:`cavities`, their order) with the region
    that has the most of its ``points`` inside it (ties: the first in canonical order), or -1
    where it encloses none (no large bubble: a void, an obstacle).

    Returns:
        ``[(face indices, region), ...]``.
    """
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    out = []
    for comp in cavities(v, f):
        inside = enclosed(regions.points, v, f[comp])
        region = -1
        if inside.any():
            count = np.bincount(regions.point_region[inside], minlength=len(regions))
            region = int(np.argmax(count))
        out.append((comp, region))
    return out


#: A particle region's cavity may miss its gas volume by this fraction before
#: :func:`fit_cavities` puts a volume-true ellipsoid in its place (the issue's tolerance).
CAVITY_TOLERANCE = 0.10
#: Icosphere subdivisions of those ellipsoids (2: 320 triangles).
ELLIPSOID_SUBDIVISIONS = 2
#: Smallest semi-axis of an ellipsoid relative to its largest (a flat or linear pocket of a
#: few particles would otherwise give a degenerate one).
ELLIPSOID_MIN_RATIO = 0.25


def gas_ellipsoid(
    points: np.ndarray, weight: np.ndarray, volume: float
) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward ellipsoid of exactly ``volume`` with the second moments of ``points``.

    Centre: the ``weight``-weighted mean; axes: the eigenvectors of the weighted covariance,
    semi-axes proportional to the square roots of its eigenvalues (at least
    :data:`ELLIPSOID_MIN_RATIO` of the largest), scaled so that the triangle mesh (not the
    smooth ellipsoid) holds ``volume``.

    Args:
        points: The region's particle positions, (n, 3), m.
        weight: Their gas volumes, (n,), m^3.
        volume: The region's gas volume, m^3 (> 0).

    Returns:
        ``(vertices (m, 3) m, faces (k, 3) int64)``, normals outward.
    """
    from vfbubbles.geometry.foam import icosphere

    w = np.asarray(weight, dtype=np.float64)
    w = w / w.sum() if w.sum() > 0 else np.full(len(points), 1.0 / len(points))
    centre = w @ points
    d = points - centre
    eigval, eigvec = np.linalg.eigh((d * w[:, None]).T @ d)
    axes = np.sqrt(np.maximum(eigval, 0.0))
    axes = np.maximum(axes, ELLIPSOID_MIN_RATIO * max(float(axes.max()), 1e-300))
    if not axes.max() > 0:  # one particle: a sphere
        axes = np.ones(3)
    u, f = icosphere(ELLIPSOID_SUBDIVISIONS)
    v = (u * axes) @ eigvec.T
    if np.linalg.det(eigvec) < 0:  # a reflection would turn the faces inward
        f = f[:, ::-1].copy()
    v *= np.cbrt(volume / mesh_volume(v, f))
    return v + centre, np.ascontiguousarray(f, dtype=np.int64)


def fit_cavities(v: np.ndarray, f: np.ndarray, regions: Regions) -> tuple[np.ndarray, np.ndarray]:
    """A particle liquid surface whose cavities hold their large bubbles' gas volumes.

    The anisotropic kernels close over a pocket of a few gas particles (its cavity is small or
    missing: a pocket of 11 particles keeps about a third of its volume). Each region whose
    cavities (those enclosing most of its particles) miss its gas volume by more than
    :data:`CAVITY_TOLERANCE` gets :func:`gas_ellipsoid` instead, turned inward as a cavity, when
    the ellipsoid lies inside the liquid (each of its vertices enclosed by the surface less those
    cavities); else its cavities stay as they are.

    Args:
        v: Vertices of the liquid surface, (m, 3), m.
        f: Its triangles, (k, 3), normals from the liquid into the gas.
        regions: The frame's large bubbles (``points``: their particles, ``point_weight``
            their gas volumes).

    Returns:
        ``(vertices, faces)`` of the surface, still closed.
    """
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    if not len(regions):
        return v, f
    owner: dict[int, list[np.ndarray]] = {r: [] for r in range(len(regions))}
    for comp, r in cavity_owners(v, f, regions):
        if r >= 0:
            owner[r].append(comp)
    drop, extra_v, extra_f = [], [], []
    base = len(v)
    for r, comps in owner.items():
        gas = float(regions.volume[r])
        have = -sum(mesh_volume(v, f[c]) for c in comps)
        if gas <= 0 or abs(have - gas) <= CAVITY_TOLERANCE * gas:
            continue
        mine = regions.point_region == r
        ev, ef = gas_ellipsoid(regions.points[mine], regions.point_weight[mine], gas)
        rest = f if not comps else np.delete(f, np.concatenate(comps), axis=0)
        if not enclosed(ev, v, rest).all():
            continue  # it would cross the liquid surface: keep the cavity
        drop.extend(comps)
        extra_v.append(ev)
        extra_f.append(ef[:, ::-1] + base)  # reversed: normals into the gas, as a cavity
        base += len(ev)
    if not extra_f:
        return v, f
    keep = np.ones(len(f), bool)
    if drop:
        keep[np.concatenate(drop)] = False
    return used_vertices_only(np.concatenate([v, *extra_v]), np.concatenate([f[keep], *extra_f]))


def without_empty_cavities(v: np.ndarray, f: np.ndarray, regions: Regions) -> np.ndarray:
    """The faces of a liquid mesh less its cavities that enclose none of the large bubbles'
    ``points`` (voids between particles with no gas in them): so that every cavity left is a
    large bubble. Returns the kept faces, (k', 3) int64 (vertices unchanged, some unused)."""
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    drop = [comp for comp, r in cavity_owners(v, f, regions) if r < 0]
    if not drop:
        return f
    keep = np.ones(f.shape[0], bool)
    keep[np.concatenate(drop)] = False
    return f[keep]


def large_meshes(
    v: np.ndarray, f: np.ndarray, regions: Regions, ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The large bubbles' meshes: the cavities of the liquid surface that enclose their samples.

    Each cavity goes to the region with the most of its ``points`` inside it (none: the cavity
    is no large bubble); its triangles are turned to face out of the gas (positive volume).

    Args:
        v: Liquid-surface vertices, (m, 3), m.
        f: Its triangles, (k, 3), normals from the liquid into the gas.
        regions: The frame's large bubbles.
        ids: Their ids, (R,) int64.

    Returns:
        ``(vertices (m', 3) m, faces (k', 3) int64, large_id per vertex (m',) int64)``, the
        bubbles by id, each with its own vertices.
    """
    v = np.asarray(v, dtype=np.float64)
    pieces: list[tuple[int, int, np.ndarray]] = []
    if len(regions):
        f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
        for j, (comp, r) in enumerate(cavity_owners(v, f, regions)):
            if r >= 0:
                pieces.append((int(ids[r]), j, f[comp]))
    pieces.sort(key=lambda t: (t[0], t[1]))
    verts, tris, owner = [], [], []
    base = 0
    for rid, _, faces in pieces:
        used, inverse = np.unique(faces, return_inverse=True)
        verts.append(v[used])
        tris.append(inverse.reshape(-1, 3)[:, ::-1] + base)  # reversed: out of the gas
        owner.append(np.full(used.size, rid, np.int64))
        base += used.size
    if not pieces:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return (np.concatenate(verts), np.ascontiguousarray(np.concatenate(tris), dtype=np.int64),
            np.concatenate(owner))  # fmt: skip
