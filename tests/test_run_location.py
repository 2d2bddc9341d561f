"""A run does not depend on where its folder lies: the USD stage's bytes depend only on the run
folder's content, and the domain and obstacles travel with the folder (``io.run_domain``,
``viz.run_inputs``)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from vfbubbles import GridFrame, Phases, UniformGrid
from vfbubbles.cli import main
from vfbubbles.core.failures import CheckpointError
from vfbubbles.core.frames import FACES, FrameError
from vfbubbles.io import run_domain, usd
from vfbubbles.io.cache import CacheWriter
from vfbubbles.io.run_domain import (
    OBSTACLES,
    domain_record,
    grid_from_record,
    read_obstacles,
    write_obstacles,
)
from vfbubbles.io.usd import write_usd
from vfbubbles.viz import run_inputs

#: Awkward floats (no short decimal, tiny, huge, negative) and an open face: what must survive
#: the trip through JSON bit for bit.
GRID = UniformGrid(
    origin=[-2.5e7, 1.0 / 3.0, 1e-300],
    cell_size=[0.1, 2.0 / 7.0, 5e-5],
    shape=(4, 5, 6),
    boundary={"z+": "open", "x-": "open"},
)


def box_mask(shape=GRID.shape) -> np.ndarray:
    solid = np.zeros(shape, dtype=bool)
    solid[1:3, 2:4, 0:2] = True
    solid[-1, -1, -1] = True  # a corner: the mask's order must come back as written
    return solid


def assert_same_grid(a: UniformGrid, b: UniformGrid) -> None:
    assert a.origin.tobytes() == b.origin.tobytes()
    assert a.cell_size.tobytes() == b.cell_size.tobytes()
    assert a.shape == b.shape and a.boundary == b.boundary


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    """A two-frame ``vfbubbles bubbles`` run of a small bubbly box, with its stage."""
    base = tmp_path_factory.mktemp("src")
    grid = UniformGrid(np.zeros(3), np.full(3, 0.1), (6, 6, 8), {"z+": "open"})
    rng = np.random.default_rng(3)
    cache = base / "flow.zarr"
    with CacheWriter(cache, kind="grid", phases=Phases.two_phase(), grid=grid) as w:
        for i in range(2):
            alpha = np.clip(0.3 + 0.1 * rng.standard_normal(grid.shape), 0.0, 1.0)
            alpha[:, :, -1] = 1.0
            u = 0.2 * rng.standard_normal((*grid.shape, 3))
            w.write(i, GridFrame.from_densities(0.05 * i, alpha, 1000.0, 1.2, u, u + 0.05))
    out = tmp_path_factory.mktemp("first_place") / "run"
    assert main(["bubbles", str(cache), "--out", str(out), "--frames", "0:2", "-q"]) == 0
    assert (out / "scene.usdc").is_file() and (out / "bubbles").is_dir()
    return out


def test_stage_bytes_do_not_depend_on_the_folder(small_run, tmp_path, monkeypatch):
    original = (small_run / "scene.usdc").read_bytes()
    # the same content under a longer path and another folder name
    moved = tmp_path / "second" / "a_much_longer_folder_name" / "run_copy"
    shutil.copytree(small_run, moved)
    (moved / "scene.usdc").unlink()
    assert write_usd(moved) == moved / "scene.usdc"
    copied = (moved / "scene.usdc").read_bytes()
    assert copied == original
    for name in (b"first_place", b"run_copy", b"a_much_longer_folder_name", b".tmp"):
        assert name not in copied
    assert write_usd(small_run, path=tmp_path / "x" / "other.usdc").read_bytes() == original
    # saved after every frame (each save appends to the crate under its temporary name): other
    # bytes than one save gives, but again the same in both places
    monkeypatch.setattr(usd, "FLUSH_ELEMENTS", 1)
    flushed = write_usd(small_run, path=tmp_path / "flushed.usdc").read_bytes()
    assert flushed == write_usd(moved, path=moved / "flushed_in_the_copy.usdc").read_bytes()
    # the text format too
    a = write_usd(small_run, path=tmp_path / "a.usda").read_bytes()
    b = write_usd(moved, path=tmp_path / "deeper" / "folder" / "b.usda").read_bytes()
    assert a == b and b"first_place" not in a and b"run_copy" not in b


def test_stage_keeps_the_run_record(small_run):
    from pxr import Usd

    stage = Usd.Stage.Open(str(small_run / "scene.usdc"))  # held: the layer needs its stage
    info = stage.GetRootLayer().customLayerData["vfbubbles"]
    run = json.loads((small_run / "run.json").read_text())
    assert "output" not in info
    assert info["source"] == run["source"] and info["model"] == run["model"]


def test_domain_record_round_trip_is_exact():
    text = json.dumps(domain_record(GRID))
    assert_same_grid(grid_from_record(json.loads(text)), GRID)
    assert json.dumps(domain_record(grid_from_record(json.loads(text)))) == text
    record = json.loads(text)
    assert set(record["boundary"]) == set(FACES)
    del record["boundary"]  # walls when absent
    assert grid_from_record(record).boundary == UniformGrid([0, 0, 0], 1.0, (1, 1, 1)).boundary


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"shape": None}, "shape must be a list of 3 integers"),
        ({"shape": [4, 5.5, 6]}, "shape must be a list of 3 integers"),
        ({"shape": [4, 5, True]}, "shape must be a list of 3 integers"),
        ({"origin": [0, 0]}, "origin must be a list of 3 numbers"),
        ({"cell_size": [0.1, "a", 0.1]}, "cell_size must be a list of 3 numbers"),
        ({"cell_size": [0.1, -1.0, 0.1]}, "cell_size must be 3 finite numbers > 0"),
        ({"origin": [0.0, float("nan"), 0.0]}, "must be finite"),
        ({"shape": [4, 0, 6]}, "shape must be 3 integers >= 1"),
        ({"boundary": {"z+": "sticky"}}, "face z+ has boundary 'sticky'"),
        ({"boundary": ["open"]}, "boundary must be an object"),
    ],
)
def test_bad_domain_record_names_it(change, words):
    record = domain_record(GRID) | change
    with pytest.raises(FrameError, match=r"^run\.json: domain: .*" + re.escape(words)):
        grid_from_record(record, "run.json: domain")
    with pytest.raises(FrameError, match=r"^domain: expected an object"):
        grid_from_record([1, 2, 3])


def test_obstacles_round_trip_and_same_bytes(tmp_path):
    assert read_obstacles(tmp_path) is None  # no file: no solid cell
    solid = box_mask()
    path = write_obstacles(tmp_path / "run", solid)
    assert path == tmp_path / "run" / OBSTACLES
    back = read_obstacles(tmp_path / "run", GRID.shape)
    assert back.dtype == np.bool_ and np.array_equal(back, solid)
    first = path.read_bytes()
    # the same mask, given as ints and in Fortran order: the same bytes
    write_obstacles(tmp_path / "run", np.asfortranarray(solid.astype(np.uint8)))
    assert path.read_bytes() == first
    assert [p.name for p in path.parent.iterdir()] == [OBSTACLES]  # no temporary file left
    # no solid cell: nothing written, and the earlier mask is gone
    assert write_obstacles(tmp_path / "run", np.zeros(GRID.shape, bool)) is None
    assert not path.exists()
    assert write_obstacles(tmp_path / "run", None) is None
    with pytest.raises(ValueError, match="must be 3-D"):
        write_obstacles(tmp_path / "run", solid[0])


def corrupt_files(good: bytes) -> dict[str, bytes]:
    import io

    def npy(a: np.ndarray) -> bytes:
        buf = io.BytesIO()
        np.save(buf, a)
        return buf.getvalue()

    return {
        "empty": b"",
        "truncated header": good[:20],
        "truncated data": good[:-7],
        "not npy": b"hello, not numpy",
        "npz": b"PK\x03\x04" + good,
        "wrong shape": npy(box_mask((4, 5, 7))),
        "wrong dtype": npy(box_mask().astype(np.float64)),
        "2-D": npy(box_mask()[0]),
    }


@pytest.mark.parametrize("kind", list(corrupt_files(b"x" * 200)))
def test_corrupt_obstacles_raise_naming_the_file(tmp_path, kind):
    good = write_obstacles(tmp_path, box_mask()).read_bytes()
    (tmp_path / OBSTACLES).write_bytes(corrupt_files(good)[kind])
    shape = None if kind == "2-D" else GRID.shape
    with pytest.raises(CheckpointError, match=r"obstacles\.npy.*expected a (3-D )?bool array") as e:
        read_obstacles(tmp_path, shape)
    assert str(tmp_path / OBSTACLES) in str(e.value)


def hand_made_run(out: Path, source: str, obstacles: bool = True) -> None:
    """A run folder as the pipeline leaves it: run.json with its domain, and the solid cells."""
    out.mkdir(parents=True)
    run = {"model": "eulerian", "source": source, run_domain.DOMAIN: domain_record(GRID)}
    (out / "run.json").write_text(json.dumps(run, indent=2))
    if obstacles:
        write_obstacles(out, box_mask())


def test_moved_run_keeps_domain_and_obstacles(tmp_path, caplog):
    first = tmp_path / "first"
    hand_made_run(first, str(tmp_path / "gone" / "flow.zarr"))
    moved = tmp_path / "elsewhere" / "deeper" / "run"
    moved.parent.mkdir(parents=True)
    shutil.move(first, moved)
    grid, solid = run_inputs.obstacles_of_run(moved)
    assert_same_grid(grid, GRID)
    assert np.array_equal(solid, box_mask())
    assert_same_grid(run_inputs.domain_of_run(moved), GRID)
    lo, hi = run_inputs.domain_box(moved, None, None, [])
    assert np.array_equal(lo, GRID.origin) and np.array_equal(hi, GRID.upper)
    assert "cannot open" not in caplog.text  # the missing source was never needed


def test_recorded_domain_without_obstacles_file_has_none(tmp_path, caplog):
    hand_made_run(tmp_path / "run", str(tmp_path / "gone"), obstacles=False)
    assert run_inputs.obstacles_of_run(tmp_path / "run") is None
    assert_same_grid(run_inputs.domain_of_run(tmp_path / "run"), GRID)
    assert "cannot open" not in caplog.text


def test_recorded_domain_bad_record_or_mask_raise(tmp_path):
    out = tmp_path / "run"
    hand_made_run(out, "flow.zarr")
    (out / OBSTACLES).write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match=r"obstacles\.npy: not a \.npy file"):
        run_inputs.obstacles_of_run(out)
    write_obstacles(out, box_mask((2, 2, 2)))  # another grid's mask
    with pytest.raises(CheckpointError, match=r"expected a bool array of shape \(4, 5, 6\)"):
        run_inputs.obstacles_of_run(out)
    run = json.loads((out / "run.json").read_text())
    run["domain"]["shape"] = "big"
    (out / "run.json").write_text(json.dumps(run))
    with pytest.raises(FrameError, match=r"run.json: domain: shape must be"):
        run_inputs.domain_of_run(out)


def test_relative_source_is_relative_to_the_run_folder(tmp_path, monkeypatch):
    """Runs without a recorded domain: a relative source (a scene run's ``flow.zarr``) is found
    in the run folder, wherever it lies and whatever the working directory."""
    from vfbubbles.io.cache import FrameCache
    from vfbubbles.solvers.synthetic import write_swirl_cache

    out = tmp_path / "run"
    out.mkdir()
    write_swirl_cache(out / "flow.zarr", 1)
    (out / "run.json").write_text(json.dumps({"source": "flow.zarr"}))
    expected = FrameCache.open(out / "flow.zarr").grid
    moved = tmp_path / "moved" / "far" / "away"
    shutil.move(out, moved)
    monkeypatch.chdir(tmp_path)  # no flow.zarr here
    grid, solid = run_inputs.obstacles_of_run(moved)
    assert_same_grid(grid, expected)
    assert solid.shape == grid.shape and solid.any()
    assert_same_grid(run_inputs.domain_of_run(moved), expected)
