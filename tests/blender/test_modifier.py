"""SubD Affector modifier in the patched Blender: binding, rest pose, rigid motion, the memo's
frame types, live weights, the SSD setup, persistence, copies and every error on the panel.
Tolerances: positions within 1e-5 of the scene's bounding-box diagonal unless stated."""
import inspect
import math
import os
import sys

import bpy
from mathutils import Matrix, Vector

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402
from ptframes_tools import bpy_compat  # noqa: E402

TOL = 1e-5


class Bind(T.unittest.TestCase):
    def setUp(self):
        T.reset()
        self.cage = T.cube_cage()
        self.skin = T.sphere_skin()
        self.mod = T.add_affector_modifier(self.skin, self.cage)

    def test_registered_with_defaults(self):
        self.assertEqual(self.mod.type, 'SUBD_AFFECTOR')
        self.assertEqual(self.mod.bl_rna.identifier, 'SubdAffectorModifier')
        fresh = self.skin.modifiers.new("other", 'SUBD_AFFECTOR')
        self.assertEqual(fresh.frame_type, 'POLY_TRANSLATION')
        self.assertEqual(fresh.strength, 1.0)
        self.assertFalse(fresh.is_bound)
        self.assertEqual(fresh.error, "")

    def test_in_the_deform_menu(self):
        """Add Modifier > Deform lists it next to Surface Deform (after it in 4.x, alphabetically
        before it in 3.x)."""
        if bpy.app.version >= (4, 0, 0):
            # 4.x draws the menu in Python: draw it into a layout that records what it adds.
            added = []

            class Recorder:
                def __getattr__(self, name):
                    return lambda *args, **kwargs: self

                def operator(self, idname, **kwargs):
                    op = type("Op", (), {})()
                    added.append((idname, op))
                    return op

            menu = bpy.types.OBJECT_MT_modifier_add_deform

            class FakeMenu:
                """The menu's `self`: its layout records, its helpers are the menu's own."""
                layout = Recorder()

                def __getattr__(self, name):
                    attr = inspect.getattr_static(menu, name)
                    if isinstance(attr, staticmethod):
                        return attr.__func__
                    if isinstance(attr, classmethod):
                        return attr.__func__.__get__(menu)
                    return attr.__get__(self) if hasattr(attr, "__get__") else attr

            fake = FakeMenu()
            with bpy.context.temp_override(object=self.skin, active_object=self.skin):
                menu.draw(fake, bpy.context)
            types = [getattr(op, "type", None) for idname, op in added
                     if idname == "object.modifier_add"]
        else:
            # 3.x: the menu is the modifier type enum, grouped by headings.
            items = bpy.types.Modifier.bl_rna.properties["type"].enum_items
            types = [e.identifier for e in items]
        self.assertIn('SURFACE_DEFORM', types)
        self.assertIn('SUBD_AFFECTOR', types)
        self.assertEqual(abs(types.index('SUBD_AFFECTOR') - types.index('SURFACE_DEFORM')), 1)

    def test_bind_and_rest_pose_identity(self):
        self.assertEqual(T.bind(self.skin, self.mod), {'FINISHED'})
        self.assertTrue(self.mod.is_bound)
        self.assertEqual(self.mod.error, "")
        rest = T.input_positions(self.skin)
        diag = T.bbox_diagonal(rest)
        for frame_type in ('POLY', 'LIMIT', 'POLY_TRANSLATION'):
            self.mod.frame_type = frame_type
            self.assertLess(T.max_distance(T.evaluated(self.skin), rest), TOL * diag, frame_type)

    def test_unbind(self):
        T.bind(self.skin, self.mod)
        self.cage.data.vertices[0].co.x -= 0.5
        self.assertGreater(T.max_distance(T.evaluated(self.skin), T.input_positions(self.skin)), 1e-3)
        T.bind(self.skin, self.mod)  # the same button unbinds
        self.assertFalse(self.mod.is_bound)
        self.assertLess(T.max_distance(T.evaluated(self.skin), T.input_positions(self.skin)), 1e-9)

    def test_timings_of_the_last_evaluation(self):
        self.assertEqual((self.mod.evaluation_time, self.mod.core_time), (0.0, 0.0))
        T.bind(self.skin, self.mod)
        self.cage.data.vertices[0].co.x -= 0.5
        self.cage.data.update()
        T.evaluated(self.skin)
        total, core = self.mod.evaluation_time, self.mod.core_time
        self.assertGreater(core, 0.0)
        self.assertLessEqual(core, total)
        with self.assertRaises(AttributeError):
            self.mod.evaluation_time = 1.0
        # An evaluation that stops before the core (an error) records no core time.
        self.cage.data.vertices.add(1)
        self.cage.data.update()
        T.evaluated(self.skin)
        self.assertIn("Affector vertices changed", self.mod.error)
        self.assertGreater(self.mod.evaluation_time, 0.0)
        self.assertEqual(self.mod.core_time, 0.0)


