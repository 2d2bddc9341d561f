"""A small run's ``scene.usdc`` in Blender (``bpy``, the ``blender`` extra), where it is installed.

Blender runs in a child process that imports only ``bpy`` and ``io/usd_blender.py`` (by its
path, as an artist runs it in Blender): Blender bundles its own USD libraries, kept apart from
usd-core's. Checked there: the instance count at two frames, the camera (the scene's, with the
pictures' vertical view angle), the frame rate, the materials' Principled BSDF inputs, and one
small Cycles frame that is not blank.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vfbubbles.geometry.foam import icosphere
from vfbubbles.geometry.surfaces import write_mesh_ply
from vfbubbles.io import usd_blender
from vfbubbles.io.ply import StatsCsv, frame_name, write_bubbles_ply
from vfbubbles.io.usd import write_usd
from vfbubbles.io.usd_scene import AIR_IN_WATER_IOR, WATER_IOR
from vfbubbles.viz.camera import VIEW_ANGLE

if importlib.util.find_spec("bpy") is None:  # not imported here: see the module docstring
    pytest.skip("bpy is not installed (pip install -e '.[blender]')", allow_module_level=True)

FPS = 25.0
#: Bubbles of each frame: frame 1 keeps frame 0's and adds births.
COUNTS = {0: 40, 1: 55}
#: The Blender run's time limit, s (import and a 64 x 36 frame take a few seconds).
BLENDER_TIMEOUT = 300

BLENDER_SCRIPT = r"""
import importlib.util, json, math, sys
import bpy

stage, helper, picture = sys.argv[1:4]
spec = importlib.util.spec_from_file_location("usd_blender", helper)
ub = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ub)
bpy.ops.wm.read_factory_settings(use_empty=True)
summary = ub.import_scene(stage)
scene = bpy.context.scene
bubbles = bpy.data.objects["Bubbles"]

def instances(frame):
    scene.frame_set(frame)
    graph = bpy.context.evaluated_depsgraph_get()
    return sum(1 for i in graph.object_instances
               if i.is_instance and i.parent and i.parent.original == bubbles)

counts = {f: instances(f) for f in (0, 1)}
materials = {}
for m in bpy.data.materials:
    node = ub._principled(m)
    if node is not None:
        materials[m.name] = {k: float(node.inputs[k].default_value)
                             for k in ("Transmission Weight", "IOR", "Alpha", "Thin Film Thickness")}
cam = scene.camera
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = 4
scene.cycles.use_denoising = False
scene.render.resolution_x, scene.render.resolution_y = 64, 36
scene.render.resolution_percentage = 100
scene.render.image_settings.file_format = "PNG"
scene.render.filepath = picture
scene.frame_set(1)
bpy.ops.render.render(write_still=True)
image = bpy.data.images.load(picture)
px = list(image.pixels)
lum = [0.2126 * px[k] + 0.7152 * px[k + 1] + 0.0722 * px[k + 2] for k in range(0, len(px), 4)]
mean = sum(lum) / len(lum)
std = math.sqrt(sum((v - mean) ** 2 for v in lum) / len(lum))
print("RESULT " + json.dumps({
    "summary": summary, "counts": counts, "fps": scene.render.fps / scene.render.fps_base,
    "camera": cam and cam.name, "angle_y": cam and math.degrees(cam.data.angle_y),
    "sensor_fit": cam and cam.data.sensor_fit,
    "frame_range": [scene.frame_start, scene.frame_end], "materials": materials,
    "picture": {"size": list(image.size), "mean": mean, "std": std,
                "min": min(lum), "max": max(lum)},
}))
"""


def make_run(out: Path) -> None:
    """Two frames of bubbles (large enough to see) inside a liquid ball, and their stats."""
    rng = np.random.default_rng(3)
    stats = StatsCsv(out / "stats.csv", ("frame", "time"))
    n = max(COUNTS.values())
    x = rng.uniform(-0.25, 0.25, (n, 3))
    sv, sf = icosphere(3)
    for i, m in COUNTS.items():
        t = i / FPS
        ids = np.arange(m, dtype=np.int64)[::-1]  # written out of order
        b = {
            "id": ids,
            "x": x[ids] + 0.02 * i,
            "v": np.tile([0.0, 0.0, 0.5], (m, 1)),
            "volume": np.full(m, 4.0 / 3.0 * math.pi * 0.03**3),
            "kind": (ids % 3).astype(np.int8),
            "birth": np.zeros(m),
        }
        write_bubbles_ply(out / "bubbles" / frame_name(i, "ply"), b, t)
        write_mesh_ply(out / "surfaces" / frame_name(i, "ply"), sv * 0.45, sf)
        stats.append({"frame": i, "time": t})


@pytest.fixture(scope="module")
def blender(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("run")
    make_run(out)
    # a Y-up stage of Z-up data: Blender turns it back to Z up
    stage = write_usd(out, up_axis="Y", data_up="z")
    picture = out / "blender.png"
    proc = subprocess.run(
        [sys.executable, "-c", BLENDER_SCRIPT, str(stage), usd_blender.__file__, str(picture)],
        capture_output=True,
        text=True,
        timeout=BLENDER_TIMEOUT,
        check=False,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(lines[-1][len("RESULT ") :])


def test_instances_at_two_frames(blender):
    assert blender["counts"] == {str(f): n for f, n in COUNTS.items()}


def test_camera_and_frame_rate(blender):
    assert blender["camera"] == "Camera"
    assert blender["summary"]["camera"] == "Camera"
    assert blender["angle_y"] == pytest.approx(VIEW_ANGLE, rel=1e-4)
    assert blender["fps"] == FPS
    assert blender["frame_range"] == [0, 1]


def test_materials_refract(blender):
    mats = blender["materials"]
    assert sorted(blender["summary"]["materials"]) == sorted(mats) == [
        "bubble_large", "bubble_medium", "bubble_small", "liquid"]  # fmt: skip
    for name, inputs in mats.items():
        assert inputs["Transmission Weight"] == 1.0
        assert inputs["Alpha"] == 1.0
        want = WATER_IOR if name == "liquid" else AIR_IN_WATER_IOR
        assert inputs["IOR"] == pytest.approx(want, rel=1e-6)


def test_cycles_frame_not_blank(blender):
    pic = blender["picture"]
    assert pic["size"] == [64, 36]
    assert pic["max"] > 0.05  # lit
    assert pic["std"] > 0.01  # something in front of the sky
