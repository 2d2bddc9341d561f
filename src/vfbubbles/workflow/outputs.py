"""The per-frame meshes beside the bubbles: liquid surface (with large bubbles) and foam.

- ``OUT/surfaces/frame_NNNNNN.ply``: the liquid surface of the frame, a closed triangle mesh whose
  inner components are the large bubbles (Sec. 3.1, 4.3). Grid data: by default the boundary of
  the large category, ``c_g = theta2`` (``surfaces.category_surface``: every cell that may hold
  small or medium bubbles inside it); with a ``threshold``, marching cubes of the gas volume
  fraction at that level (``surfaces.liquid_surface``). Particle data: the anisotropic kernels
  of Yu and Turk 2013 on the particles that are not gas samples (``c_g < theta2``), at
  colour-field level ``threshold`` (``surfaces_sph.particle_surface``), less the cavities that
  hold no gas particle (voids of the particle sampling), and with a volume-true ellipsoid as the
  cavity of a pocket of a few gas particles that the kernels close over
  (``large.fit_cavities``). Either way the gas regions inside the
  liquid too small to be large bubbles (``geometry.large``) are filled, so every cavity of a
  particle surface is one large bubble (of a grid surface, one or an obstacle).
- ``OUT/large/frame_NNNNNN.ply``: the large bubbles' meshes, the cavities of the liquid surface
  that enclose their samples, turned to face out of the gas, with the bubble's id per vertex
  (``large_id``), made from the surface and ``OUT/large/frame_NNNNNN.csv`` (written with the
  bubbles: ``workflow.bubble_frames``); so the two agree, triangle for triangle.
- ``OUT/foam/frame_NNNNNN.ply``: bubbles in contact near the liquid surface, each its sphere
  clipped by its neighbours' radical planes (``foam.foam_mesh``), with the owning bubble's id per
  vertex (``bubble_id``: each bubble's piece has its own vertices; ``io.ply.read_mesh_ply`` gives
  it per face too). Bubbles are neither moved nor resized.
- ``OUT/vtk/``, with ``Outputs.vtk``: the bubbles, surfaces and foam of every frame as VTK
  PolyData (``vtk/<series>/frame_NNNNNN.vtp``, ``io.vtk_files``) and one collection per series
  (``vtk/<series>.pvd``) with the frame times, for ParaView and CFD tools; made from the PLY
  files, so the two agree.

Every file is written atomically and recorded, with its checksum, in the run folder's manifest
(``io.runfolder.Manifest``); with ``resume=True`` a frame whose file the manifest records and
whose bytes match is kept, and any other is made again.
:func:`timed_outputs` runs these stages and the USD stage for a run folder whose bubbles are
written, each timed and with its progress bar (:func:`stage`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FrameError, GridFrame, ParticleFrame
from vfbubbles.geometry.large import (
    LARGE_PLY_COMMENT,
    LargeParams,
    LargeTracker,
    fit_cavities,
    large_meshes,
    read_csv,
    without_empty_cavities,
)
from vfbubbles.io import runfolder as rf
from vfbubbles.io import vtk_files
from vfbubbles.io.ply import (
    LARGE_ID_FIELD,
    atomic_write_bytes,
    face_fields_with_pieces,
    read_bubbles_ply,
    read_mesh_ply,
    read_mesh_ply_all,
    read_ply_time,
    vertex_field_from_faces,
    write_mesh_ply,
)
from vfbubbles.viz.camera import Camera
from vfbubbles.workflow.scene import Outputs

log = logging.getLogger("vfbubbles")

#: A stage's progress callback: ``(done, total)``.
Progress = Callable[[int, int], None]
#: Up axes a USD stage can declare (``io.usd_scene.STAGE_UP_AXES``, which needs usd-core).
STAGE_UP_AXES = ("y", "z")
#: The USD stage's up axis unless asked otherwise: Blender's (which also converts from Y).
DEFAULT_STAGE_UP = "z"


def frame_surface(
    cache,
    frame: GridFrame | ParticleFrame,
    threshold: float | None,
    theta2: float,
    large: LargeParams | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The liquid surface of one frame, as ``(vertices (m, 3) m, faces (k, 3))``.

    Args:
        cache: The frame source (its ``grid`` and ``phases`` are used).
        frame: The frame.
        threshold: Gas fraction (grid; default: the large-category boundary ``c_g = theta2``)
            or colour-field level (particles, default ``AnisotropicParams.iso``) on the surface,
            in (0, 1); None for the default.
        theta2: Gas mass fraction at and above which a sample is large.
        large: How large bubbles are found (the run's ``run.json`` ``large``; default
            ``LargeParams()``): the inside gas regions smaller than them are filled.
    """
    regions = LargeTracker.of(cache, theta2, large).regions(frame)
    if isinstance(frame, GridFrame):
        from vfbubbles.geometry.surfaces import category_surface, liquid_surface

        if threshold is not None:
            alpha = np.where(regions.filled, 0.0, frame.cell_alpha_g)
            return liquid_surface(cache.grid, alpha, threshold, frame.cell_solid)
        inside = np.zeros(cache.grid.n_cells, bool)
        inside[regions.samples] = True
        return category_surface(cache.grid, frame.cell_alpha_g, frame.cell_c_g, theta2,
                                frame.cell_solid, regions.filled,
                                inside.reshape(cache.grid.shape))  # fmt: skip
    from vfbubbles.geometry.surfaces import used_vertices_only
    from vfbubbles.geometry.surfaces_sph import AnisotropicParams, particle_surface

    phases = cache.phases
    alpha = np.asarray(frame.particle_alpha)
    c_g = alpha[:, phases.gas] * phases.gas_density / np.asarray(frame.particle_rest_density)
    volume = frame.particle_volume()
    spacing = float(np.cbrt(np.median(volume)))
    # voids of a few particle volumes are sampling noise of the particles, not gas
    params = AnisotropicParams(min_cavity=2.0)
    if threshold is not None:
        params = dataclasses.replace(params, iso=threshold)
    gas = (c_g >= theta2) & ~regions.filled
    v, f = particle_surface(frame.particle_x, volume, spacing, params, gas_mask=gas)
    # every cavity a large bubble: voids with no gas particle in them are filled
    f = without_empty_cavities(v, f, regions)
    if len(f) and len(np.unique(f)) < len(v):
        v, f = used_vertices_only(v, f)
    # and each holds its bubble's gas volume (pockets of a few particles: an ellipsoid)
    return fit_cavities(v, f, regions)


