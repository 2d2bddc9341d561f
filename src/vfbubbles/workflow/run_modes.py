"""What a run may do with a run folder that already holds work: continue, extend, replace, refuse.

A run into ``OUT/`` is one of four modes (:class:`Mode`):

- ``fresh`` (no flag): into an empty or new folder; into a folder that holds this same run (same
  source, parameters and frames) it checks and completes it, as ``resume`` does; a folder that
  holds another run, or files that are not a run's, is refused.
- ``resume``: continue the run in ``OUT/`` (same source, parameters and frames): every finished
  file is checked against the manifest, and what is missing or corrupt is made again.
- ``extend``: add frames after the last frame of the run in ``OUT/`` (same source and
  parameters): the result equals one run over all the frames.
- ``overwrite``: move the run in ``OUT/`` aside (``OUT/.previous/``) and start afresh; the old
  run is deleted only once the new one finishes.

Every refusal is a :class:`~vfbubbles.core.failures.FinishedWorkError` that says what differs
and names the three flags; nothing is written or deleted before the decision.
"""

from __future__ import annotations

import contextlib
import enum
import logging
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from vfbubbles.core.failures import FinishedWorkError
from vfbubbles.io.runfolder import LOCK, RunFolder

log = logging.getLogger("vfbubbles")

#: The stages whose files come from the bubble model's run (``run.json``): a folder holding them
#: without a ``run.json`` holds work of an unknown run.
BUBBLE_STAGES = ("bubbles", "surfaces", "foam", "usd", "frames")

#: How the flags are spelled in messages.
FLAGS = "--resume continues it, --extend adds frames after its last, --overwrite replaces it"


class Mode(enum.StrEnum):
    """What a run does with the work already in its folder (see the module docstring)."""

    FRESH = "fresh"
    RESUME = "resume"
    EXTEND = "extend"
    OVERWRITE = "overwrite"


def mode_of(resume: bool = False, extend: bool = False, overwrite: bool = False) -> Mode:
    """The mode of the ``resume`` / ``extend`` / ``overwrite`` flags (at most one may be set)."""
    given = [m for m, on in ((Mode.RESUME, resume), (Mode.EXTEND, extend),
                             (Mode.OVERWRITE, overwrite)) if on]  # fmt: skip
    if len(given) > 1:
        raise ValueError(f"--{given[0]} and --{given[1]} exclude each other: choose one")
    return given[0] if given else Mode.FRESH


@dataclass(frozen=True)
class Plan:
    """What a run will do in its folder.

    Attributes:
        action: ``"fresh"`` (start from nothing: the folder holds no run, or it was moved
            aside) or ``"continue"`` (the folder holds this run, or the start of it: check what
            is finished, make what is missing, then go on).
        frames: The frames of the whole run: the earlier run's and the added ones with
            ``extend``.
    """

    action: str
    frames: list[int]


def differences(earlier: dict, now: dict, ignore: Sequence[str] = ()) -> list[str]:
    """What differs between two run descriptions, as ``"params.seed 0 -> 7"`` items (nested
    tables flattened; keys in ``ignore`` skipped)."""
    out: list[str] = []

    def walk(a: Any, b: Any, prefix: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b), key=str):
                if k not in ignore or prefix:
                    walk(a.get(k), b.get(k), f"{prefix}{k}.")
            return
        if a != b:
            out.append(f"{prefix[:-1]} {_short(a)} -> {_short(b)}")

    walk(earlier, now, "")
    return out


