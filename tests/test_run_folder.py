"""The run folder's lock and modes: two runs never mix or lose work in one ``OUT/``.

Every comparison is byte for byte over every file of the run folder but ``.state/`` (the
checkpoints and the manifest) and ``.lock``: an interrupted, repaired, extended or replaced run
must leave exactly the files of one uninterrupted run. Most runs use a small synthetic frame
cache through ``vfbubbles.cli.main`` in this process; the runs that must be separate processes
(two runs at once, a run killed mid-way, a lock held elsewhere) start ``python -m vfbubbles``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from vfbubbles import GridFrame, Phases, UniformGrid
from vfbubbles.cli import main
from vfbubbles.core.failures import BAD_INPUT, BUSY, FINISHED_WORK, FinishedWorkError, FolderBusy
from vfbubbles.io.cache import CacheWriter, FrameCache
from vfbubbles.io.runfolder import Manifest, RunLock
from vfbubbles.workflow.run_modes import run_session
from vfbubbles.workflow.scene import load_scene
from vfbubbles.workflow.scene_run import run_scene

REPO = Path(__file__).resolve().parents[1]
CASE = REPO.parent / "shared" / "data" / "openfoam" / "bubbleColumn2D"
needs_case = pytest.mark.skipif(
    not CASE.is_dir(), reason="shared/data/openfoam/bubbleColumn2D is not beside the repo"
)

#: Frames of the synthetic cache; the runs use 0:3 and extend to 0:5.
N_FRAMES = 5

#: Seconds a subprocess may take before the test gives up on it (a run takes a few).
PROCESS_TIMEOUT = 120

#: The three flags every refusal of finished work must name.
FLAGS = ("--resume", "--extend", "--overwrite")

#: Names outside the outputs: compared by no output comparison.
NOT_OUTPUTS = (".state", ".lock")


def write_cache(path: Path, n_frames: int = N_FRAMES, shape=(8, 8, 10)) -> Path:
    """A bubbly box with a gas layer on top and random flows: a few thousand bubbles per frame
    (as ``tests/test_cli.py``)."""
    grid = UniformGrid(np.zeros(3), np.full(3, 0.1), shape, {"z+": "open"})
    rng = np.random.default_rng(1)
    with CacheWriter(path, kind="grid", phases=Phases.two_phase(), grid=grid) as w:
        for i in range(n_frames):
            alpha = np.clip(0.3 + 0.1 * rng.standard_normal(grid.shape), 0.0, 1.0)
            alpha[:, :, -1] = 1.0
            u = 0.2 * rng.standard_normal((*grid.shape, 3))
            w.write(i, GridFrame.from_densities(0.05 * i, alpha, 1000.0, 1.2, u, u + 0.05))
    return path


def files_of(out: Path, skip: tuple[str, ...] = NOT_OUTPUTS) -> dict[str, bytes]:
    """Every file under ``out`` (relative name -> bytes), but those under a top-level name in
    ``skip``."""
    found = {}
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out)
        if rel.parts[0] not in skip and p.is_file():
            found[rel.as_posix()] = p.read_bytes()
    return found


def assert_same_files(a: Path, b: Path, skip: tuple[str, ...] = NOT_OUTPUTS) -> None:
    """``a`` and ``b`` hold the same files with the same bytes (a difference named by file, not
    dumped)."""
    fa, fb = files_of(a, skip), files_of(b, skip)
    assert sorted(fa) == sorted(fb)
    differ = [name for name in fa if fa[name] != fb[name]]
    assert not differ, f"files that differ: {differ}"


def assert_unchanged(out: Path, before: dict[str, bytes]) -> None:
    """``out`` holds exactly the files of ``before`` (taken with ``skip=(".lock",)``), .state too."""
    after = files_of(out, skip=(".lock",))
    assert sorted(after) == sorted(before)
    differ = [name for name in after if after[name] != before[name]]
    assert not differ, f"files changed: {differ}"


def bubbles(source: Path, out: Path, *options: str, quiet: bool = True) -> int:
    """``vfbubbles bubbles SOURCE --out OUT [-q] OPTIONS`` in this process; its exit status."""
    return main(["bubbles", str(source), "--out", str(out), *(["-q"] if quiet else []), *options])


def command(source: Path, out: Path, *options: str) -> list[str]:
    """``vfbubbles bubbles`` as a separate process."""
    return [sys.executable, "-m", "vfbubbles", "bubbles", str(source), "--out", str(out), "-q",
            *options]  # fmt: skip


def start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def finish(proc: subprocess.Popen) -> tuple[int, str]:
    """Wait for ``proc``; its exit status and stderr."""
    _, err = proc.communicate(timeout=PROCESS_TIMEOUT)
    return proc.returncode, err


def wait_for(condition: Callable[[], bool], proc: subprocess.Popen, what: str) -> None:
    """Poll ``condition`` until true; fail when ``proc`` ends first or it takes too long."""
    deadline = time.monotonic() + PROCESS_TIMEOUT
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"the run ended (exit {proc.returncode}) before {what}: "
                        f"{proc.stderr.read()}")  # fmt: skip
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


def lock_text(out: Path) -> str:
    return (out / ".lock").read_text() if (out / ".lock").exists() else ""


def one_line(err: str) -> str:
    """The one line a refused command prints (progress bars are off with -q)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def copy_run(run: Path, to: Path) -> Path:
    shutil.copytree(run, to)
    return to


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return write_cache(tmp_path_factory.mktemp("cache") / "flow.zarr")


