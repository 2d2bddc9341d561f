"""Tests of the on-disk frame cache (vfbubbles.io.cache)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import zarr

from vfbubbles.core.frames import Boundary, FrameError, GridFrame, ParticleFrame, UniformGrid
from vfbubbles.core.phases import Phases
from vfbubbles.io.cache import (
    CacheWriter,
    FrameCache,
    chunk_shape,
    is_cache,
)

PHASES = Phases.two_phase()
GRID = UniformGrid(
    origin=np.array([-0.5, 0.0, 0.25]),
    cell_size=np.array([0.1, 0.2, 0.05]),
    shape=(5, 4, 3),
    boundary={"z+": "open", "x-": "wall"},
)


def grid_frame(seed: int, time: float, optional: bool = True) -> GridFrame:
    rng = np.random.default_rng(seed)
    s = GRID.shape
    alpha = rng.random(s)
    alpha[0] = 0.0  # whole planes of zeros: all-zero chunks must still round trip
    return GridFrame(
        time=time,
        cell_alpha_g=alpha,
        cell_c_g=rng.random(s),
        cell_u_liquid=rng.normal(size=(*s, 3)),
        cell_u_gas=rng.normal(size=(*s, 3)) if optional else None,
        cell_solid=rng.random(s) < 0.3 if optional else None,
    )


def particle_frame(seed: int, time: float, n: int = 50, v_gas: bool = True) -> ParticleFrame:
    rng = np.random.default_rng(seed)
    a = rng.random(n)
    alpha = np.stack([1.0 - a, a], axis=1)
    return ParticleFrame(
        time=time,
        particle_id=rng.permutation(10 * n)[:n].astype(np.int64) + 2**40,
        particle_x=rng.normal(size=(n, 3)),
        particle_v=rng.normal(size=(n, 3)),
        particle_alpha=alpha,
        particle_mass=rng.random(n) + 0.1,
        particle_rest_density=alpha @ PHASES.rest_density,
        smoothing_length=0.0123,
        particle_v_gas=rng.normal(size=(n, 3)) if v_gas else None,
    )


def grid_writer(path: Path, **kw) -> CacheWriter:
    return CacheWriter(path, kind="grid", phases=PHASES, grid=GRID, **kw)


def assert_bit_equal(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype
    assert a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def assert_same_grid_frame(got: GridFrame, want: GridFrame) -> None:
    want = want.validated(GRID)
    assert got.time == want.time
    for name in ("cell_alpha_g", "cell_c_g", "cell_u_liquid", "cell_u_gas", "cell_solid"):
        w = getattr(want, name)
        g = getattr(got, name)
        if w is None:
            assert g is None, name
        else:
            assert_bit_equal(g, w)


def chunk_files(array_dir: Path) -> list[Path]:
    return sorted(p for p in (array_dir / "c").rglob("*") if p.is_file())


def dead_pid() -> int:
    """The pid of a process that has exited (so it cannot be a live writer)."""
    proc = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        check=True,
        capture_output=True,
        text=True,
    )
    return int(proc.stdout)


# -- round trips -------------------------------------------------------------------------------


@pytest.mark.parametrize("optional", [True, False])
def test_grid_frame_round_trip(tmp_path: Path, optional: bool) -> None:
    frame = grid_frame(1, 0.1 + 0.2, optional)  # a time with no short decimal form
    with grid_writer(tmp_path / "run") as w:
        w.write(7, frame)
    cache = FrameCache.open(tmp_path / "run")
    got = cache.frame(7)
    assert isinstance(got, GridFrame)
    assert_same_grid_frame(got, frame)
    assert got.cell_alpha_g.dtype == np.float64
    if optional:
        assert got.cell_solid.dtype == np.bool_
    else:
        # Optional fields are absent on disk, not stored as placeholders.
        assert not (tmp_path / "run" / "frames" / "000007" / "cell_u_gas").exists()
        assert not (tmp_path / "run" / "frames" / "000007" / "cell_solid").exists()
    assert cache.times.tolist() == [0.1 + 0.2]


@pytest.mark.parametrize("v_gas", [True, False])
def test_particle_frame_round_trip(tmp_path: Path, v_gas: bool) -> None:
    frame = particle_frame(2, 1.5, v_gas=v_gas)
    with CacheWriter(tmp_path / "p", kind="particles", phases=PHASES) as w:
        w.write(0, frame)
        w.write(1, particle_frame(3, 2.5, n=0, v_gas=v_gas))  # an empty frame is legal
    cache = FrameCache.open(tmp_path / "p")
    assert cache.kind == "particles" and cache.grid is None
    got = cache.frame(0)
    assert isinstance(got, ParticleFrame)
    assert got.time == 1.5 and got.smoothing_length == 0.0123
    want = frame.validated(PHASES)
    for name in (
        "particle_id",
        "particle_x",
        "particle_v",
        "particle_alpha",
        "particle_mass",
        "particle_rest_density",
    ):
        assert_bit_equal(getattr(got, name), getattr(want, name))
    assert got.particle_id.dtype == np.int64
    if v_gas:
        assert_bit_equal(got.particle_v_gas, want.particle_v_gas)
    else:
        assert got.particle_v_gas is None
    assert cache.frame(1).n_particles == 0


def test_metadata_round_trip(tmp_path: Path) -> None:
    phases = Phases(("water", "oil", "air"), np.array([998.2, 870.0, 1.204]), gas=2)
    attrs = {"solver": "flip", "dt": 1e-3, "nested": {"list": [1, 2.5, "x"], "flag": True}}
    CacheWriter(tmp_path / "m", kind="grid", phases=phases, grid=GRID, attrs=attrs).close()
    cache = FrameCache.open(tmp_path / "m")
    assert cache.kind == "grid"
    assert cache.phases.names == ("water", "oil", "air") and cache.phases.gas == 2
    assert_bit_equal(cache.phases.rest_density, phases.rest_density)
    assert cache.grid.to_dict() == GRID.to_dict()
    assert_bit_equal(cache.grid.origin, GRID.origin)
    assert_bit_equal(cache.grid.cell_size, GRID.cell_size)
    assert cache.grid.shape == (5, 4, 3)
    assert cache.grid.boundary["z+"] is Boundary.OPEN
    assert cache.grid.boundary["z-"] is Boundary.WALL
    assert cache.attrs == attrs
    assert cache.units["cell_u_liquid"] == "m/s" and cache.units["time"] == "s"
    assert len(cache) == 0 and cache.indices.dtype == np.int64 and cache.times.dtype == np.float64
    assert is_cache(tmp_path / "m")


def test_frames_are_listed_and_iterated_in_index_order(tmp_path: Path) -> None:
    frames = {5: grid_frame(5, 0.5), 1: grid_frame(1, 0.1), 3: grid_frame(3, 0.3)}
    with grid_writer(tmp_path / "run") as w:
        for index, frame in frames.items():
            w.write(index, frame)
    cache = FrameCache.open(tmp_path / "run")
    assert cache.indices.tolist() == [1, 3, 5]
    assert cache.times.tolist() == [0.1, 0.3, 0.5]
    assert len(cache) == 3 and 3 in cache and 2 not in cache
    for index, got in zip([1, 3, 5], cache, strict=True):
        assert_same_grid_frame(got, frames[index])
    with pytest.raises(KeyError, match="no frame 2"):
        cache.frame(2)


def test_overwriting_an_index_replaces_the_frame(tmp_path: Path) -> None:
    with grid_writer(tmp_path / "run") as w:
        w.write(4, grid_frame(1, 1.0))
        w.write(4, grid_frame(2, 2.0, optional=False))
    cache = FrameCache.open(tmp_path / "run")
    assert cache.indices.tolist() == [4]
    assert_same_grid_frame(cache.frame(4), grid_frame(2, 2.0, optional=False))
    assert list((tmp_path / "run" / "_staging").iterdir()) == [
        tmp_path / "run" / "_staging" / "zarr.json"
    ]


def test_large_arrays_are_chunked() -> None:
    chunks = chunk_shape((256, 256, 256), 8, 3)
    assert np.prod(chunks) * 8 <= 2 * 1024 * 1024 and len(chunks) == 3
    vec = chunk_shape((256, 256, 256, 3), 8, 3)
    assert vec[3] == 3 and np.prod(vec) * 8 <= 2 * 1024 * 1024
    part = chunk_shape((1_000_000, 3), 8, 1)
    assert part[1] == 3 and 1 < part[0] < 1_000_000
    assert chunk_shape((5, 4, 3), 8, 3) == (5, 4, 3)  # small arrays are one chunk
    assert chunk_shape((0, 3), 8, 1) == (1, 3)  # zarr needs chunk edges >= 1


def test_chunked_frame_round_trip(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Small chunks so that this small frame spans many chunk files, edge chunks included.
    monkeypatch.setattr("vfbubbles.io.cache.CHUNK_BYTES", 64)
    frame = grid_frame(9, 0.0)
    # All-False chunks equal zarr's fill value, which zarr skips writing by default; they must
    # still be stored, or the reader's missing-chunk check would reject this frame.
    frame.cell_solid[:] = False
    with grid_writer(tmp_path / "run") as w:
        w.write(0, frame)
    arr = zarr.open_array(tmp_path / "run" / "frames" / "000000" / "cell_u_liquid", mode="r")
    assert arr.nchunks > 1 and arr.chunks[3] == 3
    assert_same_grid_frame(FrameCache.open(tmp_path / "run").frame(0), frame)


# -- atomicity and crash recovery --------------------------------------------------------------


def test_reader_ignores_staging_and_stray_entries(tmp_path: Path) -> None:
    root = tmp_path / "run"
    with grid_writer(root) as w:
        w.write(0, grid_frame(0, 0.0))
        w.write(1, grid_frame(1, 1.0))
    # A crash mid-write: a partial copy of a frame sits in the staging area.
    partial = root / "_staging" / f"new-000002-{dead_pid()}-{socket.gethostname()}"
    shutil.copytree(root / "frames" / "000001", partial)
    shutil.rmtree(partial / "cell_u_liquid")
    chunk_files(partial / "cell_c_g")[0].write_bytes(b"")
    # Entries in frames/ that are not 6-digit directories are not frames.
    (root / "frames" / "0000003").mkdir()
    (root / "frames" / "00004").mkdir()
    (root / "frames" / "000005.partial").mkdir()
    (root / "frames" / "000006").write_text("a file, not a frame")
    cache = FrameCache.open(root)
    assert cache.indices.tolist() == [0, 1]
    assert cache.times.tolist() == [0.0, 1.0]
    assert [f.time for f in cache] == [0.0, 1.0]


def test_killed_writer_leaves_finished_frames_and_no_partial_frame(tmp_path: Path) -> None:
    root = tmp_path / "run"
    with grid_writer(root) as w:
        w.write(0, grid_frame(0, 0.0))
    # A child process resumes the cache, writes frame 1, and dies hard (no cleanup, no
    # finally blocks) halfway through writing frame 2's arrays.
    script = textwrap.dedent(
        f"""
        import os, signal, numpy as np, zarr
        from vfbubbles.io import cache
        from vfbubbles.core.frames import GridFrame, UniformGrid
        from vfbubbles.core.phases import Phases
        grid = UniformGrid.from_dict({GRID.to_dict()!r})
        w = cache.CacheWriter({str(root)!r}, kind="grid", phases=Phases.two_phase(), grid=grid)
        s = grid.shape
        f = GridFrame(1.0, np.full(s, 0.5), np.full(s, 0.5), np.zeros((*s, 3)))
        w.write(1, f)
        real = zarr.Group.create_array
        def create_array(self, name, **kw):
            if name == "cell_u_liquid":
                os.kill(os.getpid(), signal.SIGKILL)
            return real(self, name, **kw)
        zarr.Group.create_array = create_array
        w.write(2, GridFrame(2.0, f.cell_alpha_g, f.cell_c_g, f.cell_u_liquid))
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    leftovers = [p.name for p in (root / "_staging").iterdir() if p.name != "zarr.json"]
    assert len(leftovers) == 1 and leftovers[0].startswith("new-000002-")
    cache = FrameCache.open(root)
    assert cache.indices.tolist() == [0, 1]
    assert cache.frame(1).time == 1.0
    # The next writer on this host removes the dead process's leftovers.
    with grid_writer(root) as w:
        assert w.resumed
    assert [p.name for p in (root / "_staging").iterdir()] == ["zarr.json"]


