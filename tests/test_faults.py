"""Runs that never lose or mix work: every write failing in turn, hard kills, a full disk.

A run of ``vfbubbles bubbles`` on ``tests/data/column2d`` (three stored frames of the real
OpenFOAM bubble column) makes a fixed sequence of atomic writes, each ending in one
``os.replace``, and of manifest appends. Each test breaks one of them (an ``OSError`` injected
at that call, a ``SIGKILL`` of a running process, a tmpfs that fills up) and then checks:

- the failing run exits with the code of its ``errno`` (3 full disk, 4 permission denied or
  read-only), printing one line ``vfbubbles bubbles: error: ...`` that names a path of the run
  folder, no traceback;
- nothing half-written is left: every per-frame file, ``run.json`` and the stage present equal
  the uninterrupted run's (``stats.csv`` may hold fewer rows), and no temporary file remains
  (after a kill, a temporary file cannot be removed by the process that made it: see
  :func:`output_files`);
- ``--resume`` then finishes with exit 0 and the run folder holds exactly the files of the
  uninterrupted run, byte for byte (``.state/`` and ``.lock`` are not outputs), each recorded in
  the manifest with its digest.

Cases: every write of the run with a full disk, and the first and last write of each kind of
file with permission denied and a read-only file system in turn (:func:`write_faults`); every
manifest append, half its line written before the disk fills; a ``SIGKILL`` during each stage
of ``vfbubbles bubbles`` (bubbles, surfaces, foam, usd) and of a 3-frame ``pipe`` scene
(simulate, render), at a seeded moment; a failed rename of a picture, the video and the
statistics plot; a tmpfs that fills in the second and in the third frame.

Pictures and video: two uninterrupted scene runs on this machine gave byte-identical
``frames/*.png`` and ``video.mp4``, so they are compared byte for byte like every other file.
``stats.png`` draws the run folder's name in its title, so every run of a test and its
reference run write into folders of the same name (``.../run``).
"""

from __future__ import annotations

import builtins
import errno
import hashlib
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from vfbubbles.cli import main
from vfbubbles.core import failures
from vfbubbles.io import runfolder as rf

REPO = Path(__file__).resolve().parents[1]
FIXTURE = Path(__file__).resolve().parent / "data" / "column2d"

#: Stored frames of the fixture (times 10, 10.5, 11 s).
N_FRAMES = 3

#: Top-level names of a run folder that are not outputs: never compared.
NOT_OUTPUTS = (rf.STATE, rf.LOCK)

#: Outputs that grow while a run goes on: an interrupted run may hold an earlier, shorter
#: version (fewer rows, fewer frames in the cache); every other file present must be final.
GROWING = (rf.STATS_CSV, rf.FLOW)

#: The scene run of the hard-kill tests: small, but every stage of a scene (simulate to video).
SCENE = ["simulate", "pipe", "--frames", "3"]

#: Seconds a subprocess may take before a test gives up on it (a run takes a few).
PROCESS_TIMEOUT = 300

#: Seconds between two looks at a running process's folder: the USD stage takes ~0.1 s.
POLL_S = 0.0005

#: Seed of the moments the hard-kill tests kill at.
SEED = 17

#: The package's message and exit code for each injected ``errno``.
ERRNO_WORDS = {
    errno.ENOSPC: ("no space left on device", failures.NO_SPACE),
    errno.EACCES: ("permission denied", failures.NOT_PERMITTED),
    errno.EROFS: ("read-only file system", failures.NOT_PERMITTED),
}


# -- what a run writes, in order ---------------------------------------------------------------


def frame_file(stage: str, i: int) -> str:
    return f"{stage}/{rf.frame_name(i, 'ply')}"


