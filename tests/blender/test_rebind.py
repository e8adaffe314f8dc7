"""The batch rebinding tool scripts/ptf_rebind.py, run for real: .blend files are built here in
code, the tool runs as a subprocess of this Blender, and its exit status, console, JSON report and
saved files are checked (the originals byte for byte)."""
import hashlib
import json
import os
import shutil
import subprocess
import sys

import bpy

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TOOL = os.path.join(REPO, "scripts", "ptf_rebind.py")

SKIN_VERTS = 24 * 11 + 2  # T.sphere_skin(): 24 segments, 12 rings
PROP_VERTS = 16 * 7 + 2 + 3  # a 16 x 8 sphere with 3 loose vertices added after its bind
GOOD = ("good_a.blend", "good_b.blend")
BAD = ("bad_flat.blend", "broken.blend")


def save(folder, name):
    path = os.path.join(folder, name)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def flat_quad_cage():
    """A cage whose one quad has four distinct but collinear vertices: binding to it fails (the
    face has zero area)."""
    return T.mesh_object("flat_quad", [(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)], [(0, 1, 2, 3)])


def build_files(folder):
    """Writes the scenes the tests rebind into `folder`:
    good_a: an unbound skin whose SubD Affector is followed by a Subdivision Surface;
    good_b: a bound skin, and prop_skin whose binding went stale (vertices added after it);
    bad_flat: a skin on a cage with a zero-area face, flat_skin whose bind found no faces on its affector
        (the request stays pending), excluded_skin in a collection its view layer excludes, and
        ok_skin, which rebinds (but the file has failures);
    broken: not a .blend file at all;
    shot: unbound local skin and prop_skin, layout_skin in a second scene, and good_a's skin
        linked in from the library."""
    T.reset()
    cage = T.cube_cage()
    skin = T.sphere_skin()
    T.add_affector_modifier(skin, cage)
    skin.modifiers.new("Subdivision", 'SUBSURF')
    save(folder, "good_a.blend")

    T.reset()
    cage = T.cube_cage()
    skin = T.sphere_skin()
    T.bind(skin, T.add_affector_modifier(skin, cage))
    prop = T.sphere_skin("prop_skin", segments=16, rings=8)
    mod = T.add_affector_modifier(prop, cage)
    T.bind(prop, mod)
    prop.data.vertices.add(3)
    prop.data.update()
    T.evaluated(prop)
    assert mod.is_bound and "Vertices changed" in mod.error, mod.error
    save(folder, "good_b.blend")

    T.reset()
    skin = T.sphere_skin()
    T.add_affector_modifier(skin, flat_quad_cage())
    flat = T.sphere_skin("flat_skin")
    mod = T.add_affector_modifier(flat, T.mesh_object("points", [(0, 0, 0), (1, 0, 0)], []))
    try:
        T.bind(flat, mod)  # fails: the operator reports it
    except RuntimeError:
        pass
    T.evaluated(flat)
    assert not mod.is_bound and "no faces" in mod.error, mod.error
    cage = T.cube_cage()
    T.add_affector_modifier(T.sphere_skin("ok_skin"), cage)
    excluded = bpy.data.collections.new("Excluded")
    bpy.context.scene.collection.children.link(excluded)
    hidden = T.sphere_skin("excluded_skin")
    T.add_affector_modifier(hidden, cage)
    bpy.context.scene.collection.objects.unlink(hidden)
    excluded.objects.link(hidden)
    bpy.context.view_layer.layer_collection.children["Excluded"].exclude = True
    save(folder, "bad_flat.blend")

    with open(os.path.join(folder, "broken.blend"), "w") as f:
        f.write("not a .blend file\n")

    T.reset()
    cage = T.cube_cage("rig_cage")
    for name in ("skin", "prop_skin"):
        T.add_affector_modifier(T.sphere_skin(name), cage)
    layout = bpy.data.scenes.new("Layout")
    layout_skin, layout_cage = T.sphere_skin("layout_skin"), T.cube_cage("layout_cage")
    T.add_affector_modifier(layout_skin, layout_cage)
    for ob in (layout_skin, layout_cage):
        bpy.context.scene.collection.objects.unlink(ob)
        layout.collection.objects.link(ob)
    with bpy.data.libraries.load(os.path.join(folder, "good_a.blend"), link=True) as (src, dst):
        dst.objects = ["skin"]
    bpy.context.scene.collection.objects.link(dst.objects[0])
    save(folder, "shot.blend")
    T.reset()


