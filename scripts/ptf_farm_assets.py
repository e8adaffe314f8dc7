"""Writes asset .blend files for trying the farm tools (scripts/ptf_farm.py): each holds an
affector cage and a skin with an unbound SubD Affector modifier, the cages differing slightly
from file to file, and a camera: frames 1-2, the cage at rest on frame 1 (where a rebind binds)
and its upper half lifted and twisted by a shape key on frame 2, so that the file is also a
regression scene (scripts/ptf_regression.py --files). Used by the farm test
(tests/farm/test_farm.py) and the farm benchmark (scripts/ptf_farm_benchmark.py).

    blender -b --factory-startup --python scripts/ptf_farm_assets.py -- --out DIR [--count 12]
        [--cage cube|body] [--segments 24] [--levels 2] [--prefix asset] [--truncated NAME ...]

--cage cube (default): a cube cage around a UV-sphere skin of --segments S segments and S/2 rings,
S * (S/2 - 1) + 2 vertices (24: 266, 128: 8066, 256: 32514). --cage body: the benchmarks' torso
cage (716 quads, 84 extraordinary vertices, three open boundaries: ptframes_tools/cages.py) with
a skin that is the cage subdivided --levels times (Blender's Subdivision Surface), 1 % of its size
outside it (levels 2: 11.6k vertices, 3: 46k), as a character's skin is its sculpted cage.
--truncated NAME writes NAME.blend as the first half of a valid file: a broken file, as a copy
that died half-way leaves it. Prints the paths written.
"""
import argparse
import math
import os
import sys

