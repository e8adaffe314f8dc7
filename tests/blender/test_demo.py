"""The demo (scripts/ptf_demo.py) end to end: it renders the labelled three-panel figure and saves a
bound scene that reopens with its animation."""
import os
import subprocess
import sys

import bpy

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


class Demo(T.unittest.TestCase):
    def test_demo_renders_and_saves(self):
        out = T.temp_dir()
        run = subprocess.run([bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1",
                              "--python", os.path.join(REPO, "scripts", "ptf_demo.py"), "--", "--out", out],
                             capture_output=True, text=True, timeout=300)
        self.assertEqual(run.returncode, 0, run.stdout[-2000:] + run.stderr[-2000:])
        figure = os.path.join(out, "brow_furrow_frame_types.png")
        image = bpy.data.images.load(figure)
        self.assertEqual(tuple(image.size), (3 * 480, 360))  # three labelled panels side by side
        bpy.ops.wm.open_mainfile(filepath=os.path.join(out, "brow_furrow.blend"))
        mod = bpy.data.objects["skin"].modifiers["SubD Affector"]
        self.assertTrue(mod.is_bound)
        self.assertEqual(mod.error, "")
        scene = bpy.context.scene
        scene.frame_set(1)
        rest = T.evaluated(bpy.data.objects["skin"])
        scene.frame_set(48)
        deep = T.evaluated(bpy.data.objects["skin"])
        self.assertGreater(max(a.z - b.z for a, b in zip(rest, deep)), 0.9)  # the furrow deepens


if __name__ == "__main__":
    T.run([Demo])
