"""farm: inputs, shards, sbatch scripts, Slurm's answers, record merging, resubmission and the HTML
summary of scripts/ptf_farm.py (plain Python, no Slurm, no Blender: the task reports are written
here as the tasks write them), its command line (dry runs, usage errors), and batch's binding
state and skip rule (ptf_rebind.py --skip-unchanged). The real cluster runs in
tests/farm/test_farm.py."""
import json
import os
import shutil
import subprocess
import sys
import tempfile
import unittest

SCRIPTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts")
sys.path.insert(0, SCRIPTS)
from ptframes_tools import batch, farm  # noqa: E402

FARM = os.path.join(SCRIPTS, "ptf_farm.py")


class Temp(unittest.TestCase):
    def setUp(self):
        self.dir = tempfile.mkdtemp(prefix="ptf_farm_")

    def tearDown(self):
        shutil.rmtree(self.dir)

    def path(self, *names):
        return os.path.join(self.dir, *names)

    def touch(self, *names, text="x"):
        path = self.path(*names)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            f.write(text)
        return path


class Inputs(Temp):
    def test_paths_globs_and_list_files(self):
        a, b = self.touch("a.blend"), self.touch("shots", "s1", "b.blend")
        c = self.touch("shots", "c.blend")
        self.touch("shots", "notes.txt")
        listed = self.touch("list.txt", text="# assets\n\nshots/c.blend\n%s\nshots/**/*.blend\n" % a)
        paths, problems = farm.expand_inputs([a, self.path("shots", "**", "*.blend")], [listed])
        self.assertEqual(problems, [])
        self.assertEqual(sorted(set(paths)), sorted([a, b, c]))
        self.assertEqual([u["file"] for u in farm.rebind_units(paths)], sorted([a, b, c]))

    def test_problems_name_each_bad_input(self):
        paths, problems = farm.expand_inputs([self.path("none*.blend"), self.path("gone.blend")],
                                             [self.path("nolist.txt")])
        self.assertEqual(paths, [])
        self.assertEqual(len(problems), 3)
        self.assertIn("cannot read the list file", problems[0])
        self.assertIn("matches no file", problems[1])
        self.assertIn("gone.blend: no such file", problems[2])


def manifest(out_dir, units, files_per_task=2, work="rebind", work_args=(), slurm=None):
    return farm.new_manifest(work, out_dir, units, files_per_task, "/opt/blender/blender",
                             "/usr/bin/python3", "/repo/scripts", list(work_args),
                             slurm or {"cpus_per_task": 1, "extra": []})


def units(*names):
    return [{"file": "/assets/%s.blend" % n, "scene": None} for n in names]


class Shards(unittest.TestCase):
    def test_shards_are_ptf_rebinds_and_cover_every_unit_once(self):
        m = manifest("/out", units(*"abcdefg"), files_per_task=3)
        self.assertEqual(m["shard_count"], 3)
        seen = []
        for i in range(3):
            shard = farm.shard_units(m, i)
            self.assertEqual(shard, batch.select_shard(m["units"], batch.Shard(i, 3)))
            self.assertLessEqual(len(shard), 3)
            seen += shard
        self.assertEqual(sorted(u["file"] for u in seen), [u["file"] for u in m["units"]])
        self.assertEqual(farm.shard_count(0, 5), 1)

    def test_array_specs(self):
        self.assertEqual(farm.array_spec([0, 1, 2, 3]), "0-3")
        self.assertEqual(farm.array_spec([7, 0, 1, 3, 4, 9], 2), "0-1,3-4,7,9%2")
        for spec in ("0-3", "0-1,3-4,7,9%2", "[5-9%2]", "2,4", "0-10:5"):
            self.assertEqual(farm.array_spec(farm.parse_array_indices(spec)),
                             farm.array_spec(farm.parse_array_indices(spec.strip("[]"))))
        self.assertEqual(farm.parse_array_indices("[5-9%2]"), [5, 6, 7, 8, 9])
        self.assertEqual(farm.parse_array_indices("0-10:5"), [0, 5, 10])
        with self.assertRaises(ValueError):
            farm.parse_array_indices("a-b")