import bmesh
import bpy
from mathutils import Vector

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ptframes_tools import cages  # noqa: E402


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def mesh_object(name, verts, faces):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def cube_cage(name, size):
    s = size
    verts = [(-s, -s, -s), (s, -s, -s), (s, s, -s), (-s, s, -s),
             (-s, -s, s), (s, -s, s), (s, s, s), (-s, s, s)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return mesh_object(name, verts, faces)


def body_cage(name, scale):
    verts, faces = cages.body_cage()
    return mesh_object(name, [tuple(scale * c for c in v) for v in verts], faces)


def subdivided_skin(name, cage, levels, offset):
    """A copy of the cage's mesh with a Subdivision Surface of `levels` applied, every vertex
    moved `offset` along its normal."""
    me = cage.data.copy()
    me.name = name
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    subsurf = ob.modifiers.new("subdivide", 'SUBSURF')
    subsurf.levels = subsurf.render_levels = levels
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = bpy.data.meshes.new_from_object(ob.evaluated_get(depsgraph))
    ob.modifiers.remove(subsurf)
    ob.data = evaluated
    evaluated.name = name
    bpy.data.meshes.remove(me)
    # All normals first: moving a vertex marks them stale, and reading one then recomputes all.
    count = len(evaluated.vertices)
    cos, normals = [0.0] * (3 * count), [0.0] * (3 * count)
    evaluated.vertices.foreach_get("co", cos)
    evaluated.vertices.foreach_get("normal", normals)
    evaluated.vertices.foreach_set("co", [c + offset * n for c, n in zip(cos, normals)])
    evaluated.update()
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


def bounds(ob):
    """(centre, largest extent) of a mesh object's vertices."""
    cos = [v.co for v in ob.data.vertices]
    lo = Vector([min(c[i] for c in cos) for i in range(3)])
    hi = Vector([max(c[i] for c in cos) for i in range(3)])
    return (lo + hi) / 2, max(hi - lo)


def pose(cage, frames=(1, 2)):
    """Shape key "pose" on the cage: its upper half lifted by a fifth of its size and twisted by
    30 degrees about its vertical axis, keyed 0 on the first frame and 1 on the second."""
    centre, size = bounds(cage)
    cage.shape_key_add(name="Basis", from_mix=False)
    key = cage.shape_key_add(name="pose", from_mix=False)
    a = math.radians(30.0)
    for point in key.data:
        x, y, z = point.co - centre
        if z > 0:
            point.co = centre + Vector((x * math.cos(a) - y * math.sin(a),
                                        x * math.sin(a) + y * math.cos(a), z + 0.2 * size))
    for frame, value in zip(frames, (0.0, 1.0)):
        key.value = value
        key.keyframe_insert("value", frame=frame)


def camera(target, name="front"):
    """A camera looking at `target` (an object) from the front right, above, framing it."""
    centre, size = bounds(target)
    cam = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    cam.location = centre + Vector((1.8, -2.6, 1.45)) * size
    cam.rotation_euler = (centre - cam.location).to_track_quat('-Z', 'Y').to_euler()
    cam.data.lens = 50.0
    bpy.context.scene.collection.objects.link(cam)
    bpy.context.scene.camera = cam
    return cam


def write_asset(path, index, cage_kind="cube", segments=24, levels=2):
    """One asset: cage "cage" (scaled by 1 + index / 100, posed on frame 2), skin "skin" with an
    unbound SubD Affector modifier "SubD Affector" on it, camera "front"; saved on frame 1."""
    reset()
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 2
    scale = 1.0 + index / 100.0
    if cage_kind == "body":
        cage = body_cage("cage", scale)
        skin = subdivided_skin("skin", cage, levels, 0.01 * bounds(cage)[1])
    else:
        cage = cube_cage("cage", scale)
        skin = sphere_skin("skin", segments)
    cage.hide_render = True  # the renders show the skin
    pose(cage)
    skin.color = (0.55, 0.80, 0.45, 1.0)
    mod = skin.modifiers.new("SubD Affector", 'SUBD_AFFECTOR')
    mod.affector = cage
    mod.frame_type = 'POLY_TRANSLATION'
    camera(skin)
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


def write_assets(folder, count, cage="cube", segments=24, levels=2, prefix="asset",
                 truncated=()):
    """Writes `count` assets PREFIX_00.blend ... and the broken files named in `truncated` into
    `folder`; returns their paths, sorted."""
    os.makedirs(folder, exist_ok=True)
    paths = [write_asset(os.path.join(folder, "%s_%02d.blend" % (prefix, i)), i, cage, segments,
                         levels) for i in range(count)]
    for name in truncated:
        broken = os.path.join(folder, name + ".blend")
        paths.append(write_truncated(broken, paths[0] if paths else write_asset(
            broken, 0, cage, segments, levels)))
    reset()
    return sorted(paths)


def main(argv):
    parser = argparse.ArgumentParser(
        prog="blender -b --factory-startup --python scripts/ptf_farm_assets.py --",
        description="Writes small asset .blend files (cube cage, sphere skin, unbound SubD "
                    "Affector) for the farm tools.")
    parser.add_argument("--out", required=True, help="folder to write into")
    parser.add_argument("--count", type=int, default=12, help="assets to write (default 12)")
    parser.add_argument("--cage", choices=("cube", "body"), default="cube",
                        help="the affector cage (default cube)")
    parser.add_argument("--segments", type=int, default=24,
                        help="cube: skin UV-sphere segments (default 24: 266 vertices)")
    parser.add_argument("--levels", type=int, default=2,
                        help="body: subdivision levels of the skin (default 2: 11.6k vertices)")
    parser.add_argument("--prefix", default="asset", help="file name prefix (default asset)")
    parser.add_argument("--truncated", nargs="+", default=[], metavar="NAME",
                        help="also write NAME.blend as a broken (truncated) file")
    args = parser.parse_args(argv)
    if args.count < 0 or args.segments < 3 or not 0 <= args.levels <= 5:
        parser.error("--count must be >= 0, --segments >= 3, --levels 0 to 5")
    for path in write_assets(args.out, args.count, args.cage, args.segments, args.levels,
                             args.prefix, args.truncated):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []))