class SharedAffector(T.unittest.TestCase):
    def test_skins_on_one_affector_deform_independently(self):
        # Bindings to one affector share its limit surface in the core; removing one modifier
        # (freeing its share) must not change the other's deformation.
        T.reset()
        cage = T.cube_cage()
        big = T.sphere_skin("big", radius=0.8)
        small = T.sphere_skin("small", radius=0.5, segments=16, rings=8)
        mods = [T.add_affector_modifier(skin, cage) for skin in (big, small)]
        for skin, mod in zip((big, small), mods):
            T.bind(skin, mod)
            self.assertTrue(mod.is_bound)
        cage.data.vertices[6].co += Vector((0.3, 0.2, 0.4))
        cage.data.update()
        before = T.evaluated(small)
        self.assertGreater(T.max_distance(before, T.input_positions(small)), 1e-3)
        big.modifiers.remove(big.modifiers[0])
        T.evaluated(big)
        self.assertLess(T.max_distance(T.evaluated(small), before), 1e-9)


class RigidMotion(T.unittest.TestCase):
    def setUp(self):
        T.reset()
        self.cage = T.cube_cage()
        self.skin = T.sphere_skin()
        self.mod = T.add_affector_modifier(self.skin, self.cage)
        T.bind(self.skin, self.mod)
        self.rest = T.input_positions(self.skin)
        self.diag = T.bbox_diagonal(self.rest)

    def test_moving_the_affector_object_moves_the_skin(self):
        M = Matrix.Translation((0.3, -1.2, 2.0)) @ Matrix.Rotation(0.7, 4, Vector((1, 2, 3)).normalized())
        self.cage.matrix_world = M
        got = T.evaluated(self.skin)
        want = [M @ p for p in self.rest]
        self.assertLess(T.max_distance(got, want), TOL * self.diag * 4)

    def test_moving_both_objects_changes_nothing(self):
        M = Matrix.Translation((5.0, 1.0, -2.0)) @ Matrix.Rotation(1.1, 4, 'Z')
        self.cage.matrix_world = M
        self.skin.matrix_world = M
        self.assertLess(T.max_distance(T.evaluated(self.skin), self.rest), TOL * self.diag)

    def test_rigid_motion_of_the_affector_vertices(self):
        M = Matrix.Translation((-0.4, 0.9, 0.2)) @ Matrix.Rotation(-0.9, 4, Vector((0, 1, 1)).normalized())
        T.assert_rigid_motion_of_affector_vertices(self, self.cage, self.skin, self.mod, self.rest,
                                                   self.diag, M, TOL * 4)