class Scripts(unittest.TestCase):
    def setUp(self):
        slurm = {"partition": "farm", "account": "show x", "time": "30:00", "mem": "4G",
                 "cpus_per_task": 2, "max_parallel": 3, "extra": ["--qos=nightly"]}
        self.m = manifest("/out dir", units(*"abcde"), work_args=["--objects", "skin*"],
                          slurm=slurm)

    def test_array_script_passes_options_through(self):
        text = farm.array_script(self.m, "/repo/scripts/ptf_farm.py", [0, 1, 2])
        lines = text.splitlines()
        self.assertEqual(lines[0], "#!/bin/bash")
        for line in ("#SBATCH --array=0-2%3", "#SBATCH --cpus-per-task=2",
                     "#SBATCH --partition=farm", "#SBATCH --account='show x'",
                     "#SBATCH --time=30:00", "#SBATCH --mem=4G", "#SBATCH --qos=nightly",
                     "#SBATCH --job-name=ptf-rebind",
                     "#SBATCH --output='/out dir/logs/%s/%%A_%%a.log'" % self.m["run"]):
            self.assertIn(line, lines)
        self.assertEqual(lines[-1], "exec /usr/bin/python3 /repo/scripts/ptf_farm.py run-task "
                                    "'/out dir'")

    def test_merge_script_runs_after_any_end(self):
        text = farm.merge_script(self.m, "/repo/scripts/ptf_farm.py", "123")
        self.assertIn("#SBATCH --dependency=afterany:123", text.splitlines())
        self.assertTrue(text.rstrip().endswith("ptf_farm.py merge '/out dir'"))

    def test_rebind_command(self):
        paths = farm.attempt_paths("/out dir", "R", 1, "9_1")
        command = farm.blender_command(self.m, farm.shard_units(self.m, 1), paths, 2,
                                       ["/out dir/report.json"])
        self.assertEqual(command[:5], ["/opt/blender/blender", "-b", "--factory-startup", "-t", "2"])
        at = command.index("--files")
        self.assertEqual(command[at + 1:at + 3], ["/assets/b.blend", "/assets/e.blend"])
        self.assertEqual(command[command.index("--output-dir") + 1], "/out dir/blend")
        self.assertEqual(command[command.index("--report") + 1], paths["records"])
        self.assertEqual(command[command.index("--skip-unchanged") + 1], "/out dir/report.json")
        self.assertEqual(command[-2:], ["--objects", "skin*"])
        in_place = manifest("/o", units("a"), work_args=["--in-place"])
        command = farm.blender_command(in_place, in_place["units"], paths)
        self.assertNotIn("--output-dir", command)
        self.assertNotIn("-t", command)
        self.assertEqual(farm.destinations(in_place, in_place["units"]), ["/assets/a.blend"])
        self.assertEqual(farm.destinations(self.m, units("a")), ["/out dir/blend/a.blend"])

    def test_regression_command(self):
        m = manifest("/o", farm.regression_units(["brow_furrow"], [("x", "/a/x.blend")]),
                     work="regression", work_args=["--references", "/refs"])
        paths = farm.attempt_paths("/o", "R", 0, "9_0")
        command = farm.blender_command(m, m["units"], paths)
        self.assertIn("ptf_regression.py", command[command.index("--python") + 1])
        self.assertEqual(command[command.index("--out") + 1], paths["regression"])
        self.assertEqual(command[command.index("--only") + 1], "brow_furrow")
        self.assertEqual(command[command.index("--files") + 1], "/a/x.blend")
        self.assertEqual(command[-2:], ["--references", "/refs"])


