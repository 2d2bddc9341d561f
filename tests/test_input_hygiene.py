"""Input hygiene of the readers: file bytes in messages are escaped and short, list counts are
checked, and series files may not name files outside their folder unless allowed."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

from vfbubbles import FrameError
from vfbubbles.cli import main
from vfbubbles.io.readers import open_source
from vfbubbles.io.readers.openfoam import OpenFOAMCase
from vfbubbles.io.readers.particles import ParticleFiles
from vfbubbles.io.readers.text import QUOTE_LIMIT, is_outside, printable
from vfbubbles.io.readers.vtk import VTKSeries

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "openfoam"
needs_data = pytest.mark.skipif(
    not DATA.is_dir(), reason="shared/data/openfoam is not beside the repo"
)
#: Terminal escapes (clear screen, set title, bell), a carriage return and a long tail.
EVIL = b"\x1b[2J\x1b]0;pwned\x07\r\t" + b"A" * 300
CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
DENSITIES = {"air": 1.2, "water": 1000.0}


def assert_clean(message: str) -> None:
    """No control character (ESC included) in the message."""
    assert not CONTROL.search(message), repr(message)


def test_printable_escapes_and_cuts():
    text = printable(EVIL)
    assert_clean(text)
    assert text.startswith(r"\x1b[2J\x1b]0;pwned\x07\r\t")
    assert len(text) == QUOTE_LIMIT and text.endswith("…")
    assert printable(b"ok \xff") == r"ok \xff"  # invalid UTF-8 shown as its byte
    assert printable("\u202eabc") == r"\u202eabc"  # a bidirectional override is escaped too
    assert printable("plain") == "plain"
    cut = printable("\x1b" * 100, limit=10)
    assert cut == r"\x1b\x1b" + "…"  # escapes are never cut in half


def test_corrupt_ply_is_quoted_escaped_and_short(tmp_path):
    header = b"ply\nformat ascii 1.0\ncomment time " + EVIL + b"\nelement vertex 1\n"
    props = b"property float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n"
    (tmp_path / "p_0000.ply").write_bytes(header + props)
    with pytest.raises(FrameError) as err:
        ParticleFiles(str(tmp_path / "p_%04d.ply"), DENSITIES).frame(0)
    message = str(err.value)
    assert_clean(message)
    quoted = re.search(r"comment '(.*)' does not give a time", message).group(1)
    assert len(quoted) <= QUOTE_LIMIT and quoted.startswith(r"time \x1b[2J")


def test_corrupt_ply_header_from_plyfile_is_escaped(tmp_path):
    (tmp_path / "q_0000.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty "
                                          + EVIL + b"\nend_header\n1\n")  # fmt: skip
    with pytest.raises(FrameError, match="not a readable PLY file") as err:
        ParticleFiles(str(tmp_path / "q_%04d.ply"), DENSITIES).frame(0)
    message = str(err.value)
    assert_clean(message)
    quoted = re.search(r"not a readable PLY file \(\w+: (.*)\)$", message).group(1)
    assert len(quoted) <= QUOTE_LIMIT and r"\x1b[2J" in quoted


def copy_case(tmp_path: Path, times: tuple[str, ...] = ("0", "0.5")) -> Path:
    """A writable copy of bubbleColumn2D with its first time folders."""
    src = DATA / "bubbleColumn2D"
    dst = tmp_path / "case"
    for name in ("system", "constant", *times):
        shutil.copytree(src / name, dst / name)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst


def edit_list(path: Path, change: int) -> None:
    """Drop (change < 0) or repeat (change > 0) values of the file's internalField list."""
    lines = path.read_text().split("\n")
    first = lines.index("(") + 5
    if change < 0:
        del lines[first : first - change]
    else:
        lines[first:first] = [lines[first]] * change
    path.write_text("\n".join(lines))


@needs_data
@pytest.mark.parametrize(("field", "change"), [("alpha.air", -2), ("alpha.air", 3), ("U.air", -2)])
def test_openfoam_list_count_mismatch_names_file_and_counts(tmp_path, field, change):
    case = copy_case(tmp_path)
    n = OpenFOAMCase(case).mesh.n_cells
    edit_list(case / "0.5" / field, change)
    with pytest.raises(FrameError) as err:
        OpenFOAMCase(case).frame(1)
    message = str(err.value)
    assert f"0.5/{field}: the list holds {n + change} values, its count says {n}" in message
    assert f"field {field} at time 0.5" in message


