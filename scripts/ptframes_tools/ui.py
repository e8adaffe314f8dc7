"""Sidebar panel of the frame-type painting add-on (View3D ▸ Sidebar ▸ PTFrames)."""
import bpy

from . import api


class VIEW3D_PT_ptf_frame_types(bpy.types.Panel):
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "PTFrames"
    bl_label = "Frame Types"

    @classmethod
    def poll(cls, context):
        return api.has_affector_modifier(context.object)

    def draw(self, context):
        layout = self.layout
        ob = context.object
        for mod in (m for m in ob.modifiers if m.type == 'SUBD_AFFECTOR'):
            box = layout.box()
            box.label(text=mod.name, icon='MOD_MESHDEFORM')
            if not mod.translation_vertex_group or not mod.rotation_vertex_group:
                box.operator("object.ptf_setup_groups", icon='GROUP_VERTEX').modifier = mod.name
            else:
                col = box.column(align=True)
                col.prop_search(mod, "translation_vertex_group", ob, "vertex_groups", text="Translation")
                col.prop_search(mod, "rotation_vertex_group", ob, "vertex_groups", text="Rotation")
            if mod.error:
                box.label(text=mod.error, icon='ERROR')

            box.label(text="Paint As")
            row = box.row(align=True)
            painting = api.painting(ob)
            for ft, label in (('LIMIT', "Limit"), ('POLY_TRANSLATION', "Poly Transl."), ('POLY', "Poly")):
                op = row.operator("paint.ptf_paint_as", text=label, depress=painting == ft)
                op.frame_type = ft
                op.modifier = mod.name
            if painting:
                box.operator("paint.ptf_finish_painting", icon='CHECKMARK')

            box.label(text="Fill Selection")
            row = box.row(align=True)
            for ft, label in (('LIMIT', "Limit"), ('POLY_TRANSLATION', "Poly Transl."), ('POLY', "Poly")):
                op = row.operator("object.ptf_fill_frame_type", text=label)
                op.frame_type = ft
                op.target = 'SELECTED'
                op.modifier = mod.name
            row = box.row(align=True)
            row.operator("object.ptf_smooth_frame_types", icon='MOD_SMOOTH').modifier = mod.name
            row.operator("object.ptf_preview_frame_types", icon='COLOR').modifier = mod.name


classes = (VIEW3D_PT_ptf_frame_types,)