class SlurmAnswers(unittest.TestCase):
    def test_sacct(self):
        text = ("123_0|COMPLETED|0:0|00:00:03|vm\n"
                "123_1|CANCELLED by 0|0:15|00:00:01|vm\n"
                "123_[4-6%2]|PENDING|0:0|00:00:00|None assigned\n"
                "124|PENDING|0:0|00:00:00|None assigned\n\n")
        states = farm.parse_sacct(text)
        self.assertEqual(states[("123", 0)]["state"], "COMPLETED")
        self.assertEqual(states[("123", 1)]["state"], "CANCELLED")
        self.assertEqual([states[("123", i)]["state"] for i in (4, 5, 6)], ["PENDING"] * 3)
        self.assertEqual(states[("124", None)]["state"], "PENDING")
        self.assertNotIn(("123", 2), states)

    def test_scontrol(self):
        text = ("JobId=7 ArrayJobId=5 ArrayTaskId=2 ArrayTaskThrottle=2 JobName=ptf-rebind "
                "JobState=FAILED Reason=NonZeroExitCode ExitCode=1:0 RunTime=00:00:03 "
                "NodeList=vm BatchHost=vm\n"
                "JobId=5 ArrayJobId=5 ArrayTaskId=3-4,6%2 JobState=PENDING Reason=JobArrayTaskLimit "
                "ExitCode=0:0 RunTime=00:00:00 NodeList=\n"
                "JobId=9 JobName=ptf-rebind-merge JobState=COMPLETED ExitCode=0:0 RunTime=00:00:01\n")
        states = farm.parse_scontrol_jobs(text)
        self.assertEqual(states[("5", 2)], {"state": "FAILED", "exit_code": "1:0",
                                            "elapsed": "00:00:03", "node": "vm"})
        self.assertEqual(sorted(i for j, i in states if j == "5"), [2, 3, 4, 6])
        self.assertEqual(states[("9", None)]["state"], "COMPLETED")

    def test_sbatch_id(self):
        self.assertEqual(farm.parse_sbatch_id("123\n"), "123")
        self.assertEqual(farm.parse_sbatch_id("124;cluster\n"), "124")
        with self.assertRaises(ValueError):
            farm.parse_sbatch_id("sbatch: error: Batch job submission failed")


def rebind_record(file, vertices=100, status="ok", message="", state="s", seconds=0.1):
    rec = batch.record(file, "skin", "SubD Affector", vertices if status != "error" else 0,
                       seconds, message if status == "error" else "", state)
    if status == "skipped":
        rec = batch.skipped_record(file, rec, state)
    return rec