def expected_events(n_frames: int = N_FRAMES) -> list[tuple[str, str]]:
    """The atomic writes (``("replace", file)``) and manifest lines (``("record", "stage:file")``,
    ``("identity", stage)``) of an uninterrupted ``vfbubbles bubbles`` run, in order: each frame's
    bubbles before its stats row and its checkpoint, each file recorded right after its rename."""
    ev = [("replace", rf.RUN_JSON)]
    for i in range(n_frames):
        table = f"{rf.LARGE}/{rf.frame_name(i, rf.LARGE_TABLE)}"  # the large bubbles' table
        ev += [("replace", frame_file(rf.BUBBLES, i)), ("record", f"{rf.BUBBLES}:{frame_file(rf.BUBBLES, i)}"),
               ("replace", table), ("record", f"{rf.LARGE}:{table}"),
               ("replace", rf.STATS_CSV), ("replace", ".state/checkpoint.npz")]  # fmt: skip
    ev += [("identity", rf.SURFACES), ("identity", rf.FOAM)]
    for stage in (rf.SURFACES, rf.LARGE, rf.FOAM):  # the large meshes: the surfaces' cavities
        for i in range(n_frames):
            ev += [("replace", frame_file(stage, i)), ("record", f"{stage}:{frame_file(stage, i)}")]
    ev += [("replace", rf.USD_STAGE), ("record", f"usd:{rf.USD_STAGE}"), ("identity", "usd_inputs")]
    return ev


EVENTS = expected_events()
WRITES = [name for kind, name in EVENTS if kind == "replace"]
APPENDS = [f"{kind}:{name}" for kind, name in EVENTS if kind != "replace"]


def write_kind(name: str) -> str:
    """What a write makes: its folder for per-frame files (``bubbles``), else its name."""
    folder, _, file = name.rpartition("/")
    return folder if rf.frame_index(file, "ply") is not None else name


def write_faults() -> list:
    """``(k, errno)``: every write with a full disk; with a refused write (EACCES and EROFS in
    turn) the first and the last write of each kind of file (:func:`write_kind`), so every
    stage meets both."""
    cases = [pytest.param(k, errno.ENOSPC, id=f"{k:02d}-{name}-ENOSPC")
             for k, name in enumerate(WRITES, 1)]  # fmt: skip
    kinds = [write_kind(name) for name in WRITES]
    picked = sorted({kinds.index(c) + 1 for c in kinds}
                    | {len(kinds) - kinds[::-1].index(c) for c in kinds})  # fmt: skip
    for j, k in enumerate(picked):
        number = (errno.EACCES, errno.EROFS)[j % 2]
        cases.append(pytest.param(k, number,
                                  id=f"{k:02d}-{WRITES[k - 1]}-{errno.errorcode[number]}"))  # fmt: skip
    return cases


# -- run folders ---------------------------------------------------------------------------------


def is_temporary(name: str) -> bool:
    """An unfinished file of an atomic write (``.NAME.XXXX.tmp``, ``.scene.PID.HEX.tmp.usdc``,
    ``.video.PID.tmp.mp4``) or of the frame cache (``.flow.zarr.creating-...``)."""
    return name.startswith(".") and (".tmp" in name or ".creating-" in name)


