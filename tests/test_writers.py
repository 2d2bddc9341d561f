"""Per-frame outputs: bubble PLY files, the statistics CSV and the atomic writes behind both."""

from __future__ import annotations

import math
import os
import stat

import numpy as np
import pytest
from plyfile import PlyData

from vfbubbles.io import ply as writers
from vfbubbles.io.ply import (
    PLY_PROPERTIES,
    StatsCsv,
    atomic_write_bytes,
    bubbles_ply_bytes,
    frame_name,
    read_bubbles_ply,
    write_bubbles_ply,
)

NAMES = tuple(name for name, _, _ in PLY_PROPERTIES)
PLY_TYPES = {"f4": "float", "f8": "double", "u4": "uint", "u1": "uchar"}


def random_bubbles(n: int, time: float, seed: int = 0) -> dict[str, np.ndarray]:
    """Bubbles as the models hand them to the writers, with values that float32 cannot hold."""
    rng = np.random.default_rng(seed)
    return {
        "id": rng.choice(2**32 - 1, size=n, replace=False).astype(np.int64),
        "x": rng.uniform(-2.0, 2.0, (n, 3)),
        "v": rng.normal(0.0, 0.3, (n, 3)),
        "volume": 10.0 ** rng.uniform(-12, -3, n),
        "kind": rng.integers(0, 2, n).astype(np.int8),
        "birth": time - rng.uniform(0.0, 3.0, n),
    }


def expected_columns(b: dict[str, np.ndarray], time: float) -> dict[str, np.ndarray]:
    """What each PLY property must hold, computed here independently (float64)."""
    cols = {name: b["x"][:, a] for a, name in enumerate("xyz")}
    cols |= {"v" + name: b["v"][:, a] for a, name in enumerate("xyz")}
    cols["radius"] = (3.0 * b["volume"] / (4.0 * math.pi)) ** (1.0 / 3.0)
    cols["volume"] = b["volume"]
    cols["id"] = b["id"]
    cols["kind"] = b["kind"]
    cols["age"] = time - b["birth"]
    return cols


def check_round_trip(path, b, time) -> None:
    cols, t = read_bubbles_ply(path)
    assert tuple(cols) == NAMES
    assert t == float(time)  # the time comment holds repr(time): exact
    want = expected_columns(b, float(time))
    n = b["id"].shape[0]
    for name, dt, _ in PLY_PROPERTIES:
        got = cols[name]
        assert got.shape == (n,), name
        assert got.dtype == np.dtype("<" + dt), name
        if dt == "f4":
            np.testing.assert_allclose(got, want[name], rtol=2e-7, atol=0, err_msg=name)
        else:
            np.testing.assert_array_equal(got, want[name], err_msg=name)


def header_lines(data: bytes) -> list[str]:
    head = data[: data.index(b"end_header\n")].decode("ascii")
    return head.splitlines()


def test_frame_name():
    assert frame_name(7, "ply") == "frame_000007.ply"
    assert frame_name(123456, "png") == "frame_123456.png"


def test_ply_round_trip_every_property(tmp_path):
    time = 0.1 + 0.2  # 0.30000000000000004: a time that only repr writes exactly
    b = random_bubbles(500, time)
    path = tmp_path / "frame_000003.ply"
    write_bubbles_ply(path, b, time)
    check_round_trip(path, b, time)
    cols, _ = read_bubbles_ply(path)
    # the ids, kinds and volumes come back bit for bit, the rest within float32 rounding
    assert cols["id"].tolist() == b["id"].tolist()
    assert cols["volume"].tobytes() == b["volume"].astype("<f8").tobytes()
    assert set(np.unique(cols["kind"]).tolist()) == {0, 1}
    np.testing.assert_array_equal(cols["age"], (time - b["birth"]).astype(np.float32))


def test_ply_time_given_as_a_numpy_scalar_reads_back(tmp_path):
    b = random_bubbles(3, 0.4)
    path = tmp_path / "f.ply"
    write_bubbles_ply(path, b, np.float64(0.4))
    check_round_trip(path, b, 0.4)
    assert "comment time 0.4" in header_lines(path.read_bytes())


def test_ply_with_no_bubbles_round_trips(tmp_path):
    b = random_bubbles(0, 1.5)
    assert b["x"].shape == (0, 3)
    path = tmp_path / "empty.ply"
    write_bubbles_ply(path, b, 1.5)
    check_round_trip(path, b, 1.5)
    assert "element vertex 0" in header_lines(path.read_bytes())
    assert PlyData.read(str(path))["vertex"].count == 0


def test_ply_ids_up_to_uint32_fit_and_beyond_raise(tmp_path):
    b = random_bubbles(4, 0.0)
    b["id"][:] = [0, 1, 2**31, 2**32 - 1]
    write_bubbles_ply(tmp_path / "ok.ply", b, 0.0)
    cols, _ = read_bubbles_ply(tmp_path / "ok.ply")
    assert cols["id"].tolist() == [0, 1, 2**31, 2**32 - 1]
    b["id"][2] = 2**32
    with pytest.raises(OverflowError, match="2\\^32"):
        write_bubbles_ply(tmp_path / "big.ply", b, 0.0)
    assert sorted(os.listdir(tmp_path)) == ["ok.ply"]  # nothing written, no temp file