class Merging(Temp):
    """Task reports written as run-task and ptf_rebind.py write them."""

    def setUp(self):
        super().setUp()
        self.out = self.path("out")
        self.m = manifest(self.out, units("a", "b", "c", "d", "e"), files_per_task=2)
        self.m["submissions"].append({"number": 1, "array_job": "10", "merge_job": "11",
                                      "shards": [0, 1, 2]})
        # shards: 0 = a, d; 1 = b, e; 2 = c

    def attempt(self, shard, attempt, records, state="finished", started=100.0, exit_status=0,
                timings=None, wall=2.0):
        paths = farm.attempt_paths(self.out, self.m["run"], shard, attempt)
        os.makedirs(os.path.dirname(paths["task"]), exist_ok=True)
        task = farm.new_attempt(self.m, shard, attempt, farm.shard_units(self.m, shard), ["x"])
        task.update({"state": state, "started": started, "ended": started + wall,
                     "exit_status": exit_status, "blender_seconds": wall,
                     "startup_seconds": 1.0})
        batch.write_json(paths["task"], task)
        if records is not None:
            batch.write_json(paths["records"], records)
        if timings is not None:
            batch.write_json(paths["timings"], {"started": started + 1.0, "files": [
                {"file": f, "open_seconds": o, "work_seconds": w, "save_seconds": s}
                for f, (o, w, s) in timings.items()]})

    def test_latest_attempt_wins_and_gaps_say_why(self):
        self.attempt(0, "10_0", [rebind_record("/assets/a.blend")], state="cancelled",
                     timings={"/assets/a.blend": (0.1, 0.5, 0.2)})
        self.attempt(0, "12_0", [rebind_record("/assets/d.blend", status="error",
                                               message="Bind failed: face 0 has zero area")],
                     started=200.0, exit_status=1)
        self.attempt(1, "10_1", [rebind_record("/assets/b.blend", status="skipped"),
                                 rebind_record("/assets/e.blend", vertices=300, seconds=2.5)],
                     timings={"/assets/e.blend": (0.2, 2.5, 0.3)})
        self.attempt(2, "10_2", [], state="running")  # killed without a word: Slurm knows
        states = {("10", 2): {"state": "TIMEOUT"}}
        records, summary = farm.merge(self.m, states)
        by_file = {os.path.basename(r["file"]): r for r in records}
        self.assertEqual([os.path.basename(r["file"]) for r in records],
                         ["a.blend", "b.blend", "c.blend", "d.blend", "e.blend"])
        self.assertEqual((by_file["a.blend"]["status"], by_file["a.blend"]["task"]), ("ok", "10_0"))
        self.assertEqual(by_file["b.blend"]["status"], "skipped")
        self.assertEqual(by_file["d.blend"]["task"], "12_0")
        self.assertIn("zero area", by_file["d.blend"]["message"])
        self.assertEqual(by_file["c.blend"]["message"],
                         "not processed: task 10_2 ended TIMEOUT before reaching it")
        self.assertEqual(by_file["c.blend"]["task"], "10_2")
        t = summary["totals"]
        self.assertEqual((t["units"], t["ok"], t["failed"], t["skipped"], t["not_processed"]),
                         (5, 2, 2, 1, 1))
        self.assertEqual(t["vertices_bound"], 100 + 100 + 300)
        self.assertEqual(summary["exit_status"], 1)
        self.assertEqual(summary["slowest"][0], "/assets/e.blend")
        files = {os.path.basename(f["label"]): f for f in summary["files"]}
        self.assertAlmostEqual(files["e.blend"]["seconds"], 3.0)
        self.assertAlmostEqual(files["a.blend"]["seconds"], 0.8)
        tasks = {t["attempt"]: t for t in summary["tasks"]}
        self.assertEqual(tasks["10_2"]["state"], "timeout")
        self.assertEqual(tasks["10_1"]["work_seconds"], 2.5)
        self.assertAlmostEqual(tasks["10_1"]["overhead_fraction"], (2.0 - 2.5) / 2.0)

    def test_never_started_and_all_good(self):
        self.attempt(0, "10_0", [rebind_record("/assets/a.blend"), rebind_record("/assets/d.blend")])
        self.attempt(1, "10_1", [rebind_record("/assets/b.blend"), rebind_record("/assets/e.blend")])
        records, summary = farm.merge(self.m, {("10", 2): {"state": "CANCELLED"}})
        self.assertEqual(records[2]["message"],
                         "not processed: its task (shard 2) never started (Slurm: CANCELLED)")
        self.assertIsNone(records[2]["task"])
        self.attempt(2, "10_2", [rebind_record("/assets/c.blend")])
        records, summary = farm.merge(self.m)
        self.assertEqual(summary["exit_status"], 0)
        self.assertEqual([r["task"] for r in records], ["10_0", "10_1", "10_2", "10_0", "10_1"])

    def test_resubmission_picks_dead_and_failing_shards(self):
        self.attempt(0, "10_0", [rebind_record("/assets/a.blend")], state="cancelled")
        self.attempt(1, "10_1", [rebind_record("/assets/b.blend"),
                                 rebind_record("/assets/e.blend", status="error", message="x")],
                     exit_status=1)
        states = {("10", 0): {"state": "CANCELLED"}, ("10", 1): {"state": "FAILED"},
                  ("10", 2): {"state": "PENDING"}}
        again, active, why = farm.shards_to_resubmit(self.m, states)
        self.assertEqual((again, active), ([0, 1], [2]))
        self.assertEqual(why[0], "task 10_0 cancelled")
        self.assertEqual(why[1], "1 failed: e.blend")
        self.assertEqual(farm.active_jobs(self.m, states), ["10"])
        states[("10", 2)] = {"state": "CANCELLED"}  # cancelled while it waited: never ran
        again, _, why = farm.shards_to_resubmit(self.m, states)
        self.assertEqual(again, [0, 1, 2])
        self.assertEqual(why[2], "never ran (CANCELLED)")

    def test_previous_reports_oldest_first(self):
        self.attempt(1, "12_1", [], started=300.0)
        self.attempt(1, "10_1", [], started=100.0)
        self.assertEqual(farm.previous_reports(self.m, 1), [
            os.path.join(self.out, "report.json"),
            farm.attempt_paths(self.out, self.m["run"], 1, "10_1")["records"],
            farm.attempt_paths(self.out, self.m["run"], 1, "12_1")["records"]])

    def test_html_summary(self):
        self.attempt(0, "10_0", [rebind_record("/assets/a.blend"),
                                 rebind_record("/assets/d.blend", status="error",
                                               message="<bad> & worse")])
        _, summary = farm.merge(self.m)
        path = farm.write_html(self.path("report.html"), summary)
        with open(path, encoding="utf-8") as f:
            text = f.read()
        self.assertIn("&lt;bad&gt; &amp; worse", text)
        self.assertNotIn("<bad>", text)
        self.assertIn("/assets/a.blend", text)
        self.assertIn('href="logs/%s/10_0.log"' % self.m["run"], text)  # relative to DIR
        self.assertIn("4 of 5 failed", text)  # b, c, e never ran, d failed
        self.assertEqual(text.count('<td class="error">ERROR</td>'), 4)
        slowest = text[text.index("<h2>Slowest"):text.index("<h2>Tasks")]
        self.assertIn("a.blend", slowest)
        self.assertNotIn("b.blend", slowest)  # never ran: no time to rank

    def test_manifest_round_trip_and_errors(self):
        os.makedirs(self.out)
        farm.write_manifest(self.m)
        self.assertEqual(farm.read_manifest(self.out), self.m)
        with self.assertRaisesRegex(farm.FarmError, "no farm run"):
            farm.read_manifest(self.path("elsewhere"))
        self.touch("out", "farm.json", text="{}")
        with self.assertRaisesRegex(farm.FarmError, "not a farm manifest"):
            farm.read_manifest(self.out)