@pytest.fixture(scope="module")
def run03(cache, tmp_path_factory) -> Path:
    """An uninterrupted run of frames 0:3, seed 0 (tests copy it before changing anything)."""
    out = tmp_path_factory.mktemp("run03") / "out"
    assert bubbles(cache, out, "--frames", "0:3") == 0
    return out


@pytest.fixture(scope="module")
def run05(cache, tmp_path_factory) -> Path:
    """An uninterrupted run of frames 0:5."""
    out = tmp_path_factory.mktemp("run05") / "out"
    assert bubbles(cache, out, "--frames", "0:5") == 0
    return out


@pytest.fixture(scope="module")
def other_run(cache, tmp_path_factory) -> Path:
    """Another run: frames 0:2 with seed 7."""
    out = tmp_path_factory.mktemp("other") / "out"
    assert bubbles(cache, out, "--frames", "0:2", "--seed", "7") == 0
    return out


# -- 1. two runs at once -------------------------------------------------------------------


@needs_case
def test_two_runs_at_once_one_refused_other_unharmed(tmp_path):
    out, lone = tmp_path / "out", tmp_path / "lone"
    first = start(command(CASE, out, "--frames", "10:13", "--seed", "0"))
    alone = start(command(CASE, lone, "--frames", "10:13", "--seed", "0"))
    try:
        wait_for(lambda: lock_text(out).strip() != "", first, "the first run took the lock")
        # stopped while it holds the lock, so the second surely finds it held
        first.send_signal(signal.SIGSTOP)
        try:
            code, err = finish(start(command(CASE, out, "--frames", "10:13", "--seed", "7")))
        finally:
            first.send_signal(signal.SIGCONT)
        line = one_line(err)
        assert code == BUSY, err
        assert f"pid {first.pid} on {socket.gethostname()}" in line
        assert str(out) in line
        assert finish(first)[0] == 0
        assert finish(alone)[0] == 0
    finally:
        for p in (first, alone):
            if p.poll() is None:
                p.kill()
    assert_same_files(out, lone)
    assert lock_text(out) == ""  # released: emptied, not removed


# -- 2. a stale lock -------------------------------------------------------------------------


