"""ptframes tools: frame-type painting for the SubD Affector modifier.

The add-on (operators.py, ui.py) and its Python API (api.py) need Blender; frame_types.py and the
batch / regression helpers in this folder are plain Python.
"""

bl_info = {
    "name": "PTFrames: Frame-Type Painting",
    "author": "ptframes",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Sidebar > PTFrames",
    "description": "Paint Poly / Limit / Poly Translation frame types for the SubD Affector modifier",
    "category": "Rigging",
}

try:
    import bpy
except ImportError:  # the plain-Python modules of this package are usable without Blender
    bpy = None

if bpy is not None:
    from bpy.app.handlers import persistent

    from . import api, operators, ui

    classes = operators.classes + ui.classes

    @persistent
    def _apply_strokes(scene, depsgraph):
        """After each weight-paint stroke, fold the scratch group into the frame weights."""
        for update in depsgraph.updates:
            ob = getattr(update.id, "original", None)
            if isinstance(ob, bpy.types.Object) and api.painting(ob) is not None:
                try:
                    api.apply_stroke(ob)
                except Exception as e:  # a handler must not break the depsgraph update
                    print("ptframes: painting %s stopped: %s" % (ob.name, e))
                    api.finish_paint(ob)

    def register():
        for cls in classes:
            bpy.utils.register_class(cls)
        bpy.app.handlers.depsgraph_update_post.append(_apply_strokes)

    def unregister():
        if _apply_strokes in bpy.app.handlers.depsgraph_update_post:
            bpy.app.handlers.depsgraph_update_post.remove(_apply_strokes)
        for cls in reversed(classes):
            bpy.utils.unregister_class(cls)