def sha256(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def rebind(*args, blend=None):
    """Runs the tool (on `blend` opened by Blender, else as the arguments say)."""
    cmd = [bpy.app.binary_path, "-b", "--factory-startup"] + ([blend] if blend else [])
    cmd += ["--python", TOOL, "--"] + list(args)
    run = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         universal_newlines=True, timeout=300)
    print(run.stdout[-3000:], run.stderr[-3000:])
    return run


def read_report(path):
    with open(path) as f:
        return json.load(f)


def by_name(records):
    """{(file name, object): record}."""
    return {(os.path.basename(r["file"]), r["object"]): r for r in records}


class Files(T.unittest.TestCase):
    """Builds the files once per class into a temporary folder."""

    @classmethod
    def setUpClass(cls):
        cls.folder = T.temp_dir()
        build_files(cls.folder)
        cls.hashes = {name: sha256(cls.path(name)) for name in os.listdir(cls.folder)}

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.folder)

    @classmethod
    def path(cls, name):
        return os.path.join(cls.folder, name)

    def setUp(self):
        self.scratch = T.temp_dir()  # the tool's outputs and reports

    def tearDown(self):
        shutil.rmtree(self.scratch)

    def out(self, name):
        return os.path.join(self.scratch, name)

    def assert_originals_untouched(self):
        self.assertEqual({n: sha256(self.path(n)) for n in os.listdir(self.folder)}, self.hashes)

    def assert_bound(self, path, objects):
        """`path` opens with each of `objects` (name: vertex count) bound, in its rest shape."""
        bpy.ops.wm.open_mainfile(filepath=path)
        for name, verts in objects.items():
            ob = bpy.data.objects[name]
            mod = ob.modifiers["SubD Affector"]
            self.assertTrue(mod.is_bound, name)
            self.assertEqual(len(ob.data.vertices), verts, name)
            later = ob.modifiers[1:]
            self.assertTrue(all(m.show_viewport for m in later))  # the tool restores them
            for m in later:
                m.show_viewport = False
            self.assertLess(T.max_distance(T.evaluated(ob), T.input_positions(ob)), 1e-5, name)
            self.assertEqual(mod.error, "", name)


