"""Reliability in Blender: what riggers do to a bound setup never crashes and never loses the
binding silently; the panel (the `error` property) says what happened and what to do. Also the
bad-input rows of the reliability matrix at the modifier layer."""
import os
import sys

import bpy
import bmesh
from mathutils import Vector

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402
from ptframes_tools import bpy_compat  # noqa: E402


def bound_setup():
    T.reset()
    cage = T.cube_cage()
    skin = T.sphere_skin()
    mod = T.add_affector_modifier(skin, cage)
    T.bind(skin, mod)
    return cage, skin, mod


class RiggerActions(T.unittest.TestCase):
    def test_deleting_the_affector_keeps_the_binding_and_undo_restores_it(self):
        cage, skin, mod = bound_setup()
        bpy.context.view_layer.objects.active = skin
        bpy.ops.ed.undo_push(message="bound")
        bpy.data.objects.remove(cage)
        bpy.ops.ed.undo_push(message="affector deleted")
        pos = T.evaluated(skin)
        self.assertIn("No affector object", skin.modifiers[0].error)
        self.assertTrue(skin.modifiers[0].is_bound)
        self.assertLess(T.max_distance(pos, T.input_positions(skin)), 1e-9)
        bpy.ops.ed.undo()
        skin = bpy.data.objects["skin"]
        self.assertIsNotNone(skin.modifiers[0].affector)
        T.evaluated(skin)
        self.assertEqual(skin.modifiers[0].error, "")

    def test_changing_the_affector_topology_asks_for_a_rebind(self):
        cage, skin, mod = bound_setup()
        bpy.context.view_layer.objects.active = skin
        bpy.ops.ed.undo_push(message="bound")
        bm = bmesh.new()
        bm.from_mesh(cage.data)
        bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=1, use_grid_fill=True)
        bm.to_mesh(cage.data)
        bm.free()
        cage.data.update()
        T.evaluated(skin)
        self.assertIn("Affector vertices changed from 8 to", mod.error)
        self.assertTrue(mod.is_bound)
        bpy.ops.ed.undo_push(message="subdivided")
        bpy.ops.ed.undo()  # undoing the edit brings back a working setup
        skin = bpy.data.objects["skin"]
        mod = skin.modifiers[0]
        T.evaluated(skin)
        self.assertEqual(mod.error, "")
        bpy.ops.ed.redo()
        skin = bpy.data.objects["skin"]
        mod = skin.modifiers[0]
        T.evaluated(skin)
        self.assertIn("Affector vertices changed from 8 to", mod.error)
        T.bind(skin, mod)  # unbind
        T.bind(skin, mod)  # rebind to the new topology
        self.assertTrue(mod.is_bound)
        T.evaluated(skin)
        self.assertEqual(mod.error, "")

    def test_renamed_or_deleted_groups_are_named_on_the_panel(self):
        cage, skin, mod = bound_setup()
        g = skin.vertex_groups.new(name="brow translation")
        g.add(range(len(skin.data.vertices)), 1.0, 'REPLACE')
        mod.translation_vertex_group = g.name
        T.evaluated(skin)
        self.assertEqual(mod.error, "")
        g.name = "renamed"  # Blender does not follow renames into modifier settings
        T.evaluated(skin)
        self.assertEqual(mod.translation_vertex_group, "brow translation")
        self.assertIn('Vertex group "brow translation" not found', mod.error)
        self.assertIn("rename it back or pick another group", mod.error)
        g.name = "brow translation"  # renaming it back fixes it
        T.evaluated(skin)
        self.assertEqual(mod.error, "")
        bpy.context.view_layer.objects.active = skin
        bpy.ops.ed.undo_push(message="painted")
        skin.vertex_groups.remove(g)
        skin.update_tag()  # removing a group through Python does not tag the object itself
        bpy.ops.ed.undo_push(message="group deleted")
        pos = T.evaluated(skin)
        self.assertIn('Vertex group "brow translation" not found', mod.error)
        self.assertTrue(mod.is_bound)
        bpy.ops.ed.undo()
        skin = bpy.data.objects["skin"]
        T.evaluated(skin)
        self.assertIn("brow translation", skin.vertex_groups)
        self.assertEqual(skin.modifiers[0].error, "")
        for p in pos:
            self.assertTrue(all(abs(c) < 1e6 for c in p))

    def test_linking_the_skin_into_another_file(self):
        cage, skin, mod = bound_setup()
        cage.data.vertices[6].co += Vector((0.3, 0.2, 0.1))
        cage.data.update()
        want = T.evaluated(skin)
        path = os.path.join(T.temp_dir(), "library.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path)
        T.reset()
        with bpy.data.libraries.load(path, link=True) as (src, dst):
            dst.objects = ["skin", "cage"]
        for ob in dst.objects:
            bpy.context.scene.collection.objects.link(ob)
        linked = bpy.data.objects["skin"]
        self.assertIsNotNone(linked.library)
        self.assertTrue(linked.modifiers[0].is_bound)
        self.assertLess(T.max_distance(T.evaluated(linked), want), 1e-6)
        self.assertEqual(linked.modifiers[0].error, "")

    def test_applying_the_modifier_keeps_the_deformed_shape(self):
        cage, skin, mod = bound_setup()
        cage.data.vertices[0].co.x -= 0.4
        cage.data.update()
        want = T.evaluated(skin)
        bpy.context.view_layer.objects.active = skin
        bpy.ops.ed.undo_push(message="before apply")
        with bpy.context.temp_override(object=skin, active_object=skin):
            bpy.ops.object.modifier_apply(modifier=mod.name)
        bpy.ops.ed.undo_push(message="applied")
        self.assertEqual(len(skin.modifiers), 0)
        self.assertLess(T.max_distance(T.input_positions(skin), want), 1e-6)
        bpy.ops.ed.undo()
        skin = bpy.data.objects["skin"]
        self.assertTrue(skin.modifiers[0].is_bound)

    def test_saved_bound_then_affector_edited(self):
        cage, skin, mod = bound_setup()
        folder = T.temp_dir()
        bpy.ops.wm.save_as_mainfile(filepath=os.path.join(folder, "a.blend"))
        cage.data.vertices.add(2)
        cage.data.update()
        bpy.ops.wm.save_as_mainfile(filepath=os.path.join(folder, "b.blend"))
        bpy.ops.wm.open_mainfile(filepath=os.path.join(folder, "b.blend"))
        skin = bpy.data.objects["skin"]
        T.evaluated(skin)
        self.assertIn("Affector vertices changed from 8 to 10", skin.modifiers[0].error)
        self.assertTrue(skin.modifiers[0].is_bound)


class BadInputMatrix(T.unittest.TestCase):
    """The reliability matrix's rows at the modifier layer: a clear message or a proper bind."""

    def bind_to(self, verts, faces, skin_points=((0.2, 0.1, 0.5),)):
        T.reset()
        cage = T.mesh_object("cage", verts, faces)
        skin = T.mesh_object("skin", skin_points, [])
        mod = T.add_affector_modifier(skin, cage)
        try:
            T.bind(skin, mod)
        except RuntimeError:
            pass
        pos = T.evaluated(skin)
        for p in pos:
            self.assertTrue(all(c == c for c in p), "NaN written")
        return mod

    def test_all_points_coincident(self):
        mod = self.bind_to([(0, 0, 0)] * 4, [(0, 1, 2, 3)])
        self.assertFalse(mod.is_bound)
        self.assertIn("Bind failed", mod.error)

    def test_zero_length_edge(self):
        mod = self.bind_to([(0, 0, 0), (1, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2, 3)])
        self.assertTrue(mod.is_bound or "Bind failed" in mod.error, mod.error)

    def test_single_triangle(self):
        mod = self.bind_to([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
        self.assertTrue(mod.is_bound, mod.error)

    # Non-manifold cages bind, as Blender's Subdivision Surface shows them (OpenSubdiv refines
    # them); rigid motion on them is in test_modifier.NonManifold.
    def test_bow_tie_vertex(self):
        mod = self.bind_to([(0, 0, 0), (1, 0, 0), (1, 1, 0), (-1, 0, 0.2), (-1, -1, 0)],
                           [(0, 1, 2), (0, 3, 4)])
        self.assertTrue(mod.is_bound, mod.error)

    def test_edge_on_three_faces(self):
        mod = self.bind_to([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1)],
                           [(0, 1, 2), (1, 0, 3), (0, 1, 4)])
        self.assertTrue(mod.is_bound, mod.error)

    def test_collinear_quad(self):
        mod = self.bind_to([(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)], [(0, 1, 2, 3)])
        self.assertFalse(mod.is_bound)
        self.assertIn("face 0 has zero area", mod.error)

    def test_skin_of_one_vertex_and_far_away(self):
        mod = self.bind_to([(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1),
                            (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)],
                           [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)],
                           skin_points=((2e6, -1e6, 3e6),))
        self.assertTrue(mod.is_bound, mod.error)

    def skin_on_limit_point(self, cage, ptex_corner):
        """A skin vertex exactly on the affector's limit surface at a cage vertex (its limit
        position, from a level-6 Subdivision Surface of the cage), bound and posed."""
        sub = cage.modifiers.new("limit", 'SUBSURF')
        sub.levels = 6
        sub.use_limit_surface = True
        dg = bpy.context.evaluated_depsgraph_get()
        dg.update()
        limit_co = cage.evaluated_get(dg).data.vertices[ptex_corner].co.copy()
        cage.modifiers.remove(sub)
        skin = T.mesh_object("skin", [tuple(limit_co)], [])
        mod = T.add_affector_modifier(skin, cage)
        T.bind(skin, mod)
        self.assertTrue(mod.is_bound, mod.error)
        self.assertLess((T.evaluated(skin)[0] - limit_co).length, 1e-4)
        for v in cage.data.vertices:
            v.co *= 1.3
        cage.data.update()
        self.assertTrue(all(c == c for c in T.evaluated(skin)[0]))
        self.assertEqual(mod.error, "")

    def test_skin_on_a_crease(self):
        T.reset()
        cage = T.cube_cage()
        bpy_compat.set_edge_crease(cage.data, 0, 1.0)
        self.skin_on_limit_point(cage, cage.data.edges[0].vertices[0])

    def test_skin_at_an_extraordinary_vertex(self):
        T.reset()
        self.skin_on_limit_point(T.cube_cage(), 0)  # valence 3

    def test_skin_at_a_boundary_corner(self):
        T.reset()
        self.skin_on_limit_point(T.strip_cage(nx=4), 0)

    def test_skin_without_vertices(self):
        T.reset()
        cage = T.cube_cage()
        skin = T.mesh_object("skin", [], [])
        mod = T.add_affector_modifier(skin, cage)
        try:
            T.bind(skin, mod)
        except RuntimeError:
            pass
        T.evaluated(skin)
        self.assertFalse(mod.is_bound)
        self.assertIn("no vertices", mod.error)


if __name__ == "__main__":
    T.run([RiggerActions, BadInputMatrix])
