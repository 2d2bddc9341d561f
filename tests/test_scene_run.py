"""A scene end to end through the library: stages, coupled mode, errors."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from vfbubbles.core.failures import FinishedWorkError
from vfbubbles.io.ply import StatsCsv, read_bubbles_ply
from vfbubbles.workflow.scene import SceneError, load_scene, scenes_dir
from vfbubbles.workflow.scene_run import run_scene, up_axis


def tiny_soap(tmp_path):
    """The soap scene with 1 cm particles (1,000 liquid particles) and 3 frames."""
    text = (scenes_dir() / "soap.toml").read_text()
    text = text.replace("particle_radius = 0.0025 ", "particle_radius = 0.005 ", 1)
    data = tomllib.loads(text)
    assert data["solver"]["particle_radius"] == 0.005
    path = tmp_path / "tiny_soap.toml"
    path.write_text(text)
    return load_scene(path, "full")


def test_coupled_soap_writes_every_output(tmp_path):
    scene = tiny_soap(tmp_path)
    out = tmp_path / "run"
    s = run_scene(scene, out, frames=3, pictures=False, coupled=True)
    names = sorted(p.name for p in (out / "bubbles").glob("*.ply"))
    assert names == ["frame_000000.ply", "frame_000001.ply", "frame_000002.ply"]
    rows = StatsCsv.read(out / "stats.csv")
    assert [int(r["frame"]) for r in rows] == [0, 1, 2]
    for r, name in zip(rows, names, strict=True):
        cols, t = read_bubbles_ply(out / "bubbles" / name)
        assert t == pytest.approx(float(r["time"]))
        assert len(cols["id"]) == int(r["n_small"]) + int(r["n_medium"])
        assert np.all(cols["volume"] > 0)
    assert json.loads((out / "run.json").read_text())["coupled"] is True
    for key in ("flow", "surfaces", "foam", "usd"):
        assert s.written[key].exists(), key
    # the stage's camera is the scene's [render] view (z up: the stage's axes are the scene's)
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(s.written["usd"]))
    cam = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    eye = cam.ComputeLocalToWorldTransform(Usd.TimeCode.Default()).ExtractTranslation()
    np.testing.assert_allclose(eye, scene.render["position"], atol=1e-12)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert s.primary["gas_balance_rel_error"] < 1e-6
    assert s.seconds["bubbles (in the loop)"] > 0


def test_coupled_steps_per_frame(tmp_path):
    # the paper's coupling: a fixed number of bubble steps a frame, not one per solver step
    out = tmp_path / "run"
    s = run_scene(tiny_soap(tmp_path), out, frames=2, pictures=False, coupled=True,
                  coupled_steps=8)  # fmt: skip
    assert [int(r["frame"]) for r in StatsCsv.read(out / "stats.csv")] == [0, 1]
    assert json.loads((out / "run.json").read_text())["coupled_steps_per_frame"] == 8
    assert s.primary["steps"] > 8  # many solver steps, 8 bubble steps
    with pytest.raises(ValueError, match="steps per frame"):
        run_scene(tiny_soap(tmp_path), tmp_path / "z", frames=2, coupled=True, coupled_steps=0)


def test_coupled_needs_sph_and_no_resume(tmp_path):
    with pytest.raises(ValueError, match="coupled mode needs an SPH scene"):
        run_scene(load_scene("pipe"), tmp_path / "p", frames=2, coupled=True)
    with pytest.raises(ValueError, match="no --resume"):
        run_scene(tiny_soap(tmp_path), tmp_path / "s", frames=2, coupled=True, resume=True)


def test_pipe_primary_only_then_resume(tmp_path):
    out = tmp_path / "pipe"
    s = run_scene(load_scene("pipe"), out, frames=2, bubbles=False)
    assert set(s.written) == {"flow"} and not (out / "bubbles").exists()
    with pytest.raises(FinishedWorkError, match="2 frames, this one asks 3"):
        run_scene(load_scene("pipe"), out, frames=3, pictures=False, resume=True)
    s = run_scene(load_scene("pipe"), out, frames=3, pictures=False, extend=True)
    assert [r["frame"] for r in s.stats] == [0, 1, 2]
    assert s.primary["resumed_from"] == 2  # the first frame computed by this call


def test_a_new_view_resumes_the_same_simulation(tmp_path):
    """[render] is the view: changing it (camera, thinning) continues the run, not refused."""
    import dataclasses

    out = tmp_path / "pipe"
    scene = load_scene("pipe")
    run_scene(scene, out, frames=2, bubbles=False)
    other = dataclasses.replace(scene, render={**scene.render, "thin": 3, "zoom": 2.0})
    s = run_scene(other, out, frames=2, bubbles=False, resume=True)
    assert s.primary["resumed_from"] == 2  # nothing simulated again
    changed = dataclasses.replace(scene, fps=scene.fps * 2)  # a setting of the simulation
    with pytest.raises(FinishedWorkError, match="other settings"):
        run_scene(changed, out, frames=2, bubbles=False, resume=True)


def test_render_final_in_the_scene_renders_the_last_frames(tmp_path):
    """[render] final = true: after the previews the scene run renders its last frames finally
    (Mitsuba); the keys are checked when the scene loads."""
    import dataclasses

    from vfbubbles.viz.final_render import RendererMissing, load_mitsuba

    try:
        load_mitsuba("llvm_ad_rgb")
    except RendererMissing as e:
        pytest.skip(str(e))
    scene = load_scene("pipe")
    render = {**scene.render, "final": True, "samples": 2, "final_last": 1}
    out = tmp_path / "pipe"
    s = run_scene(dataclasses.replace(scene, render=render), out, frames=2)
    assert sorted(p.name for p in (out / "final").glob("*.png")) == ["frame_000001.png"]
    assert s.written["final_video"].is_file()
    bad = tmp_path / "bad.toml"
    text = (
        (scenes_dir() / "pipe.toml").read_text().replace("[render]\n", "[render]\nsamples = 0\n", 1)
    )
    bad.write_text(text)
    with pytest.raises(SceneError, match="samples"):
        load_scene(bad)


def test_up_axis_follows_gravity():
    assert up_axis(load_scene("dambreak")) == "y"
    assert up_axis(load_scene("soap")) == "z"
