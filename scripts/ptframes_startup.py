"""Enables the ptframes add-on whenever the patched Blender starts, and again after "Load Factory
Settings" (which disables every add-on that is not Blender's own default).

scripts/build_blender.sh installs this file into Blender's scripts/startup folder and the add-on
(scripts/ptframes_tools) into scripts/addons (Blender 3.x) or scripts/addons_core (4.2 and later).
"""
import sys

import addon_utils
import bpy
from bpy.app.handlers import persistent

ADDON = "ptframes_tools"


def enable():
    # Startup modules register before add-on folders are on sys.path.
    for path in addon_utils.paths():
        if path not in sys.path:
            sys.path.append(path)
    if not addon_utils.check(ADDON)[1]:
        addon_utils.enable(ADDON, default_set=True)


@persistent
def _reenable(*_args):
    enable()


def register():
    enable()
    bpy.app.handlers.load_factory_preferences_post.append(_reenable)


def unregister():
    if _reenable in bpy.app.handlers.load_factory_preferences_post:
        bpy.app.handlers.load_factory_preferences_post.remove(_reenable)
    addon_utils.disable(ADDON)
