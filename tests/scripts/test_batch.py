"""batch: arguments, shards, name matching, report records and the atomic save of the batch
rebinding tool scripts/ptf_rebind.py (plain Python, no Blender)."""
import contextlib
import io
import json
import os
import shutil
import stat
import sys
import tempfile
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts"))
from ptframes_tools import batch  # noqa: E402


def parse(*argv, open_file="/shots/a.blend"):
    return batch.parse_args(list(argv), open_file)


class Temp(unittest.TestCase):
    def setUp(self):
        self.dir = tempfile.mkdtemp(prefix="ptf_batch_")

    def tearDown(self):
        shutil.rmtree(self.dir)

    def path(self, *names):
        return os.path.join(self.dir, *names)

    def touch(self, name, text="x"):
        with open(self.path(name), "w") as f:
            f.write(text)
        return self.path(name)


class UsageErrors(unittest.TestCase):
    def assert_usage_error(self, *argv, says, open_file="/shots/a.blend"):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), self.assertRaises(SystemExit) as cm:
            parse(*argv, open_file=open_file)
        self.assertEqual(cm.exception.code, 2)
        self.assertIn(says, err.getvalue())

    def test_bad_shards(self):
        for text, says in (("2/2", "less than N"), ("1/0", "at least 1"), ("x", "not I/N"),
                           ("1/2/3", "not I/N"), ("1.5/2", "not I/N"), ("", "not I/N")):
            self.assert_usage_error("--shard=" + text, says=says)
        self.assert_usage_error("--shard", "-1/2", says="--shard")

    def test_destinations_exclude_each_other(self):
        self.assert_usage_error("--output", "b.blend", "--in-place", says="not allowed with")
        self.assert_usage_error("--files", "a.blend", "--output-dir", "o", "--in-place",
                                says="not allowed with")

    def test_forms(self):
        self.assert_usage_error(says="no .blend file is open", open_file="")
        self.assert_usage_error("--output-dir", "/out", says="--output-dir goes with --files")
        self.assert_usage_error("--files", "a.blend", "--output", "b.blend", says="--output-dir")
        self.assert_usage_error("--files", says="expected at least one argument")
        self.assert_usage_error("--frobnicate", says="unrecognized arguments")

    def test_never_over_the_source_without_in_place(self):
        self.assert_usage_error("--output", "/shots/../shots/a.blend", says="--in-place")
        self.assert_usage_error("--files", "/shots/a.blend", "--output-dir", "/shots/",
                                says="over itself")

    def test_output_dir_name_clash(self):
        self.assert_usage_error("--files", "/x/a.blend", "/y/a.blend", "--output-dir", "/out",
                                says="would both be saved as /out/a.blend")


class Arguments(Temp):
    def test_after_the_separator(self):
        self.assertEqual(batch.script_argv(["blender", "-b", "f.blend", "--python", "t.py", "--",
                                            "--in-place", "--"]), ["--in-place", "--"])
        self.assertEqual(batch.script_argv(["blender", "-b"]), [])

    def test_defaults_are_a_dry_run_of_everything(self):
        args = parse()
        self.assertEqual((args.objects, args.modifiers, args.shard), ("*", "*", batch.ALL))
        self.assertFalse(batch.saves(args))
        self.assertIsNone(batch.output_path("/shots/a.blend", args))

    def test_destinations(self):
        self.assertEqual(batch.output_path("/shots/a.blend", parse("--in-place")),
                         "/shots/a.blend")
        self.assertEqual(batch.output_path("/shots/a.blend", parse("--output", "/o/b.blend")),
                         "/o/b.blend")
        args = parse("--files", "/shots/a.blend", "--output-dir", "/o")
        self.assertEqual(batch.output_path("/shots/a.blend", args), "/o/a.blend")
        self.assertTrue(batch.saves(args))
        self.assertEqual(parse("--files", "a.blend", "b.blend", "--shard", "1/3").shard,
                         batch.Shard(1, 3))

    def test_files_sorted_and_deduplicated(self):
        a, b = self.touch("a.blend"), self.touch("b.blend")
        os.symlink(a, self.path("link.blend"))
        cwd = os.getcwd()
        os.chdir(self.dir)
        try:
            got = batch.unique_sorted_files(["b.blend", a, "./a.blend", "link.blend",
                                             self.path("missing.blend")])
        finally:
            os.chdir(cwd)
        self.assertEqual(got, [a, b, self.path("missing.blend")])


