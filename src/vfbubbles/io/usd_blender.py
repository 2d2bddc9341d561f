"""Import a run's ``scene.usdc`` into Blender and finish what Blender's USD importer leaves out.

Blender 5.0's importer (``bpy.ops.wm.usd_import``) reads the stage's bubbles (a point cloud
instancing the three prototypes), meshes, camera and lights, but

- maps no ``UsdPreviewSurface`` input to the Principled BSDF's Transmission: ``opacity`` becomes
  Alpha (alpha-blended ghosts), ``ior`` IOR. The stage records each material's physical intent
  as ``userProperties:vfbubbles:*`` attributes (:mod:`vfbubbles.io.usd_scene`), which Blender
  imports as the material's custom properties; :func:`apply_materials` sets the Principled BSDF
  from them (Transmission, IOR, Roughness, Thin Film; Alpha back to 1);
- keeps the scene's frame rate (24 fps) whatever the stage says: :func:`apply_scene` sets it from
  the ``vfbubbles:framesPerSecond`` custom property of the imported ``World`` object;
- does not make the imported camera the scene's camera: :func:`apply_scene` does;
- turns the stage's dome light into the world's background only when the scene has a world:
  :func:`import_scene` makes one first when there is none.

This module needs only ``bpy`` (no other part of vfbubbles, no NumPy), so it also runs as a
script in Blender itself::

    blender --python src/vfbubbles/io/usd_blender.py -- OUT/scene.usdc

or from Blender's Python console / text editor (``import_scene("/path/to/scene.usdc")``), or
with the ``bpy`` module (``pip install 'vfbubbles[blender]'``).
"""

from __future__ import annotations

import os
import sys

__all__ = ["PRINCIPLED_INPUTS", "apply_materials", "apply_scene", "import_scene"]

#: Custom-property prefix of what the stage records for Blender (``userProperties:vfbubbles:``
#: attributes arrive without their ``userProperties:`` namespace).
PREFIX = "vfbubbles:"
#: The material properties the stage records, and the Principled BSDF input each one sets.
PRINCIPLED_INPUTS = {
    "transmission": "Transmission Weight",
    "ior": "IOR",
    "roughness": "Roughness",
    "filmThickness": "Thin Film Thickness",
    "filmIor": "Thin Film IOR",
}
#: The property that marks a material as one of ours.
MARKER = PREFIX + "transmission"
#: The custom property of the imported ``World`` object holding the stage's frame rate.
FPS_PROPERTY = PREFIX + "framesPerSecond"
#: Name of the world made for a scene that has none (so the dome light has one to become).
WORLD_NAME = "vfbubbles"


def _principled(material):
    """The Principled BSDF node of ``material`` (a ``bpy.types.Material``), or None."""
    tree = material.node_tree
    if tree is None:
        return None
    return next((n for n in tree.nodes if n.type == "BSDF_PRINCIPLED"), None)


def apply_materials(materials) -> list[str]:
    """Set the Principled BSDF of every material of a vfbubbles stage from its properties.

    Args:
        materials: ``bpy.types.Material`` objects (e.g. ``bpy.data.materials``); those without
            the ``vfbubbles:transmission`` property, or without a Principled BSDF, are left alone.

    Returns:
        Names of the materials changed. Each gets Transmission Weight, IOR, Roughness, Thin Film
        Thickness (nm) and Thin Film IOR from the stage, Alpha 1 (the light passes by
        transmission, not by blending), and, where the transmission is not 0, ray-traced
        refraction in EEVEE (Cycles always refracts).
    """
    changed = []
    for mat in materials:
        node = _principled(mat) if MARKER in mat.keys() else None
        if node is None:
            continue
        for prop, socket in PRINCIPLED_INPUTS.items():
            if PREFIX + prop in mat.keys() and socket in node.inputs:
                node.inputs[socket].default_value = float(mat[PREFIX + prop])
        node.inputs["Alpha"].default_value = 1.0
        if float(mat[MARKER]) > 0:
            mat.surface_render_method = "DITHERED"  # EEVEE's opaque path, which refracts
            mat.use_raytrace_refraction = True
        changed.append(mat.name)
    return changed


def apply_scene(scene, objects) -> dict:
    """Frame rate and camera of ``scene`` from the objects a stage import made.

    Args:
        scene: The ``bpy.types.Scene`` imported into.
        objects: The objects the import created.

    Returns:
        ``{"fps": the scene's frames per second now (float), "camera": the name of the scene's
        camera or None}``. The rate is ``fps / fps_base`` (Blender holds an integer ``fps`` and
        a divisor: 29.97 is 30 / 1.001).
    """
    for obj in objects:
        if FPS_PROPERTY in obj.keys():
            fps = float(obj[FPS_PROPERTY])
            if fps > 0:
                scene.render.fps = max(1, round(fps))
                scene.render.fps_base = scene.render.fps / fps
            break
    cameras = sorted((o for o in objects if o.type == "CAMERA"), key=lambda o: o.name)
    if cameras:
        scene.camera = cameras[0]
    return {
        "fps": scene.render.fps / scene.render.fps_base,
        "camera": None if scene.camera is None else scene.camera.name,
    }


def import_scene(path: str | os.PathLike, **options) -> dict:
    """Import a vfbubbles ``scene.usdc`` into the current Blender scene and finish it.

    Args:
        path: The stage file.
        options: Further keyword arguments of ``bpy.ops.wm.usd_import`` (e.g. ``scale``).

    Returns:
        :func:`apply_scene`'s answer plus ``"materials"`` (the names :func:`apply_materials`
        changed) and ``"objects"`` (the names of the objects imported, sorted).

    Raises:
        FileNotFoundError: No file at ``path``.
        RuntimeError: Blender's importer reports a failure.
    """
    import bpy

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such USD stage")
    scene = bpy.context.scene
    if scene.world is None:  # the stage's dome light becomes the world's background
        scene.world = bpy.data.worlds.new(WORLD_NAME)
    before = set(bpy.data.objects)
    if "FINISHED" not in bpy.ops.wm.usd_import(filepath=path, **options):
        raise RuntimeError(f"{path}: Blender's USD import did not finish")
    made = [o for o in bpy.data.objects if o not in before]
    materials = {s.material for o in made for s in o.material_slots if s.material is not None}
    result = apply_scene(scene, made)
    result["materials"] = sorted(apply_materials(sorted(materials, key=lambda m: m.name)))
    result["objects"] = sorted(o.name for o in made)
    return result


def _main(argv: list[str]) -> int:
    """``blender --python usd_blender.py -- SCENE.usdc``: import and finish one stage."""
    args = argv[argv.index("--") + 1 :] if "--" in argv else argv[1:]
    if len(args) != 1:
        print("usage: blender --python usd_blender.py -- OUT/scene.usdc", file=sys.stderr)
        return 2
    try:
        result = import_scene(args[0])
    except (OSError, RuntimeError) as e:
        print(f"vfbubbles: {e}", file=sys.stderr)
        return 1
    print(f"vfbubbles: imported {args[0]}: {result['fps']:g} fps, camera {result['camera']}, "
          f"materials {', '.join(result['materials']) or 'none'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    code = _main(sys.argv)
    if code:
        sys.exit(code)
