"""Helpers for the SubD Affector tests that run inside the patched Blender (no opaque fixtures:
every scene is built here in code).

Each test file is run as
    blender -b --factory-startup --python-exit-code 1 --python tests/blender/test_X.py
and exits non-zero when a test fails (see run()).
"""
import ctypes
import struct
import sys
import tempfile
import unittest

import bpy
import bmesh
from mathutils import Vector

from ptframes_tools import brow_furrow  # the add-on the build installs and enables


def reset():
    """An empty scene."""
    bpy.ops.wm.read_factory_settings(use_empty=True)


def mesh_object(name, verts, faces):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(v) for v in verts], [], [tuple(f) for f in faces])
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def strip_cage(name="cage", nx=8, depth=0.0):
    """The brow-furrow cage: nx x 2 quads over [0,nx] x [0,2], middle row sunk by depth."""
    return mesh_object(name, *brow_furrow.furrow_strip(nx, depth))


def set_strip_depth(cage, nx, depth):
    verts, _ = brow_furrow.furrow_strip(nx, depth)
    for i in range(nx + 1):
        cage.data.vertices[(nx + 1) + i].co.z = verts[(nx + 1) + i][2]
    cage.data.update()


def grid_skin(name="skin", x0=0.0, x1=8.0, nx=48, y0=0.2, y1=1.8, ny=16, z=0.25):
    return mesh_object(name, *brow_furrow.grid(x0, x1, nx, y0, y1, ny, z))


def cube_cage(name="cage", size=1.0):
    s = size
    verts = [(-s, -s, -s), (s, -s, -s), (s, s, -s), (-s, s, -s),
             (-s, -s, s), (s, -s, s), (s, s, s), (-s, s, s)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return mesh_object(name, verts, faces)


def sphere_skin(name="skin", radius=0.8, segments=24, rings=12):
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=segments, v_segments=rings, radius=radius)
    bm.to_mesh(me)
    bm.free()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def add_affector_modifier(skin, cage, frame_type="POLY_TRANSLATION", name="SubD Affector"):
    mod = skin.modifiers.new(name, 'SUBD_AFFECTOR')
    mod.affector = cage
    mod.frame_type = frame_type
    return mod


def bind(skin, mod):
    """Binds (or unbinds) with the operator, as the panel button does."""
    with bpy.context.temp_override(object=skin, active_object=skin):
        result = bpy.ops.object.subd_affector_bind(modifier=mod.name)
    evaluated(skin)
    return result


def evaluated(ob):
    """World-independent evaluated vertex positions (object space) of a mesh object."""
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    ob_eval = ob.evaluated_get(dg)
    return [v.co.copy() for v in ob_eval.data.vertices]


def assert_rigid_motion_of_affector_vertices(test, cage, skin, mod, rest, diag, M, tol):
    """Moves every affector vertex by the rigid motion M and checks, for each frame type, that the
    skin's evaluated positions are its rest positions moved by M within tol * diag."""
    for v in cage.data.vertices:
        v.co = M @ v.co
    cage.data.update()
    for frame_type in ('POLY', 'LIMIT', 'POLY_TRANSLATION'):
        mod.frame_type = frame_type
        test.assertLess(max_distance(evaluated(skin), [M @ p for p in rest]), tol * diag, frame_type)


def input_positions(ob):
    return [v.co.copy() for v in ob.data.vertices]


def max_distance(a, b):
    return max((p - q).length for p, q in zip(a, b))


def bbox_diagonal(points):
    lo = Vector((min(p.x for p in points), min(p.y for p in points), min(p.z for p in points)))
    hi = Vector((max(p.x for p in points), max(p.y for p in points), max(p.z for p in points)))
    return (hi - lo).length


def save_with_modifier_type_number(mod, path, number):
    """Saves the open file to `path` (uncompressed) with `mod`'s ModifierData.type written as
    `number` instead of its own (200 for the SubD Affector): how files of builds patched before
    2026-12, which stored it as 61, look. The field's offset is read from the live struct, the
    struct found in the file by the modifier's name, which must be unique in the file."""
    own = 200
    address = mod.as_pointer()
    live = ctypes.string_at(address, 256)
    marker = mod.name.encode() + b"\0"
    name_at = live.index(marker)
    type_at = live.index(struct.pack("<i", own))  # ModifierData.type, before the name
    assert type_at < name_at, "ModifierData.type not found before the name"
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=False)
    with open(path, "rb") as f:
        data = bytearray(f.read())
    written = live[type_at:name_at + len(marker)]  # the struct from its type field to the name
    assert data.count(written) == 1, "the modifier's struct is not unique in the file"
    at = data.index(written)
    data[at:at + 4] = struct.pack("<i", number)
    with open(path, "wb") as f:
        f.write(data)


def temp_dir():
    return tempfile.mkdtemp(prefix="ptf_blender_")


def run(test_case_classes):
    """Runs the given TestCase classes; exits Blender with status 1 on any failure."""
    suite = unittest.TestSuite()
    for cls in test_case_classes:
        suite.addTests(unittest.defaultTestLoader.loadTestsFromTestCase(cls))
    result = unittest.TextTestRunner(stream=sys.stdout, verbosity=2).run(suite)
    sys.stdout.flush()
    if not result.wasSuccessful():
        sys.exit(1)