class Shards(unittest.TestCase):
    def test_parse(self):
        self.assertEqual(batch.parse_shard("0/1"), batch.Shard(0, 1))
        self.assertEqual(batch.parse_shard(" 3 / 4 "), batch.Shard(3, 4))
        for text in ("4/4", "0/0", "a/b", "-1/2", "1", "1/2/3"):
            with self.assertRaises(ValueError):
                batch.parse_shard(text)

    def test_shards_partition_the_items(self):
        items = list("abcdefghij")
        for n in range(1, 13):
            parts = [batch.select_shard(items, batch.Shard(i, n)) for i in range(n)]
            self.assertEqual(sorted(x for p in parts for x in p), items, n)
            self.assertLessEqual(max(map(len, parts)) - min(map(len, parts)), 1, n)
        self.assertEqual(batch.select_shard(items, batch.Shard(1, 4)), ["b", "f", "j"])
        self.assertEqual(batch.select_shard(items, batch.ALL), items)


class Matching(unittest.TestCase):
    def test_globs(self):
        self.assertTrue(batch.matches("skin", "*"))
        self.assertTrue(batch.matches("prop_skin", "prop*"))
        self.assertTrue(batch.matches("SubD Affector.001", "SubD Affector*"))
        self.assertTrue(batch.matches("skin_L", "skin_[LR]"))
        self.assertFalse(batch.matches("skin_C", "skin_[LR]"))
        self.assertFalse(batch.matches("Skin", "skin"))  # Blender names are case-sensitive
        self.assertFalse(batch.matches("my_skin", "skin*"))


class Records(unittest.TestCase):
    def test_records_and_summary(self):
        ok = batch.record("/s/a.blend", "skin", "SubD Affector", 12345, 0.41999, "")
        bad = batch.record("/s/b.blend", "skin", "SubD Affector", error="Bind failed: x")
        broken = batch.record("/s/c.blend", None, None, error="File format is not supported")
        self.assertEqual(ok, {"file": "/s/a.blend", "object": "skin", "modifier": "SubD Affector",
                              "vertices_bound": 12345, "seconds": 0.42, "status": "ok",
                              "message": ""})
        self.assertEqual((bad["status"], bad["vertices_bound"]), ("error", 0))
        self.assertEqual(batch.failed([ok, bad, broken]), [bad, broken])
        self.assertEqual(batch.summary([ok, bad, broken]), "1 rebound, 2 failed")
        self.assertEqual(batch.summary([]), "0 rebound, 0 failed")
        self.assertEqual((batch.exit_status([ok]), batch.exit_status([ok, bad])), (0, 1))
        self.assertEqual(batch.progress_line(ok),
                         "[rebind] a.blend: skin / SubD Affector: 12345 vertices bound in 0.42 s")
        self.assertEqual(batch.progress_line(bad),
                         "[rebind] b.blend: skin / SubD Affector: FAILED: Bind failed: x")
        self.assertEqual(batch.progress_line(broken),
                         "[rebind] c.blend: FAILED: File format is not supported")
        json.dumps([ok, bad, broken])

    def test_operator_message(self):
        self.assertEqual(batch.operator_message("Error: Bind failed: non-manifold\n"),
                         "Bind failed: non-manifold")
        self.assertEqual(batch.operator_message("Error: a\nError: b\n"), "a\nb")

    def test_save_plan(self):
        ok = batch.record("/s/a.blend", "skin", "m", 1, 0.1)
        bad = batch.record("/s/a.blend", "skin", "m", error="no")
        self.assertEqual(batch.save_plan("/s/a.blend", [ok], parse()), (None, ""))
        self.assertEqual(batch.save_plan("/s/a.blend", [ok, bad], parse("--in-place")),
                         (None, "not saved: 1 failed"))
        self.assertEqual(batch.save_plan("/s/a.blend", [ok], parse("--in-place")),
                         ("/s/a.blend", ""))
        self.assertEqual(batch.save_plan("/s/a.blend", [], parse("--in-place")),
                         (None, "nothing rebound, left as it is"))
        self.assertEqual(batch.save_plan("/s/a.blend", [], parse("--output", "/o/a.blend")),
                         ("/o/a.blend", ""))


