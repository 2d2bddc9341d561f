"""Every failure of the command is one line and a distinct exit code (``vfbubbles.core.failures``):
full disks, read-only and misplaced output folders, sizes too big to allocate, counts that would
never finish, truncated checkpoints. Each run is two frames of the shared 2D bubble column."""

from __future__ import annotations

import errno
import os
import time
from pathlib import Path

import pytest

from vfbubbles.cli import main
from vfbubbles.core import failures
from vfbubbles.io import ply

CASE = Path(__file__).resolve().parents[2] / "shared" / "data" / "openfoam" / "bubbleColumn2D"
needs_case = pytest.mark.skipif(
    not CASE.is_dir(), reason="shared/data/openfoam is not beside the repo"
)

#: The options that keep a run short: two frames, bubbles and stats only.
SHORT = ["--frames", "0:2", "--no-surfaces", "--no-foam", "--no-usd", "-q"]

#: Seconds a refused run may take at most: it must stop before any frame is computed.
AT_ONCE_S = 30.0


def bubbles(out: Path, *extra: str) -> int:
    return main(["bubbles", str(CASE), "--out", str(out), *SHORT, *extra])


def one_line(capsys, *words: str) -> str:
    """The error line of the last run, checked: one line, the command's prefix, no traceback,
    every word of ``words`` in it."""
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    assert "\n" not in err, err
    assert err.startswith("vfbubbles bubbles: error: "), err
    for word in words:
        assert word in err, (word, err)
    return err


def test_exit_codes_are_distinct():
    codes = [failures.OK, failures.INTERNAL, failures.BAD_INPUT, failures.NO_SPACE,
             failures.NOT_PERMITTED, failures.NOT_A_FOLDER, failures.NO_MEMORY,
             failures.CORRUPT, failures.INTERRUPTED]  # fmt: skip
    assert len(set(codes)) == len(codes)