@needs_data
def test_openfoam_parser_message_is_escaped(tmp_path):
    case = copy_case(tmp_path, ("0",))
    f = case / "constant" / "thermophysicalProperties.air"
    f.write_bytes(f.read_bytes().replace(b"perfectGas", b"perfectGas " + EVIL, 1))
    with pytest.raises(FrameError, match=r"thermophysicalProperties\.air") as err:
        OpenFOAMCase(case)
    assert_clean(str(err.value))


def write_frame(path: Path) -> str:
    """A tiny image-data frame (alpha.air, U.water); returns its file name."""
    img = pv.ImageData(dimensions=(3, 3, 3), spacing=(0.1, 0.1, 0.1))
    img.cell_data["alpha.air"] = np.full(img.n_cells, 0.25)
    img.cell_data["U.water"] = np.zeros((img.n_cells, 3))
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)
    return path.name


def write_pvd(path: Path, names: list[str]) -> Path:
    sets = "".join(f'<DataSet timestep="{i}" file="{n}"/>' for i, n in enumerate(names))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f'<VTKFile type="Collection"><Collection>{sets}</Collection></VTKFile>')
    return path


def write_series(path: Path, names: list[str]) -> Path:
    files = [{"name": n, "time": float(i)} for i, n in enumerate(names)]
    path.write_text(json.dumps({"file-series-version": "1.0", "files": files}))
    return path


@pytest.fixture
def outside(tmp_path) -> dict[str, Path]:
    """Series files in a/b/ whose second entry lies outside a/b/ (relative or absolute)."""
    folder = tmp_path / "a" / "b"
    write_frame(folder / "f0.vti")
    elsewhere = tmp_path / "x.vti"
    write_frame(elsewhere)
    return {
        "pvd relative": write_pvd(folder / "up.pvd", ["f0.vti", "../../x.vti"]),
        "pvd absolute": write_pvd(folder / "abs.pvd", ["f0.vti", str(elsewhere)]),
        "series relative": write_series(folder / "up.vti.series", ["f0.vti", "sub/../../../x.vti"]),
        "series absolute": write_series(folder / "abs.vti.series", ["f0.vti", str(elsewhere)]),
    }


@pytest.mark.parametrize("which", ["pvd relative", "pvd absolute", "series relative",
                                   "series absolute"])  # fmt: skip
def test_series_entries_outside_their_folder_are_refused_unless_allowed(outside, which):
    path = outside[which]
    with pytest.raises(FrameError, match=r"entry 1 \(time 1\) names '.*x\.vti', outside") as err:
        VTKSeries(path, densities=DENSITIES)
    assert str(path) in str(err.value)
    with pytest.raises(FrameError, match="outside the folder"):
        open_source(path, densities=DENSITIES)
    s = VTKSeries(path, densities=DENSITIES, allow_outside=True)
    assert len(s) == 2 and s.frame(1).cell_alpha_g.mean() == pytest.approx(0.25)
    assert len(open_source(path, densities=DENSITIES, allow_outside=True)) == 2


def test_cli_allow_outside_follows_the_entry_only_when_asked(outside, capsys):
    path = str(outside["pvd relative"])
    assert main(["info", path, "--densities", "water=1000,air=1.2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "outside the folder" in err and "Traceback" not in err
    assert main(["info", path, "--densities", "water=1000,air=1.2", "--allow-outside"]) == 0


def test_series_entries_inside_their_folder_are_read(tmp_path):
    folder = tmp_path / "data"
    write_frame(folder / "sub" / "f1.vti")
    write_frame(folder / "f0.vti")
    s = VTKSeries(write_pvd(folder / "ok.pvd", ["f0.vti", "sub/../sub/f1.vti"]),
                  densities=DENSITIES)  # fmt: skip
    assert len(s) == 2


def test_ensight_case_naming_a_file_outside_is_refused(tmp_path):
    case = tmp_path / "ens" / "flow.case"
    case.parent.mkdir()
    case.write_text("FORMAT\ntype: ensight gold\n\nGEOMETRY\nmodel: ../../etc/flow.geo\n")
    with pytest.raises(FrameError, match=r"flow.case: a GEOMETRY or VARIABLE line names "
                                         r"'../../etc/flow.geo', outside"):  # fmt: skip
        VTKSeries(case)
    with pytest.raises(FrameError, match="not a readable EnSight case"):
        VTKSeries(case, allow_outside=True)  # followed: the geometry file is not there


def test_is_outside():
    assert is_outside("../x.vtu") and is_outside("/abs/x.vtu") and is_outside("a/../../x.vtu")
    assert not is_outside("x.vtu") and not is_outside("a/../x.vtu") and not is_outside("./a/x")
