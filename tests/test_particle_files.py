"""Per-frame particle files (PLY, VTK polydata) read into ParticleFrame."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from plyfile import PlyData, PlyElement

from vfbubbles import FrameError
from vfbubbles.io.readers.particles import ParticleFiles, is_particle_pattern

DENS = {"water": 1000.0, "air": 1.2}


def particles(seed: int, n: int = 50):
    rng = np.random.default_rng(seed)
    return {
        "x": rng.uniform(size=(n, 3)),
        "v": rng.normal(size=(n, 3)),
        "alpha_g": rng.uniform(0, 0.9, n),
        "mass": rng.uniform(1e-6, 2e-6, n),
        "id": rng.permutation(n) + 100,
    }


def write_ply(path, p, time=None, names=("vx", "vy", "vz")):
    n = p["x"].shape[0]
    dt = [(a, "f8") for a in "xyz"] + [(nm, "f8") for nm in names] + [
        ("alpha_g", "f8"), ("mass", "f8"), ("id", "i4")]  # fmt: skip
    v = np.empty(n, dtype=dt)
    for i, a in enumerate("xyz"):
        v[a] = p["x"][:, i]
        v[names[i]] = p["v"][:, i]
    v["alpha_g"], v["mass"], v["id"] = p["alpha_g"], p["mass"], p["id"]
    comments = [] if time is None else [f"time {time!r}"]
    PlyData([PlyElement.describe(v, "vertex")], comments=comments).write(str(path))


def test_ply_sequence_printf_pattern_in_numeric_order(tmp_path):
    data = [particles(i) for i in range(3)]
    for i, p in zip((2, 10, 1), data, strict=True):  # names sort differently than numbers
        write_ply(tmp_path / f"f_{i:d}.ply", p, time=0.1 * i)
    src = ParticleFiles(str(tmp_path / "f_%d.ply"), DENS, smoothing_length=0.02)
    assert [f.name for f in src.files] == ["f_1.ply", "f_2.ply", "f_10.ply"]
    np.testing.assert_allclose(src.times, [0.1, 0.2, 1.0])
    f = src.frame(0)  # f_1 holds data[2]
    p = data[2]
    np.testing.assert_array_equal(f.particle_x, p["x"])
    np.testing.assert_array_equal(f.particle_v, p["v"])
    np.testing.assert_array_equal(f.particle_id, p["id"])
    g = src.phases.gas
    assert src.phases.gas_name == "air"
    np.testing.assert_array_equal(f.particle_alpha[:, g], p["alpha_g"])
    np.testing.assert_allclose(f.particle_alpha.sum(axis=1), 1.0)
    np.testing.assert_allclose(
        f.particle_rest_density, (1 - p["alpha_g"]) * 1000.0 + p["alpha_g"] * 1.2
    )
    assert f.smoothing_length == 0.02
    assert is_particle_pattern(str(tmp_path / "f_%d.ply")) and is_particle_pattern("a/*.vtp")


def test_vtk_polydata_glob_and_map(tmp_path):
    for i in range(2):
        p = particles(10 + i)
        cloud = pv.PolyData(p["x"])
        cloud.point_data["vel"] = p["v"]
        cloud.point_data["gas"] = p["alpha_g"]
        cloud.point_data["m"] = p["mass"]
        cloud.point_data["pid"] = p["id"]
        cloud.point_data["h"] = np.full(len(p["id"]), 0.03)
        cloud.field_data["TIME"] = [0.5 * i]
        cloud.save(tmp_path / f"p{i}.vtp")
    with pytest.raises(FrameError, match=r"no field for alpha_g.*field_map alpha_g=FIELD"):
        ParticleFiles(str(tmp_path / "*.vtp"), DENS).frame(0)
    src = ParticleFiles(str(tmp_path / "*.vtp"), DENS, field_map={"alpha_g": "gas", "id": "pid"})
    f = src.frame(1)
    p = particles(11)
    np.testing.assert_allclose(f.particle_x, p["x"], rtol=1e-6)  # VTK points are float32 here
    np.testing.assert_array_equal(f.particle_v, p["v"])
    np.testing.assert_array_equal(f.particle_id, p["id"])
    assert f.smoothing_length == pytest.approx(0.03)
    assert f.time == 0.5
    with pytest.raises(FrameError, match="no such field"):
        ParticleFiles(str(tmp_path / "*.vtp"), DENS, field_map={"alpha_g": "nope"}).frame(0)


def test_bad_particle_input_is_named(tmp_path):
    with pytest.raises(FrameError, match="no particle files match"):
        ParticleFiles(str(tmp_path / "*.ply"), DENS)
    p = particles(0)
    write_ply(tmp_path / "a.ply", p)
    with pytest.raises(FrameError, match="densities"):
        ParticleFiles(str(tmp_path / "*.ply"), None)
    with pytest.raises(FrameError, match="smoothing length"):
        ParticleFiles(str(tmp_path / "*.ply"), DENS).frame(0)
    p["alpha_g"][3] = 1.5
    write_ply(tmp_path / "a.ply", p)
    with pytest.raises(FrameError, match=r"a.ply \(frame 0\).*outside \[0, 1\]"):
        ParticleFiles(str(tmp_path / "*.ply"), DENS, smoothing_length=0.1).frame(0)
    (tmp_path / "a.ply").write_bytes((tmp_path / "a.ply").read_bytes()[:300])
    with pytest.raises(FrameError, match=r"a\.ply: not a readable PLY file"):
        ParticleFiles(str(tmp_path / "*.ply"), DENS, smoothing_length=0.1).frame(0)


def test_cli_runs_the_lagrangian_model_on_particle_files_like_the_api(tmp_path, capsys):
    import json

    from vfbubbles.cli import main
    from vfbubbles.io.ply import read_bubbles_ply
    from vfbubbles.workflow.pipeline import add_bubbles

    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(*[np.arange(8) * 0.01] * 3, indexing="ij"), -1).reshape(-1, 3)
    ids = np.arange(g.shape[0])
    for i in range(4):
        p = {
            "x": g + 0.001 * i,
            "v": np.tile([0.025, 0.0, 0.0], (g.shape[0], 1)),
            "alpha_g": np.where(g[:, 2] > 0.05, 0.5, 0.1) + 0.01 * rng.uniform(size=g.shape[0]),
            "mass": np.full(g.shape[0], 1e-3),
            "id": ids,
        }
        write_ply(tmp_path / f"frame_{i:04d}.ply", p, time=0.04 * i)
    pattern = str(tmp_path / "frame_%04d.ply")
    opts = ["--densities", "water=1000,air=1.2", "--smoothing-length", "0.02"]
    assert main(["info", pattern, *opts]) == 0
    text = capsys.readouterr().out
    assert "4 files" in text and "512 in the first frame" in text and "gas: air" in text
    out = tmp_path / "cli"
    assert main(["bubbles", pattern, "--out", str(out), "-q", "--eps", "0.4", *opts]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["model"] == "lagrangian" and run["params"]["eps"] == 0.4
    add_bubbles(pattern, tmp_path / "api", {"eps": 0.4}, densities={"water": 1000.0, "air": 1.2},
                smoothing_length=0.02)  # fmt: skip
    for i in range(4):
        name = f"bubbles/frame_{i:06d}.ply"
        assert (out / name).read_bytes() == (tmp_path / "api" / name).read_bytes()
    cols, _ = read_bubbles_ply(out / "bubbles" / "frame_000003.ply")
    medium = cols["kind"] == 1
    assert medium.sum() == 128 and (~medium).sum() > 0  # one medium bubble per particle above
    assert (out / "stats.csv").read_bytes() == (tmp_path / "api" / "stats.csv").read_bytes()
    # grid-only options are refused for particle data, with a clear message
    assert (
        main(["bubbles", pattern, "--out", str(tmp_path / "bad"), "-q", "--eps", "2", *opts]) == 2
    )
    assert "eps" in capsys.readouterr().err