class NonManifold(T.unittest.TestCase):
    """Cages Blender's Subdivision Surface shows (OpenSubdiv refines them) bind and deform: three
    quads on one edge (a fin) plus a bow-tie vertex where a fourth quad touches them."""

    def setUp(self):
        T.reset()
        verts = [(0, 0, 0), (2, 0, 0)]
        faces = []
        for k in range(3):
            a = 2 * math.pi * k / 3
            verts += [(0, math.cos(a), math.sin(a)), (2, math.cos(a), math.sin(a))]
            faces.append((0, 1, 3 + 2 * k, 2 + 2 * k))
        verts += [(2.8, 0.6, 0.2), (2.9, -0.5, -0.3), (3.6, 0.1, 0.4)]  # 8, 9, 10 around vertex 1
        faces.append((1, 9, 10, 8))
        self.cage = T.mesh_object("fin", verts, faces)
        points = [(0.2 + 3.2 * i / 11, 0.9 * math.cos(t) * r, 0.9 * math.sin(t) * r)
                  for i in range(12) for t in (0.3, 1.5, 2.4, 3.7, 4.4, 5.6) for r in (0.3, 0.8)]
        self.skin = T.mesh_object("skin", points, [])
        self.mod = T.add_affector_modifier(self.skin, self.cage)
        T.bind(self.skin, self.mod)
        self.rest = T.input_positions(self.skin)
        self.diag = T.bbox_diagonal([v.co for v in self.cage.data.vertices])

    def test_binds_every_vertex_and_keeps_the_rest_pose(self):
        self.assertTrue(self.mod.is_bound, self.mod.error)
        self.assertEqual(self.mod.error, "")
        for frame_type in ('POLY', 'LIMIT', 'POLY_TRANSLATION'):
            self.mod.frame_type = frame_type
            self.assertLess(T.max_distance(T.evaluated(self.skin), self.rest), TOL * self.diag,
                            frame_type)

    def test_rigid_motion_of_the_affector_vertices(self):
        M = Matrix.Translation((0.7, -0.2, 1.1)) @ Matrix.Rotation(1.3, 4, Vector((1, -1, 2)).normalized())
        T.assert_rigid_motion_of_affector_vertices(self, self.cage, self.skin, self.mod, self.rest,
                                                   self.diag, M, TOL * 4)


class BoundarySmooth(T.unittest.TestCase):
    """The affector's open boundaries follow the modifier's Boundary Smooth as Blender's
    Subdivision Surface does: a skin made of Blender's own limit-surface vertices of an open cage
    (Subdivision Surface, limit surface on, quality 10), bound with LIMIT frames, follows a pose of
    the cage onto Blender's limit surface of the posed cage within 1e-5 of the diagonal, with the
    same setting on both sides; the other setting moves the corners off it."""

    @staticmethod
    def limit_vertices(cage, boundary_smooth):
        sub = cage.modifiers.new("Subdivision", 'SUBSURF')
        sub.levels = 2
        sub.quality = 10
        sub.use_limit_surface = True
        sub.boundary_smooth = boundary_smooth
        points = T.evaluated(cage)
        cage.modifiers.remove(sub)
        return points

    def test_skin_on_the_limit_surface_stays_on_it(self):
        for setting, other in (('ALL', 'PRESERVE_CORNERS'), ('PRESERVE_CORNERS', 'ALL')):
            with self.subTest(boundary_smooth=setting):
                T.reset()
                verts = [(x, y, 0.3 * math.sin(x + 2 * y)) for y in range(4) for x in range(4)]
                faces = [(j * 4 + i, j * 4 + i + 1, j * 4 + i + 5, j * 4 + i + 4)
                         for j in range(3) for i in range(3)]
                cage = T.mesh_object("cage", verts, faces)
                skin = T.mesh_object("skin", self.limit_vertices(cage, setting), [])
                mod = T.add_affector_modifier(skin, cage, frame_type='LIMIT')
                mod.boundary_smooth = setting
                T.bind(skin, mod)
                self.assertTrue(mod.is_bound, mod.error)
                for k, v in enumerate(cage.data.vertices):  # a non-rigid pose
                    v.co += Vector((0.1 * math.sin(k), 0.15 * math.cos(2 * k), 0.2 * math.sin(3 * k)))
                cage.data.update()
                diag = T.bbox_diagonal([v.co for v in cage.data.vertices])
                got = T.evaluated(skin)
                self.assertLess(T.max_distance(got, self.limit_vertices(cage, setting)), TOL * diag)
                self.assertGreater(T.max_distance(got, self.limit_vertices(cage, other)), 1e-3 * diag)
                self.assertEqual(mod.error, "")

    def test_changing_it_while_bound_asks_for_a_bind(self):
        T.reset()
        cage = T.mesh_object("cage", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [(0, 1, 2, 3)])
        skin = T.mesh_object("skin", [(0.3, 0.4, 0.2), (0.8, 0.1, -0.1)], [])
        mod = T.add_affector_modifier(skin, cage)
        T.bind(skin, mod)
        rest = T.input_positions(skin)
        mod.boundary_smooth = 'PRESERVE_CORNERS'
        self.assertLess(T.max_distance(T.evaluated(skin), rest), 1e-7)  # passes through
        self.assertIn("Boundary Smooth changed since bind", mod.error)
        mod.boundary_smooth = 'ALL'
        T.evaluated(skin)
        self.assertEqual(mod.error, "")