def dead_pid() -> int:
    """The pid of a process that has ended."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_lock_is_taken_over(run03, cache, tmp_path, capsys):
    out = copy_run(run03, tmp_path / "out")
    pid = dead_pid()
    holder = {"pid": pid, "host": socket.gethostname(), "started": "2020-01-01T00:00:00+0000"}
    (out / ".lock").write_text(json.dumps(holder) + "\n")
    capsys.readouterr()
    assert bubbles(cache, out, "--frames", "0:3", "--resume", quiet=False) == 0
    err = capsys.readouterr().err
    assert "taking over the lock" in err
    assert f"pid {pid} on {socket.gethostname()}" in err
    assert_same_files(out, run03)
    assert lock_text(out) == ""


# -- 3. refusals -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "differs"),
    [
        (["--frames", "0:2"], ("frames 0..2", "frames 0..1")),
        (["--frames", "0:3", "--seed", "7", "--resume"], ("seed", "0 -> 7")),
        (["--frames", "0:3", "--resume", "--surface-threshold", "0.2"], ("threshold", "0.2")),
        (["--frames", "0:3", "--seed", "7"], ("seed", "0 -> 7")),
    ],
    ids=["other-frames", "other-seed-resume", "other-threshold-resume", "other-seed"],
)
def test_other_run_is_refused_and_folder_unchanged(run03, cache, tmp_path, capsys, options,
                                                   differs):  # fmt: skip
    out = copy_run(run03, tmp_path / "out")
    before = files_of(out, skip=(".lock",))
    capsys.readouterr()
    assert bubbles(cache, out, *options) == FINISHED_WORK
    line = one_line(capsys.readouterr().err)
    for word in (*FLAGS, *differs, str(out)):
        assert word in line, (word, line)
    assert_unchanged(out, before)
    assert lock_text(out) == ""


@pytest.mark.parametrize("flag", [[], ["--resume"], ["--extend"], ["--overwrite"]],
                         ids=["no-flag", "resume", "extend", "overwrite"])  # fmt: skip
def test_folder_that_is_not_a_run_is_refused(cache, tmp_path, capsys, flag):
    """No mode moves or deletes the user's own files (not even a lock file is left)."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("not a run's\n")
    (out / "data").mkdir()
    (out / "data" / "x.csv").write_text("1,2\n")
    before = files_of(out, skip=())
    capsys.readouterr()
    assert bubbles(cache, out, "--frames", "0:3", *flag) == FINISHED_WORK
    line = one_line(capsys.readouterr().err)
    assert "notes.txt" in line and str(out) in line
    assert_unchanged(out, before)
    assert not (out / ".lock").exists()


def test_bad_input_into_new_folder_leaves_nothing(tmp_path, capsys):
    out = tmp_path / "outs" / "new"
    (tmp_path / "outs").mkdir()
    capsys.readouterr()
    assert bubbles(tmp_path / "no_such_case", out) == BAD_INPUT
    line = one_line(capsys.readouterr().err)
    assert "no_such_case" in line
    assert list((tmp_path / "outs").iterdir()) == []


def test_bad_input_into_finished_folder_changes_nothing(run03, tmp_path):
    out = copy_run(run03, tmp_path / "out")
    before = files_of(out, skip=(".lock",))
    for flag in ([], ["--resume"], ["--overwrite"]):
        assert bubbles(tmp_path / "no_such_case", out, *flag) == BAD_INPUT
        assert_unchanged(out, before)


# -- 4. --extend -----------------------------------------------------------------------------


def test_extend_equals_one_long_run(run03, run05, cache, tmp_path):
    out = copy_run(run03, tmp_path / "out")
    assert bubbles(cache, out, "--frames", "3:5", "--extend") == 0
    assert_same_files(out, run05)  # every file: bubbles, meshes, stats, run.json, scene.usdc
    assert json.loads((out / "run.json").read_text())["frames"] == list(range(5))


def test_extend_with_a_gap_is_refused(run03, cache, tmp_path, capsys):
    out = copy_run(run03, tmp_path / "out")
    before = files_of(out, skip=(".lock",))
    capsys.readouterr()
    assert bubbles(cache, out, "--frames", "4:5", "--extend") == FINISHED_WORK
    line = one_line(capsys.readouterr().err)
    for word in (*FLAGS, "frames 0..2", "frame 4", str(out)):
        assert word in line, (word, line)
    assert_unchanged(out, before)


# -- 5. --resume repairs -------------------------------------------------------------------


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def flip_byte(path: Path) -> None:
    """Alter one byte in the middle, keeping the size (only the digest can tell)."""
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def damage_many(out: Path) -> None:
    (out / "bubbles" / "frame_000001.ply").unlink()
    truncate(out / "surfaces" / "frame_000002.ply")
    (out / "foam" / "frame_000000.ply").unlink()
    truncate(out / "scene.usdc")
    truncate(out / "stats.csv")


