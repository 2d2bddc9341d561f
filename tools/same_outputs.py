"""Byte-for-byte comparison of the run outputs of two commits: the check behind a pure refactor.

Runs the same commands in a checkout of BASE and in the working tree, each with ``PYTHONPATH`` at
its own ``src/`` (one virtualenv serves both, as ``ab-bench`` does), each writing into the same
output path (the USD stage records the path it was written to), then compares every file of the
two output folders by SHA-256. The cases:

- ``demo``: ``vfbubbles demo`` (the soap scene at preview size: flow cache, bubbles, surfaces,
  foam, USD stage, stats, pictures and video);
- ``column2d``: ``vfbubbles bubbles`` on the shared OpenFOAM case ``bubbleColumn2D``.

Usage::

    .venv/bin/python tools/same_outputs.py BASE [--case demo --case column2d] [--demo-frames N]

Prints one line per case (``same`` or the files that differ) and ``identical=<bool>`` last; exits
1 when any file differs or a command fails.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COLUMN_2D = ROOT.parent / "shared" / "data" / "openfoam" / "bubbleColumn2D"


def case_command(case: str, out: Path, demo_frames: int | None) -> list[str]:
    """The ``vfbubbles`` argument list of one case, writing into ``out``."""
    if case == "demo":
        extra = ["--frames", str(demo_frames)] if demo_frames else []
        return ["demo", "--out", str(out), "-q", *extra]
    if case == "column2d":
        return ["bubbles", str(COLUMN_2D), "--out", str(out), "-q"]
    raise ValueError(f"unknown case {case!r} (demo, column2d)")


def digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every file below ``folder``, keyed by its relative path."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def run_case(tree: Path, case: str, work: Path, keep: Path, demo_frames: int | None) -> None:
    """Run one case with the code of ``tree`` into ``work`` and move the result to ``keep``."""
    shutil.rmtree(work, ignore_errors=True)
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    env.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    cmd = [sys.executable, "-m", "vfbubbles.cli", *case_command(case, work, demo_frames)]
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"same_outputs: {case} failed in {tree}: {done.stderr.strip()[-400:]}")
    shutil.move(str(work), str(keep))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", help="the commit to compare against (for example HEAD~1)")
    ap.add_argument("--case", action="append", choices=["demo", "column2d"],
                    help="a case to run (default: both)")  # fmt: skip
    ap.add_argument("--demo-frames", type=int, help="frames of the demo (default: the scene's)")
    args = ap.parse_args()
    cases = args.case or ["demo", "column2d"]
    tmp = Path(tempfile.mkdtemp(prefix="same_outputs_"))
    base_tree = tmp / "base"
    subprocess.run(["git", "worktree", "add", "-q", "--detach", str(base_tree), args.base],
                   cwd=ROOT, check=True)  # fmt: skip
    same = True
    try:
        for case in cases:
            work = tmp / "run" / case
            for side, tree in (("base", base_tree), ("work", ROOT)):
                run_case(tree, case, work, tmp / side / case, args.demo_frames)
            a, b = digests(tmp / "base" / case), digests(tmp / "work" / case)
            differ = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
            same &= not differ
            print(
                f"{case}: {len(a)} files, " + ("same" if not differ else f"differ: {differ[:10]}")
            )
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(base_tree)], cwd=ROOT)
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"identical={same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
