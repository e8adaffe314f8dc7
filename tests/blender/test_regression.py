"""The regression-render tool scripts/ptf_regression.py, run as a person runs it (a background
Blender subprocess): the committed references match, renders are deterministic, a wrong frame type
fails image and geometry checks, usage errors exit 2, --update writes references (into a
temporary folder: the committed ones are never touched here)."""
import glob
import json
import os
import shutil
import subprocess
import sys

import bpy

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TOOL = os.path.join(REPO, "scripts", "ptf_regression.py")
REFERENCES = os.path.join(REPO, "tests", "regression", "references")
#: This Blender's reference images (positions are shared by every Blender, images are not).
SERIES = "blender-%d.%d" % tuple(bpy.app.version[:2])
IMAGES = os.path.join(REFERENCES, SERIES)


def run_tool(*args):
    """Runs the tool in a new background Blender; returns (exit status, stdout + stderr)."""
    command = [bpy.app.binary_path, "-b", "--factory-startup", "--python", TOOL, "--"] + list(args)
    proc = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=300)
    return proc.returncode, proc.stdout


def load_summary(out):
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f)


def reference_scenes(folder=REFERENCES):
    """Scene names that have references: one positions file per scene."""
    return sorted(os.path.basename(p)[:-len(".json")]
                  for p in glob.glob(os.path.join(folder, "*.json")))


def snapshot(folder):
    return {p: os.stat(p).st_mtime_ns
            for p in glob.glob(os.path.join(folder, "**", "*"), recursive=True)}


class CommittedReferences(T.unittest.TestCase):
    """One full run, shared by the tests of this class."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = T.temp_dir()
        cls.out = os.path.join(cls.tmp, "all")
        cls.before = snapshot(REFERENCES)
        cls.status, cls.log = run_tool("--out", cls.out)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp)

    def test_everything_matches(self):
        self.assertEqual(self.status, 0, self.log[-3000:])
        self.assertIn("all %d scenes match" % len(reference_scenes()), self.log)
        self.assertEqual(snapshot(REFERENCES), self.before,
                         "a comparison run changed the references")

    def test_report_lists_every_scene_with_its_images(self):
        self.assertGreaterEqual(len(reference_scenes()), 4)
        with open(os.path.join(self.out, "report.html"), encoding="utf-8") as f:
            html = f.read()
        summary = load_summary(self.out)
        self.assertTrue(summary["passed"])
        self.assertEqual(sorted(s["name"] for s in summary["scenes"]), reference_scenes())
        for scene in summary["scenes"]:
            self.assertIn('id="%s"' % scene["name"], html)
            self.assertGreaterEqual(len(scene["images"]), 3, scene["name"])
            self.assertGreaterEqual(len(scene["geometry"]), 3, scene["name"])
            self.assertTrue(all(c["passed"] for c in scene["images"] + scene["geometry"]))
        sources = [s.split('"')[0] for s in html.split('<img src="')[1:]]
        self.assertEqual(len(sources), 3 * sum(len(s["images"]) for s in summary["scenes"]))
        for src in sources:
            self.assertTrue(os.path.isfile(os.path.join(self.out, src)), src)

    def test_renders_are_deterministic(self):
        out = os.path.join(self.tmp, "again")
        status, log = run_tool("--out", out, "--only", "monkey_head")
        self.assertEqual(status, 0, log[-3000:])
        renders = sorted(glob.glob(os.path.join(out, "images", "monkey_head.f*[a-z].png")))
        renders = [p for p in renders if not p.endswith((".ref.png", ".diff.png"))]
        self.assertEqual(len(renders), 6)
        for path in renders:
            with open(path, "rb") as a, open(path.replace(out, self.out), "rb") as b:
                self.assertEqual(a.read(), b.read(), os.path.basename(path))


class WrongFrameType(T.unittest.TestCase):
    """Forcing the brow furrow to one frame type: the skins of the other types fail."""

    def setUp(self):
        self.tmp = T.temp_dir()

    def tearDown(self):
        shutil.rmtree(self.tmp)

    def test_a_wrong_frame_type_fails_image_and_geometry(self):
        for frame_type in ('POLY', 'LIMIT'):
            with self.subTest(frame_type=frame_type):
                out = os.path.join(self.tmp, frame_type)
                status, log = run_tool("--out", out, "--only", "brow_furrow",
                                       "--override-frame-type", frame_type)
                self.assertEqual(status, 1, log[-3000:])
                self.assertIn("FAILED: brow_furrow", log)
                self.assertRegex(log, r"FAIL brow_furrow frame 3 camera oblique: image \d+ pixels")
                self.assertRegex(log, r"FAIL brow_furrow frame 3 skin_\w+: geometry max deviation")
                (scene,) = load_summary(out)["scenes"]
                self.assertFalse(scene["passed"])
                failed_images = [c for c in scene["images"] if not c["passed"]]
                self.assertGreaterEqual(len(failed_images), 2)
                for c in scene["geometry"]:
                    unchanged = c["object"] == "skin_" + frame_type.lower()
                    self.assertEqual(c["passed"], unchanged, c)
                    if not unchanged:
                        self.assertGreater(c["max_deviation"], 0.01, c)
                with open(os.path.join(out, "report.html"), encoding="utf-8") as f:
                    html = f.read()
                self.assertIn("forced to frame type %s" % frame_type, html)
                self.assertIn('<span class="fail">FAIL</span>', html)


class Usage(T.unittest.TestCase):
    def setUp(self):
        self.tmp = T.temp_dir()

    def tearDown(self):
        shutil.rmtree(self.tmp)

    def test_usage_errors_exit_2_and_touch_nothing(self):
        before = snapshot(REFERENCES)
        for args in (["--only", "no_such_scene"], ["--frobnicate"],
                     ["--update", "--override-frame-type", "POLY"],
                     ["--override-frame-type", "CAGE"]):
            with self.subTest(args=args):
                status, log = run_tool("--out", self.tmp, *args)
                self.assertEqual(status, 2, log[-3000:])
                self.assertIn("usage:", log)
        self.assertEqual(snapshot(REFERENCES), before)

    def test_update_writes_references_and_removes_stale_ones(self):
        refs = os.path.join(self.tmp, "refs")
        out = os.path.join(self.tmp, "out")
        status, log = run_tool("--out", out, "--references", refs, "--only", "ngon_pyramid")
        self.assertEqual(status, 1, log[-3000:])
        self.assertIn("run with --update", log)
        os.makedirs(os.path.join(refs, SERIES), exist_ok=True)
        stale = os.path.join(refs, SERIES, "ngon_pyramid.f9.gone.png")
        shutil.copyfile(os.path.join(IMAGES, "ngon_pyramid.f1.front.png"), stale)
        status, log = run_tool("--out", out, "--references", refs, "--only", "ngon_pyramid",
                               "--update")
        self.assertEqual(status, 0, log[-3000:])
        self.assertIn("UPDATED references of ngon_pyramid", log)
        self.assertFalse(os.path.exists(stale))
        self.assertEqual(sorted(os.listdir(refs)), sorted(["ngon_pyramid.json", SERIES]))
        self.assertEqual(sorted(os.listdir(os.path.join(refs, SERIES))),
                         sorted(os.path.basename(p) for p in
                                glob.glob(os.path.join(IMAGES, "ngon_pyramid.*"))))
        status, log = run_tool("--out", out, "--references", refs, "--only", "ngon_pyramid")
        self.assertEqual(status, 0, log[-3000:])


if __name__ == "__main__":
    T.run([CommittedReferences, WrongFrameType, Usage])