def write_surfaces(
    out: str | Path | rf.RunFolder,
    cache,
    indices: Sequence[int],
    threshold: float | None = None,
    theta2: float = 0.1,
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
    large: LargeParams | None = None,
) -> list[Path]:
    """Write ``OUT/surfaces/frame_NNNNNN.ply`` for the given frames of ``cache``.

    Args:
        out: Output folder.
        cache: The frame source the bubbles were made from.
        indices: Frame indices.
        threshold: See :func:`frame_surface`.
        theta2: See :func:`frame_surface`.
        resume: Keep the finished files (recorded in the manifest, bytes unchanged).
        progress: Called with ``(done, total)`` after each frame.
        large: See :func:`frame_surface`.

    Returns:
        The files, in frame order.
    """

    def one(i: int, path: Path) -> str:
        v, f = frame_surface(cache, cache.frame(i), threshold, theta2, large)
        return write_mesh_ply(path, v, f, "vfbubbles liquid surface")

    return _per_frame(out, rf.SURFACES, indices, resume, progress, one)


def run_large_params(out: str | Path | rf.RunFolder) -> LargeParams:
    """The large-bubble parameters a run folder's bubbles were made with (``run.json``
    ``large``; the defaults for a run that records none)."""
    path = rf.RunFolder.of(out).run_json
    record = json.loads(path.read_text()).get("large") if path.exists() else None
    if not record:
        return LargeParams()
    try:
        params = LargeParams(**record)
        params.validate()
    except (TypeError, ValueError) as e:
        raise FrameError(f"{path}: large {record!r} is not a large-bubble record ({e})") from None
    return params