def _short(value: Any, limit: int = 40) -> str:
    text = str(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def frames_text(frames: Sequence[int]) -> str:
    """``"frames 10..12"`` (or ``"frame 4"``, ``"no frame"``)."""
    if not frames:
        return "no frame"
    if len(frames) == 1:
        return f"frame {frames[0]}"
    return f"frames {frames[0]}..{frames[-1]}"


def refusal(folder: RunFolder, what: str) -> FinishedWorkError:
    """The error for a run that would replace or mix with the finished work in ``folder``."""
    return FinishedWorkError(
        f"{folder.path} holds finished work: {what}; {FLAGS} (deleted once the new run "
        "finishes), or write to another --out"
    )


def plan_run(
    folder: RunFolder, run: dict, mode: Mode, indices: Sequence[int], what: str = "run"
) -> Plan:
    """Decide what a run does in ``folder`` (see the module docstring).

    Args:
        folder: The run folder (locked by the caller).
        run: The new run's description (``run.json``), with its ``"frames"``.
        mode: The mode asked for.
        indices: Every stored frame index of the source, in order (``extend`` must add the
            frames right after the earlier run's last).
        what: What the folder would hold, for messages (``"run"``, ``"scene run"``).

    Raises:
        FinishedWorkError: the folder holds another run (or files that are not a run's) and
            the mode does not allow what this run would do.
    """
    frames = list(run["frames"])
    refuse_foreign(folder)  # never moved aside, never deleted: not a run's files
    if mode is Mode.OVERWRITE:
        return Plan("fresh", frames)
    earlier = folder.earlier_run()
    if earlier is None:
        if folder.has_work(stages=BUBBLE_STAGES):
            raise refusal(folder, "output files without a run.json")
        return Plan("fresh", frames)
    old = [int(i) for i in earlier.get("frames", [])]
    diff = differences(earlier, run, ignore=("frames",))
    if diff:
        raise refusal(folder, f"a {what} of {frames_text(old)} with other settings "
                              f"({'; '.join(diff[:3])})")  # fmt: skip
    if frames == old:
        if mode is Mode.FRESH:
            log.info("%s holds this same %s: checking and completing it", folder.path, what)
        return Plan("continue", frames)
    if mode is not Mode.EXTEND:
        raise refusal(
            folder, f"a {what} of {frames_text(old)}, this one asks {frames_text(frames)}"
        )
    return Plan("continue", extended_frames(folder, old, frames, list(indices)))


def refuse_foreign(folder: RunFolder) -> None:
    """Refuse a folder that holds files no run writes (the user's own): no mode may move or
    delete them."""
    foreign = folder.foreign_entries()
    if foreign:
        raise FinishedWorkError(
            f"{folder.path} is not a vfbubbles run folder (it holds {', '.join(foreign[:3])}"
            f"{', ...' if len(foreign) > 3 else ''}): write to a new or empty --out"
        )


def extended_frames(folder: RunFolder, old: list[int], asked: list[int], indices: list[int]):
    """The frames of a run ``old`` extended by the frames of ``asked`` after its last: they
    must follow it directly in the source (``indices``); frames of ``asked`` up to the last
    old one must be old ones."""
    last = old[-1]
    added = [i for i in asked if i > last]
    stray = sorted(set(i for i in asked if i <= last) - set(old))
    if stray:
        raise refusal(folder, f"a run of {frames_text(old)}; --extend adds frames after "
                              f"frame {last}, not {frames_text(stray)}")  # fmt: skip
    if added:
        pos = indices.index(last) if last in indices else None
        if pos is None or pos + 1 >= len(indices) or indices[pos + 1] != added[0]:
            raise refusal(folder, f"a run of {frames_text(old)}; --extend must go on at the "
                                  f"next stored frame, not at frame {added[0]}")  # fmt: skip
        log.info("extending %s by %s", frames_text(old), frames_text(added))
    return old + added


def check_identities(folder: RunFolder, identities: dict[str, Any], mode: Mode) -> None:
    """Refuse a run whose stages would mix files made with other parameters into ``folder``:
    ``identities`` maps a stage (``"surfaces"``, ...) to the parameters its files will be made
    with; a stage whose manifest records others is refused unless ``mode`` is ``overwrite``."""
    if mode is Mode.OVERWRITE:
        return
    for stage, identity in identities.items():
        if not folder.manifest.same_identity(stage, identity):
            diff = differences({stage: folder.manifest.identity(stage)}, {stage: identity})
            raise refusal(folder, f"{stage} made with other settings ({'; '.join(diff[:3])})")


@contextlib.contextmanager
def run_session(out: str | os.PathLike) -> Iterator[RunFolder]:
    """Hold the run folder ``out`` for one run: its lock for the ``with`` block, and, once the
    outermost session of this process on it ends without an error, the deletion of a run that
    ``--overwrite`` moved aside. A stage run by another on the same folder (the bubbles of a
    scene run) joins the open session and gets the same :class:`RunFolder`
    (``RunFolder.of``).

    Raises:
        core.failures.FolderBusy: another live run holds the folder.
    """
    folder = RunFolder(out)
    created = _missing_folders(folder.path)
    new_lock = not (folder.path / LOCK).exists()
    try:
        with folder.lock:
            key = os.path.realpath(folder.path)
            outer = key not in RunFolder.open_runs
            if outer:
                RunFolder.open_runs[key] = folder
                folder.remove_temporaries()  # a killed run's: nobody else writes here now
            try:
                yield RunFolder.open_runs[key]
                if outer:
                    RunFolder.open_runs[key].drop_previous()
            finally:
                if outer:
                    del RunFolder.open_runs[key]
    except BaseException:
        if new_lock:
            _remove_if_unused(folder, created)
        raise


def _missing_folders(path) -> list:
    """``path`` and those of its parents that do not exist yet, deepest first."""
    missing = []
    p = os.path.abspath(path)
    while not os.path.exists(p) and p != os.path.dirname(p):
        missing.append(p)
        p = os.path.dirname(p)
    return missing


def _remove_if_unused(folder: RunFolder, created: list) -> None:
    """After a failed run that brought the lock file (and ``created`` folders): remove what it
    made where it wrote nothing else, so a run refused for bad input leaves nothing behind."""
    with contextlib.suppress(OSError):
        if {p.name for p in folder.path.iterdir()} <= {LOCK}:
            (folder.path / LOCK).unlink(missing_ok=True)
            for p in created:
                os.rmdir(p)
        elif folder.foreign_entries() and not folder.has_work():
            (folder.path / LOCK).unlink(missing_ok=True)  # the user's folder: as it was