def furrow_metrics(skin, cage, mod, frame_type, nx=8, depth=1.0):
    """(inverted skin faces, depth kept at the fold centre) after deepening the fold."""
    mod.frame_type = frame_type
    T.set_strip_depth(cage, nx, depth)
    pos = T.evaluated(skin)
    rest = T.input_positions(skin)
    inverted = 0
    for poly in skin.data.polygons:
        a, b, c, d = (pos[i] for i in poly.vertices)
        n = (c - a).cross(d - b)
        inverted += n.z < 0
    # the skin vertex above the fold centre (x = nx/2, y = 1)
    centre = min(range(len(rest)), key=lambda i: (rest[i] - Vector((nx / 2, 1.0, 0.25))).length)
    kept = (rest[centre].z - pos[centre].z) / depth
    T.set_strip_depth(cage, nx, 0.0)
    return inverted, kept


class BrowFurrow(T.unittest.TestCase):
    """The memo's Figure 1, measured: POLY crunches, LIMIT loses depth, POLY_TRANSLATION neither."""

    def setUp(self):
        T.reset()
        self.cage = T.strip_cage(nx=8)
        self.skin = T.grid_skin(nx=96, ny=32)
        self.mod = T.add_affector_modifier(self.skin, self.cage)
        T.bind(self.skin, self.mod)

    def test_frame_types_differ_as_the_memo_says(self):
        poly = furrow_metrics(self.skin, self.cage, self.mod, 'POLY')
        limit = furrow_metrics(self.skin, self.cage, self.mod, 'LIMIT')
        pt = furrow_metrics(self.skin, self.cage, self.mod, 'POLY_TRANSLATION')
        print("brow furrow (inverted faces, depth kept): POLY %s LIMIT %s POLY_TRANSLATION %s"
              % (poly, limit, pt))
        self.assertGreaterEqual(poly[0], 1)
        self.assertEqual(limit[0], 0)
        self.assertLessEqual(limit[1], 0.8)
        self.assertEqual(pt[0], 0)
        self.assertGreaterEqual(pt[1], 0.95)