def large_frame_mesh(
    out: Path, cache, index: int, theta2: float, large: LargeParams | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The large bubbles' meshes of one frame (``geometry.large.large_meshes``) from its liquid
    surface file and its large-bubble table, as ``(vertices, faces, large_id per vertex)``.

    Raises:
        FrameError: the table does not name the frame's gas regions (made from another frame
            or other parameters), naming the file.
    """
    table = out / rf.LARGE / rf.frame_name(index, rf.LARGE_TABLE)
    rows = read_csv(table)
    regions = LargeTracker.of(cache, theta2, large).regions(cache.frame(index))
    by_first = dict(zip(rows["first_sample"].tolist(), rows["id"].tolist(), strict=True))
    missing = [int(k) for k in regions.first_sample if int(k) not in by_first]
    if missing or len(by_first) != len(regions):
        raise FrameError(
            f"{table}: lists {len(by_first)} large bubbles, frame {index} has {len(regions)} "
            "(made from another frame or other parameters: run the bubbles again)"
        )
    ids = np.array([by_first[int(k)] for k in regions.first_sample], dtype=np.int64)
    v, f, _ = read_mesh_ply(out / rf.SURFACES / rf.frame_name(index, "ply"))
    return large_meshes(v, f, regions, ids)


def write_large(
    out: str | Path | rf.RunFolder,
    cache,
    indices: Sequence[int],
    theta2: float,
    large: LargeParams | None = None,
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Write ``OUT/large/frame_NNNNNN.ply`` (:func:`large_frame_mesh`) for the given frames,
    each made from the frame's liquid surface and large-bubble table.

    Args:
        out: The run folder, holding ``surfaces/`` and ``large/*.csv`` of ``indices``.
        cache: The frame source the bubbles were made from.
        indices: Frame indices.
        theta2: The bubble model's ``theta2``.
        large: The run's large-bubble parameters (default :func:`run_large_params`).
        resume: Keep the files the manifest verifies, made from the same inputs.
        progress: Called with ``(done, total)`` after each frame.

    Returns:
        The files, in frame order.
    """
    run = rf.RunFolder.of(out)
    large = run_large_params(run) if large is None else large

    def one(i: int, path: Path) -> str:
        v, f, owner = large_frame_mesh(run.path, cache, i, theta2, large)
        return write_mesh_ply(path, v, f, LARGE_PLY_COMMENT,
                              vertex_fields={LARGE_ID_FIELD: owner})  # fmt: skip

    def inputs(i: int) -> str:
        """Made from the frame's liquid surface and its large-bubble table."""
        table = run.frame_path(rf.LARGE, i, rf.LARGE_TABLE)
        digests = (run.manifest.digest(rf.SURFACES, run.frame_path(rf.SURFACES, i)),
                   rf.file_digest(table) if table.exists() else None)  # fmt: skip
        return "/".join(str(d) for d in digests)

    return _per_frame(run, rf.LARGE, indices, resume, progress, one, inputs)


def foam_depth_default(radii: np.ndarray) -> float:
    """Default foam layer depth of a frame: four median bubble diameters, m."""
    return 8.0 * float(np.median(radii)) if len(radii) else 0.0


def free_surface_vertices(vertices: np.ndarray, cache, index: int) -> np.ndarray:
    """The vertices of a liquid surface that are free surface: not on a wall or an obstacle.

    The closed liquid mesh also runs along the domain walls and the obstacles the liquid
    touches; foam forms only where liquid meets gas. With a grid, vertices within 3/4 of a cell
    of the domain boundary or of a solid cell are dropped; without one, all are kept.

    Args:
        vertices: Surface vertices, shape (m, 3), m.
        cache: The frame source (its ``grid``; grid frames' ``cell_solid``).
        index: The frame index.

    Returns:
        The free-surface vertices, shape (m', 3), m.
    """
    grid = getattr(cache, "grid", None)
    if grid is None or len(vertices) == 0:
        return vertices
    margin = 0.75 * grid.cell_size
    inside = np.all((vertices > grid.origin + margin) & (vertices < grid.upper - margin), axis=1)
    frame = cache.frame(index) if cache.kind == "grid" else None
    solid = None if frame is None else frame.cell_solid
    if solid is not None and solid.any():
        from scipy.ndimage import binary_dilation

        near = binary_dilation(solid, np.ones((3, 3, 3), bool))
        cell = np.floor((vertices - grid.origin) / grid.cell_size).astype(np.int64)
        cell = np.clip(cell, 0, np.asarray(grid.shape) - 1)
        inside &= ~near[cell[:, 0], cell[:, 1], cell[:, 2]]
    return vertices[inside]