def test_resume_restores_a_frame_caught_mid_replacement(tmp_path: Path) -> None:
    root = tmp_path / "run"
    with grid_writer(root) as w:
        w.write(0, grid_frame(0, 0.0))
        w.write(1, grid_frame(1, 1.0))
    # Killed between moving frame 1's old version aside and moving the new one in.
    host = socket.gethostname()
    pid = dead_pid()
    os.rename(root / "frames" / "000001", root / "_staging" / f"old-000001-{pid}-{host}")
    shutil.copytree(root / "frames" / "000000", root / "_staging" / f"new-000001-{pid}-{host}")
    assert FrameCache.open(root).indices.tolist() == [0]
    with grid_writer(root):
        pass
    cache = FrameCache.open(root)
    assert cache.indices.tolist() == [0, 1]
    assert_same_grid_frame(cache.frame(1), grid_frame(1, 1.0))
    assert [p.name for p in (root / "_staging").iterdir()] == ["zarr.json"]


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    root = tmp_path / "run"
    with grid_writer(root) as w:
        bad = grid_frame(0, 0.0)
        bad.cell_alpha_g[1, 1, 1] = 1.5
        with pytest.raises(FrameError, match="cell_alpha_g"):
            w.write(0, bad)
        with pytest.raises(TypeError, match="GridFrame"):
            w.write(0, particle_frame(0, 0.0))
        with pytest.raises(ValueError, match=r"0\.\.999999"):
            w.write(1_000_000, grid_frame(0, 0.0))
        with pytest.raises(TypeError):
            w.write(1.0, grid_frame(0, 0.0))
    assert len(FrameCache.open(root)) == 0
    assert [p.name for p in (root / "_staging").iterdir()] == ["zarr.json"]
    with pytest.raises(ValueError, match="closed"):
        w.write(0, grid_frame(0, 0.0))