class PaintedWeights(T.unittest.TestCase):
    def setUp(self):
        T.reset()
        self.cage = T.strip_cage(nx=8)
        self.skin = T.grid_skin(nx=48, ny=16)
        self.mod = T.add_affector_modifier(self.skin, self.cage, frame_type='POLY')
        T.bind(self.skin, self.mod)
        T.set_strip_depth(self.cage, 8, 1.0)

    def test_groups_take_effect_without_rebinding(self):
        poly = T.evaluated(self.skin)
        # Paint every vertex as POLY_TRANSLATION: t = 1 everywhere, r = 0 (empty rotation group).
        tg = self.skin.vertex_groups.new(name="translation")
        rg = self.skin.vertex_groups.new(name="rotation")
        tg.add(range(len(self.skin.data.vertices)), 1.0, 'REPLACE')
        self.mod.translation_vertex_group = "translation"
        self.mod.rotation_vertex_group = "rotation"
        painted = T.evaluated(self.skin)
        self.assertGreater(T.max_distance(painted, poly), 1e-2)
        self.mod.translation_vertex_group = ""
        self.mod.rotation_vertex_group = ""
        self.mod.frame_type = 'POLY_TRANSLATION'
        self.assertLess(T.max_distance(T.evaluated(self.skin), painted), 1e-6)
        # Inverting the rotation group gives r = 1: with t = 1 that is POLY again.
        self.mod.translation_vertex_group = "translation"
        self.mod.rotation_vertex_group = "rotation"
        self.mod.invert_rotation_vertex_group = True
        self.assertLess(T.max_distance(T.evaluated(self.skin), poly), 1e-6)
        # Repainting a weight changes the result immediately.
        before = T.evaluated(self.skin)
        rg.add([0, 1, 2], 1.0, 'REPLACE')  # inverted: these become r = 0
        self.assertGreater(T.max_distance(T.evaluated(self.skin), before), 0.0)
        self.assertTrue(self.mod.is_bound)

    def test_strength_and_influence_group(self):
        full = T.evaluated(self.skin)
        rest = T.input_positions(self.skin)
        self.mod.strength = 0.5
        half = T.evaluated(self.skin)
        for a, b, c in zip(rest, half, full):
            self.assertLess((b - (a + 0.5 * (c - a))).length, 1e-5)
        self.mod.strength = 1.0
        g = self.skin.vertex_groups.new(name="mask")
        g.add([0], 1.0, 'REPLACE')
        self.mod.vertex_group = "mask"
        masked = T.evaluated(self.skin)
        self.assertLess((masked[0] - full[0]).length, 1e-6)
        self.assertLess(max((masked[i] - rest[i]).length for i in range(1, len(rest))), 1e-9)


class ArmatureSetup(T.unittest.TestCase):
    """The memo's setup: SSD (Armature) before SubD Affector on the skin, the affector driven by
    the same armature. Bones move; the skin follows without drift."""

    def test_follows_the_bones_without_drift(self):
        T.reset()
        cage = T.strip_cage(nx=8)
        skin = T.grid_skin(nx=32, ny=12)
        arm_data = bpy.data.armatures.new("rig")
        rig = bpy.data.objects.new("rig", arm_data)
        bpy.context.scene.collection.objects.link(rig)
        bpy.context.view_layer.objects.active = rig
        bpy.ops.object.mode_set(mode='EDIT')
        b = arm_data.edit_bones.new("root")
        b.head, b.tail = (4.0, 1.0, -1.0), (4.0, 1.0, 0.0)
        bpy.ops.object.mode_set(mode='OBJECT')
        for ob in (cage, skin):
            g = ob.vertex_groups.new(name="root")
            g.add(range(len(ob.data.vertices)), 1.0, 'REPLACE')
            m = ob.modifiers.new("Armature", 'ARMATURE')
            m.object = rig
        mod = T.add_affector_modifier(skin, cage)
        T.bind(skin, mod)
        rest = T.evaluated(skin)
        diag = T.bbox_diagonal(rest)
        pb = rig.pose.bones["root"]
        for frame in range(5):
            angle = 0.3 * frame
            pb.rotation_mode = 'XYZ'
            pb.rotation_euler = (angle, 0.2 * angle, 0.0)
            pb.location = (0.1 * frame, 0.0, 0.05 * frame)
            got = T.evaluated(skin)
            # A rigid bone motion moves the whole setup rigidly: the skin equals the armature's
            # own motion of the rest skin.
            M = rig.matrix_world @ pb.matrix @ pb.bone.matrix_local.inverted()
            want = [M @ p for p in T.input_positions(skin)]
            self.assertLess(T.max_distance(got, want), 1e-4 * diag, "frame %d" % frame)
        pb.rotation_euler = (0, 0, 0)
        pb.location = (0, 0, 0)
        self.assertLess(T.max_distance(T.evaluated(skin), rest), TOL * diag)