def write_foam(
    out: str | Path | rf.RunFolder,
    cache,
    indices: Sequence[int],
    depth: float | None = None,
    subdivisions: int = 1,
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Write ``OUT/foam/frame_NNNNNN.ply`` from the bubble files of the given frames.

    The foam of a frame is every bubble that touches another and lies within ``depth`` of the
    frame's free liquid surface (``OUT/surfaces/`` less walls and obstacles, see
    :func:`free_surface_vertices`; without surfaces, every bubble in contact).

    Args:
        out: Output folder holding ``bubbles/`` (and ``surfaces/``).
        cache: The frame source the bubbles were made from.
        indices: Frame indices.
        depth: Foam layer depth below the surface, m; None for :func:`foam_depth_default`.
        subdivisions: Icosphere subdivisions per bubble (1: 80 triangles, 2: 320).
        resume: Keep the finished files (recorded in the manifest, bytes unchanged).
        progress: Called with ``(done, total)`` after each frame.

    Returns:
        The files, in frame order.
    """
    from vfbubbles.geometry.foam import foam_mesh, foam_selection

    out = rf.RunFolder.of(out).path

    def one(i: int, path: Path) -> str:
        cols, _ = read_bubbles_ply(out / rf.BUBBLES / rf.frame_name(i, "ply"))
        x = np.stack([cols["x"], cols["y"], cols["z"]], axis=1).astype(np.float64)
        r = cols["radius"].astype(np.float64)
        surface = out / rf.SURFACES / rf.frame_name(i, "ply")
        sv = None
        if surface.exists():
            sv = free_surface_vertices(read_mesh_ply(surface)[0], cache, i)
        d = foam_depth_default(r) if depth is None else depth
        pick = foam_selection(x, r, sv, d if sv is not None else None)
        v, f, owner = foam_mesh(x[pick], r[pick], cols["id"][pick].astype(np.int64), subdivisions)
        # per vertex, not per face: meshio reads no PLY with a per-face property
        owner_v = vertex_field_from_faces(f, owner, len(v))
        return write_mesh_ply(path, v, f, "vfbubbles foam", vertex_fields={"bubble_id": owner_v})

    def inputs(i: int) -> str:
        """The foam of a frame is made from its bubbles and its surface."""
        m = rf.RunFolder.of(out).manifest
        return "/".join(str(m.digest(stage, rf.RunFolder.of(out).frame_path(stage, i)))
                        for stage in (rf.BUBBLES, rf.SURFACES))  # fmt: skip

    return _per_frame(out, rf.FOAM, indices, resume, progress, one, inputs)


def _per_frame(
    out: str | Path | rf.RunFolder,
    stage: str,
    indices: Sequence[int],
    resume: bool,
    progress: Callable[[int, int], None] | None,
    make: Callable[[int, Path], str],
    inputs: Callable[[int], str] | None = None,
) -> list[Path]:
    """``make(index, path)`` (which returns the file's SHA-256) for each frame's file of
    ``stage`` in the run folder ``out``, each recorded in the manifest with ``inputs(index)``
    (a digest of the files it is made from); with ``resume`` a file the manifest verifies, made
    from the same inputs, is kept. Files of other frames are removed. Returns the files in frame
    order."""
    run = rf.RunFolder.of(out)
    folder = run.stage_dir(stage)
    folder.mkdir(parents=True, exist_ok=True)
    rf.remove_other_frames(folder, "ply", indices)
    paths = []
    for n, i in enumerate(indices, 1):
        path = run.frame_path(stage, i)
        made_from = None if inputs is None else inputs(i)
        if not (resume and run.manifest.verified(stage, path, made_from)):
            run.manifest.record(stage, path, make(i, path), made_from)
        paths.append(path)
        if progress:
            progress(n, len(indices))
    return paths


#: Tells the VTK files of one layout from another's (``io.vtk_files``): a resumed run makes
#: again the files of another layout. Change it with the bytes the writer gives.
VTK_LAYOUT = "vtp-1"


def vtk_frame_bytes(series: str, source: Path, time: float) -> bytes:
    """The ``.vtp`` bytes of one frame of a VTK series, from the frame's PLY file.

    Args:
        series: ``"bubbles"``, ``"surfaces"``, ``"foam"`` or ``"large"``
            (``io.runfolder.VTK_SERIES``).
        source: The frame's PLY file of that stage.
        time: The frame time, s.
    """
    if series == rf.BUBBLES:
        cols, _ = read_bubbles_ply(source)
        return vtk_files.bubbles_vtp_bytes(cols, time)
    mesh = read_mesh_ply_all(source)
    # the foam's bubble_id and the large bubbles' large_id per triangle too
    cells = face_fields_with_pieces(mesh, source)
    what = {rf.SURFACES: "vfbubbles liquid surface", rf.FOAM: "vfbubbles foam",
            rf.LARGE: LARGE_PLY_COMMENT}[series]  # fmt: skip
    return vtk_files.mesh_vtp_bytes(
        mesh.vertices, mesh.faces, time, what, mesh.vertex_fields, cells
    )


def frame_times(out: Path, indices: Sequence[int]) -> dict[int, float]:
    """The time of each frame, s, from its bubble PLY file's header.

    Raises:
        ValueError: a bubble file names no time (the message names it).
    """
    times = {}
    for i in indices:
        path = out / rf.BUBBLES / rf.frame_name(i, "ply")
        t = read_ply_time(path)
        if not np.isfinite(t):
            raise ValueError(f"{path}: no frame time in its header (comment time T)")
        times[i] = t
    return times


def write_vtk(
    out: str | Path | rf.RunFolder,
    series: Sequence[str],
    indices: Sequence[int],
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Write ``OUT/vtk/<series>/frame_NNNNNN.vtp`` for the given frames from the PLY files of
    each series, and ``OUT/vtk/<series>.pvd`` listing them with their times.

    A collection is removed before its frames are touched and written after the last of them,
    so it never lists a frame that is not written (a killed run leaves none; the next writes it
    whole). Files of other frames are removed.

    Args:
        out: The run folder, its PLY files of ``series`` written for ``indices``.
        series: The series to write, of ``io.runfolder.VTK_SERIES``.
        indices: Frame indices.
        resume: Keep the ``.vtp`` files the manifest verifies, made from the same PLY bytes.
        progress: Called with ``(done, total)`` after each frame.

    Returns:
        The collections, one per series.
    """
    run = rf.RunFolder.of(out)
    m = run.manifest
    times = frame_times(run.path, indices)
    for name in series:
        run.vtk_collection(name).unlink(missing_ok=True)
    collections = []
    for name in series:
        folder = run.path / rf.VTK / name
        folder.mkdir(parents=True, exist_ok=True)
        rf.remove_other_frames(folder, rf.VTP, indices)
    for n, i in enumerate(indices, 1):
        for name in series:
            source = run.frame_path(name, i)
            path = run.vtk_frame_path(name, i)
            made_from = f"{VTK_LAYOUT}:{rf.file_digest(source)}"
            stage_name = f"{rf.VTK}/{name}"
            if not (resume and m.verified(stage_name, path, made_from)):
                data = vtk_frame_bytes(name, source, times[i])
                m.record(stage_name, path, atomic_write_bytes(path, data), made_from)
        if progress:
            progress(n, len(indices))
    for name in series:
        path = run.vtk_collection(name)
        rows = [(times[i], f"{name}/{rf.frame_name(i, rf.VTP)}") for i in indices]
        m.record(rf.VTK, path, atomic_write_bytes(path, vtk_files.pvd_bytes(rows)))
        collections.append(path)
    return collections


def stage(name: str, progress, seconds: dict[str, float], fn):
    """Run ``fn(bar)`` with the stage's progress callback, timing it into ``seconds[name]``."""
    bar = progress(name) if progress else None
    t0 = time.perf_counter()
    try:
        return fn(bar)
    finally:
        seconds[name] = time.perf_counter() - t0
        if bar is not None and hasattr(bar, "close"):
            bar.close()


def output_identities(outputs: Outputs) -> dict[str, dict]:
    """The parameters each per-frame mesh stage's files are made with, as the manifest records
    them (a resumed run must ask for the same: ``run_modes.check_identities``). The USD stage is
    one file made from all the others: it is made again whenever they or its settings change."""
    ids: dict[str, dict] = {}
    if outputs.surfaces:
        ids[rf.SURFACES] = {"threshold": outputs.surface_threshold}
    if outputs.foam:
        ids[rf.FOAM] = {"depth": None, "subdivisions": 1}
    return ids


def timed_outputs(
    out: Path,
    cache,
    outputs: Outputs,
    theta2: float,
    fps: float | None,
    up: str = "z",
    resume: bool = False,
    progress: Callable[[str], Progress | None] | None = None,
    seconds: dict[str, float] | None = None,
    *,
    stage_up: str = DEFAULT_STAGE_UP,
    camera: Camera | None = None,
) -> dict[str, Path]:
    """Surfaces, foam, the VTK files and the USD stage of a run folder whose bubbles are
    written.

    Args:
        out: The run folder (``bubbles/`` written).
        cache: The frame source the bubbles were made from.
        outputs: What to write.
        theta2: The bubble model's ``theta2`` (gas samples of particle data).
        fps: Frames per second of the USD stage; None to take it from the frame times.
        up: The simulation's vertical axis, ``"x"``, ``"y"`` or ``"z"`` (the USD stage turns it
            onto ``stage_up``; its default camera looks with it up).
        resume: Keep the finished files of an earlier run (checked against the manifest); the
            USD stage is kept when it and every file it was made from are unchanged.
        progress: Called with a stage name; returns its ``(done, total)`` callback or None.
        seconds: Filled with wall seconds per stage.
        stage_up: The USD stage's up axis, ``"y"`` or ``"z"`` (any case): the convention of the
            tool it is meant for (Blender: Z; Houdini, Maya: Y).
        camera: The USD stage's camera in the simulation's axes (a scene's ``[render]`` table
            through ``viz.camera.camera_from_dict``); None fields automatic, as the pictures'.

    Returns:
        Output name -> path for what was written.
    """
    seconds = {} if seconds is None else seconds
    folder = rf.RunFolder.of(out)
    out = folder.path
    indices = [i for i, _ in rf.frame_files(out / rf.BUBBLES, "ply")]
    for name, identity in output_identities(outputs).items():
        folder.manifest.set_identity(name, identity)

    def run(name, fn):
        return stage(name, progress, seconds, fn)

    written = {}
    large = run_large_params(folder)
    if outputs.surfaces:
        run("surfaces", lambda bar: write_surfaces(folder, cache, indices,
                                                   outputs.surface_threshold, theta2, resume,
                                                   bar, large))  # fmt: skip
        written["surfaces"] = out / rf.SURFACES
    # the large bubbles' meshes are the surface's cavities: made where both are
    has_tables = all(folder.frame_path(rf.LARGE, i, rf.LARGE_TABLE).exists() for i in indices)
    if outputs.surfaces and has_tables:
        run("large", lambda bar: write_large(folder, cache, indices, theta2, large, resume, bar))
        written["large"] = out / rf.LARGE
    if outputs.foam:
        run("foam", lambda bar: write_foam(folder, cache, indices, resume=resume, progress=bar))
        written["foam"] = out / rf.FOAM
    if outputs.vtk:
        series = [rf.BUBBLES] + [name for name, on in ((rf.SURFACES, outputs.surfaces),
                                                       (rf.FOAM, outputs.foam),
                                                       (rf.LARGE, "large" in written))
                                 if on]  # fmt: skip
        run("vtk", lambda bar: write_vtk(folder, series, indices, resume, bar))
        written["vtk"] = out / rf.VTK
    if outputs.usd:
        written["usd"] = run("usd", lambda bar: write_stage(folder, fps, up, resume, bar,
                                                            stage_up, camera))  # fmt: skip
    return written


def camera_identity(camera: Camera | None) -> str:
    """The camera asked of the USD stage as the manifest records it: its fields as sorted JSON
    (``null``: automatic), so that a resumed run with another camera writes the stage again."""
    return json.dumps(None if camera is None else dataclasses.asdict(camera), sort_keys=True)


def write_stage(
    folder: rf.RunFolder,
    fps: float | None,
    up: str,
    resume: bool,
    progress,
    stage_up: str = DEFAULT_STAGE_UP,
    camera: Camera | None = None,
) -> Path:
    """``OUT/scene.usdc`` (``io.usd.write_usd``), recorded in the manifest with a digest of
    every file it is made from and of its settings (``fps``, the data's ``up``, ``stage_up``,
    ``camera``; see :func:`timed_outputs`); with ``resume`` an unchanged stage of unchanged
    files and settings is kept."""
    from vfbubbles.io.usd import write_usd

    path = folder.path / rf.USD_STAGE
    m = folder.manifest
    stats = folder.stats_csv
    stage_up = stage_up.upper()
    inputs = m.inputs_digest([rf.BUBBLES, rf.SURFACES, rf.FOAM, rf.LARGE]) + f" fps={fps} up={up}"
    inputs += f" stage_up={stage_up} camera={camera_identity(camera)}"
    inputs += rf.file_digest(stats) if stats.exists() else ""
    if resume and m.verified("usd", path) and m.identity("usd_inputs") == inputs:
        if progress is not None:
            progress(1, 1)
        return path
    write_usd(folder.path, fps=fps, up_axis=stage_up, data_up=up, camera=camera,
              progress=progress)  # fmt: skip
    m.record("usd", path)
    m.set_identity("usd_inputs", inputs)
    return path