# -- resume and mismatches ---------------------------------------------------------------------


def test_resume_appends(tmp_path: Path) -> None:
    root = tmp_path / "run"
    with grid_writer(root, attrs={"solver": "a"}) as w:
        assert not w.resumed
        w.write(0, grid_frame(0, 0.0))
        w.write(1, grid_frame(1, 1.0))
    # Same run again (phases and grid rebuilt from scratch, equal but not identical objects).
    grid = UniformGrid.from_dict(json.loads(json.dumps(GRID.to_dict())))
    with CacheWriter(root, kind="grid", phases=Phases.two_phase(), grid=grid) as w:
        assert w.resumed
        assert w.indices.tolist() == [0, 1]
        assert w.attrs == {"solver": "a"}
        w.write(2, grid_frame(2, 2.0))
    cache = FrameCache.open(root)
    assert cache.indices.tolist() == [0, 1, 2]
    assert_same_grid_frame(cache.frame(0), grid_frame(0, 0.0))
    assert_same_grid_frame(cache.frame(2), grid_frame(2, 2.0))
    with grid_writer(root, attrs={"restarts": 1}):
        pass
    assert FrameCache.open(root).attrs == {"solver": "a", "restarts": 1}


@pytest.mark.parametrize(
    "kw",
    [
        {"kind": "grid", "phases": Phases.two_phase(gas_density=1.3), "grid": GRID},
        {
            "kind": "grid",
            "phases": PHASES,
            "grid": UniformGrid(GRID.origin, GRID.cell_size, GRID.shape),
        },
        {"kind": "grid", "phases": PHASES, "grid": UniformGrid(GRID.origin, 0.1, GRID.shape)},
        {"kind": "particles", "phases": PHASES, "grid": GRID},
    ],
    ids=["phases", "boundary", "cell_size", "kind"],
)
def test_mismatching_reopen_raises(tmp_path: Path, kw: dict) -> None:
    root = tmp_path / "run"
    with grid_writer(root) as w:
        w.write(0, grid_frame(0, 0.0))
    with pytest.raises(FileExistsError, match="different run"):
        CacheWriter(root, **kw)
    assert FrameCache.open(root).indices.tolist() == [0]  # untouched
    # overwrite=True starts afresh with the new metadata.
    CacheWriter(root, **kw, overwrite=True).close()
    cache = FrameCache.open(root)
    assert len(cache) == 0 and cache.kind == kw["kind"]