def temporary_files(folder: Path) -> list[str]:
    """Every temporary file or folder anywhere under ``folder`` (``.state/`` included)."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                  if is_temporary(p.name))  # fmt: skip


def output_files(folder: Path, temporary: bool = False) -> dict[str, str]:
    """The outputs of a run folder: relative name -> SHA-256, every file but those under
    ``.state/`` and ``.lock``; temporary files only with ``temporary`` (a killed run's cannot
    be removed by the run that made them)."""
    found = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if rel.parts[0] in NOT_OUTPUTS or not p.is_file():
            continue
        if not temporary and any(is_temporary(part) for part in rel.parts):
            continue
        found[rel.as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return found


def assert_same_outputs(got: Path, want: Path) -> None:
    """``got`` holds exactly the outputs of ``want``, byte for byte (differences named)."""
    a, b = output_files(got), output_files(want)
    missing, extra = sorted(set(b) - set(a)), sorted(set(a) - set(b))
    differ = sorted(n for n in set(a) & set(b) if a[n] != b[n])
    assert not (missing or extra or differ), f"missing {missing}, extra {extra}, differ {differ}"


def assert_nothing_half_written(got: Path, want: Path) -> None:
    """Every output of an interrupted run ``got`` equals the finished run's (``want``), but those
    that grow as the run goes on (:data:`GROWING`); ``stats.csv`` holds the first rows."""
    a, b = output_files(got), output_files(want)
    final = [n for n in a if not n.startswith(GROWING)]
    assert set(final) <= set(b), sorted(set(final) - set(b))
    differ = [n for n in final if a[n] != b[n]]
    assert not differ, f"half-written or wrong files: {differ}"
    if rf.STATS_CSV in a:
        rows = (got / rf.STATS_CSV).read_text().splitlines()
        assert rows == (want / rf.STATS_CSV).read_text().splitlines()[: len(rows)]


def assert_manifest_vouches(folder: Path) -> None:
    """Every per-frame file and the stage are recorded in the manifest with their bytes."""
    m = rf.Manifest(folder)
    for stage in (rf.BUBBLES, rf.SURFACES, rf.FOAM):
        for _, path in rf.frame_files(folder / stage, "ply"):
            assert m.verified(stage, path), path
    assert m.verified("usd", folder / rf.USD_STAGE)


def assert_one_line(err: str, command: str, words: str, folder: Path) -> str:
    """The error output of a failed run: one line, the command's prefix, ``words`` and a path
    inside ``folder`` in it, no traceback."""
    line = err.strip()
    assert "Traceback" not in err, err
    assert line and "\n" not in line, err
    assert line.startswith(f"vfbubbles {command}: error: "), line
    assert words in line, line
    assert str(folder) in line, line
    return line


def bubbles(out: Path, *options: str) -> int:
    """``vfbubbles bubbles FIXTURE --out OUT -q OPTIONS`` in this process; its exit status."""
    return main(["bubbles", str(FIXTURE), "--out", str(out), "-q", *options])


# -- counting and failing calls ------------------------------------------------------------------


class Events:
    """Records the ``os.replace`` calls and manifest appends of runs in this process, and fails
    the ``fail_replace``-th rename or the ``fail_append``-th append (with ``number``).

    Args:
        out: The run folder (names are recorded relative to it).
        fail_replace: Which ``os.replace`` raises (1-based), or None.
        fail_append: Which append to the manifest writes half its line and raises, or None.
        number: The ``errno`` of the raised ``OSError``.
    """

    def __init__(self, out: Path, fail_replace=None, fail_append=None, number=errno.ENOSPC):
        self.out = out
        self.fail_replace, self.fail_append, self.number = fail_replace, fail_append, number
        self.log: list[tuple[str, str]] = []
        self.replaces = self.appends = 0

    def error(self) -> OSError:
        return OSError(self.number, os.strerror(self.number))

    def install(self, monkeypatch: pytest.MonkeyPatch) -> None:
        real_replace, real_open, real_append = os.replace, builtins.open, rf.Manifest._append
        events = self

        def replace(src, dst, *args, **kwargs):
            name = Path(os.path.relpath(dst, events.out))
            if name.parts[0] == os.pardir:  # not the run's (numba's cache, fonts, ...)
                return real_replace(src, dst, *args, **kwargs)
            events.replaces += 1
            if events.replaces == events.fail_replace:
                raise events.error()
            real_replace(src, dst, *args, **kwargs)
            events.log.append(("replace", name.as_posix()))

        def append(self, entry: dict) -> None:
            real_append(self, entry)
            if "identity" in entry:
                events.log.append(("identity", entry["stage"]))
            else:
                events.log.append(("record", f"{entry['stage']}:{entry['file']}"))

        def manifest_open(file, mode="r", *args, **kwargs):
            f = real_open(file, mode, *args, **kwargs)
            if mode == "ab" and Path(file).name == rf.MANIFEST:
                events.appends += 1
                if events.appends == events.fail_append:
                    return HalfWrite(f, events.error())
            return f

        monkeypatch.setattr(os, "replace", replace)
        monkeypatch.setattr(rf.Manifest, "_append", append)
        # the manifest's own open(): builtins stay untouched for everyone else
        monkeypatch.setattr(rf, "open", manifest_open, raising=False)


class HalfWrite:
    """A file whose first write stores half its bytes and then fails (a disk filling up)."""

    def __init__(self, f, error: OSError) -> None:
        self.f, self.err = f, error

    def __enter__(self) -> HalfWrite:
        return self

    def __exit__(self, *exc) -> None:
        self.f.close()

    def tell(self) -> int:
        return self.f.tell()

    def write(self, data: bytes) -> int:
        self.f.write(data[: len(data) // 2])
        self.f.flush()
        raise self.err


# -- the uninterrupted runs ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, list[tuple[str, str]]]:
    """The uninterrupted run (``.../run``) and its events (:class:`Events`)."""
    out = tmp_path_factory.mktemp("reference") / "run"
    events = Events(out)
    with pytest.MonkeyPatch.context() as mp:
        events.install(mp)
        assert bubbles(out) == 0
    return out, events.log


@pytest.fixture(scope="module")
def scene_reference(tmp_path_factory) -> Path:
    """The uninterrupted scene run (``.../run``)."""
    out = tmp_path_factory.mktemp("scene_reference") / "run"
    assert main([*SCENE, "--out", str(out), "-q"]) == 0
    return out


def test_every_output_is_written_atomically_in_order(reference):
    out, log = reference
    assert log == EVENTS
    written = {name for kind, name in log if kind == "replace"}
    assert set(output_files(out, temporary=True)) <= written
    assert temporary_files(out) == []
    assert_manifest_vouches(out)


# -- 2. every write failing in turn --------------------------------------------------------------


@pytest.mark.parametrize("k, number", write_faults())
def test_a_failed_write_exits_cleanly_and_resume_completes(
    k, number, reference, tmp_path, capsys, monkeypatch
):
    ref, _ = reference
    out = tmp_path / "run"
    words, code = ERRNO_WORDS[number]
    with monkeypatch.context() as mp:
        events = Events(out, fail_replace=k, number=number)
        events.install(mp)
        assert bubbles(out) == code
    assert events.replaces == k
    assert_one_line(capsys.readouterr().err, "bubbles", words, out)
    if out.exists():
        assert temporary_files(out) == []
        assert_nothing_half_written(out, ref)
    assert bubbles(out, "--resume") == 0, capsys.readouterr().err
    assert_same_outputs(out, ref)
    assert_manifest_vouches(out)


@pytest.mark.parametrize("k", range(1, len(APPENDS) + 1),
                         ids=[f"{k:02d}-{a}" for k, a in enumerate(APPENDS, 1)])  # fmt: skip
def test_a_failed_manifest_append_exits_cleanly_and_resume_completes(
    k, reference, tmp_path, capsys, monkeypatch
):
    ref, _ = reference
    out = tmp_path / "run"
    with monkeypatch.context() as mp:
        events = Events(out, fail_append=k)
        events.install(mp)
        assert bubbles(out) == failures.NO_SPACE
    assert events.appends == k
    assert_one_line(capsys.readouterr().err, "bubbles", "no space left on device", out)
    assert temporary_files(out) == []
    assert_nothing_half_written(out, ref)
    # the manifest ends in half a line: the resumed run must neither trip on it nor trust it
    assert not (out / rf.STATE / rf.MANIFEST).read_bytes().endswith(b"\n")
    assert bubbles(out, "--resume") == 0, capsys.readouterr().err
    assert_same_outputs(out, ref)
    assert_manifest_vouches(out)


# -- 3. hard kills -------------------------------------------------------------------------------


def started(out: Path, stage: str) -> Callable[[], bool]:
    """Whether ``stage`` of a run into ``out`` has begun: its folder holds an entry (a finished
    file or an atomic write's temporary), or for ``usd`` the stage's temporary file exists."""
    folders = {"simulate": out / rf.FLOW / "frames", "render": out / rf.FRAMES}

    def check() -> bool:
        if stage == "usd":
            return any(n.startswith(".scene.") for n in _names(out))
        return bool(_names(folders.get(stage, out / stage)))

    return check


def _names(folder: Path) -> list[str]:
    try:
        return os.listdir(folder)
    except FileNotFoundError:
        return []


def kill_during(argv: list[str], stage_started: Callable[[], bool], delay: float) -> None:
    """Run ``argv`` as a process and ``SIGKILL`` it ``delay`` s after ``stage_started()``; fail
    when it ends before."""
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + PROCESS_TIMEOUT
        while not stage_started():
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"the run ended (exit {proc.poll()}) before the stage began: "
                            f"{proc.stderr.read().decode()}")  # fmt: skip
            time.sleep(POLL_S)
        time.sleep(delay)
        assert proc.poll() is None, "the run finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=PROCESS_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL


#: Longest wait after a stage begins before the kill, s: within the stage's own time (bubbles
#: ~0.6 s, surfaces ~0.5, foam ~0.3, usd ~0.07; simulate ~1.5, render ~4 for the scene).
KILL_WITHIN = {"bubbles": 0.3, "surfaces": 0.2, "foam": 0.1, "usd": 0.01,
               "simulate": 0.8, "render": 1.5}  # fmt: skip


@pytest.mark.parametrize("stage", ["bubbles", "surfaces", "foam", "usd"])
def test_killed_bubbles_run_resumes_to_the_same_files(stage, reference, tmp_path, capsys):
    ref, _ = reference
    out = tmp_path / "run"
    delay = random.Random(f"{SEED}-{stage}").uniform(0.0, KILL_WITHIN[stage])
    argv = [sys.executable, "-m", "vfbubbles", "bubbles", str(FIXTURE), "--out", str(out), "-q"]
    kill_during(argv, started(out, stage), delay)
    assert_nothing_half_written(out, ref)
    assert bubbles(out, "--resume") == 0, capsys.readouterr().err
    assert_same_outputs(out, ref)
    assert_manifest_vouches(out)


@pytest.mark.parametrize("stage", ["simulate", "render"])
def test_killed_scene_run_resumes_to_the_same_files(stage, scene_reference, tmp_path, capsys):
    out = tmp_path / "run"
    delay = random.Random(f"{SEED}-{stage}").uniform(0.0, KILL_WITHIN[stage])
    argv = [sys.executable, "-m", "vfbubbles", *SCENE, "--out", str(out), "-q"]
    kill_during(argv, started(out, stage), delay)
    assert_nothing_half_written(out, scene_reference)
    assert main([*SCENE, "--out", str(out), "--resume", "-q"]) == 0, capsys.readouterr().err
    assert_same_outputs(out, scene_reference)
    assert_manifest_vouches(out)


# -- 4. a disk that fills up ---------------------------------------------------------------------


def mount_tmpfs(where: Path, kib: int, remount: bool = False) -> None:
    """Mount (or resize) a tmpfs of ``kib`` KiB at ``where``; skip the test where not allowed."""
    opts = f"remount,size={kib}k" if remount else f"size={kib}k"
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)],
                           capture_output=True, text=True, timeout=30)  # fmt: skip
    except (OSError, subprocess.SubprocessError) as e:
        pytest.skip(f"cannot mount a tmpfs here ({e})")
    if r.returncode != 0:
        if remount:
            pytest.fail(f"cannot resize the tmpfs at {where}: {r.stderr.strip()}")
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")


@pytest.fixture
def small_disk(tmp_path):
    """A folder for a tmpfs (:func:`mount_tmpfs`), unmounted after the test."""
    where = tmp_path / "disk"
    where.mkdir()
    yield where
    if os.path.ismount(where):
        subprocess.run(["umount", str(where)], check=False, timeout=30)
        if os.path.ismount(where):
            subprocess.run(["umount", "-l", str(where)], check=False, timeout=30)


def disk_use_kib(folder: Path) -> int:
    """KiB a finished run folder takes on disk (its checkpoint included)."""
    return sum(p.stat().st_blocks * 512 for p in folder.rglob("*") if p.is_file()) // 1024


#: How full the disk gets, as a part of what the finished run takes: in the bubbles of the second
#: frame, and of the third (a checkpoint is written beside the last one, so the peak is higher).
FULL_AT = {"frame 1": 0.25, "frame 2": 0.5}


@pytest.mark.parametrize("when", list(FULL_AT))
def test_full_disk_keeps_finished_frames_and_resume_completes(when, reference, small_disk, capsys):
    ref, _ = reference
    mount_tmpfs(small_disk, int(FULL_AT[when] * disk_use_kib(ref)))
    out = small_disk / "run"
    assert bubbles(out) == failures.NO_SPACE
    assert_one_line(capsys.readouterr().err, "bubbles", "no space left on", out)
    assert temporary_files(out) == []
    assert output_files(out), "the disk filled before any file was written"
    assert_nothing_half_written(out, ref)
    mount_tmpfs(small_disk, 64 * 1024, remount=True)
    assert bubbles(out, "--resume") == 0, capsys.readouterr().err
    assert_same_outputs(out, ref)
    assert_manifest_vouches(out)
    shutil.rmtree(out)


#: The picture writes of a scene run: a frame, the video (its own temporary file), the plot.
PICTURE_WRITES = [f"{rf.FRAMES}/{rf.frame_name(0, 'png')}", rf.VIDEO, rf.STATS_PNG]


@pytest.mark.parametrize("name", PICTURE_WRITES)
def test_a_failed_picture_write_exits_cleanly_and_resume_completes(
    name, scene_reference, tmp_path, capsys, monkeypatch
):
    """A scene run whose pictures were lost is resumed; the rename of ``name`` fails (full
    disk); the next ``--resume`` completes it."""
    out = tmp_path / "run"
    shutil.copytree(scene_reference, out)
    shutil.rmtree(out / rf.FRAMES)
    (out / rf.VIDEO).unlink()
    (out / rf.STATS_PNG).unlink()
    real_replace = os.replace

    def replace(src, dst, *args, **kwargs):
        if Path(dst) == out / name:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_replace(src, dst, *args, **kwargs)

    resume = [*SCENE, "--out", str(out), "--resume", "-q"]
    with monkeypatch.context() as mp:
        mp.setattr(os, "replace", replace)
        assert main(resume) == failures.NO_SPACE
    assert_one_line(capsys.readouterr().err, "simulate", "no space left on device", out)
    assert temporary_files(out) == []
    assert_nothing_half_written(out, scene_reference)
    assert main(resume) == 0, capsys.readouterr().err
    assert_same_outputs(out, scene_reference)


# ---- found while writing these tests --------------------------------------------------------


def test_full_disk_in_the_usd_stage_exits_3_naming_the_stage(reference, small_disk, capsys):
    """A full disk while USD saves the stage (``pxr.Tf.ErrorException``, not an OSError) is exit 3
    naming the stage."""
    ref, _ = reference
    usd_kib = (ref / rf.USD_STAGE).stat().st_blocks // 2
    mount_tmpfs(small_disk, disk_use_kib(ref) - usd_kib // 2)  # full halfway through the stage
    out = small_disk / "run"
    rc = bubbles(out)
    err = capsys.readouterr().err
    assert rc == failures.NO_SPACE, err
    assert_one_line(err, "bubbles", "no space left on", out)


def test_resume_removes_the_temporary_files_of_a_killed_run(reference, tmp_path, capsys):
    """The temporary file of a run killed while writing the stage is removed by the next run."""
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "vfbubbles", "bubbles", str(FIXTURE), "--out", str(out), "-q"]
    kill_during(argv, started(out, "usd"), 0.0)
    assert temporary_files(out)  # the killed run's
    assert bubbles(out, "--resume") == 0, capsys.readouterr().err
    assert temporary_files(out) == []


def test_video_on_a_full_disk_is_not_replaced_by_a_truncated_one(
    scene_reference, small_disk, capsys
):
    """A video ffmpeg could not finish (full disk) never replaces the good one: exit 3, one
    line, the old video kept."""
    mount_tmpfs(small_disk, 64 * 1024)
    out = small_disk / "run"
    shutil.copytree(scene_reference, out)
    used = os.statvfs(small_disk)
    used_kib = (used.f_blocks - used.f_bfree) * used.f_frsize // 1024
    mount_tmpfs(small_disk, used_kib + 100, remount=True)  # less than the video, more than the plot
    r = subprocess.run(
        [sys.executable, "-m", "vfbubbles", "render", str(out), "-q"],
        capture_output=True,
        text=True,
    )
    assert (out / rf.VIDEO).read_bytes() == (scene_reference / rf.VIDEO).read_bytes()
    assert r.returncode == failures.NO_SPACE, r.stderr
    assert_one_line(r.stderr, "render", "no space left on", out)


def test_stats_png_does_not_depend_on_the_folder_name(tmp_path, scene_reference):
    """stats.png does not depend on the run folder's name (its title is the run's source)."""
    from vfbubbles.viz.stats_plot import plot_stats

    pngs = []
    for name in ("run", "another_name"):
        d = tmp_path / name
        d.mkdir()
        shutil.copy(scene_reference / rf.STATS_CSV, d / rf.STATS_CSV)
        pngs.append(plot_stats(d).read_bytes())
    assert pngs[0] == pngs[1]
