"""The SubD Affector regression scenes, built from code in the patched Blender (used by
scripts/ptf_regression.py; nothing here compares or reports).

Every scene starts from an empty file, binds at frame BIND_FRAME with its affectors at rest and is
posed by animated shape keys on the affectors, keyed at every frame of FRAMES: the modifier
follows its affector's evaluated cage through the depsgraph, as in a rig. Affectors are hidden
from the render and drawn as dark wireframes instead. Rendering is Workbench, solid shading with
the built-in studio light, fixed object colours, 8 anti-aliasing samples (a fixed pattern, no
random sampling), no dither and no metadata stamps, so a render depends only on the geometry and
the rasteriser (bit-identical from run to run).
"""
import math
from dataclasses import dataclass
from typing import Callable

import bmesh
import bpy
from mathutils import Matrix, Vector
from mathutils.bvhtree import BVHTree

import numpy as np

from . import bpy_compat, frame_types
from .brow_furrow import furrow_strip, grid, grid_faces

BIND_FRAME = 0
FRAMES = (1, 2, 3)
RESOLUTION = (320, 240)
FRAME_TYPES = tuple(frame_types.FRAME_TYPES)

BACKGROUND = (0.16, 0.17, 0.19)
CAGE_COLOUR = (0.03, 0.03, 0.03, 1.0)
SKIN_COLOURS = {
    'POLY': (0.85, 0.45, 0.35, 1.0),
    'LIMIT': (0.40, 0.60, 0.85, 1.0),
    'POLY_TRANSLATION': (0.55, 0.80, 0.45, 1.0),
}
HEAD_COLOUR = (0.80, 0.68, 0.58, 1.0)


@dataclass(frozen=True)
class RegressionScene:
    """A named scene: build() fills an empty file with affectors, skins, cameras and poses."""
    name: str
    title: str
    build: Callable[[], None]


# --- building blocks ------------------------------------------------------------------------

def _link(name, me, location, smooth):
    """Shades, finishes and links a new mesh as an object of the scene."""
    for poly in me.polygons:
        poly.use_smooth = smooth
    me.update()
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)
    return ob


def mesh_object(name, verts, faces, location=(0.0, 0.0, 0.0), smooth=False):
    """A mesh object linked to the scene."""
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(v) for v in verts], [], [tuple(f) for f in faces])
    return _link(name, me, location, smooth)


def bmesh_object(name, fill, location=(0.0, 0.0, 0.0), smooth=True):
    """A mesh object made by fill(bm) with bmesh operators."""
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    fill(bm)
    bm.to_mesh(me)
    bm.free()
    return _link(name, me, location, smooth)


def as_cage(ob, thickness=0.02):
    """Hides an affector from the render and shows its edges instead, as a dark wireframe: a
    second object sharing the affector's mesh (so it follows the affector's shape keys) with a
    Wireframe modifier. The affector itself has no modifier of its own."""
    ob.hide_render = True
    wire = bpy.data.objects.new(ob.name + "_wire", ob.data)
    wire.parent = ob
    wire.color = CAGE_COLOUR
    mod = wire.modifiers.new("wire", 'WIREFRAME')
    mod.thickness = thickness
    mod.use_even_offset = False
    bpy.context.scene.collection.objects.link(wire)
    return ob


def pose(cage, name, positions, values):
    """Adds a shape key to an affector (Basis first), positions per vertex, keyed with
    values (frame -> key value) and 0 at the bind frame."""
    if cage.data.shape_keys is None:
        cage.shape_key_add(name="Basis", from_mix=False)
    key = cage.shape_key_add(name=name, from_mix=False)
    for point, co in zip(key.data, positions):
        point.co = co
    for frame, value in [(BIND_FRAME, 0.0)] + sorted(values.items()):
        key.value = value
        key.keyframe_insert("value", frame=frame)
    return key


def affect(skin, cage, frame_type, name="SubD Affector", group=""):
    """Adds a SubD Affector modifier driven by cage (influence restricted to a vertex group)."""
    mod = skin.modifiers.new(name, 'SUBD_AFFECTOR')
    mod.affector = cage
    mod.frame_type = frame_type
    mod.vertex_group = group
    return mod


