"""regression_compare: image reading and writing (OpenImageIO), the image metric and its
thresholds, the geometry tolerance, the reference position files and the HTML report of
scripts/ptf_regression.py (plain Python, numpy and OpenImageIO, no Blender)."""
import contextlib
import io
import json
import os
import shutil
import sys
import tempfile
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts"))

import numpy as np  # noqa: E402
import OpenImageIO as oiio  # noqa: E402

from ptframes_tools import regression_compare as C  # noqa: E402


def synthetic_image(width=320, height=240, channels=3, seed=1):
    """A smooth gradient with some texture: an image like a render."""
    y, x = np.mgrid[0:height, 0:width]
    rng = np.random.default_rng(seed)
    image = np.stack([(x * 255 // width), (y * 255 // height), ((x + y) % 64) * 3], axis=2)
    image = image + rng.integers(0, 4, image.shape)
    if channels == 4:
        image = np.concatenate([image, np.full((height, width, 1), 255)], axis=2)
    return np.clip(image, 0, 255).astype(np.uint8)


def write_with_oiio(path, pixels, fmt):
    """Writes an array with OpenImageIO directly, in pixel format fmt (e.g. oiio.UINT16)."""
    height, width, channels = pixels.shape
    out = oiio.ImageOutput.create(path)
    assert out.open(path, oiio.ImageSpec(width, height, channels, fmt)), oiio.geterror()
    assert out.write_image(pixels), out.geterror()
    out.close()
    return path


class Temp(unittest.TestCase):
    def setUp(self):
        self.dir = tempfile.mkdtemp(prefix="ptf_regression_compare_")

    def tearDown(self):
        shutil.rmtree(self.dir)

    def path(self, name):
        return os.path.join(self.dir, name)

    def write_bytes(self, name, blob):
        with open(self.path(name), "wb") as f:
            f.write(blob)
        return self.path(name)


class ImageFiles(Temp):
    def test_write_then_read_rgb_and_rgba(self):
        for channels in (3, 4):
            image = synthetic_image(37, 23, channels)
            C.write_image(self.path("a.png"), image)
            back = C.read_image(self.path("a.png"))
            self.assertEqual(back.dtype, np.uint8)
            np.testing.assert_array_equal(back, image[:, :, :3])
        self.assertEqual(os.listdir(self.dir), ["a.png"])  # nothing left beside it

    def test_grey_grey_alpha_and_sixteen_bits(self):
        grey = synthetic_image(17, 9, 3)[:, :, :1]
        path = write_with_oiio(self.path("g.png"), grey, oiio.UINT8)
        np.testing.assert_array_equal(C.read_image(path), np.repeat(grey, 3, axis=2))
        grey_alpha = np.ascontiguousarray(synthetic_image(17, 9, 4)[:, :, 2:])
        path = write_with_oiio(self.path("ga.png"), grey_alpha, oiio.UINT8)
        np.testing.assert_array_equal(C.read_image(path), np.repeat(grey_alpha[:, :, :1], 3, axis=2))
        wide = synthetic_image(11, 7, 3).astype(np.uint16) * 257
        path = write_with_oiio(self.path("w.png"), wide, oiio.UINT16)
        np.testing.assert_array_equal(C.read_image(path), (wide // 257).astype(np.uint8))

    def test_format_is_read_from_the_contents(self):
        image = synthetic_image(13, 8, 3)
        C.write_image(self.path("a.tif"), image)
        os.replace(self.path("a.tif"), self.path("renamed.png"))
        np.testing.assert_array_equal(C.read_image(self.path("renamed.png")), image)

    def test_not_an_image_is_refused(self):
        path = self.path("x.png")
        with open(path, "wb") as f:
            f.write(b"GIF89a....")
        with self.assertRaisesRegex(ValueError, "x.png is not a readable image"):
            C.read_image(path)


class Images(Temp):
    def setUp(self):
        super().setUp()
        self.reference = synthetic_image()

    def test_identical_images_pass(self):
        result = C.compare_pixels(self.reference, self.reference.copy())
        self.assertTrue(result.passed, result.message)
        self.assertEqual((result.differing_pixels, result.max_difference), (0, 0))
        self.assertEqual(result.mean_difference, 0.0)

    def test_alpha_is_ignored(self):
        rgba = np.concatenate([self.reference, np.zeros(self.reference.shape[:2] + (1,), np.uint8)],
                              axis=2)
        self.assertTrue(C.compare_pixels(self.reference, rgba).passed)

    def test_changed_block_fails(self):
        image = self.reference.copy()
        image[100:120, 200:220] = 255 - image[100:120, 200:220]  # 400 pixels, far above 0.1 %
        result = C.compare_pixels(self.reference, image)
        self.assertFalse(result.passed)
        self.assertEqual(result.differing_pixels, 400)
        self.assertIn("400 pixels", result.message)

    def test_few_scattered_pixels_pass(self):
        image = self.reference.copy()
        image[::40, ::40] = 255 - image[::40, ::40]  # 48 pixels (0.06 %): anti-aliasing noise
        result = C.compare_pixels(self.reference, image)
        self.assertTrue(result.passed, result.message)
        self.assertEqual(result.differing_pixels, 48)

    def test_threshold_of_a_pixel(self):
        image = self.reference.astype(np.int16)
        image[0:20, 0:20, 1] += C.PIXEL_THRESHOLD
        self.assertTrue(C.compare_pixels(self.reference, np.clip(image, 0, 255)).passed)
        image[0:20, 0:20, 1] += 1
        self.assertFalse(C.compare_pixels(self.reference, np.clip(image, 0, 255)).passed)

    def test_faint_noise_passes_a_global_shift_fails(self):
        rng = np.random.default_rng(7)
        noise = rng.integers(-1, 2, self.reference.shape)
        noisy = np.clip(self.reference.astype(np.int16) + noise, 0, 255).astype(np.uint8)
        self.assertTrue(C.compare_pixels(self.reference, noisy).passed)
        shifted = np.clip(self.reference.astype(np.int16) + 2, 0, 255).astype(np.uint8)
        result = C.compare_pixels(self.reference, shifted)
        self.assertEqual(result.differing_pixels, 0)
        self.assertFalse(result.passed, "a lighting change under the pixel threshold")

    def test_size_mismatch_fails(self):
        result = C.compare_pixels(self.reference, self.reference[:, :300])
        self.assertFalse(result.passed)
        self.assertIn("300x240", result.message)

    def test_files_and_difference_image(self):
        image = self.reference.copy()
        image[10:15, 10:15] = np.clip(image[10:15, 10:15].astype(np.int16) + 20, 0, 255)
        C.write_image(self.path("ref.png"), self.reference)
        C.write_image(self.path("new.png"), image)
        result = C.compare_image_files(self.path("ref.png"), self.path("new.png"),
                                       self.path("diff.png"))
        self.assertTrue(result.passed, result.message)  # 25 pixels: under 0.1 %
        self.assertEqual((result.differing_pixels, result.max_difference), (25, 20))
        diff = C.read_image(self.path("diff.png"))
        self.assertEqual(diff.shape, self.reference.shape)
        self.assertEqual(int(diff[0, 0].max()), 0)
        self.assertEqual(int(diff[12, 12].max()), 20 * C.DIFFERENCE_SCALE)

    def test_missing_reference_fails(self):
        C.write_image(self.path("new.png"), self.reference)
        result = C.compare_image_files(self.path("none.png"), self.path("new.png"),
                                       self.path("diff.png"))
        self.assertFalse(result.passed)
        self.assertIn("--update", result.message)
        self.assertFalse(os.path.exists(self.path("diff.png")))


class Geometry(Temp):
    def setUp(self):
        super().setUp()
        self.reference = np.random.default_rng(3).uniform(-2, 2, (50, 3))

    def test_within_tolerance_passes(self):
        moved = self.reference.copy()
        moved[7, 2] += 0.9 * C.POSITION_TOLERANCE
        result = C.compare_positions(self.reference, moved)
        self.assertTrue(result.passed, result.message)
        self.assertEqual(result.vertex, 7)

    def test_beyond_tolerance_fails_and_names_the_vertex(self):
        moved = self.reference.copy()
        moved[31, 0] -= 2 * C.POSITION_TOLERANCE
        result = C.compare_positions(self.reference, moved)
        self.assertFalse(result.passed)
        self.assertEqual(result.vertex, 31)
        self.assertAlmostEqual(result.max_deviation, 2 * C.POSITION_TOLERANCE, places=12)
        self.assertIn("vertex 31", result.message)

    def test_count_mismatch_missing_reference_and_nan_fail(self):
        self.assertFalse(C.compare_positions(self.reference, self.reference[:-1]).passed)
        self.assertIn("run with --update", C.compare_positions(None, self.reference).message)
        broken = self.reference.copy()
        broken[0, 0] = np.nan
        self.assertFalse(C.compare_positions(self.reference, broken).passed)

    def test_reference_file_round_trip(self):
        frames = {1: {"skin": self.reference, "other": -self.reference[:3]},
                  2: {"skin": self.reference + 1.0, "other": np.zeros((3, 3)) - 1e-9}}
        path = self.path("scene.json")
        C.write_positions(path, "scene", frames)
        with open(path) as f:
            data = json.load(f)  # valid JSON
        self.assertEqual(data["scene"], "scene")
        self.assertEqual(data["decimals"], C.POSITION_DECIMALS)
        back = C.read_positions(path)
        self.assertEqual(sorted(back), [1, 2])
        for frame, objects in frames.items():
            for name, positions in objects.items():
                stored = np.array(back[frame][name])
                self.assertLessEqual(np.abs(stored - positions).max(), 0.5e-6 + 1e-15)
                self.assertTrue(C.compare_positions(stored, positions).passed)
        with open(path) as f:
            self.assertNotRegex(f.read(), r"-0\.0[,\]]")
        self.assertIsNone(C.read_positions(self.path("missing.json")))


class Report(Temp):
    def scenes(self):
        good = C.SceneReport("good_scene", "all fine")
        good.images.append(C.ImageCheck(1, "front", "images/good.ref.png", "images/good.png",
                                        "images/good.diff.png", C.ImageResult(True, message="ok")))
        good.geometry.append(C.GeometryCheck(1, "skin", C.GeometryResult(True, 0.0, 0, "ok")))
        bad = C.SceneReport("bad_scene", "<broken> & wrong")
        bad.images.append(C.ImageCheck(2, "side", "", "images/bad.png", "",
                                       C.ImageResult(False, message="no reference")))
        bad.geometry.append(C.GeometryCheck(2, "skin", C.GeometryResult(False, 0.5, 3, "far")))
        crashed = C.SceneReport("crashed_scene", "crashed", error="bind failed: skin/mod: oops")
        return [good, bad, crashed]

    def test_pass_and_failures(self):
        good, bad, crashed = self.scenes()
        self.assertTrue(good.passed)
        self.assertFalse(bad.passed)
        self.assertFalse(crashed.passed)
        self.assertEqual(bad.failures(), ["bad_scene frame 2 camera side: image no reference",
                                          "bad_scene frame 2 skin: geometry far"])
        self.assertEqual(crashed.failures(), ["crashed_scene: bind failed: skin/mod: oops"])

    def test_html_lists_every_scene_image_and_verdict(self):
        path = self.path("report.html")
        C.write_report(path, "Title & more", self.scenes(), notes=["forced <POLY>"])
        with open(path, encoding="utf-8") as f:
            text = f.read()
        for name in ("good_scene", "bad_scene", "crashed_scene"):
            self.assertIn('id="%s"' % name, text)
        for src in ("images/good.ref.png", "images/good.png", "images/good.diff.png"):
            self.assertIn('src="%s"' % src, text)
        self.assertIn("Title &amp; more", text)
        self.assertIn("&lt;broken&gt; &amp; wrong", text)
        self.assertIn("forced &lt;POLY&gt;", text)
        self.assertNotIn("<broken>", text)
        self.assertIn("bind failed: skin/mod: oops", text)
        self.assertEqual(text.count('class="fail">FAIL'), 2 + 2 + 2)  # scene rows, headings, checks

    def test_summary(self):
        data = C.summary(self.scenes())
        json.dumps(data)
        self.assertFalse(data["passed"])
        self.assertEqual([s["name"] for s in data["scenes"]], ["good_scene", "bad_scene",
                                                               "crashed_scene"])
        self.assertEqual([s["passed"] for s in data["scenes"]], [True, False, False])
        self.assertEqual(data["thresholds"]["position_tolerance"], C.POSITION_TOLERANCE)

    def test_summary_reads_back_into_the_same_report(self):
        # The farm merges the summaries of scenes run apart into one report (scripts/ptf_farm.py).
        scenes = self.scenes()
        scenes[1].file, scenes[1].seconds = "/assets/bad.blend", 1.25
        scenes[1].geometry[0].result.max_deviation = float("inf")
        data = json.loads(json.dumps(C.summary(scenes, "T", ["a note"])))
        self.assertEqual((data["title"], data["notes"]), ("T", ["a note"]))
        back = C.scene_reports(data)
        self.assertEqual(back, scenes)
        C.write_report(self.path("a.html"), "T", scenes, ["a note"])
        C.write_report(self.path("b.html"), data["title"], back, data["notes"])
        with open(self.path("a.html")) as a, open(self.path("b.html")) as b:
            self.assertEqual(a.read(), b.read())

    def test_file_scene_names_and_arguments(self):
        self.assertEqual(C.file_scene_name("/x/char.bob v2.blend"), "char_bob_v2")
        parser = C.build_parser(["brow_furrow"], ("POLY", "LIMIT"), "/out", "/refs")
        os.makedirs(self.path("sub"))
        a, b = self.path("a.blend"), os.path.join(self.path("sub"), "b.v2.blend")
        again = os.path.join(self.path("sub"), "a.blend")
        for path in (a, b, again):
            with open(path, "w") as f:
                f.write("x")
        args = parser.parse_args(["--files", b, a, a])
        C.check_args(parser, args, ["brow_furrow"])
        self.assertEqual(args.file_scenes, [("a", a), ("b_v2", b)])  # sorted, once each
        for argv, says in ((["--files", a, again], "would both be the scene a"),
                           (["--files", self.path("gone.blend")], "no such file"),
                           (["--frames", "1"], "--frames goes with --files")):
            err = io.StringIO()
            with contextlib.redirect_stderr(err), self.assertRaises(SystemExit) as cm:
                C.check_args(parser, parser.parse_args(argv), ["brow_furrow"])
            self.assertEqual(cm.exception.code, 2)
            self.assertIn(says, err.getvalue())


if __name__ == "__main__":
    unittest.main()