def damage_manifest_tail(out: Path) -> None:
    """The manifest's last line cut short (a run killed while recording), its file deleted."""
    manifest = out / ".state" / "manifest.jsonl"
    lines = manifest.read_bytes().splitlines(keepends=True)
    last = json.loads(lines[-1])
    manifest.write_bytes(b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    if "file" in last:
        (out / last["file"]).unlink()
    truncate(out / "scene.usdc")


def damage_bubbles_byte(out: Path) -> None:
    flip_byte(out / "bubbles" / "frame_000002.ply")


def damage_surface_byte(out: Path) -> None:
    flip_byte(out / "surfaces" / "frame_000001.ply")


def damage_foam_and_usd_bytes(out: Path) -> None:
    flip_byte(out / "foam" / "frame_000002.ply")
    flip_byte(out / "scene.usdc")


@pytest.mark.parametrize(
    "damage",
    [
        damage_many,
        damage_bubbles_byte,
        damage_surface_byte,
        damage_foam_and_usd_bytes,
        damage_manifest_tail,
    ],
    ids=[
        "deleted-and-truncated",
        "bubble-byte",
        "surface-byte",
        "foam-and-usd-bytes",
        "manifest-cut",
    ],
)
def test_resume_repairs_to_the_uninterrupted_run(run03, cache, tmp_path, damage):
    out = copy_run(run03, tmp_path / "out")
    damage(out)
    with pytest.raises(AssertionError):
        assert_same_files(out, run03)  # the damage is real
    assert bubbles(cache, out, "--frames", "0:3", "--resume") == 0
    assert_same_files(out, run03)
    assert_manifest_vouches(out)


def assert_manifest_vouches(out: Path) -> None:
    """The manifest records every per-frame file and the stage with their bytes (what a next
    ``--resume`` trusts)."""
    manifest = Manifest(out)
    for stage in ("bubbles", "surfaces", "foam"):
        for path in sorted((out / stage).glob("*.ply")):
            assert manifest.verified(stage, path), path
    assert manifest.verified("usd", out / "scene.usdc")


def test_same_run_again_into_finished_folder_changes_nothing(run03, cache, tmp_path):
    out = copy_run(run03, tmp_path / "out")
    assert bubbles(cache, out, "--frames", "0:3") == 0
    assert_same_files(out, run03)


def test_same_run_again_without_flag_completes_it(run03, cache, tmp_path):
    out = copy_run(run03, tmp_path / "out")
    damage_many(out)
    assert bubbles(cache, out, "--frames", "0:3") == 0
    assert_same_files(out, run03)


# -- 6. --overwrite --------------------------------------------------------------------------


def test_overwrite_replaces_another_run(other_run, run03, cache, tmp_path):
    out = copy_run(other_run, tmp_path / "out")
    assert bubbles(cache, out, "--frames", "0:3", "--seed", "0", "--overwrite") == 0
    assert not (out / ".previous").exists()
    assert_same_files(out, run03)


@pytest.mark.parametrize("then", ["--overwrite", "--resume"])
def test_overwrite_killed_keeps_old_run_aside(other_run, run03, cache, tmp_path, capsys, then):
    out = copy_run(other_run, tmp_path / "out")
    old = files_of(other_run, skip=(".lock",))
    proc = start(command(cache, out, "--frames", "0:3", "--overwrite"))
    try:
        wait_for(lambda: (out / ".previous").is_dir()
                 and (out / "bubbles" / "frame_000001.ply").exists(),
                 proc, "the overwrite wrote its second frame")  # fmt: skip
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=PROCESS_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    # the old run is whole, aside; the lock names the killed run
    assert_unchanged(out / ".previous", old)
    assert json.loads(lock_text(out))["pid"] == proc.pid
    capsys.readouterr()
    assert bubbles(cache, out, "--frames", "0:3", then, quiet=False) == 0
    assert "taking over the lock" in capsys.readouterr().err
    assert not (out / ".previous").exists()
    assert_same_files(out, run03)


# -- 7. scene runs ---------------------------------------------------------------------------


def assert_same_frames(a: Path, b: Path) -> None:
    """Two frame caches hold the same frames, field by field."""
    ca, cb = FrameCache.open(a), FrameCache.open(b)
    assert list(ca.indices) == list(cb.indices)
    for i in ca.indices:
        fa, fb = ca.frame(int(i)), cb.frame(int(i))
        for f in dataclasses.fields(fa):
            va, vb = getattr(fa, f.name), getattr(fb, f.name)
            if isinstance(va, np.ndarray):
                np.testing.assert_array_equal(va, vb, err_msg=f"frame {i} {f.name}")
            else:
                assert va == vb, (i, f.name)


def test_scene_extend_equals_direct_run(tmp_path):
    scene = load_scene("pipe")
    out, direct = tmp_path / "out", tmp_path / "direct"
    run_scene(scene, out, frames=2, pictures=False)
    before = files_of(out, skip=(".lock",))
    with pytest.raises(FinishedWorkError, match="--extend"):
        run_scene(scene, out, frames=3, pictures=False)
    assert_unchanged(out, before)
    run_scene(scene, out, frames=3, pictures=False, extend=True)
    run_scene(scene, direct, frames=3, pictures=False)
    assert_same_frames(out / "flow.zarr", direct / "flow.zarr")
    assert len(FrameCache.open(out / "flow.zarr")) == 3
    for name in ("stats.csv", "run.json"):
        assert (out / name).read_bytes() == (direct / name).read_bytes(), name
    assert_same_files(out, direct)  # every file: bubbles, meshes, stage, flow.zarr


def test_scene_resume_recomputes_a_damaged_flow_cache(tmp_path):
    """A chunk of the primary simulation's cache deleted or altered after the run: --resume runs
    the primary solver again (nothing else changes), and an intact cache is not simulated again."""
    scene = load_scene("pipe")
    out, direct = tmp_path / "out", tmp_path / "direct"
    run_scene(scene, direct, frames=2, pictures=False)
    run_scene(scene, out, frames=2, pictures=False)
    s = run_scene(scene, out, frames=2, pictures=False, resume=True)
    assert s.primary["resumed_from"] == 2  # whole: nothing simulated again
    chunks = sorted(p for p in (out / "flow.zarr").rglob("*") if p.is_file() and p.stat().st_size)
    chunks[len(chunks) // 2].write_bytes(b"\0" * chunks[len(chunks) // 2].stat().st_size)
    chunks[-1].unlink()
    s = run_scene(scene, out, frames=2, pictures=False, resume=True)
    assert s.primary["resumed_from"] == 0  # simulated again from the first frame
    assert_same_files(out, direct)


# -- 8. the lock itself ------------------------------------------------------------------------

#: A process that tries the lock of a folder (argv[1]): prints "busy: MESSAGE" or "free".
TRY_LOCK = """
import sys
from vfbubbles.core.failures import FolderBusy
from vfbubbles.io.runfolder import Manifest, RunLock
try:
    with RunLock(sys.argv[1]):
        print("free")
except FolderBusy as e:
    print("busy:", e)
"""

#: A process that holds the lock of a folder (argv[1]) until its stdin closes.
HOLD_LOCK = """
import sys
from vfbubbles.io.runfolder import Manifest, RunLock
with RunLock(sys.argv[1]):
    print("locked", flush=True)
    sys.stdin.read()
"""


def try_lock(out: Path) -> str:
    """What another process finds: ``"free"`` or ``"busy: ..."``."""
    done = subprocess.run([sys.executable, "-c", TRY_LOCK, str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=PROCESS_TIMEOUT, check=True)  # fmt: skip
    return done.stdout.strip()


def test_lock_is_reentrant_in_a_process_and_exclusive_between(tmp_path):
    out = tmp_path / "out"
    host = socket.gethostname()
    with run_session(out) as outer:
        holder = json.loads(lock_text(out))
        assert (holder["pid"], holder["host"]) == (os.getpid(), host)
        with run_session(out) as inner:
            assert inner is outer  # one folder, one manifest for every stage of the run
            assert f"pid {os.getpid()} on {host}" in try_lock(out)
        # the inner session's end does not give the outer one's lock away
        assert json.loads(lock_text(out))["pid"] == os.getpid()
        assert try_lock(out).startswith("busy:")
    assert lock_text(out) == ""
    assert try_lock(out) == "free"


def test_lock_held_by_another_process_refuses_this_one(cache, tmp_path, capsys):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(out)], cwd=REPO,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(FolderBusy, match=f"pid {holder.pid} on {socket.gethostname()}"):
            RunLock(out).acquire()
        with pytest.raises(FolderBusy), run_session(out):
            pass
        capsys.readouterr()
        assert bubbles(cache, out, "--frames", "0:3") == BUSY
        assert f"pid {holder.pid}" in one_line(capsys.readouterr().err)
        assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing written
    finally:
        holder.stdin.close()
        holder.wait(timeout=PROCESS_TIMEOUT)
    assert holder.returncode == 0
    with RunLock(out):
        assert json.loads(lock_text(out))["pid"] == os.getpid()
    assert lock_text(out) == ""


@pytest.mark.parametrize("flag", [[], ["--resume"], ["--extend"], ["--overwrite"]],
                         ids=["no-flag", "resume", "extend", "overwrite"])  # fmt: skip
def test_finished_folder_locked_elsewhere_is_left_alone(run03, cache, tmp_path, capsys, flag):
    out = copy_run(run03, tmp_path / "out")
    before = files_of(out, skip=(".lock",))
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(out)], cwd=REPO,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        capsys.readouterr()
        # --overwrite too: nothing of a live run is moved aside
        assert bubbles(cache, out, "--frames", "0:5" if flag else "0:3", *flag) == BUSY
        assert f"pid {holder.pid}" in one_line(capsys.readouterr().err)
        assert_unchanged(out, before)
    finally:
        holder.stdin.close()
        holder.wait(timeout=PROCESS_TIMEOUT)


# ---- found while writing these tests ----------------------------------------------------------


def test_bad_input_leaves_no_created_parent_folder(tmp_path, capsys):
    """A refused run into OUT whose parents do not exist removes OUT but not the parents that
    RunLock.acquire's mkdir(parents=True) created."""
    (tmp_path / "outs").mkdir()
    out = tmp_path / "outs" / "missing" / "parent" / "new"
    assert bubbles(tmp_path / "no_such_case", out) == BAD_INPUT
    assert list((tmp_path / "outs").iterdir()) == []


def test_extend_after_a_damaged_frame_equals_one_long_run(run03, run05, cache, tmp_path, capsys):
    """--extend on a run with a missing bubble file restarts the model from frame 0 but feeds it
    the first *asked* frame (3) as frame 0: exit 2, 'frame 1: time 0.05 s is not after frame 0
    (0.15 s)'. Expected: the missing frame made again, then the extension: equal to 0:5."""
    out = copy_run(run03, tmp_path / "out")
    (out / "bubbles" / "frame_000001.ply").unlink()
    assert bubbles(cache, out, "--frames", "3:5", "--extend") == 0, capsys.readouterr().err
    assert_same_files(out, run05)


def test_remove_temporaries_clears_every_stage_folder_and_keeps_finished_files(tmp_path):
    from vfbubbles.io import runfolder as rf

    folder = rf.RunFolder(tmp_path / "run")
    dirs = [*rf.PLY_STAGES, rf.FRAMES, rf.FINAL, rf.VTK, *(f"{rf.VTK}/{s}" for s in rf.VTK_SERIES)]
    temps, kept = [], []
    for d in dirs:
        (folder.path / d).mkdir(parents=True, exist_ok=True)
        temps.append(folder.path / d / ".frame_000001.ply.ab12.tmp")
        kept.append(folder.path / d / "frame_000001.ply")
    for p in temps + kept:
        p.write_bytes(b"x")
    assert sorted(folder.remove_temporaries()) == sorted(temps)
    assert all(p.exists() for p in kept) and not any(p.exists() for p in temps)
    assert rf.LARGE in rf.PLY_STAGES  # the large bubbles' folder among them