@needs_case
def test_out_under_a_regular_file_exits_5(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    assert bubbles(afile / "out") == failures.NOT_A_FOLDER
    one_line(capsys, "not a folder", str(afile))
    assert bubbles(afile) == failures.NOT_A_FOLDER
    one_line(capsys, str(afile))
    assert afile.read_text() == "not a folder"


@needs_case
@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores file permissions")
def test_read_only_out_exits_4(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    out.chmod(0o500)
    try:
        assert bubbles(out) == failures.NOT_PERMITTED
    finally:
        out.chmod(0o700)
    one_line(capsys, "permission denied", str(out))


@needs_case
@pytest.mark.parametrize(
    ("number", "words"),
    [(errno.EACCES, ["permission denied"]), (errno.EROFS, ["read-only file system"])],
)
def test_a_refused_write_exits_4(number, words, tmp_path, capsys, monkeypatch):
    """As the read-only test, for root too: the bubble writer is refused."""

    def refused(path, data):
        raise OSError(number, os.strerror(number), str(path))

    monkeypatch.setattr(ply, "atomic_write_bytes", refused)
    assert bubbles(tmp_path / "out") == failures.NOT_PERMITTED
    one_line(capsys, *words, "frame_000000.ply")


@needs_case
def test_a_full_disk_exits_3_and_names_the_folder(tmp_path, capsys, monkeypatch):
    def full(path, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # a write names no file

    monkeypatch.setattr(ply, "atomic_write_bytes", full)
    out = tmp_path / "out"
    assert bubbles(out) == failures.NO_SPACE
    one_line(capsys, "no space left", str(out))


@needs_case
def test_verbose_adds_the_traceback(tmp_path, capsys, monkeypatch):
    def full(path, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(ply, "atomic_write_bytes", full)
    assert bubbles(tmp_path / "out", "-v") == failures.NO_SPACE
    err = capsys.readouterr().err
    assert "Traceback" in err
    assert err.strip().splitlines()[-1].startswith("vfbubbles bubbles: error: no space left")


@needs_case
def test_huge_substeps_are_refused_at_once_naming_the_bound(tmp_path, capsys):
    t0 = time.perf_counter()
    assert bubbles(tmp_path / "out", "--substeps", "1e21") == failures.BAD_INPUT
    assert time.perf_counter() - t0 < AT_ONCE_S
    one_line(capsys, "substeps = 1e+21", f"[1, {failures.MAX_SUBSTEPS}]")
    assert not (tmp_path / "out").exists()


@needs_case
def test_a_tiny_cell_size_is_refused_before_allocating(tmp_path, capsys):
    t0 = time.perf_counter()
    assert bubbles(tmp_path / "out", "--cell-size", "1e-5") == failures.NO_MEMORY
    assert time.perf_counter() - t0 < AT_ONCE_S
    one_line(capsys, "cell_size 1e-05 m", "cells", "TB", f"{failures.MAX_CELLS:,}")


@needs_case
def test_a_truncated_checkpoint_exits_7(tmp_path, capsys):
    out = tmp_path / "out"
    assert bubbles(out) == 0
    checkpoint = out / ".state" / "checkpoint.npz"
    data = checkpoint.read_bytes()
    checkpoint.write_bytes(data[: len(data) // 2])
    assert bubbles(out, "--resume") == failures.CORRUPT
    one_line(capsys, "checkpoint", str(checkpoint))
    checkpoint.write_bytes(b"")
    assert bubbles(out, "--resume") == failures.CORRUPT
    one_line(capsys, "checkpoint", str(checkpoint))


def test_check_cells_against_the_memory_available():
    failures.check_cells(1000, "a grid", available=10**9)
    with pytest.raises(failures.SizeError, match=r"a grid gives 1e\+06 cells \(64 MB\).*1 MB"):
        failures.check_cells(1e6, "a grid", available=10**6)
    with pytest.raises(failures.SizeError, match="cells allowed"):
        failures.check_cells(float("inf"), "a grid", available=10**9)


def test_available_memory_is_positive_where_known():
    m = failures.available_memory()
    assert m is None or m > 0


@pytest.mark.parametrize(
    ("value", "ok"),
    [(1, True), (5.0, True), (10_000, True), (0, False), (10_001, False), (2.5, False),
     (float("inf"), False), (float("nan"), False), (True, False), ("3", False)],
)  # fmt: skip
def test_check_count(value, ok):
    if ok:
        assert failures.check_count(value, "n", 1, 10_000) == int(value)
    else:
        with pytest.raises(ValueError, match=r"n = .*: expected an integer in \[1, 10000\]"):
            failures.check_count(value, "n", 1, 10_000)


def test_failure_maps_every_kind_to_one_line():
    where = Path("/some/out")
    cases = [
        (OSError(errno.ENOSPC, "x"), failures.NO_SPACE, "no space left on device (/some/out)"),
        (OSError(errno.ENOTDIR, "x", "/a/f/out"), failures.NOT_A_FOLDER, "(/a/f/out)"),
        (OSError(errno.EISDIR, "x", "/a/d"), failures.NOT_A_FOLDER, "is a folder"),
        (OSError(errno.EACCES, "x", "/o/.frame.ply.abc.tmp"), failures.NOT_PERMITTED, "(/o)"),
        (FileExistsError("our own message"), failures.BAD_INPUT, "our own message"),
        (FileNotFoundError(errno.ENOENT, "x", "/none"), failures.BAD_INPUT, "(/none)"),
        (MemoryError(), failures.NO_MEMORY, "out of memory"),
        (failures.CheckpointError("bad ckpt"), failures.CORRUPT, "bad ckpt"),
        (ValueError("theta1"), failures.BAD_INPUT, "theta1"),
        (EOFError("No data left"), failures.CORRUPT, "truncated"),
        (KeyboardInterrupt(), failures.INTERRUPTED, "interrupted"),
        (RuntimeError("boom\nmore"), failures.INTERNAL, "RuntimeError: boom (run with -v"),
    ]
    for exc, code, words in cases:
        f = failures.failure(exc, where)
        assert f.code == code, (exc, f)
        assert words in f.message, (exc, f)
        assert "\n" not in f.message


@pytest.mark.parametrize(
    ("exc", "code", "words"),
    [(KeyboardInterrupt(), failures.INTERRUPTED, "interrupted"),
     (RuntimeError("a bug"), failures.INTERNAL, "error: RuntimeError: a bug")],
)  # fmt: skip
def test_interrupts_and_bugs_are_one_line_too(exc, code, words, capsys, monkeypatch):
    from vfbubbles import cli

    def raising(args):
        raise exc

    monkeypatch.setitem(cli.COMMANDS, "scenes", raising)
    assert main(["scenes"]) == code
    err = capsys.readouterr().err.strip()
    assert err.startswith("vfbubbles scenes: ") and words in err, err
    assert "\n" not in err and "Traceback" not in err


def test_scene_frames_and_coupled_steps_are_bounded(tmp_path, capsys):
    too_many = str(failures.MAX_FRAMES + 1)
    assert main(["demo", "pipe", "--out", str(tmp_path), "--frames", too_many, "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"frames = {too_many}" in err and "Traceback" not in err
    args = ["simulate", "soap", "--out", str(tmp_path / "s"), "--coupled", "--coupled-steps"]
    assert main([*args, str(failures.MAX_SUBSTEPS + 1), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "coupled steps per frame" in err and f"[1, {failures.MAX_SUBSTEPS}]" in err


def test_a_scene_grid_beyond_the_cell_bound_is_refused_before_allocating(tmp_path, capsys):
    from importlib import resources

    text = resources.files("vfbubbles.workflow.scenes").joinpath("pipe.toml").read_text()
    assert "cells = [20, 20, 100]" in text
    scene = tmp_path / "huge.toml"
    scene.write_text(text.replace("cells = [20, 20, 100]", "cells = [20000, 20000, 100000]"))
    t0 = time.perf_counter()
    assert main(["simulate", str(scene), "--out", str(tmp_path / "o"), "--quality", "full"]) == 6
    assert time.perf_counter() - t0 < AT_ONCE_S
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "cells = [20000, 20000, 100000]" in err and "4e+13 cells" in err


def test_an_sph_scene_beyond_the_particle_bound_is_refused_before_allocating(tmp_path, capsys):
    from importlib import resources

    text = resources.files("vfbubbles.workflow.scenes").joinpath("soap.toml").read_text()
    assert "particle_radius = 0.0025 " in text and "particle_radius = 0.005 " in text
    scene = tmp_path / "huge.toml"
    scene.write_text(text.replace("particle_radius = 0.0025 ", "particle_radius = 0.00001 "))
    t0 = time.perf_counter()
    out = tmp_path / "o"
    assert main(["simulate", str(scene), "--out", str(out), "--quality", "full"]) == 6
    assert time.perf_counter() - t0 < AT_ONCE_S
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "particle_radius 1e-05 m" in err and "particles allowed" in err
    assert not out.exists()


def test_check_particles_against_the_memory_available():
    failures.check_particles(1000, "a lattice", available=10**9)
    with pytest.raises(failures.SizeError, match=r"up to 1e\+06 particles \(160 MB\).*1 MB"):
        failures.check_particles(1e6, "a lattice", available=10**6)
    with pytest.raises(failures.SizeError, match="particles allowed"):
        failures.check_particles(failures.MAX_PARTICLES + 1.0, "a lattice", available=10**15)