class AtomicSave(Temp):
    def test_temp_path_is_hidden_beside_the_destination(self):
        tmp = batch.temp_path(self.path("shot.blend"), "123-ab")
        self.assertEqual(os.path.dirname(tmp), self.dir)
        self.assertTrue(os.path.basename(tmp).startswith(".shot.blend."))
        self.assertIn("123-ab", tmp)
        self.assertNotEqual(tmp, batch.temp_path(self.path("shot.blend"), "124-ab"))
        self.assertFalse(tmp.endswith((".blend", ".blend1")))

    def test_replaces_and_keeps_permissions(self):
        dest = self.touch("shot.blend", "old")
        os.chmod(dest, 0o640)
        seen = []

        def write(tmp):
            self.assertFalse(os.path.exists(tmp))  # Blender would back up an existing file
            self.assertEqual(os.path.dirname(tmp), self.dir)
            seen.append(tmp)
            with open(tmp, "w") as f:
                f.write("new")

        self.assertEqual(batch.atomic_save(dest, write), dest)
        with open(dest) as f:
            self.assertEqual(f.read(), "new")
        self.assertEqual(stat.S_IMODE(os.stat(dest).st_mode), 0o640)
        self.assertEqual(os.listdir(self.dir), ["shot.blend"])
        self.assertFalse(os.path.exists(seen[0]))

    def test_failure_leaves_the_destination_and_no_stray(self):
        dest = self.touch("shot.blend", "old")

        def write(tmp):
            for partial in (tmp, tmp + "@"):
                with open(partial, "w") as f:
                    f.write("half")
            raise RuntimeError("Error: disk full")

        with self.assertRaises(RuntimeError):
            batch.atomic_save(dest, write)
        with open(dest) as f:
            self.assertEqual(f.read(), "old")
        self.assertEqual(os.listdir(self.dir), ["shot.blend"])

    def test_writer_that_writes_nothing_fails(self):
        with self.assertRaises(OSError):
            batch.atomic_save(self.path("shot.blend"), lambda tmp: None)
        self.assertEqual(os.listdir(self.dir), [])

    def test_new_folder_and_symbolic_link(self):
        dest = self.path("new", "deeper", "shot.blend")
        batch.atomic_save(dest, lambda tmp: shutil.copy(self.touch("src", "a"), tmp))
        self.assertTrue(os.path.isfile(dest))
        os.symlink(dest, self.path("link.blend"))
        batch.atomic_save(self.path("link.blend"),
                          lambda tmp: shutil.copy(self.touch("src", "b"), tmp))
        self.assertTrue(os.path.islink(self.path("link.blend")))  # the target was replaced
        with open(dest) as f:
            self.assertEqual(f.read(), "b")

    def test_report(self):
        records = [batch.record("/s/a.blend", "skin", "m", 3, 0.5),
                   batch.record("/s/b.blend", None, None, error="broken")]
        path = batch.write_report(self.path("r", "report.json"), records)
        with open(path) as f:
            self.assertEqual(json.load(f), records)


if __name__ == "__main__":
    unittest.main()