def nearness_group(skin, cage, name, inner, outer):
    """A vertex group on skin: weight 1 within inner of the cage's faces, falling smoothly to 0
    at outer (rest positions, object spaces ignored: both objects must share one)."""
    me = cage.data
    tree = BVHTree.FromPolygons([v.co for v in me.vertices], [p.vertices for p in me.polygons])
    group = skin.vertex_groups.new(name=name)
    for v in skin.data.vertices:
        _, _, _, distance = tree.find_nearest(v.co)
        if distance is None or distance >= outer:
            continue
        s = min(1.0, (outer - distance) / (outer - inner))
        group.add([v.index], s * s * (3.0 - 2.0 * s), 'REPLACE')
    return group


def add_camera(name, location, target, lens=50.0, ortho_scale=None):
    """A camera at location looking at target: perspective with a focal length of lens (mm), or
    orthographic over ortho_scale (scene units across) when given."""
    cam = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    cam.location = location
    direction = Vector(target) - Vector(location)
    cam.rotation_euler = direction.to_track_quat('-Z', 'Y').to_euler()
    if ortho_scale is None:
        cam.data.lens = lens
    else:
        cam.data.type = 'ORTHO'
        cam.data.ortho_scale = ortho_scale
    bpy.context.scene.collection.objects.link(cam)
    return cam


# --- scenes ---------------------------------------------------------------------------------

def build_brow_furrow():
    """Three copies of the memo's brow-furrow strip side by side, one skin each with frame type
    POLY, LIMIT and POLY_TRANSLATION; the fold deepens to depth 1 (45 degrees) over the frames."""
    nx, sx, sy = 8, 48, 16
    skin_verts, skin_faces = grid(0.0, float(nx), sx, 0.2, 1.8, sy, 0.25)
    for k, frame_type in enumerate(FRAME_TYPES):
        offset = (0.0, 3.0 * k, 0.0)
        cage = as_cage(mesh_object("cage_%s" % frame_type.lower(), *furrow_strip(nx, 0.0), offset))
        pose(cage, "furrow", furrow_strip(nx, 1.0)[0], {1: 1.0 / 3.0, 2: 2.0 / 3.0, 3: 1.0})
        skin = mesh_object("skin_%s" % frame_type.lower(), skin_verts, skin_faces, offset)
        skin.color = SKIN_COLOURS[frame_type]
        affect(skin, cage, frame_type)
    add_camera("oblique", (8.0, -2.6, 5.6), (4.0, 3.9, -0.5), lens=26.0)
    add_camera("section", (20.0, 4.0, 0.8), (4.0, 4.0, -0.3), ortho_scale=8.8)