class DynamicBind(T.unittest.TestCase):
    def test_dynamic_bind_carries_shape_keys_along(self):
        T.reset()
        cage = T.cube_cage()
        skin = T.sphere_skin()
        mod = T.add_affector_modifier(skin, cage)
        skin.shape_key_add(name="Basis")
        key = skin.shape_key_add(name="bulge")
        for kv in key.data:
            kv.co = kv.co * 1.1
        T.bind(skin, mod)  # bound with the key at 0
        key.value = 1.0
        keyed = [kv.co.copy() for kv in key.data]
        static = T.evaluated(skin)
        self.assertLess(T.max_distance(static, T.input_positions(skin)), 1e-6)  # follows the cage alone
        mod.use_dynamic_bind = True
        self.assertLess(T.max_distance(T.evaluated(skin), keyed), 1e-5)  # the key is carried along


class Persistence(T.unittest.TestCase):
    @staticmethod
    def save_quit_reopen(name):
        """Saves the scene, loads factory settings, reopens it: the skin and its modifier."""
        path = os.path.join(T.temp_dir(), name)
        bpy.ops.wm.save_as_mainfile(filepath=path)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.wm.open_mainfile(filepath=path)
        skin = bpy.data.objects["skin"]
        return skin, skin.modifiers["SubD Affector"]

    @staticmethod
    def bound_posed_cube(crease=0.0):
        """A sphere skin bound (LIMIT) to a cube cage whose first four edges have `crease`, one
        cage vertex then moved: the skin, its modifier and its deformed positions."""
        T.reset()
        cage = T.cube_cage()
        for e in cage.data.edges[:4]:
            bpy_compat.set_edge_crease(cage.data, e.index, crease)
        cage.data.update()
        skin = T.sphere_skin()
        mod = T.add_affector_modifier(skin, cage, frame_type='LIMIT')
        T.bind(skin, mod)
        cage.data.vertices[6].co += Vector((0.3, 0.2, 0.4))
        cage.data.update()
        return skin, mod, T.evaluated(skin)

    def test_file_with_the_old_type_number(self):
        # Builds patched before 2026-12 stored the SubD Affector as modifier type 61, which is
        # Blender 4.3's GreasePencilOpacity; now it is 200. Read back, 61 is this modifier in a file
        # older than 4.0 (one of those builds wrote it) and Blender's own modifier in a 4.x file.
        # The old file is made from a new one (ptf_testing.save_with_modifier_type_number); a 3.4
        # file read by 4.3 is checked by cross_version.py.
        skin, mod, before = self.bound_posed_cube()
        mod.name = "SubD Affector old type"
        path = os.path.join(T.temp_dir(), "old_type.blend")
        T.save_with_modifier_type_number(mod, path, 61)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.wm.open_mainfile(filepath=path)
        skin = bpy.data.objects["skin"]
        mod = skin.modifiers["SubD Affector old type"]
        if bpy.app.version >= (4, 0, 0):
            self.assertEqual(mod.type, 'GREASE_PENCIL_OPACITY')
            return
        self.assertEqual(mod.type, 'SUBD_AFFECTOR')
        self.assertTrue(mod.is_bound)
        self.assertLess(T.max_distance(T.evaluated(skin), before), 1e-7)
        self.assertEqual(mod.error, "")

    def test_save_quit_reopen_deforms_identically(self):
        skin, mod, before = self.bound_posed_cube()
        skin, mod = self.save_quit_reopen("bound.blend")
        self.assertTrue(mod.is_bound)
        self.assertEqual(mod.frame_type, 'LIMIT')
        self.assertLess(T.max_distance(T.evaluated(skin), before), 1e-7)
        self.assertEqual(mod.error, "")

    def test_semi_sharp_creases_survive_save_and_reopen(self):
        # Blender 3.4 saves edge creases as 8-bit values (0.7 comes back as 178/255 = 0.698): the
        # binding is to the crease as the file keeps it, so save/reopen, twice, changes nothing, and
        # an edit below the file's precision is no change either. Blender 4.x saves the float.
        skin, mod, before = self.bound_posed_cube(crease=0.7)
        self.assertGreater(T.max_distance(before, T.input_positions(skin)), 0.05)  # it deforms
        stored = 0.7 if bpy_compat.CREASES_ARE_ATTRIBUTES else 178 / 255
        for _ in range(2):
            skin, mod = self.save_quit_reopen("creased.blend")
            self.assertAlmostEqual(bpy_compat.edge_crease(bpy.data.objects["cage"].data, 0), stored,
                                   places=6)
            self.assertLess(T.max_distance(T.evaluated(skin), before), 1e-7)
            self.assertEqual(mod.error, "")
        cage = bpy.data.objects["cage"]
        if not bpy_compat.CREASES_ARE_ATTRIBUTES:
            bpy_compat.set_edge_crease(cage.data, 0, 178.5 / 255)  # below the file's precision
            cage.data.update()
            self.assertLess(T.max_distance(T.evaluated(skin), before), 1e-7)
            self.assertEqual(mod.error, "")
        bpy_compat.set_edge_crease(cage.data, 0, 0.5)  # a real edit is one
        cage.data.update()
        T.evaluated(skin)
        self.assertIn("Affector creases changed since bind", mod.error)

    def test_duplicate_and_copy_modifier_keep_the_binding(self):
        T.reset()
        cage = T.cube_cage()
        skin = T.sphere_skin()
        mod = T.add_affector_modifier(skin, cage)
        T.bind(skin, mod)
        cage.data.vertices[2].co.z += 0.5
        cage.data.update()
        want = T.evaluated(skin)
        dup = skin.copy()
        dup.data = skin.data.copy()
        bpy.context.scene.collection.objects.link(dup)
        self.assertTrue(dup.modifiers["SubD Affector"].is_bound)
        self.assertLess(T.max_distance(T.evaluated(dup), want), 1e-7)
        other = T.sphere_skin("other")
        with bpy.context.temp_override(object=skin, active_object=skin, selected_objects=[skin, other]):
            bpy.ops.object.modifier_copy_to_selected(modifier=mod.name)
        self.assertTrue(other.modifiers["SubD Affector"].is_bound)
        self.assertLess(T.max_distance(T.evaluated(other), want), 1e-7)

    def test_undo_redo_of_bind_and_unbind(self):
        T.reset()
        cage = T.cube_cage()
        skin = T.sphere_skin()
        mod = T.add_affector_modifier(skin, cage)
        bpy.context.view_layer.objects.active = skin
        bpy.ops.ed.undo_push(message="before bind")
        T.bind(skin, mod)
        bpy.ops.ed.undo_push(message="bind")
        self.assertTrue(skin.modifiers[0].is_bound)
        bpy.ops.ed.undo()
        self.assertFalse(bpy.data.objects["skin"].modifiers[0].is_bound)
        bpy.ops.ed.redo()
        self.assertTrue(bpy.data.objects["skin"].modifiers[0].is_bound)
        skin = bpy.data.objects["skin"]
        T.bind(skin, skin.modifiers[0])  # unbind
        bpy.ops.ed.undo_push(message="unbind")
        self.assertFalse(skin.modifiers[0].is_bound)
        bpy.ops.ed.undo()
        self.assertTrue(bpy.data.objects["skin"].modifiers[0].is_bound)
        bpy.ops.ed.redo()
        self.assertFalse(bpy.data.objects["skin"].modifiers[0].is_bound)


