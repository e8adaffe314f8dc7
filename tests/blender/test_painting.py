"""The frame-type painting add-on (scripts/ptframes_tools) in the patched Blender: its operators
and Python API change the vertex groups and the deformation as expected."""
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402

from ptframes_tools import api, frame_types  # noqa: E402  (installed and enabled by the build)


class Painting(T.unittest.TestCase):
    def setUp(self):
        T.reset()
        self.cage = T.strip_cage(nx=8)
        self.skin = T.grid_skin(nx=32, ny=12)
        self.mod = T.add_affector_modifier(self.skin, self.cage, frame_type='POLY')
        T.bind(self.skin, self.mod)
        T.set_strip_depth(self.cage, 8, 1.0)
        bpy.context.view_layer.objects.active = self.skin
        self.n = len(self.skin.data.vertices)

    def reference(self, frame_type):
        """Evaluated positions of the same skin with one frame type everywhere (no groups)."""
        mod = self.mod
        saved = (mod.translation_vertex_group, mod.rotation_vertex_group, mod.frame_type)
        mod.translation_vertex_group = mod.rotation_vertex_group = ""
        mod.frame_type = frame_type
        pos = T.evaluated(self.skin)
        mod.translation_vertex_group, mod.rotation_vertex_group, mod.frame_type = saved
        return pos

    def test_enabled_by_default(self):
        import addon_utils
        self.assertEqual(addon_utils.check("ptframes_tools"), (True, True))
        self.assertTrue(hasattr(bpy.types, "VIEW3D_PT_ptf_frame_types"))

    def test_frame_types_are_the_modifiers(self):
        # One definition of the frame types on the Python side, tied to the modifier's RNA enum:
        # the operators show RNA's own items, the presets name exactly those types in that order
        # (their weights are tied to the C++ ones by test_fill_everything_equals_the_frame_type).
        from ptframes_tools import operators
        rna = bpy.types.SubdAffectorModifier.bl_rna.properties['frame_type'].enum_items
        self.assertEqual([i.identifier for i in rna], list(frame_types.FRAME_TYPES))
        self.assertEqual(operators.FRAME_TYPE_ITEMS,
                         tuple((i.identifier, i.name, i.description) for i in rna))
        fill = bpy.ops.object.ptf_fill_frame_type.get_rna_type()
        self.assertEqual(fill.properties['frame_type'].enum_items.keys(), list(frame_types.FRAME_TYPES))

    def test_setup_groups_keeps_the_deformation(self):
        before = T.evaluated(self.skin)
        with bpy.context.temp_override(object=self.skin):
            self.assertEqual(bpy.ops.object.ptf_setup_groups(), {'FINISHED'})
        self.assertEqual(self.mod.translation_vertex_group, "SubD Affector translation")
        self.assertEqual(self.mod.rotation_vertex_group, "SubD Affector rotation")
        self.assertLess(T.max_distance(T.evaluated(self.skin), before), 1e-6)

    def test_fill_everything_equals_the_frame_type(self):
        for ft in ('POLY_TRANSLATION', 'LIMIT', 'POLY'):
            with bpy.context.temp_override(object=self.skin):
                bpy.ops.object.ptf_fill_frame_type(frame_type=ft, target='ALL')
            t, r = api.frame_weights(self.skin)
            self.assertEqual(set(t), {frame_types.FRAME_TYPES[ft][0]})
            self.assertEqual(set(r), {frame_types.FRAME_TYPES[ft][1]})
            self.assertLess(T.max_distance(T.evaluated(self.skin), self.reference(ft)), 1e-5, ft)

    def test_fill_selection_and_vertex_group(self):
        poly = T.evaluated(self.skin)
        pt = self.reference('POLY_TRANSLATION')
        half = [i for i, v in enumerate(self.skin.data.vertices) if v.co.x < 4.0]
        for v in self.skin.data.vertices:
            v.select = v.index in half
        with bpy.context.temp_override(object=self.skin):
            bpy.ops.object.ptf_fill_frame_type(frame_type='POLY_TRANSLATION', target='SELECTED')
        got = T.evaluated(self.skin)
        for i in range(self.n):
            want = pt[i] if i in half else poly[i]
            self.assertLess((got[i] - want).length, 1e-5, i)
        # A vertex group as the region: the rest becomes LIMIT.
        g = self.skin.vertex_groups.new(name="jaw")
        rest = [i for i in range(self.n) if i not in half]
        g.add(rest, 1.0, 'REPLACE')
        api.set_frame_type(self.skin, None, 'LIMIT', vertex_group="jaw")
        t, r = api.frame_weights(self.skin)
        self.assertTrue(all(t[i] == 0.0 and r[i] == 0.0 for i in rest))
        self.assertTrue(all(t[i] == 1.0 and r[i] == 0.0 for i in half))

    def test_paint_as_strokes_blend_both_weights(self):
        limit = self.reference('LIMIT')
        with bpy.context.temp_override(object=self.skin, active_object=self.skin):
            self.assertEqual(bpy.ops.paint.ptf_paint_as(frame_type='LIMIT'), {'FINISHED'})
        self.assertEqual(bpy.context.object.mode, 'WEIGHT_PAINT')
        stroke = self.skin.vertex_groups[api.STROKE_GROUP]
        self.assertEqual(self.skin.vertex_groups.active_index, stroke.index)
        self.assertEqual(bpy.context.scene.tool_settings.unified_paint_settings.weight, 1.0)
        # Renaming the object mid-session keeps the session.
        self.skin.name = "renamed skin"
        self.assertEqual(api.painting(self.skin), 'LIMIT')
        # A brush stroke: full strength on vertex 0, half on vertex 1 (what the brush writes).
        stroke.add([0], 1.0, 'REPLACE')
        stroke.add([1], 0.5, 'REPLACE')
        self.skin.data.update()
        T.evaluated(self.skin)  # the depsgraph handler folds the stroke in
        t, r = api.frame_weights(self.skin)
        self.assertAlmostEqual(t[0], 0.0)
        self.assertAlmostEqual(r[0], 0.0)
        self.assertAlmostEqual(t[1], 0.5, places=5)
        self.assertAlmostEqual(r[1], 0.5, places=5)
        self.assertEqual((t[2], r[2]), (1.0, 1.0))
        # The deformation follows at once: vertex 0 is now a LIMIT vertex.
        self.assertLess((T.evaluated(self.skin)[0] - limit[0]).length, 1e-5)
        with bpy.context.temp_override(object=self.skin):
            bpy.ops.paint.ptf_finish_painting()
        self.assertNotIn(api.STROKE_GROUP, self.skin.vertex_groups)

    def test_smooth_transition_removes_the_seam(self):
        half = [i for i, v in enumerate(self.skin.data.vertices) if v.co.x < 4.0]
        api.set_frame_type(self.skin, None, 'LIMIT', vertices=half)

        def worst_jump():
            t, _ = api.frame_weights(self.skin)
            return max(abs(t[e.vertices[0]] - t[e.vertices[1]]) for e in self.skin.data.edges)

        self.assertEqual(worst_jump(), 1.0)
        with bpy.context.temp_override(object=self.skin):
            bpy.ops.object.ptf_smooth_frame_types(iterations=6, factor=0.5)
        self.assertLess(worst_jump(), 0.5)
        t, r = api.frame_weights(self.skin)
        self.assertTrue(all(0.0 <= x <= 1.0 for x in t + r))

    def test_preview_colours_by_frame_type(self):
        api.set_frame_type(self.skin, None, 'LIMIT', vertices=[0])
        api.set_frame_type(self.skin, None, 'POLY_TRANSLATION', vertices=[1])
        with bpy.context.temp_override(object=self.skin):
            bpy.ops.object.ptf_preview_frame_types()
        attr = self.skin.data.color_attributes[api.PREVIEW_ATTRIBUTE]
        for i, ft in ((0, 'LIMIT'), (1, 'POLY_TRANSLATION'), (2, 'POLY')):
            got = tuple(attr.data[i].color)[:3]
            for a, b in zip(got, frame_types.PREVIEW_COLORS[ft]):
                self.assertAlmostEqual(a, b, places=5)

    def test_bad_input_is_reported_not_raised(self):
        plain = T.mesh_object("plain", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
        with bpy.context.temp_override(object=plain):
            self.assertFalse(bpy.ops.object.ptf_setup_groups.poll())
        with self.assertRaises(ValueError):
            api.set_frame_type(self.skin, None, 'SMOOTH')
        with self.assertRaises(ValueError):
            api.set_frame_type(self.skin, None, 'POLY', vertex_group="missing")


if __name__ == "__main__":
    T.run([Painting])