def cube_cage(size=1.0):
    s = size
    verts = [(-s, -s, -s), (s, -s, -s), (s, s, -s), (-s, s, -s),
             (-s, -s, s), (s, -s, s), (s, s, s), (-s, s, s)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return verts, faces


def build_creased_cube():
    """A cube cage with its top rim fully creased (1.0) and one upright edge semi-creased (0.6,
    which Blender 3.4 files keep exactly as 153/255, so every Blender deforms it alike),
    a sphere skin inside; the top is lifted and twisted, one bottom corner pulled out."""
    verts, faces = cube_cage()
    cage = as_cage(mesh_object("cage", verts, faces))
    creases = {(4, 5): 1.0, (5, 6): 1.0, (6, 7): 1.0, (4, 7): 1.0, (1, 5): 0.6}
    for edge in cage.data.edges:
        bpy_compat.set_edge_crease(cage.data, edge.index, creases.get(tuple(sorted(edge.vertices)), 0.0))
    posed = []
    for i, (x, y, z) in enumerate(verts):
        if z > 0:
            a = math.radians(35.0)
            x, y, z = x * math.cos(a) - y * math.sin(a), x * math.sin(a) + y * math.cos(a), z + 0.5
        elif i == 0:
            x, y, z = x - 0.5, y - 0.4, z - 0.3
        posed.append((x, y, z))
    pose(cage, "lift_twist", posed, {1: 1.0 / 3.0, 2: 2.0 / 3.0, 3: 1.0})
    skin = bmesh_object("skin", lambda bm: bmesh.ops.create_uvsphere(
        bm, u_segments=32, v_segments=16, radius=0.8))
    skin.color = SKIN_COLOURS['POLY_TRANSLATION']
    affect(skin, cage, 'POLY_TRANSLATION')
    add_camera("front", (3.6, -5.2, 2.9), (0.0, 0.0, 0.15), lens=40.0)


def pentagon_pyramid(radius=1.0, base=-0.5, apex=1.2):
    """A pyramid on a regular pentagon: one n-gon (the base, facing down) and five triangles."""
    verts = [(radius * math.cos(2 * math.pi * k / 5), radius * math.sin(2 * math.pi * k / 5), base)
             for k in range(5)] + [(0.0, 0.0, apex)]
    faces = [tuple(reversed(range(5)))] + [(k, (k + 1) % 5, 5) for k in range(5)]
    return verts, faces


def build_ngon_pyramid():
    """A pentagon-based pyramid cage (an n-gon and triangles: extraordinary vertices and ptex
    sub-faces), an ico-sphere skin inside; the apex bends over, one base corner is pulled out."""
    verts, faces = pentagon_pyramid()
    cage = as_cage(mesh_object("cage", verts, faces))
    posed = list(verts)
    posed[5] = (0.7, 0.2, 1.0)
    posed[0] = (1.45, 0.0, -0.7)
    posed[3] = (verts[3][0], verts[3][1], -0.2)
    pose(cage, "bend", posed, {1: 1.0 / 3.0, 2: 2.0 / 3.0, 3: 1.0})
    skin = bmesh_object("skin", lambda bm: bmesh.ops.create_icosphere(
        bm, subdivisions=3, radius=0.5))
    skin.data.transform(Matrix.Diagonal((1.0, 1.0, 1.3, 1.0)))
    skin.color = SKIN_COLOURS['POLY_TRANSLATION']
    affect(skin, cage, 'POLY_TRANSLATION')
    add_camera("front", (3.4, -4.6, 2.2), (0.3, 0.0, 0.2), lens=55.0)


def face_patch(name, xs, zs, surface_y):
    """An open grid cage over the face of the head (which looks down -Y): vertices at x in xs,
    z in zs, y = surface_y(x, z); quads facing -Y."""
    nx, nz = len(xs) - 1, len(zs) - 1
    verts = [(x, surface_y(x, z), z) for z in zs for x in xs]
    faces = [tuple(reversed(f)) for f in grid_faces(nx, nz)]
    return as_cage(mesh_object(name, verts, faces))


def build_monkey_head():
    """Blender's monkey as the skin of two low-poly face cages: a brow patch that furrows (middle
    down and back, outer brows up) and a jaw patch that opens (rotates down about a hinge behind
    the cheeks). Each cage's modifier is restricted by a vertex group to the skin near it."""
    skin = bmesh_object("head", lambda bm: bmesh.ops.create_monkey(bm))
    skin.color = HEAD_COLOUR
    brow = face_patch("cage_brow", (-0.9, -0.45, 0.0, 0.45, 0.9), (0.3, 0.6, 0.9),
                      lambda x, z: -1.0 + 0.7 * x * x + 1.3 * max(0.0, z - 0.6))
    jaw = face_patch("cage_jaw", (-0.6, -0.2, 0.2, 0.6), (-1.0, -0.6, -0.2),
                     lambda x, z: -0.9 + 0.6 * x * x)
    furrowed = []
    for v in brow.data.vertices:
        x, y, z = v.co
        centre = math.exp(-(x / 0.45) ** 2)
        raised = 0.08 * (1.0 - centre) if z > 0.4 else 0.0
        furrowed.append((x, y + 0.12 * centre, z - 0.18 * centre + raised))
    pose(brow, "furrow", furrowed, {1: 0.4, 2: 0.8, 3: 1.0})
    hinge_y, hinge_z, angle = -0.1, -0.15, math.radians(20.0)
    opened = []
    for v in jaw.data.vertices:
        x, y, z = v.co
        dy, dz = y - hinge_y, z - hinge_z
        opened.append((x, hinge_y + dy * math.cos(angle) - dz * math.sin(angle),
                       hinge_z + dy * math.sin(angle) + dz * math.cos(angle)))
    pose(jaw, "open", opened, {1: 0.0, 2: 0.5, 3: 1.0})
    nearness_group(skin, brow, "brow", 0.35, 0.6)
    nearness_group(skin, jaw, "jaw", 0.35, 0.6)
    affect(skin, brow, 'POLY_TRANSLATION', name="Brow", group="brow")
    affect(skin, jaw, 'POLY_TRANSLATION', name="Jaw", group="jaw")
    add_camera("front", (1.6, -5.6, 0.8), (0.0, 0.0, 0.0), lens=50.0)
    add_camera("side", (5.4, -2.4, 0.4), (0.0, -0.2, -0.1), lens=50.0)


SCENES = (
    RegressionScene("brow_furrow", "brow furrow, POLY / LIMIT / POLY_TRANSLATION side by side",
                    build_brow_furrow),
    RegressionScene("creased_cube", "creased cube cage, sphere skin", build_creased_cube),
    RegressionScene("ngon_pyramid", "pentagon pyramid cage (n-gon and triangles)",
                    build_ngon_pyramid),
    RegressionScene("monkey_head", "monkey head, brow furrow and jaw open", build_monkey_head),
)


# --- running --------------------------------------------------------------------------------

def setup_render(scene):
    """Fixed Workbench render settings (see the module docstring)."""
    r = scene.render
    r.engine = 'BLENDER_WORKBENCH'
    r.resolution_x, r.resolution_y = RESOLUTION
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.film_transparent = False
    r.dither_intensity = 0.0
    r.use_compositing = r.use_sequencer = False
    for prop in r.bl_rna.properties:
        if prop.identifier.startswith("use_stamp"):
            setattr(r, prop.identifier, False)
    settings = r.image_settings
    settings.file_format = 'PNG'
    settings.color_mode = 'RGB'
    settings.color_depth = '8'
    settings.compression = 100
    scene.display.render_aa = '8'
    shading = scene.display.shading
    shading.light = 'STUDIO'
    shading.studio_light = 'Default'
    shading.use_world_space_lighting = False
    shading.color_type = 'OBJECT'
    shading.show_cavity = False
    shading.show_shadows = False
    shading.show_specular_highlight = True
    shading.show_object_outline = False
    shading.show_xray = False
    shading.show_backface_culling = False
    scene.view_settings.view_transform = 'Standard'
    scene.view_settings.look = 'None'
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.display_settings.display_device = 'sRGB'
    world = bpy.data.worlds.new("background")
    world.color = BACKGROUND
    scene.world = world


def build(spec):
    """Replaces the open file by the scene of spec, at the bind frame."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    setup_render(scene)
    spec.build()
    scene.frame_start, scene.frame_end = FRAMES[0], FRAMES[-1]
    scene.frame_set(BIND_FRAME)


def affector_modifiers(ob):
    return [m for m in ob.modifiers if m.type == 'SUBD_AFFECTOR']


def deformed_objects():
    """The scene's objects with a SubD Affector modifier, by name."""
    return sorted((ob for ob in bpy.context.scene.objects if affector_modifiers(ob)),
                  key=lambda ob: ob.name)


def cameras():
    """The scene's cameras, by name."""
    return sorted((ob for ob in bpy.context.scene.objects if ob.type == 'CAMERA'),
                  key=lambda ob: ob.name)


def override_frame_type(frame_type):
    """Forces every SubD Affector modifier of the scene to frame_type."""
    for ob in deformed_objects():
        for mod in affector_modifiers(ob):
            mod.frame_type = frame_type


def bind_all(only_unbound=False):
    """Binds every SubD Affector modifier (at the current frame; with only_unbound the ones not
    bound yet: the bind operator toggles, so a bound one pressed again would unbind); returns
    the problems, as 'object/modifier: message' lines (empty when every modifier is bound
    without error)."""
    problems = []
    for ob in deformed_objects():
        for mod in affector_modifiers(ob):
            if only_unbound and mod.is_bound:
                continue
            with bpy.context.temp_override(object=ob, active_object=ob):
                bpy.ops.object.subd_affector_bind(modifier=mod.name)
    bpy.context.evaluated_depsgraph_get().update()
    for ob in deformed_objects():
        for mod in affector_modifiers(ob):
            if not mod.is_bound or mod.error:
                problems.append("%s/%s: %s" % (ob.name, mod.name, mod.error or "not bound"))
    return problems


def set_frame(frame):
    """Poses the scene at frame and evaluates it."""
    bpy.context.scene.frame_set(frame)
    bpy.context.evaluated_depsgraph_get().update()


def modifier_errors():
    """'object/modifier: message' for every SubD Affector modifier showing an error now."""
    return ["%s/%s: %s" % (ob.name, mod.name, mod.error)
            for ob in deformed_objects() for mod in affector_modifiers(ob) if mod.error]


def evaluated_positions(ob):
    """Evaluated object-space vertex positions of a mesh object, N x 3 float64."""
    ob_eval = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    verts = ob_eval.data.vertices
    co = np.empty(len(verts) * 3, np.float32)
    verts.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def render(camera, path):
    """Renders the current frame through camera to a PNG file."""
    scene = bpy.context.scene
    scene.camera = camera
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