def test_writer_refuses_foreign_paths(tmp_path: Path) -> None:
    other = tmp_path / "other"
    other.mkdir()
    (other / "precious.txt").write_text("keep me")
    for overwrite in (False, True):
        with pytest.raises(FileExistsError, match="not a vfbubbles cache"):
            grid_writer(other, overwrite=overwrite)
    assert (other / "precious.txt").read_text() == "keep me"
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError):
        grid_writer(tmp_path / "file")
    empty = tmp_path / "empty"
    empty.mkdir()
    grid_writer(empty).close()  # an empty directory is fine to create in
    assert is_cache(empty)
    with pytest.raises(ValueError, match="needs the grid"):
        CacheWriter(tmp_path / "g", kind="grid", phases=PHASES)
    with pytest.raises(ValueError, match="kind"):
        CacheWriter(tmp_path / "g", kind="mesh", phases=PHASES, grid=GRID)
    assert not (tmp_path / "g").exists()


# -- corruption --------------------------------------------------------------------------------


@pytest.mark.parametrize("damage", ["truncate", "empty", "flip", "delete"])
@pytest.mark.parametrize("field", ["cell_c_g", "cell_u_liquid", "cell_solid"])
def test_corrupt_chunk_gives_frame_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, damage: str, field: str
) -> None:
    monkeypatch.setattr("vfbubbles.io.cache.CHUNK_BYTES", 48)  # several chunks per field
    root = tmp_path / "run"
    with grid_writer(root) as w:
        w.write(2, grid_frame(2, 2.0))
        w.write(3, grid_frame(3, 3.0))
    files = chunk_files(root / "frames" / "000003" / field)
    assert len(files) > 1
    victim = files[len(files) // 2]
    data = victim.read_bytes()
    if damage == "truncate":
        victim.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        victim.write_bytes(b"")
    elif damage == "flip":
        victim.write_bytes(data[:-8] + bytes(b ^ 0xFF for b in data[-8:]))
    else:
        victim.unlink()
    cache = FrameCache.open(root)
    with pytest.raises(FrameError, match=rf"frame 3\b.*{field}") as info:
        cache.frame(3)
    assert str(root) in str(info.value)
    assert_same_grid_frame(cache.frame(2), grid_frame(2, 2.0))  # other frames unaffected


def test_corrupt_particle_chunk_gives_frame_error(tmp_path: Path) -> None:
    root = tmp_path / "p"
    with CacheWriter(root, kind="particles", phases=PHASES) as w:
        w.write(12, particle_frame(0, 0.0))
    victim = chunk_files(root / "frames" / "000012" / "particle_mass")[0]
    victim.write_bytes(victim.read_bytes()[:5])
    with pytest.raises(FrameError, match=r"frame 12\b.*particle_mass"):
        FrameCache.open(root).frame(12)


def test_missing_or_broken_field_gives_frame_error(tmp_path: Path) -> None:
    root = tmp_path / "run"
    with grid_writer(root) as w:
        for i in range(3):
            w.write(i, grid_frame(i, float(i)))
    shutil.rmtree(root / "frames" / "000000" / "cell_alpha_g")
    (root / "frames" / "000001" / "cell_u_liquid" / "zarr.json").write_text("{not json")
    (root / "frames" / "000002" / "zarr.json").write_text('{"zarr_format": 3}')
    cache = FrameCache.open(root)
    with pytest.raises(FrameError, match=r"frame 0: field cell_alpha_g is missing"):
        cache.frame(0)
    with pytest.raises(FrameError, match=r"frame 1: field cell_u_liquid is corrupt"):
        cache.frame(1)
    with pytest.raises(FrameError, match=r"frame 2\b.*attributes"):
        cache.frame(2)
    with pytest.raises(FrameError, match=r"frame 2\b"):
        _ = cache.times


# -- not a cache -------------------------------------------------------------------------------


def test_opening_a_non_cache_gives_frame_error(tmp_path: Path) -> None:
    missing = tmp_path / "missing"
    empty = tmp_path / "empty"
    empty.mkdir()
    a_file = tmp_path / "file.zarr"
    a_file.write_text("hello")
    plain = tmp_path / "plain.zarr"
    zarr.create_group(str(plain), zarr_format=3, attributes={"something": "else"})
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "zarr.json").write_text("{")
    for path in (missing, empty, a_file, plain, broken):
        with pytest.raises(FrameError, match="expected a vfbubbles cache") as info:
            FrameCache.open(path)
        assert str(path) in str(info.value)
        assert not is_cache(path)


def test_broken_root_metadata_gives_frame_error(tmp_path: Path) -> None:
    root = tmp_path / "run"
    grid_writer(root).close()
    meta_path = root / "zarr.json"
    good = json.loads(meta_path.read_text())

    def with_attrs(**changes: object) -> None:
        meta = json.loads(json.dumps(good))
        meta["attributes"].update(changes)
        meta_path.write_text(json.dumps(meta))

    cases = {
        "format_version": {"format_version": 99},
        "kind": {"kind": "mesh"},
        "phases": {"phases": {"names": ["water"]}},
        "grid": {"grid": {"origin": [0, 0], "cell_size": [1, 1, 1], "shape": [1, 1, 1]}},
    }
    for what, changes in cases.items():
        with_attrs(**changes)
        with pytest.raises(FrameError, match=what) as info:
            FrameCache.open(root)
        assert str(root) in str(info.value)
    with_attrs(grid=None)
    with pytest.raises(FrameError, match="grid is missing"):
        FrameCache.open(root)
    with_attrs()
    shutil.rmtree(root / "frames")
    with pytest.raises(FrameError, match="frames"):
        FrameCache.open(root)