class RegressionRecords(unittest.TestCase):
    def test_scene_records(self):
        summary = {"scenes": [
            {"name": "brow_furrow", "file": "", "seconds": 1.5, "passed": True, "error": "",
             "images": [{"frame": 1, "camera": "front", "passed": True, "message": "m"}],
             "geometry": [{"frame": 1, "object": "skin", "passed": True, "message": "m"}]},
            {"name": "asset_00", "file": "/a/asset_00.blend", "seconds": 0.5, "passed": False,
             "error": "", "images": [{"frame": 2, "camera": "front", "passed": False,
                                      "message": "9 pixels differ"}], "geometry": []}]}
        records = farm.regression_records(summary)
        self.assertEqual([(r["file"], r["scene"], r["status"]) for r in records],
                         [(None, "brow_furrow", "ok"), ("/a/asset_00.blend", "asset_00", "error")])
        self.assertEqual(records[1]["message"], "frame 2 camera front: 9 pixels differ")
        self.assertEqual((records[0]["checks"], records[1]["failed_checks"]), (2, 1))


class BindingState(Temp):
    def test_digest(self):
        a = batch.state_digest([("x", b"\x00\x01"), ("y", {"b": 1, "a": [1.5, None]})])
        same = batch.state_digest([("x", b"\x00\x01"), ("y", {"a": [1.5, None], "b": 1})])
        self.assertEqual(a, same)
        self.assertEqual(len(a), 64)
        # Framed by label and length: moving bytes from one part to the next changes it.
        self.assertNotEqual(batch.state_digest([("x", b"ab"), ("y", b"c")]),
                            batch.state_digest([("x", b"a"), ("y", b"bc")]))
        self.assertNotEqual(a, batch.state_digest([("x", b"\x00\x02"), ("y", {"b": 1})]))

    def test_previous_states_and_the_skip_rule(self):
        report = self.path("report.json")
        a, b = self.touch("a.blend"), self.touch("b.blend")
        batch.write_report(report, [
            rebind_record(a, state="s1"),
            rebind_record(b, status="error", message="bad", state="s2"),
            batch.record(b, None, None, error="saving failed"),
            rebind_record(self.path("c.blend"), status="skipped", state="s3")])
        previous = batch.read_previous_states([self.path("missing.json"), report])
        self.assertEqual(sorted(os.path.basename(k[0]) for k in previous), ["a.blend", "c.blend"])
        dest = self.touch("out", "a.blend")
        states = {("skin", "SubD Affector"): "s1"}
        earlier = batch.unchanged(a, states, previous, dest)
        self.assertEqual([r["state"] for r in earlier], ["s1"])
        self.assertIsNone(batch.unchanged(a, {("skin", "SubD Affector"): "s9"}, previous, dest))
        self.assertIsNone(batch.unchanged(a, states, previous, self.path("out", "gone.blend")))
        more = dict(states)
        more[("prop", "SubD Affector")] = "s1"  # a modifier the earlier run did not have
        self.assertIsNone(batch.unchanged(a, more, previous, dest))
        self.assertIsNone(batch.unchanged(a, {}, previous, dest))
        self.assertIsNotNone(batch.unchanged(a, states, previous, None))  # a dry run
        skipped = batch.skipped_record(a, earlier[0], "s1")
        self.assertEqual((skipped["status"], skipped["vertices_bound"], skipped["state"]),
                         ("skipped", 100, "s1"))
        self.assertEqual(batch.summary([rebind_record(a), skipped]),
                         "1 rebound, 0 failed, 1 skipped (unchanged)")
        self.assertEqual(batch.exit_status([skipped]), 0)
        self.touch("broken.json", text="{not json")
        with self.assertRaisesRegex(ValueError, "broken.json"):
            batch.read_previous_states([self.path("broken.json")])

    def test_records_without_state_keep_their_fields(self):
        self.assertNotIn("state", batch.record("a", "o", "m"))
        self.assertEqual(batch.record("a", "o", "m", state="d")["state"], "d")

    def test_stray_temp_files_are_the_atomic_saves(self):
        dest = self.path("o [1]", "a.blend")
        os.makedirs(os.path.dirname(dest))
        strays = [batch.temp_path(dest, "12-ab"), batch.temp_path(dest, "13-cd") + "@"]
        for path in strays + [self.path("o [1]", "b.blend"),
                              batch.temp_path(self.path("o [1]", "b.blend"), "1")]:
            with open(path, "w") as f:
                f.write("x")
        self.assertEqual(batch.stray_temp_files(dest), sorted(strays))

    def test_force_needs_skip_unchanged(self):
        with self.assertRaises(SystemExit) as cm, open(os.devnull, "w") as null:
            stderr, sys.stderr = sys.stderr, null
            try:
                batch.parse_args(["--files", "a.blend", "--force"])
            finally:
                sys.stderr = stderr
        self.assertEqual(cm.exception.code, 2)


