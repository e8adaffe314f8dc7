"""The ptframes demo: the memo's brow furrow (Figure 1) in the patched Blender.

    build/blender/bin/blender -b --factory-startup --python scripts/ptf_demo.py -- [--out DIR]

Builds the scene from code — an affector cage strip whose middle row sinks into a furrow (a
45-degree fold), a skin 0.25 above it bound with the SubD Affector modifier — renders the posed
furrow end-on with each frame type (Workbench; the cage drawn as a wire) and composes them,
labelled, into DIR/brow_furrow_frame_types.png (POLY | LIMIT | POLY_TRANSLATION). Saves
DIR/brow_furrow.blend, ready for a rigger: bound, the furrow animated over 48 frames.
"""
import argparse
import math
import os
import subprocess
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ptframes_tools import brow_furrow, frame_types  # noqa: E402

NX = 8
DEPTH = 1.0
FRAME_TYPES = tuple(frame_types.FRAME_TYPES)
LABELS = {'POLY': "POLY", 'LIMIT': "LIMIT", 'POLY_TRANSLATION': "POLY TRANSLATION"}


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="ptf_demo.py", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(os.getcwd(), "build", "demo"))
    return ap.parse_args(argv)


def mesh_object(name, verts, faces):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    cage = mesh_object("affector", *brow_furrow.furrow_strip(NX, 0.0))
    cage.hide_render = True
    # What the render shows of the cage: a wireframe copy that follows it.
    wire = bpy.data.objects.new("affector wire", cage.data)
    scene.collection.objects.link(wire)
    wire.modifiers.new("wire", 'WIREFRAME').thickness = 0.03
    wire.color = (0.95, 0.45, 0.05, 1.0)

    skin = mesh_object("skin", *brow_furrow.grid(0.0, float(NX), 96, 0.2, 1.8, 48, 0.25))
    skin.color = (0.75, 0.78, 0.82, 1.0)
    mod = skin.modifiers.new("SubD Affector", 'SUBD_AFFECTOR')
    mod.affector = cage
    mod.frame_type = 'POLY_TRANSLATION'
    with bpy.context.temp_override(object=skin, active_object=skin):
        bpy.ops.object.subd_affector_bind(modifier=mod.name)
    bpy.context.evaluated_depsgraph_get().update()
    if not mod.is_bound:
        raise RuntimeError("bind failed: " + mod.error)
    # Display only: the skin is a sheet seen edge-on; a little thickness makes its profile visible.
    thickness = skin.modifiers.new("display thickness", 'SOLIDIFY')
    thickness.thickness = 0.04
    thickness.offset = 0.0

    # The fold deepens over the animation: the middle row of the cage sinks (shape key).
    cage.shape_key_add(name="Basis")
    fold = cage.shape_key_add(name="furrow")
    for i in range(NX + 1):
        fold.data[(NX + 1) + i].co.z = -DEPTH
    fold.value = 0.0
    fold.keyframe_insert("value", frame=1)
    fold.value = 1.0
    fold.keyframe_insert("value", frame=48)
    scene.frame_start, scene.frame_end = 1, 48

    label = bpy.data.curves.new("label", 'FONT')
    label.align_x = 'CENTER'
    label.size = 0.36
    text = bpy.data.objects.new("label", label)
    scene.collection.objects.link(text)
    text.location = (-0.5, 0.55, 1.45)
    text.rotation_euler = (math.radians(90), 0, math.radians(-90))
    text.color = (0.05, 0.05, 0.05, 1.0)

    # End-on orthographic view: the furrow's profile, where POLY folds the skin over itself.
    cam_data = bpy.data.cameras.new("camera")
    cam_data.type = 'ORTHO'
    cam_data.ortho_scale = 4.6
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (-6.0, -0.3, 0.9)
    cam.rotation_euler = (math.radians(84), 0, math.radians(-79))
    scene.camera = cam

    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = 480, 360
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    shading = scene.display.shading
    shading.light = 'STUDIO'
    shading.color_type = 'OBJECT'
    shading.show_cavity = False
    shading.show_object_outline = True
    scene.display.render_aa = '8'
    scene.world = bpy.data.worlds.new("world")
    scene.world.color = (1.0, 1.0, 1.0)
    scene.render.image_settings.file_format = 'PNG'
    return scene, skin, mod, text


def render(scene, path):
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)


def main():
    args = parse_args()
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    scene, skin, mod, text = build_scene()
    scene.frame_set(scene.frame_end)  # the deepest fold
    panels = []
    for ft in FRAME_TYPES:
        mod.frame_type = ft
        text.data.body = LABELS[ft]
        path = os.path.join(out, "panel_%s.png" % ft.lower())
        render(scene, path)
        panels.append(path)
        print("[demo] rendered %s" % path)
    figure = os.path.join(out, "brow_furrow_frame_types.png")
    subprocess.run(["oiiotool", *panels, "--mosaic", "3x1", "-o", figure], check=True)
    mod.frame_type = 'POLY_TRANSLATION'
    text.data.body = ""
    scene.frame_set(1)
    blend = os.path.join(out, "brow_furrow.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    print("[demo] image: %s" % figure)
    print("[demo] scene: %s  (open it: build/blender/bin/blender %s)" % (blend, blend))


if __name__ == "__main__":
    try:
        main()
    except Exception as e:  # report, and make the background Blender exit non-zero
        import traceback
        traceback.print_exc()
        print("[demo] error: %s" % e)
        sys.exit(1)
