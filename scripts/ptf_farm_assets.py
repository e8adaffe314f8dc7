"""Writes small asset .blend files for trying the farm tools (scripts/ptf_farm.py): each holds a
cube affector cage and a UV-sphere skin inside it with an unbound SubD Affector modifier, the
cages differing slightly from file to file, and a camera: frames 1-2, the cage at rest on frame 1
(where a rebind binds) and its top lifted and twisted by a shape key on frame 2, so that the file
is also a regression scene (scripts/ptf_regression.py --files). Used by the farm test (tests/farm/test_farm.py) and
the farm benchmark (scripts/ptf_farm_benchmark.py).

    blender -b --factory-startup --python scripts/ptf_farm_assets.py -- --out DIR [--count 12]
        [--segments 24] [--prefix asset] [--truncated NAME ...]

--segments sets the skin's size: a UV sphere of S segments and S/2 rings has S * (S/2 - 1) + 2
vertices (24: 266, 128: 8066, 256: 32514). --truncated NAME writes NAME.blend as the first half
of a valid file: a broken file, as a copy that died half-way leaves it. Prints the paths written.
"""
import argparse
import math
import os
import sys

import bmesh
import bpy


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def cube_cage(name, size):
    s = size
    verts = [(-s, -s, -s), (s, -s, -s), (s, s, -s), (-s, s, -s),
             (-s, -s, s), (s, -s, s), (s, s, s), (-s, s, s)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def sphere_skin(name, segments, radius=0.8):
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=segments, v_segments=max(3, segments // 2),
                              radius=radius)
    bm.to_mesh(me)
    bm.free()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def skin_vertex_count(segments):
    """Vertices of the skin write_asset makes with `segments`."""
    return segments * (max(3, segments // 2) - 1) + 2


def pose(cage, frames=(1, 2)):
    """Shape key "pose" on the cage: its top lifted by 0.4 and twisted by 30 degrees, keyed 0 on
    the first frame and 1 on the second."""
    cage.shape_key_add(name="Basis", from_mix=False)
    key = cage.shape_key_add(name="pose", from_mix=False)
    a = math.radians(30.0)
    for point in key.data:
        x, y, z = point.co
        if z > 0:
            point.co = (x * math.cos(a) - y * math.sin(a), x * math.sin(a) + y * math.cos(a),
                        z + 0.4)
    for frame, value in zip(frames, (0.0, 1.0)):
        key.value = value
        key.keyframe_insert("value", frame=frame)


def camera(name="front"):
    cam = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    cam.location = (3.6, -5.2, 2.9)
    cam.rotation_euler = (math.radians(65.0), 0.0, math.radians(35.0))
    cam.data.lens = 60.0
    bpy.context.scene.collection.objects.link(cam)
    bpy.context.scene.camera = cam
    return cam


def write_asset(path, index, segments):
    """One asset: cage "cage" (a cube, half-size 1 + index / 100, posed on frame 2), skin "skin"
    with an unbound SubD Affector modifier "SubD Affector" on it, camera "front"; saved on
    frame 1."""
    reset()
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 2
    cage = cube_cage("cage", 1.0 + index / 100.0)
    cage.hide_render = True  # the renders show the skin
    pose(cage)
    skin = sphere_skin("skin", segments)
    skin.color = (0.55, 0.80, 0.45, 1.0)
    mod = skin.modifiers.new("SubD Affector", 'SUBD_AFFECTOR')
    mod.affector = cage
    mod.frame_type = 'POLY_TRANSLATION'
    camera()
    scene.frame_set(1)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def write_truncated(path, valid_path):
    """A broken .blend: the first half of a valid one."""
    with open(valid_path, "rb") as f:
        data = f.read()
    with open(path, "wb") as f:
        f.write(data[:len(data) // 2])
    return path


def write_assets(folder, count, segments=24, prefix="asset", truncated=()):
    """Writes `count` assets PREFIX_00.blend ... and the broken files named in `truncated` into
    `folder`; returns their paths, sorted."""
    os.makedirs(folder, exist_ok=True)
    paths = [write_asset(os.path.join(folder, "%s_%02d.blend" % (prefix, i)), i, segments)
             for i in range(count)]
    for name in truncated:
        paths.append(write_truncated(os.path.join(folder, name + ".blend"),
                                     paths[0] if paths else write_asset(
                                         os.path.join(folder, name + ".blend"), 0, segments)))
    reset()
    return sorted(paths)


def main(argv):
    parser = argparse.ArgumentParser(
        prog="blender -b --factory-startup --python scripts/ptf_farm_assets.py --",
        description="Writes small asset .blend files (cube cage, sphere skin, unbound SubD "
                    "Affector) for the farm tools.")
    parser.add_argument("--out", required=True, help="folder to write into")
    parser.add_argument("--count", type=int, default=12, help="assets to write (default 12)")
    parser.add_argument("--segments", type=int, default=24,
                        help="skin UV-sphere segments (default 24: 266 vertices)")
    parser.add_argument("--prefix", default="asset", help="file name prefix (default asset)")
    parser.add_argument("--truncated", nargs="+", default=[], metavar="NAME",
                        help="also write NAME.blend as a broken (truncated) file")
    args = parser.parse_args(argv)
    if args.count < 0 or args.segments < 3:
        parser.error("--count must be >= 0 and --segments >= 3")
    for path in write_assets(args.out, args.count, args.segments, args.prefix, args.truncated):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []))