FAKE_BLENDER = """#!%s
# Stands in for Blender running ptf_rebind.py: writes the report and timings of the files it is
# given; FAKE_MODE=crash dies of SIGSEGV after the first file.
import json, os, signal, sys, time
time.sleep(0.2)  # Blender's start-up, before the script's first line
started = time.time()
args = sys.argv[sys.argv.index("--") + 1:]
files = []
for arg in args[args.index("--files") + 1:]:
    if arg.startswith("--"):
        break
    files.append(arg)
report, timings = args[args.index("--report") + 1], args[args.index("--timings") + 1]
records, entries = [], []
for path in files:
    records.append({"file": path, "object": "skin", "modifier": "SubD Affector",
                    "vertices_bound": 10, "seconds": 0.5, "status": "ok", "message": "",
                    "state": "s"})
    entries.append({"file": path, "open_seconds": 0.1, "work_seconds": 0.5,
                    "save_seconds": 0.2})
    for name, data in ((report, records), (timings, {"started": started, "files": entries})):
        with open(name, "w") as f:
            json.dump(data, f)
    if os.environ.get("FAKE_MODE") == "crash":
        os.kill(os.getpid(), signal.SIGSEGV)
"""


class TaskWithoutSlurm(Temp):
    """run-task --shard and merge, with a stand-in for Blender."""

    def setUp(self):
        super().setUp()
        self.blender = self.touch("fake_blender", text=FAKE_BLENDER % sys.executable)
        os.chmod(self.blender, 0o755)
        self.out = self.path("out")
        os.makedirs(self.out)
        self.m = farm.new_manifest("rebind", self.out, units("a", "b", "c"), 3, self.blender,
                                   sys.executable, SCRIPTS, ["--objects", "*"], {"extra": []})
        farm.write_manifest(self.m)

    def farm(self, *args, mode=""):
        env = dict(os.environ, PATH="/nonexistent", FAKE_MODE=mode)
        env.pop("SLURM_ARRAY_TASK_ID", None)
        return subprocess.run([sys.executable, FARM] + list(args), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, universal_newlines=True, env=env,
                              timeout=60)

    def test_a_task_and_its_merge(self):
        stray = batch.temp_path(os.path.join(self.out, "blend", "b.blend"), "99-dead")
        self.touch("out", "blend", os.path.basename(stray))
        run = self.farm("run-task", self.out, "--shard", "0")
        self.assertEqual(run.returncode, 0, run.stderr)
        self.assertFalse(os.path.exists(stray), "a killed save's temporary file is cleaned up")
        (task,) = farm.load_attempts(self.m)
        self.assertEqual((task["state"], task["exit_status"], task["shard"]), ("finished", 0, 0))
        self.assertEqual(len(task["records"]), 3)
        self.assertGreaterEqual(task["startup_seconds"], 0.2)  # the stand-in's start-up
        self.assertLess(task["startup_seconds"], task["blender_seconds"])
        run = self.farm("merge", self.out)
        self.assertEqual(run.returncode, 0, run.stderr)
        records = batch_records(self.out)
        self.assertEqual([r["task"] for r in records], [task["attempt"]] * 3)
        with open(os.path.join(self.out, "summary.json")) as f:
            self.assertEqual(json.load(f)["totals"]["ok"], 3)

    def test_blender_dying_is_a_crash(self):
        run = self.farm("run-task", self.out, "--shard", "0", mode="crash")
        self.assertEqual(run.returncode, 1)
        (task,) = farm.load_attempts(self.m)
        self.assertEqual((task["state"], task["signal"]), ("crashed", 11))
        run = self.farm("merge", self.out)
        self.assertEqual(run.returncode, 1)
        records = batch_records(self.out)
        self.assertEqual([r["status"] for r in records], ["ok", "error", "error"])
        self.assertIn("Blender died (signal 11)", records[1]["message"])

    def test_no_blender_on_the_node(self):
        os.remove(self.blender)
        run = self.farm("run-task", self.out, "--shard", "0")
        self.assertEqual(run.returncode, 1)
        (task,) = farm.load_attempts(self.m)
        self.assertEqual(task["state"], "crashed")
        self.farm("merge", self.out)
        self.assertIn("could not start", batch_records(self.out)[0]["message"])

    def test_outside_slurm_without_a_shard_is_a_usage_error(self):
        run = self.farm("run-task", self.out)
        self.assertEqual(run.returncode, 2)
        self.assertIn("--shard", run.stderr)
        run = self.farm("run-task", self.out, "--shard", "7")
        self.assertEqual(run.returncode, 2)