def test_ply_is_standard_binary_little_endian(tmp_path):
    n, time = 37, 2.25
    b = random_bubbles(n, time, seed=3)
    data = bubbles_ply_bytes(b, time)
    lines = header_lines(data)
    assert lines[0] == "ply"
    assert lines[1] == "format binary_little_endian 1.0"
    assert f"element vertex {n}" in lines
    props = [line.split()[1:] for line in lines if line.startswith("property")]
    assert props == [[PLY_TYPES[dt], name] for name, dt, _ in PLY_PROPERTIES]
    assert f"comment time {time!r}" in lines
    # the body is exactly n packed little-endian records, decoded here without plyfile
    record = np.dtype([(name, "<" + dt) for name, dt, _ in PLY_PROPERTIES])
    assert record.itemsize == 45
    body = data[data.index(b"end_header\n") + len(b"end_header\n") :]
    assert len(body) == n * record.itemsize
    raw = np.frombuffer(body, dtype=record)
    want = expected_columns(b, time)
    np.testing.assert_array_equal(raw["id"], want["id"])
    np.testing.assert_array_equal(raw["volume"], want["volume"])
    np.testing.assert_allclose(raw["x"], want["x"], rtol=2e-7)
    # and plyfile sees one vertex element of n binary little-endian rows
    path = tmp_path / "f.ply"
    write_bubbles_ply(path, b, time)
    assert path.read_bytes() == data
    ply = PlyData.read(str(path))
    assert not ply.text and ply.byte_order == "<"
    assert [e.name for e in ply.elements] == ["vertex"]
    assert ply["vertex"].count == n


def test_atomic_write_creates_replaces_whole_and_leaves_no_temp_files(tmp_path):
    path = tmp_path / "sub" / "dir" / "out.bin"
    atomic_write_bytes(path, b"a long first version of the file\n" * 100)
    assert sorted(os.listdir(path.parent)) == ["out.bin"]
    atomic_write_bytes(path, b"short")
    assert path.read_bytes() == b"short"  # no tail of the longer old content
    assert sorted(os.listdir(path.parent)) == ["out.bin"]
    # the mode is what open() would give, not mkstemp's 0600
    umask = writers.UMASK
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask


def test_atomic_write_failure_keeps_the_old_file_and_removes_the_temp(tmp_path, monkeypatch):
    path = tmp_path / "stats.csv"
    atomic_write_bytes(path, b"old\n")

    def broken_replace(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(writers.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk gone"):
        atomic_write_bytes(path, b"new\n")
    assert path.read_bytes() == b"old\n"
    assert os.listdir(tmp_path) == ["stats.csv"]


COLUMNS = ("frame", "time", "n_small", "bubble_volume", "eq1_residual")


def stats_rows(n: int) -> list[dict]:
    rng = np.random.default_rng(5)
    rows = []
    for i in range(n):
        rows.append(
            {
                "frame": np.int64(i),
                "time": i * 0.1,  # 0.30000000000000004 and the like
                "n_small": int(rng.integers(0, 10**9)),
                "bubble_volume": np.float64(rng.uniform() * 10.0 ** rng.integers(-300, 300)),
                "eq1_residual": float(np.float32(rng.uniform(0, 1e-6))),
            }
        )
    rows[-1]["eq1_residual"] = 5e-324  # the smallest subnormal
    return rows


def check_rows(got: list[dict[str, str]], want: list[dict]) -> None:
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert tuple(g) == COLUMNS
        for c in COLUMNS:
            if isinstance(w[c], float | np.floating):
                assert float(g[c]) == float(w[c]), c  # exact: written with repr
                assert g[c] == repr(float(w[c]))
            else:
                assert int(g[c]) == int(w[c]), c


def test_stats_csv_rows_round_trip_and_file_is_complete_after_each_append(tmp_path):
    path = tmp_path / "stats.csv"
    rows = stats_rows(6)
    s = StatsCsv(path, COLUMNS)
    assert not path.exists()  # nothing is written before the first row
    for k, row in enumerate(rows, start=1):
        s.append(row)
        text = path.read_text()
        assert text.endswith("\n")
        assert text.splitlines()[0] == ",".join(COLUMNS)
        assert len(text.splitlines()) == k + 1
        check_rows(StatsCsv.read(path), rows[:k])
        assert os.listdir(tmp_path) == ["stats.csv"]


def test_stats_csv_continues_given_rows(tmp_path):
    """The resume path: rows of finished frames are given, the next append writes them all."""
    path = tmp_path / "stats.csv"
    rows = stats_rows(4)
    s = StatsCsv(path, COLUMNS, rows[:3])
    s.append(rows[3])
    check_rows(StatsCsv.read(path), rows)
    with pytest.raises(KeyError):
        StatsCsv(tmp_path / "other.csv", COLUMNS).append({"frame": 0})