class Errors(T.unittest.TestCase):
    """Every error shows on the panel (the `error` property) and the mesh passes through."""

    def setUp(self):
        T.reset()
        self.cage = T.cube_cage()
        self.skin = T.sphere_skin()
        self.mod = T.add_affector_modifier(self.skin, self.cage)

    def assert_passthrough(self, text):
        pos = T.evaluated(self.skin)
        self.assertIn(text, self.mod.error)
        self.assertLess(T.max_distance(pos, T.input_positions(self.skin)), 1e-9)

    def test_no_affector(self):
        T.bind(self.skin, self.mod)
        self.mod.affector = None
        self.assert_passthrough("No affector object")
        self.assertTrue(self.mod.is_bound)  # the binding is kept

    def test_affector_not_a_mesh_is_refused(self):
        empty = bpy.data.objects.new("empty", None)
        bpy.context.scene.collection.objects.link(empty)
        self.mod.affector = empty
        self.assertEqual(self.mod.affector, self.cage)  # only mesh objects are accepted

    def test_affector_without_faces(self):
        points = T.mesh_object("points", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [])
        self.mod.affector = points
        with self.assertRaises(RuntimeError):
            T.bind(self.skin, self.mod)
        self.assert_passthrough("Bind failed: Affector has no faces")
        self.assertFalse(self.mod.is_bound)
        # The failed request is over: fixing the affector does not bind behind the rigger's back,
        # and Bind works at once.
        self.mod.affector = self.cage
        T.evaluated(self.skin)
        self.assertFalse(self.mod.is_bound)
        self.assertEqual(T.bind(self.skin, self.mod), {'FINISHED'})
        self.assertTrue(self.mod.is_bound)
        self.assertEqual(self.mod.bound_vertex_count, len(self.skin.data.vertices))

    def test_affector_vertex_count_changed(self):
        T.bind(self.skin, self.mod)
        self.cage.data.vertices.add(1)
        self.cage.data.update()
        self.assert_passthrough("Affector vertices changed from 8 to 9")

    def test_affector_face_count_changed(self):
        T.bind(self.skin, self.mod)
        me = self.cage.data
        import bmesh
        bm = bmesh.new()
        bm.from_mesh(me)
        bm.faces.ensure_lookup_table()
        bm.faces.remove(bm.faces[0])
        bm.to_mesh(me)
        bm.free()
        me.update()
        self.assert_passthrough("Affector faces changed from 6 to 5")

    def test_affector_face_changed_with_the_same_counts(self):
        T.bind(self.skin, self.mod)
        import bmesh
        bm = bmesh.new()
        bm.from_mesh(self.cage.data)
        bmesh.ops.reverse_faces(bm, faces=bm.faces[:])  # same counts, every face reordered
        bm.to_mesh(self.cage.data)
        bm.free()
        self.cage.data.update()
        self.assert_passthrough("Affector face 0 changed")

    def test_affector_creases_changed(self):
        T.bind(self.skin, self.mod)
        bpy_compat.set_edge_crease(self.cage.data, 0, 0.5)
        self.cage.data.update()
        self.assert_passthrough("Affector creases changed since bind")
        bpy_compat.set_edge_crease(self.cage.data, 0, 0.0)  # back as bound: deforms again
        self.cage.data.update()
        T.evaluated(self.skin)
        self.assertEqual(self.mod.error, "")

    def test_skin_vertex_count_changed(self):
        T.bind(self.skin, self.mod)
        self.skin.data.vertices.add(1)
        self.skin.data.update()
        n = len(self.skin.data.vertices)
        self.assert_passthrough("Vertices changed from %d to %d" % (n - 1, n))

    def test_bind_failure_names_the_reason(self):
        # A cage whose quad has no area cannot be bound.
        bad = T.mesh_object("flat_quad", [(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)],
                            [(0, 1, 2, 3)])
        self.mod.affector = bad
        with self.assertRaises(RuntimeError):  # the operator reports the failure
            T.bind(self.skin, self.mod)
        self.assertFalse(self.mod.is_bound)
        self.assert_passthrough("Bind failed")
        self.assertIn("face 0 has zero area", self.mod.error)


if __name__ == "__main__":
    T.run([Bind, RigidMotion, NonManifold, BoundarySmooth, BrowFurrow, PaintedWeights, ArmatureSetup, DynamicBind,
           Persistence, Errors])
