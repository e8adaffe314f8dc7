"""Looks at the SubD Affector panel and the frame-type painting sidebar in a real Blender window
(run under Xvfb by ctest). Builds a bound brow-furrow scene, enters Weight Paint mode, opens the
sidebar's PTFrames tab, paints a frame type through the panel's operators, takes screenshots and
exits non-zero if anything is missing.

    xvfb-run -a -s "-screen 0 1600x900x24" blender --factory-startup \
        --python tests/gui/test_panels_in_window.py -- OUT_DIR
"""
import os
import sys
import traceback

import bpy

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "blender"))
import ptf_testing as T  # noqa: E402

OUT = sys.argv[sys.argv.index("--") + 1] if "--" in sys.argv else "/tmp"
failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def window_override():
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == 'VIEW_3D')
    region = next(r for r in area.regions if r.type == 'WINDOW')
    return dict(window=win, screen=win.screen, area=area, region=region)


def setup():
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob)
    cage = T.strip_cage(nx=8)
    skin = T.grid_skin(nx=48, ny=16)
    T.add_affector_modifier(skin, cage, frame_type='POLY')
    bpy.context.view_layer.objects.active = skin
    skin.select_set(True)
    # Saving and reopening closes the splash screen, as opening a file does for a user.
    path = os.path.join(OUT, "ptframes_gui_scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    bpy.app.timers.register(use_panels, first_interval=0.5)


def use_panels():
    global STATE
    try:
        skin = bpy.data.objects["skin"]
        cage = bpy.data.objects["cage"]
        mod = skin.modifiers["SubD Affector"]
        ov = window_override()
        with bpy.context.temp_override(**ov, object=skin, active_object=skin):
            bpy.ops.object.subd_affector_bind(modifier=mod.name)
            check(mod.is_bound, "modifier bound from the window")
            bpy.ops.object.ptf_setup_groups(modifier=mod.name)
            bpy.ops.paint.ptf_paint_as(frame_type='POLY_TRANSLATION', modifier=mod.name)
            check(bpy.context.object.mode == 'WEIGHT_PAINT', "paint as enters Weight Paint mode")
            bpy.ops.view3d.view_selected()
        T.set_strip_depth(cage, 8, 1.0)
        for area in ov["screen"].areas:
            if area.type == 'PROPERTIES':
                area.spaces.active.context = 'MODIFIER'
        ov["area"].spaces.active.show_region_ui = True
        STATE = (skin, mod)
        with bpy.context.temp_override(**ov):
            # The sidebar's PTFrames tab, shown the way a popover shows it (tabs cannot be picked
            # from Python in 3.4).
            bpy.ops.wm.call_panel(name="VIEW3D_PT_ptf_frame_types", keep_open=True)
    except Exception:
        traceback.print_exc()
        os._exit(1)
    bpy.app.timers.register(shoot, first_interval=1.5)


def shoot():
    try:
        skin, mod = STATE
        ov = window_override()
        with bpy.context.temp_override(**ov):
            check(bpy.types.VIEW3D_PT_ptf_frame_types.poll(bpy.context), "sidebar panel polls true")
            path = os.path.join(OUT, "ptframes_weight_paint.png")
            bpy.ops.screen.screenshot(filepath=path)
            check(os.path.getsize(path) > 10000, "screenshot written: " + path)
        check(mod.error == "", "no modifier error")
    except Exception:
        traceback.print_exc()
        failures.append("exception")
    sys.stdout.flush()
    os._exit(1 if failures else 0)


def start():
    try:
        setup()
    except Exception:
        traceback.print_exc()
        os._exit(1)


STATE = None
bpy.app.timers.register(start, first_interval=0.5)
