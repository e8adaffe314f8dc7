"""A .blend saved bound in one Blender opens in another with its binding, deforming identically.

    blender -b --factory-startup --python cross_version.py -- write DIR
    other_blender -b --factory-startup --python-exit-code 1 --python cross_version.py -- check DIR

`write` builds a creased cube cage (creases 1.0 and 0.7) with a posed vertex and a sphere skin
bound with each frame type, saves DIR/cross_version.blend and the deformed positions
(DIR/cross_version.json), and the same scene with one modifier stored as type 61, as builds patched
before 2026-12 wrote it (DIR/cross_version_old_type.blend). `check` opens the file and asserts
that every skin is still bound and deforms to the saved positions within 1e-5 of the scene's
diagonal (the same core, the same float input: only the Blender around it differs). ctest runs it
across Blender 3.4.1 and 4.3.2 when both are built (tests/CMakeLists.txt, PTF_BLENDER_WRITER).
"""
import json
import os
import sys

import bpy
from mathutils import Vector

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402
from ptframes_tools import bpy_compat, frame_types  # noqa: E402

TOL = 1e-5
FRAME_TYPES = tuple(frame_types.FRAME_TYPES)


def write(folder):
    T.reset()
    cage = T.cube_cage()
    for e in cage.data.edges:
        a, b = sorted(e.vertices)
        bpy_compat.set_edge_crease(cage.data, e.index, 1.0 if (a, b) == (0, 1) else 0.7 if b == 5 else 0.0)
    cage.data.update()
    for frame_type in FRAME_TYPES:
        skin = T.sphere_skin("skin_" + frame_type)
        T.bind(skin, T.add_affector_modifier(skin, cage, frame_type=frame_type))
    cage.data.vertices[6].co += Vector((0.3, 0.2, 0.4))
    cage.data.update()
    result = {"blender": bpy.app.version_string,
              "diagonal": T.bbox_diagonal([v.co for v in cage.data.vertices]),
              "skins": {}}
    for frame_type in FRAME_TYPES:
        skin = bpy.data.objects["skin_" + frame_type]
        result["skins"][skin.name] = [list(p) for p in T.evaluated(skin)]
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(folder, "cross_version.blend"))
    # The same scene as builds patched before 2026-12 wrote it, with the modifier as type 61.
    skin = bpy.data.objects["skin_LIMIT"]
    mod = skin.modifiers["SubD Affector"]
    mod.name = "SubD Affector old type"
    T.save_with_modifier_type_number(
        mod, os.path.join(folder, "cross_version_old_type.blend"), 61)
    result["old_type_file"] = bpy.app.version < (4, 0, 0)
    with open(os.path.join(folder, "cross_version.json"), "w") as f:
        json.dump(result, f)


class CrossVersion(T.unittest.TestCase):
    folder = None

    def test_file_opens_bound_and_deforms_identically(self):
        with open(os.path.join(self.folder, "cross_version.json")) as f:
            saved = json.load(f)
        bpy.ops.wm.open_mainfile(filepath=os.path.join(self.folder, "cross_version.blend"))
        for name, positions in saved["skins"].items():
            skin = bpy.data.objects[name]
            mod = skin.modifiers["SubD Affector"]
            self.assertEqual(mod.type, 'SUBD_AFFECTOR', name)
            self.assertTrue(mod.is_bound, name)
            got = T.evaluated(skin)
            self.assertEqual(mod.error, "", name)
            self.assertLess(T.max_distance(got, [Vector(p) for p in positions]),
                            TOL * saved["diagonal"],
                            "%s: saved by Blender %s" % (name, saved["blender"]))

    def test_file_with_the_old_type_number_opens_bound(self):
        # 61 is read as the SubD Affector only from files older than 4.0 (test_modifier.py).
        with open(os.path.join(self.folder, "cross_version.json")) as f:
            saved = json.load(f)
        bpy.ops.wm.open_mainfile(filepath=os.path.join(self.folder, "cross_version_old_type.blend"))
        mod = bpy.data.objects["skin_LIMIT"].modifiers["SubD Affector old type"]
        if not saved["old_type_file"]:
            self.assertEqual(mod.type, 'GREASE_PENCIL_OPACITY')
            return
        self.assertEqual(mod.type, 'SUBD_AFFECTOR')
        self.assertTrue(mod.is_bound)
        got = T.evaluated(bpy.data.objects["skin_LIMIT"])
        self.assertEqual(mod.error, "")
        self.assertLess(T.max_distance(got, [Vector(p) for p in saved["skins"]["skin_LIMIT"]]),
                        TOL * saved["diagonal"])


if __name__ == "__main__":
    mode, folder = sys.argv[sys.argv.index("--") + 1:][:2]
    if mode == "write":
        write(folder)
    else:
        CrossVersion.folder = folder
        T.run([CrossVersion])
