"""Operators of the frame-type painting add-on (thin wrappers around api)."""
import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from . import api

#: The modifier's own frame types (its RNA enum): the same names and descriptions as its panel.
FRAME_TYPE_ITEMS = api.modifier_frame_types()

TARGET_ITEMS = (
    ('SELECTED', "Selected", "Selected vertices (in Weight Paint: the vertex selection mask)"),
    ('GROUP', "Vertex Group", "Vertices with weight in a vertex group"),
    ('ALL', "All", "Every vertex"),
)


class _ModifierOperator:
    modifier: StringProperty(name="Modifier", description="SubD Affector modifier (default: the first)")

    @classmethod
    def poll(cls, context):
        return api.has_affector_modifier(context.object)

    def modifier_name(self, context):
        return self.modifier or api.affector_modifier(context.object).name

    def run(self, context, fn):
        try:
            fn(context.object, self.modifier_name(context))
        except ValueError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        context.object.data.update()
        return {'FINISHED'}


class OBJECT_OT_ptf_setup_groups(_ModifierOperator, bpy.types.Operator):
    """Create the translation and rotation vertex groups (if missing) and hook them to the modifier"""
    bl_idname = "object.ptf_setup_groups"
    bl_label = "Set Up Frame-Type Groups"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        return self.run(context, lambda ob, mod: api.setup_groups(ob, mod))


class PAINT_OT_ptf_paint_as(_ModifierOperator, bpy.types.Operator):
    """Paint a frame type with the weight brush: strokes blend both frame weights toward it"""
    bl_idname = "paint.ptf_paint_as"
    bl_label = "Paint As"
    bl_options = {'REGISTER', 'UNDO'}

    frame_type: EnumProperty(name="Frame Type", items=FRAME_TYPE_ITEMS, default='POLY_TRANSLATION')

    def execute(self, context):
        status = self.run(context, lambda ob, mod: api.begin_paint(ob, mod, self.frame_type))
        if status == {'FINISHED'} and context.mode != 'PAINT_WEIGHT':
            bpy.ops.object.mode_set(mode='WEIGHT_PAINT')
        return status


class PAINT_OT_ptf_finish_painting(bpy.types.Operator):
    """Stop painting a frame type (removes the scratch stroke group)"""
    bl_idname = "paint.ptf_finish_painting"
    bl_label = "Finish Painting"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.object is not None and api.painting(context.object) is not None

    def execute(self, context):
        api.finish_paint(context.object)
        return {'FINISHED'}


class OBJECT_OT_ptf_fill_frame_type(_ModifierOperator, bpy.types.Operator):
    """Lay a frame type on the selection, a vertex group or the whole mesh"""
    bl_idname = "object.ptf_fill_frame_type"
    bl_label = "Fill Frame Type"
    bl_options = {'REGISTER', 'UNDO'}

    frame_type: EnumProperty(name="Frame Type", items=FRAME_TYPE_ITEMS, default='POLY_TRANSLATION')
    target: EnumProperty(name="Target", items=TARGET_ITEMS, default='SELECTED')
    vertex_group: StringProperty(name="Vertex Group", description="With target Vertex Group")
    amount: FloatProperty(name="Amount", min=0.0, max=1.0, default=1.0,
                          description="How far the weights move toward the frame type")

    def execute(self, context):
        def fill(ob, mod):
            changed = api.set_frame_type(
                ob, mod, self.frame_type, vertex_group=self.vertex_group if self.target == 'GROUP' else None,
                selected=self.target == 'SELECTED', amount=self.amount)
            self.report({'INFO'}, "%d vertices set to %s" % (len(changed), self.frame_type))
        return self.run(context, fill)


class OBJECT_OT_ptf_smooth_frame_types(_ModifierOperator, bpy.types.Operator):
    """Smooth the translation and rotation weights so that frame-type regions blend"""
    bl_idname = "object.ptf_smooth_frame_types"
    bl_label = "Smooth Transition"
    bl_options = {'REGISTER', 'UNDO'}

    iterations: IntProperty(name="Iterations", min=1, max=100, default=4)
    factor: FloatProperty(name="Factor", min=0.0, max=1.0, default=0.5)
    only_selected: bpy.props.BoolProperty(name="Only Selected", default=False)

    def execute(self, context):
        return self.run(context, lambda ob, mod: api.smooth_transition(
            ob, mod, self.iterations, self.factor, selected=self.only_selected))


class OBJECT_OT_ptf_preview_frame_types(_ModifierOperator, bpy.types.Operator):
    """Colour the mesh by frame type (Limit blue, Poly Translation green, Poly red)"""
    bl_idname = "object.ptf_preview_frame_types"
    bl_label = "Preview Frame Types"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        status = self.run(context, lambda ob, mod: api.update_preview(ob, mod))
        if status == {'FINISHED'}:
            for area in (context.screen.areas if context.screen else []):
                if area.type == 'VIEW_3D':
                    shading = area.spaces.active.shading
                    shading.type = 'SOLID'
                    shading.color_type = 'VERTEX'
        return status


classes = (
    OBJECT_OT_ptf_setup_groups,
    PAINT_OT_ptf_paint_as,
    PAINT_OT_ptf_finish_painting,
    OBJECT_OT_ptf_fill_frame_type,
    OBJECT_OT_ptf_smooth_frame_types,
    OBJECT_OT_ptf_preview_frame_types,
)