class ManyFiles(Files):
    def files(self):
        return [self.path(n) for n in GOOD + BAD]

    def test_output_dir_report_and_exit_status(self):
        out = self.out("out")
        report = self.out("report.json")
        run = rebind("--files", *self.files(), "--output-dir", out, "--report", report)
        self.assertEqual(run.returncode, 1)
        self.assertIn("4 rebound, 4 failed", run.stdout)
        self.assertIn("skin / SubD Affector: %d vertices bound in" % SKIN_VERTS, run.stdout)
        records = read_report(report)
        self.assertEqual(len(records), 8)
        for r in records:
            self.assertEqual(set(r), {"file", "object", "modifier", "vertices_bound", "seconds",
                                      "status", "message"})
        got = by_name(records)
        for key, verts in ((("good_a.blend", "skin"), SKIN_VERTS),  # not the subdivided count
                           (("good_b.blend", "skin"), SKIN_VERTS),
                           (("good_b.blend", "prop_skin"), PROP_VERTS),  # the stale one, rebound
                           (("bad_flat.blend", "ok_skin"), SKIN_VERTS)):
            self.assertEqual(got[key]["status"], "ok", key)
            self.assertEqual(got[key]["vertices_bound"], verts, key)
            self.assertEqual(got[key]["message"], "", key)
            self.assertEqual(got[key]["modifier"], "SubD Affector", key)
            self.assertGreater(got[key]["seconds"], 0.0)
        fin = got[("bad_flat.blend", "skin")]
        self.assertEqual((fin["status"], fin["vertices_bound"]), ("error", 0))
        self.assertEqual(fin["file"], self.path("bad_flat.blend"))
        self.assertIn("face 0 has zero area", fin["message"])
        self.assertIn("Bind failed", fin["message"])
        flat = got[("bad_flat.blend", "flat_skin")]
        self.assertEqual(flat["status"], "error")
        self.assertIn("Affector has no faces", flat["message"])
        self.assertIn("no view layer", got[("bad_flat.blend", "excluded_skin")]["message"])
        broken = got[("broken.blend", None)]
        self.assertEqual((broken["status"], broken["modifier"]), ("error", None))
        self.assertEqual(broken["file"], self.path("broken.blend"))
        self.assertIn("not supported", broken["message"])
        # Only the files whose every modifier rebound are saved; no temporary file is left.
        self.assertEqual(sorted(os.listdir(out)), sorted(GOOD))
        self.assert_originals_untouched()
        self.assert_bound(os.path.join(out, "good_a.blend"), {"skin": SKIN_VERTS})
        self.assert_bound(os.path.join(out, "good_b.blend"),
                          {"skin": SKIN_VERTS, "prop_skin": PROP_VERTS})

    def test_in_place_rewrites_only_good_files(self):
        folder = self.out("in_place")
        os.mkdir(folder)
        for name in GOOD + BAD:
            shutil.copy(self.path(name), folder)
        run = rebind("--files", *[os.path.join(folder, n) for n in GOOD + BAD], "--in-place")
        self.assertEqual(run.returncode, 1)
        self.assertEqual(sorted(os.listdir(folder)), sorted(GOOD + BAD))  # no .blend1, no tmp
        for name in GOOD:
            self.assertNotEqual(sha256(os.path.join(folder, name)), self.hashes[name], name)
        for name in BAD:
            self.assertEqual(sha256(os.path.join(folder, name)), self.hashes[name], name)
        self.assert_bound(os.path.join(folder, "good_b.blend"),
                          {"skin": SKIN_VERTS, "prop_skin": PROP_VERTS})

    def test_shards_cover_every_file_once(self):
        files = self.files() + [os.path.join(self.folder, ".", GOOD[0])]  # a duplicate
        seen = []
        for shard in ("0/2", "1/2"):
            report = self.out("shard_%s.json" % shard[0])
            run = rebind("--files", *files, "--shard", shard, "--report", report)
            self.assertIn("shard %s: 2 of 4 files" % shard, run.stdout)
            self.assertIn("dry run", run.stdout)
            seen.append({r["file"] for r in read_report(report)})
        self.assertFalse(seen[0] & seen[1])
        self.assertEqual(seen[0] | seen[1], set(self.files()))
        self.assert_originals_untouched()

    def test_bad_shard_is_a_usage_error(self):
        for shard in ("2/2", "1/0"):
            run = rebind("--files", *self.files(), "--shard", shard)
            self.assertEqual(run.returncode, 2, shard)
            self.assertIn("--shard", run.stderr)
        self.assert_originals_untouched()


class SingleFile(Files):
    def test_objects_glob(self):
        out = self.out("shot_out.blend")
        report = self.out("shot.json")
        run = rebind("--objects", "prop*", "--output", out, "--report", report,
                     blend=self.path("shot.blend"))
        self.assertEqual(run.returncode, 0)
        self.assertIn("1 rebound, 0 failed", run.stdout)
        self.assertEqual([(r["object"], r["status"]) for r in read_report(report)],
                         [("prop_skin", "ok")])
        self.assert_originals_untouched()
        bpy.ops.wm.open_mainfile(filepath=out)
        self.assertTrue(bpy.data.objects["prop_skin"].modifiers[0].is_bound)
        self.assertFalse(bpy.data.objects["skin", None].modifiers[0].is_bound)  # not matched

    def test_object_shards_cover_every_local_object_once(self):
        seen = []
        for shard in ("0/2", "1/2"):
            report = self.out("shot_%s.json" % shard[0])
            run = rebind("--shard", shard, "--report", report, blend=self.path("shot.blend"))
            self.assertEqual(run.returncode, 0)
            self.assertIn("skipping skin [good_a.blend]: linked from", run.stdout)
            records = read_report(report)
            self.assertTrue(all(r["status"] == "ok" for r in records))  # also the other scene's
            seen.append([r["object"] for r in records])
        # Sorted by name: layout_skin, prop_skin, skin.
        self.assertEqual(seen, [["layout_skin", "skin"], ["prop_skin"]])
        self.assert_originals_untouched()

    def test_output_over_the_open_file_is_refused(self):
        run = rebind("--output", self.path("shot.blend"), blend=self.path("shot.blend"))
        self.assertEqual(run.returncode, 2)
        self.assertIn("--in-place", run.stderr)
        self.assert_originals_untouched()


if __name__ == "__main__":
    T.run([ManyFiles, SingleFile])
