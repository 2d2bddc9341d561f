"""The ``vfbubbles`` command line and ``pipeline.add_bubbles`` end to end, on small frame caches."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vfbubbles import GridFrame, Phases, UniformGrid
from vfbubbles.cli import main
from vfbubbles.core.failures import FINISHED_WORK
from vfbubbles.io.cache import CacheWriter, FrameCache
from vfbubbles.io.ply import StatsCsv, read_bubbles_ply
from vfbubbles.workflow import pipeline

N_FRAMES = 5


def write_cache(path: Path, n_frames: int = N_FRAMES, gas: bool = True, shape=(8, 8, 10)) -> Path:
    """A bubbly box with a gas layer on top and random flows: a few thousand bubbles per frame."""
    grid = UniformGrid(np.zeros(3), np.full(3, 0.1), shape, {"z+": "open"})
    rng = np.random.default_rng(1)
    with CacheWriter(path, kind="grid", phases=Phases.two_phase(), grid=grid) as w:
        for i in range(n_frames):
            alpha = np.clip(0.3 + 0.1 * rng.standard_normal(grid.shape), 0.0, 1.0)
            alpha[:, :, -1] = 1.0
            u = 0.2 * rng.standard_normal((*grid.shape, 3))
            u_gas = u + 0.05 if gas else None
            w.write(i, GridFrame.from_densities(0.05 * i, alpha, 1000.0, 1.2, u, u_gas))
    return path


@pytest.fixture(scope="session")
def cache(tmp_path_factory) -> Path:
    return write_cache(tmp_path_factory.mktemp("cache") / "flow.zarr")


@pytest.fixture(scope="session")
def reference(cache, tmp_path_factory) -> Path:
    """An uninterrupted run with the default parameters, through the API."""
    out = tmp_path_factory.mktemp("reference") / "out"
    s = pipeline.add_bubbles(cache, out)
    assert s.frames == list(range(N_FRAMES))
    return out


def ply_names(out: Path) -> list[str]:
    return sorted(p.name for p in (out / "bubbles").iterdir())


def assert_same_outputs(a: Path, b: Path) -> None:
    """Every PLY file and stats.csv byte for byte."""
    names = ply_names(a)
    assert names == ply_names(b)
    for name in names:
        assert (a / "bubbles" / name).read_bytes() == (b / "bubbles" / name).read_bytes(), name
    assert (a / "stats.csv").read_bytes() == (b / "stats.csv").read_bytes()


def run_json(out: Path) -> dict:
    return json.loads((out / "run.json").read_text())


def bubbles(cache: Path, out: Path, *options: str) -> int:
    return main(["bubbles", str(cache), "--out", str(out), "-q", *options])


def test_cli_and_api_write_identical_files(cache, reference, tmp_path):
    out = tmp_path / "cli"
    assert bubbles(cache, out) == 0
    assert ply_names(out) == [f"frame_{i:06d}.ply" for i in range(N_FRAMES)]
    assert_same_outputs(out, reference)
    rows = StatsCsv.read(out / "stats.csv")
    assert [int(r["frame"]) for r in rows] == list(range(N_FRAMES))
    run = run_json(out)
    assert run["frames"] == list(range(N_FRAMES))
    assert run["velocity"] == "gas"  # auto, and the cache has a gas velocity
    assert run["source"] == str(cache.resolve())
    assert (out / ".state" / "checkpoint.npz").is_file()


def test_same_seed_same_files_other_seed_differs(cache, tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert bubbles(cache, a, "--seed", "7") == 0
    assert bubbles(cache, b, "--seed", "7") == 0
    assert bubbles(cache, c, "--seed", "8") == 0
    assert_same_outputs(a, b)
    assert run_json(a)["params"]["seed"] == 7
    for name in ply_names(a):
        assert (a / "bubbles" / name).read_bytes() != (c / "bubbles" / name).read_bytes(), name


def test_frames_slice_writes_exactly_those_frames(cache, tmp_path):
    out = tmp_path / "out"
    assert bubbles(cache, out, "--frames", "1:3") == 0
    assert ply_names(out) == ["frame_000001.ply", "frame_000002.ply"]
    rows = StatsCsv.read(out / "stats.csv")
    assert [int(r["frame"]) for r in rows] == [1, 2]
    times = FrameCache.open(cache).times
    for i in (1, 2):
        cols, t = read_bubbles_ply(out / "bubbles" / f"frame_{i:06d}.ply")
        assert t == times[i]
        assert cols["id"].size == int(rows[i - 1]["n_small"]) + int(rows[i - 1]["n_medium"])
    assert run_json(out)["frames"] == [1, 2]


def test_min_volume_zero_satisfies_eq1_to_rounding(cache, reference, tmp_path):
    out = tmp_path / "out"
    assert bubbles(cache, out, "--min-volume", "0") == 0
    rows = StatsCsv.read(out / "stats.csv")
    assert len(rows) == N_FRAMES
    assert all(float(r["eq1_residual"]) < 1e-9 for r in rows)
    run = run_json(out)
    assert run["params"]["min_volume"] == 0.0 and run["min_volume_m3"] == 0.0
    # the default minimum leaves a measurable residual: the option did reach the model
    default = StatsCsv.read(reference / "stats.csv")
    assert max(float(r["eq1_residual"]) for r in default) > 1e-9


def test_theta2_and_substeps_reach_the_model(cache, reference, tmp_path):
    out = tmp_path / "out"
    assert bubbles(cache, out, "--theta2", "0.2", "--substeps", "3", "--velocity", "liquid") == 0
    run = run_json(out)
    assert run["params"]["theta2"] == 0.2
    assert run["params"]["substeps"] == 3
    assert run["params"]["velocity"] == "liquid" and run["velocity"] == "liquid"
    last = "frame_000004.ply"
    assert (out / "bubbles" / last).read_bytes() != (reference / "bubbles" / last).read_bytes()


def test_substeps_auto_is_recorded_and_each_frame_says_its_count(cache, tmp_path):
    out = tmp_path / "out"
    assert bubbles(cache, out, "--substeps", "auto") == 0
    assert run_json(out)["params"]["substeps"] == "auto"
    rows = StatsCsv.read(out / "stats.csv")
    assert int(rows[0]["substeps"]) == 0 and all(int(r["substeps"]) >= 1 for r in rows[1:])
    cfg = tmp_path / "auto.toml"
    cfg.write_text('[bubbles]\nsubsteps = "auto"\n')
    out2 = tmp_path / "out2"
    assert bubbles(cache, out2, "--config", str(cfg)) == 0
    assert (out2 / "stats.csv").read_bytes() == (out / "stats.csv").read_bytes()


def test_config_file_and_options_over_it(cache, tmp_path):
    cfg = tmp_path / "params.toml"
    cfg.write_text("[bubbles]\nseed = 5\ntheta1 = 0.4\n")
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert bubbles(cache, a, "--config", str(cfg)) == 0
    assert bubbles(cache, b, "--seed", "5", "--theta1", "0.4") == 0
    assert run_json(a)["params"] == run_json(b)["params"]
    assert run_json(a)["params"]["seed"] == 5 and run_json(a)["params"]["theta1"] == 0.4
    assert_same_outputs(a, b)
    assert bubbles(cache, c, "--config", str(cfg), "--seed", "6") == 0
    params = run_json(c)["params"]
    assert params["seed"] == 6 and params["theta1"] == 0.4


def test_resume_after_interrupt_gives_the_uninterrupted_files(cache, reference, tmp_path):
    out = tmp_path / "out"

    def stop_after_third(done, total, row):
        assert total == N_FRAMES
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pipeline.add_bubbles(cache, out, progress=stop_after_third)
    assert ply_names(out) == [f"frame_{i:06d}.ply" for i in range(3)]
    assert [int(r["frame"]) for r in StatsCsv.read(out / "stats.csv")] == [0, 1, 2]
    assert main(["bubbles", str(cache), "--out", str(out), "--resume", "-q"]) == 0
    assert_same_outputs(out, reference)
    # resuming a finished run changes nothing
    assert main(["bubbles", str(cache), "--out", str(out), "--resume", "-q"]) == 0
    assert_same_outputs(out, reference)


def test_resume_of_a_checkpoint_from_before_a_stats_column(cache, tmp_path):
    """A run stopped by a version whose stats rows had no ``substeps`` column resumes: the earlier
    rows get it empty (it used to end in "error: 'substeps'")."""
    import json

    from vfbubbles.io.ply import atomic_write_npz, read_npz

    out = tmp_path / "out"

    def stop_after_third(done, total, row):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pipeline.add_bubbles(cache, out, progress=stop_after_third)
    path = out / ".state" / "checkpoint.npz"
    arrays = read_npz(path)
    meta = json.loads(str(arrays.pop("meta")))
    for r in meta["rows"]:
        del r["substeps"]
    atomic_write_npz(path, {"meta": np.array(json.dumps(meta)), **arrays})
    assert main(["bubbles", str(cache), "--out", str(out), "--resume", "-q"]) == 0
    rows = StatsCsv.read(out / "stats.csv")
    assert [r["substeps"] for r in rows[:3]] == ["", "", ""] and rows[3]["substeps"] == "5"


def test_resume_with_other_parameters_is_refused(cache, tmp_path, capsys):
    out = tmp_path / "out"
    assert bubbles(cache, out, "--frames", "0:2") == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    assert bubbles(cache, out, "--frames", "0:2", "--resume", "--seed", "3") == FINISHED_WORK
    err = capsys.readouterr().err
    assert "params.seed 0 -> 3" in err and "--overwrite" in err and "--extend" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


@pytest.fixture(scope="session")
def cache_without_gas(tmp_path_factory) -> Path:
    return write_cache(
        tmp_path_factory.mktemp("nogas") / "flow.zarr", 2, gas=False, shape=(2, 2, 3)
    )


def write_text(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# (name, argv after "bubbles" with SRC/OUT/DIR placeholders, config text, words the message names)
BAD_INPUTS = [
    ("missing source", ["DIR/nothing.zarr"], None, ["nothing.zarr", "no such file"]),
    ("plain folder", ["DIR"], None, ["not a frame sequence vfbubbles reads", "OpenFOAM case"]),
    ("frames not numbers", ["SRC", "--frames", "a:b"], None, ["'a:b'", "START:STOP"]),
    ("frames select nothing", ["SRC", "--frames", "50:60"], None, ["select no frame"]),
    ("frames with a step", ["SRC", "--frames", "::2"], None, ["step"]),
    ("gas velocity absent", ["NOGAS", "--velocity", "gas"], None, ["gas velocity", "cell_u_gas"]),
    ("theta1 out of range", ["SRC", "--theta1", "2"], None, ["theta1", "(0, 1]"]),
    ("substeps zero", ["SRC", "--substeps", "0"], None, ["substeps"]),
    (
        "config substeps",
        ["SRC"],
        '[bubbles]\nsubsteps = "fast"\n',
        ["substeps", "auto", "bad.toml"],
    ),
    ("negative min volume", ["SRC", "--min-volume", "-1"], None, ["min_volume"]),
    ("negative seed", ["SRC", "--seed", "-1"], None, ["seed"]),
    ("config unknown key", ["SRC"], "[bubbles]\ncolour = 3\n", ["'colour'", "bad.toml"]),
    ("config wrong type", ["SRC"], '[bubbles]\ntheta1 = "high"\n', ["theta1", "float", "bad.toml"]),
    ("config bad value", ["SRC"], '[bubbles]\nvelocity = "fast"\n', ["velocity", "bad.toml"]),
    ("config not toml", ["SRC"], "[bubbles\n", ["not valid TOML", "bad.toml"]),
    ("config not a table", ["SRC"], "bubbles = 3\n", ["[bubbles]", "bad.toml"]),
    ("config stray key", ["SRC"], "seed = 1\n[bubbles]\n", ["'seed'", "bad.toml"]),
    ("config missing", ["SRC", "--config", "DIR/none.toml"], None, ["none.toml"]),
    ("config a folder", ["SRC", "--config", "DIR"], None, ["cannot read config"]),
]


@pytest.mark.parametrize(
    ("argv", "config", "words"), [c[1:] for c in BAD_INPUTS], ids=[c[0] for c in BAD_INPUTS]
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    argv, config, words, cache, cache_without_gas, tmp_path, capsys
):
    where = {"SRC": str(cache), "NOGAS": str(cache_without_gas), "DIR": str(tmp_path)}
    args = []
    for a in argv:
        for key, value in where.items():
            a = a.replace(key, value)
        args.append(a)
    if config is not None:
        args += ["--config", str(write_text(tmp_path / "bad.toml", config))]
    out = tmp_path / "out"
    assert main(["bubbles", *args, "--out", str(out), "-q"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("vfbubbles bubbles: error: ")
    assert "\n" not in err, err
    assert "Traceback" not in captured.err
    for word in words:
        assert word in err, (word, err)
    assert not out.exists()


def test_synthetic_bad_options_exit_2(tmp_path, capsys):
    for opts, word in ((["--frames", "0"], "--frames"), (["--fps", "0"], "--fps")):
        assert main(["synthetic", str(tmp_path / "c.zarr"), "-q", *opts]) == 2
        err = capsys.readouterr().err.strip()
        assert word in err and "\n" not in err
        assert not (tmp_path / "c.zarr").exists()


def test_corrupt_frame_mid_run_stops_with_its_name_and_keeps_earlier_frames(
    cache, reference, tmp_path, capsys
):
    broken = tmp_path / "broken.zarr"
    shutil.copytree(cache, broken)
    chunks = sorted(p for p in (broken / "frames" / "000002" / "cell_alpha_g").rglob("*")
                    if p.is_file() and p.name != "zarr.json")  # fmt: skip
    assert chunks
    data = chunks[0].read_bytes()
    chunks[0].write_bytes(data[: len(data) // 2])
    out = tmp_path / "out"
    assert bubbles(broken, out) == 2
    err = capsys.readouterr().err.strip()
    assert "frame 2" in err and "cell_alpha_g" in err
    assert "\n" not in err and "Traceback" not in err
    assert sorted(p.name for p in (out / "bubbles").iterdir()) == [
        "frame_000000.ply",
        "frame_000001.ply",
    ]  # and no temp file
    for name in ply_names(out):
        cols, _ = read_bubbles_ply(out / "bubbles" / name)
        assert cols["id"].size > 0
        assert (out / "bubbles" / name).read_bytes() == (reference / "bubbles" / name).read_bytes()
    assert [int(r["frame"]) for r in StatsCsv.read(out / "stats.csv")] == [0, 1]


BUBBLE_OPTIONS = ["--out", "--frames", "--resume", "--theta1", "--theta2", "--velocity",
                  "--substeps", "--min-volume", "--seed", "--config", "-q", "-v"]  # fmt: skip


def help_text(argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0
    return capsys.readouterr().out


def test_help_lists_commands_and_every_bubbles_option(capsys):
    top = help_text(["--help"], capsys)
    for command in ("bubbles", "synthetic", "demo", "render"):
        assert command in top
    text = help_text(["bubbles", "--help"], capsys)
    for option in BUBBLE_OPTIONS:
        assert f" {option} " in text or f" {option}," in text or f"[{option}" in text, option
    for command in ("synthetic", "demo", "render"):
        assert "-q" in help_text([command, "--help"], capsys)


def test_synthetic_bubbles_render(tmp_path):
    flow, out = tmp_path / "flow.zarr", tmp_path / "out"
    assert main(["synthetic", str(flow), "--frames", "2", "-q"]) == 0
    assert list(FrameCache.open(flow).indices) == [0, 1]
    assert main(["bubbles", str(flow), "--out", str(out), "-q"]) == 0
    assert main(["render", str(out), "-q"]) == 0
    pngs = sorted(p.name for p in (out / "frames").glob("*.png"))
    assert pngs == ["frame_000000.png", "frame_000001.png"]
    for png in [*(out / "frames").glob("*.png"), out / "stats.png"]:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "video.mp4").read_bytes()[4:8] == b"ftyp"
    for folder in ("surfaces", "foam"):
        assert sorted(p.name for p in (out / folder).glob("*.ply")) == ply_names(out)
    assert (out / "scene.usdc").is_file()


def test_render_camera_options(tmp_path, capsys):
    flow, out = tmp_path / "flow.zarr", tmp_path / "out"
    assert main(["synthetic", str(flow), "--frames", "1", "-q"]) == 0
    args = ["bubbles", str(flow), "--out", str(out), "-q", "--no-foam", "--no-usd"]
    assert main(args) == 0
    assert not (out / "foam").exists() and not (out / "scene.usdc").exists()
    cam = ["--position", "0.5,-0.6,0.5", "--focal-point", "0.1,0.1,0.5", "--view-up", "0,0,1"]
    assert main(["render", str(out), "-q", "--size", "320x200", *cam]) == 0
    import imageio.v3 as iio

    assert iio.imread(out / "frames" / "frame_000000.png").shape[:2] == (200, 320)
    assert main(["render", str(out), "-q", "--position", "1,2"]) == 2
    assert "--position '1,2': expected three numbers" in capsys.readouterr().err
    assert main(["render", str(out), "-q", "--size", "big"]) == 2
    assert main(["render", str(tmp_path / "nothing"), "-q"]) == 2


def test_demo_end_to_end(tmp_path, capsys):
    from vfbubbles.cli import default_scene

    assert default_scene() == "soap"
    root = tmp_path / "pipe"
    assert main(["demo", "pipe", "--out", str(tmp_path), "--frames", "3", "--seed", "1"]) == 0
    names = ["frame_000000.ply", "frame_000001.ply", "frame_000002.ply"]
    assert ply_names(root) == names
    for folder in ("surfaces", "foam"):
        assert sorted(p.name for p in (root / folder).glob("*.ply")) == names
    assert run_json(root)["params"]["seed"] == 1
    assert len(list((root / "frames").glob("*.png"))) == 3
    for name in ("video.mp4", "stats.png", "stats.csv", "scene.usdc", "render.json"):
        assert (root / name).is_file(), name
    assert FrameCache.open(root / "flow.zarr").indices.tolist() == [0, 1, 2]
    summary = capsys.readouterr().out
    assert "pipe (preview) finished" in summary and str(root / "scene.usdc") in summary


def stage_bubbles_at(out: Path, frame: int) -> tuple[str, np.ndarray, np.ndarray]:
    """The stage's up axis, and a frame's bubble positions in the stage and in its PLY file
    (both in id order, as the stage writes them)."""
    from pxr import Usd, UsdGeom

    from vfbubbles.io.usd import bubble_order, read_usd_bubbles

    stage = Usd.Stage.Open(str(out / "scene.usdc"))
    cols, _ = read_bubbles_ply(out / "bubbles" / f"frame_{frame:06d}.ply")
    ply = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)[bubble_order(cols["id"])]
    return str(UsdGeom.GetStageUpAxis(stage)), read_usd_bubbles(stage, frame)["positions"], ply


@pytest.mark.parametrize(
    ("options", "stage_up", "turn"),
    [
        ((), "Z", lambda p: p),  # z-up data in the default Z-up stage: as written
        (("--usd-up", "y"), "Y", lambda p: np.stack([p[:, 0], p[:, 2], -p[:, 1]], axis=1)),
        # x-up data (refused before the stage could turn it): x becomes the stage's z
        (("--up", "x"), "Z", lambda p: np.stack([-p[:, 2], p[:, 1], p[:, 0]], axis=1)),
    ],
)
def test_usd_up_turns_the_data_onto_the_stage_axis(cache, tmp_path, options, stage_up, turn):
    out = tmp_path / "out"
    fast = ("--frames", "0:2", "--no-surfaces", "--no-foam")
    assert bubbles(cache, out, *fast, *options) == 0
    up, got, ply = stage_bubbles_at(out, 1)
    assert up == stage_up
    assert len(got) > 0
    want = turn(ply).astype(np.float32)
    np.testing.assert_array_equal(got, want)  # a signed permutation: exact in float32
    # the turned data's vertical axis is the stage's: its extent along it is the data's
    axis = "xyz".index(dict(zip(options[::2], options[1::2], strict=True)).get("--up", "z"))
    span = np.ptp(ply[:, axis])
    assert np.ptp(got[:, "xyz".index(stage_up.lower())]) == pytest.approx(span, rel=1e-6)


def test_usd_up_change_on_resume_rewrites_only_the_stage(cache, tmp_path):
    out = tmp_path / "out"
    fast = ("--frames", "0:2", "--no-surfaces", "--no-foam")
    assert bubbles(cache, out, *fast) == 0
    first = (out / "bubbles" / "frame_000001.ply").read_bytes()
    assert bubbles(cache, out, *fast, "--resume", "--usd-up", "y") == 0
    assert stage_bubbles_at(out, 1)[0] == "Y"
    assert (out / "bubbles" / "frame_000001.ply").read_bytes() == first
    assert bubbles(cache, out, *fast, "--resume") == 0
    assert stage_bubbles_at(out, 1)[0] == "Z"


def test_usd_up_bad_value_exits_2(cache, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        bubbles(cache, tmp_path / "out", "--usd-up", "x")
    assert e.value.code == 2
    assert "--usd-up" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert "--usd-up" in help_text(["bubbles", "--help"], capsys)