def batch_records(out_dir):
    with open(os.path.join(out_dir, "report.json")) as f:
        return json.load(f)


class CommandLine(Temp):
    """ptf_farm.py as a pipeline calls it; dry runs need neither Slurm nor Blender (a stand-in
    executable takes Blender's place)."""

    def run_farm(self, *args):
        env = dict(os.environ, PATH="/nonexistent")  # no sbatch: a dry run must not need it
        return subprocess.run([sys.executable, FARM] + list(args), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, universal_newlines=True, env=env,
                              timeout=60)

    def setUp(self):
        super().setUp()
        self.files = [self.touch("assets", "%s.blend" % n) for n in "abcde"]
        self.out = self.path("out")

    def test_dry_run_prints_scripts_and_commands(self):
        run = self.run_farm("submit", "rebind", "--out-dir", self.out, "--files-per-task", "2",
                            "--max-parallel", "2", "--partition", "p1", "--time", "10:00",
                            "--sbatch-option=--qos=q", "--blender", sys.executable,
                            "--dry-run", self.path("assets", "*.blend"), "--",
                            "--modifiers", "SubD*", "--force")
        self.assertEqual(run.returncode, 0, run.stderr)
        out = run.stdout
        for line in ("#SBATCH --array=0-2%2", "#SBATCH --partition=p1", "#SBATCH --time=10:00",
                     "#SBATCH --qos=q", "#SBATCH --dependency=afterany:<array job id>"):
            self.assertIn(line + "\n", out)
        tasks = [line for line in out.splitlines() if line.startswith("# task ")]
        self.assertEqual(len(tasks), 3)
        self.assertIn("--files %s %s " % (self.files[0], self.files[3]), tasks[0])
        self.assertIn("--output-dir %s/blend" % self.out, tasks[0])
        self.assertIn("--modifiers 'SubD*' --force", tasks[0])
        self.assertFalse(os.path.exists(self.out), "a dry run writes nothing")
        run = self.run_farm("submit", "rebind", "--out-dir", self.out, "--blender", sys.executable,
                            "--dry-run", *self.files)
        self.assertEqual(run.returncode, 0, run.stderr)
        self.assertIn("files per task: 50 (the default)", run.stderr)  # no Slurm to ask
        self.assertIn("#SBATCH --array=0\n", run.stdout)

    def test_usage_errors_exit_2(self):
        blender = ["--blender", sys.executable]
        for args, says in (
                (["rebind", "--out-dir", self.out] + blender, "no .blend files"),
                (["rebind", "--out-dir", self.out, self.path("x*.blend")] + blender,
                 "matches no file"),
                (["rebind", "--out-dir", self.out, self.files[0]] + blender
                 + ["--", "--report", "r.json"], "--report is the farm's"),
                (["rebind", "--out-dir", self.out, self.files[0]] + blender
                 + ["--", "--shard", "0/2"], "--shard is the farm's"),
                (["rebind", "--out-dir", self.out, self.files[0], "--files-per-task", "0"]
                 + blender, "at least 1"),
                (["rebind", self.files[0]] + blender, "--out-dir"),
                (["rebind", "--out-dir", self.out, self.files[0], "--blender",
                  self.path("no-blender")], "not an executable"),
                (["render", "--out-dir", self.out, self.files[0]] + blender, "invalid choice"),
                (["rebind", "--out-dir", self.out, self.files[0]] + blender + ["--", "--objects"],
                 "expected one argument")):
            run = self.run_farm("submit", *args)
            self.assertEqual(run.returncode, 2, (args, run.stderr))
            self.assertIn(says, run.stderr, args)
        other = self.touch("elsewhere", "a.blend")
        run = self.run_farm("submit", "rebind", "--out-dir", self.out, self.files[0], other,
                            "--dry-run", *blender)
        self.assertEqual(run.returncode, 2)
        self.assertIn("would both be saved as", run.stderr)  # ptf_rebind.py's own check
        run = self.run_farm("frobnicate")
        self.assertEqual(run.returncode, 2)
        self.assertIn("unknown command", run.stderr)
        run = self.run_farm("status", self.path("nothing-here"))
        self.assertEqual(run.returncode, 2)
        self.assertIn("no farm run", run.stderr)

    def test_without_slurm_submit_says_so(self):
        run = self.run_farm("submit", "rebind", "--out-dir", self.out, self.files[0],
                            "--blender", sys.executable)
        self.assertEqual(run.returncode, 3, run.stderr)
        self.assertIn("sbatch not found", run.stderr)
        self.assertEqual(run.stdout, "")


if __name__ == "__main__":
    unittest.main()
