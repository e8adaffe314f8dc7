"""The farm (scripts/ptf_farm.py) on a real single-node Slurm cluster: munged, slurmctld and slurmd
started here by scripts/slurm_local.sh in a state directory and stopped afterwards in every case.
Against it, with asset files built here (scripts/ptf_farm_assets.py):

- 12 small files, one broken, rebound by an array job: the broken file's task reports it (and
  Slurm marks that task FAILED), the others finish, the merged report says so, exit status 1;
  the skip rule: a second run skips every file whose binding state is unchanged (outputs left
  byte for byte), rebinds the one whose cage was edited, and --force rebinds them all;
- a task cancelled with scancel half-way through its shard: inputs intact byte for byte, the
  merged report names what was not processed, resubmit-failed runs only that shard again, skips
  what the cancelled task had finished, and every file ends rebound (nothing lost);
- a regression-render array whose merged HTML report is the single-machine run's, byte for byte.

    blender -b --factory-startup --python-exit-code 1 --python tests/farm/test_farm.py

Environment: PTF_PYTHON, the Python 3 that runs ptf_farm.py and its tasks (default python3);
PTF_FARM_TEST_DIR, where the cluster's state directory goes (default: a temporary folder); a
cluster left there by a killed earlier run is stopped first.
"""
import glob
import hashlib
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time

import bpy

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tests", "blender"))
sys.path.insert(0, os.path.join(REPO, "scripts"))
import ptf_testing as T  # noqa: E402
import ptf_farm_assets as assets  # noqa: E402

SLURM_LOCAL = os.path.join(REPO, "scripts", "slurm_local.sh")
FARM = os.path.join(REPO, "scripts", "ptf_farm.py")
REGRESSION = os.path.join(REPO, "scripts", "ptf_regression.py")
REFERENCES = os.path.join(REPO, "tests", "regression", "references")
PYTHON = os.environ.get("PTF_PYTHON") or shutil.which("python3")
BLENDER = bpy.app.binary_path
TIMEOUT = 300

#: The test's scratch folder (set by main).
SCRATCH = None


def farm(*args, check_ids=True):
    """Runs ptf_farm.py; returns the finished process (stdout, stderr as text)."""
    run = subprocess.run([PYTHON, FARM] + [str(a) for a in args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, universal_newlines=True, timeout=TIMEOUT)
    print("$ ptf_farm.py %s -> %d\n%s%s" % (" ".join(map(str, args[:3])), run.returncode,
                                            run.stdout[-2000:], run.stderr[-3000:]), flush=True)
    return run


def submit(*args):
    return farm("submit", *args[:1], "--blender", BLENDER, "--python", PYTHON, "--poll", "0.5",
                *args[1:])


def job_ids(run):
    """The array and merge job ids a submission printed on stdout."""
    ids = run.stdout.split()
    assert len(ids) == 2 and all(i.isdigit() for i in ids), run.stdout
    return ids


def sha256(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def hashes(folder):
    return {name: sha256(os.path.join(folder, name)) for name in sorted(os.listdir(folder))}


def read_json(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def wait_until(test, what, timeout=TIMEOUT, every=0.1):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = test()
        if value:
            return value
        time.sleep(every)
    raise AssertionError("timed out after %d s waiting for %s" % (timeout, what))


def status(out):
    run = farm("status", out, "--json")
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


def by_file(records):
    return {os.path.basename(r["file"]): r for r in records}


def shard_of(name, names, shards):
    """The shard a file goes to: its position among the sorted files, modulo the shards."""
    return sorted(names).index(name) % shards


class Cluster:
    """scripts/slurm_local.sh start / stop on one state directory."""

    def __init__(self, state_dir):
        self.dir = state_dir

    def start(self):
        run = subprocess.run([SLURM_LOCAL, "start", self.dir], stdout=subprocess.PIPE,
                             universal_newlines=True, timeout=TIMEOUT)
        assert run.returncode == 0, "slurm_local.sh start failed"
        exports = {}
        for line in run.stdout.splitlines():
            m = re.fullmatch(r"export ([A-Z_]+)=(.*)", line)
            assert m, "slurm_local.sh start printed a line that is not an export: %r" % line
            exports[m.group(1)] = shlex.split(m.group(2))[0]
        assert "SLURM_CONF" in exports, run.stdout
        os.environ.update(exports)
        return run.stdout

    def stop(self):
        subprocess.run([SLURM_LOCAL, "stop", self.dir], timeout=TIMEOUT)

    def processes(self):
        """(pid, command line) of the processes of the cluster: the ones whose command line
        names its state directory (the daemons) or that hold a file in it open (job step
        daemons hold slurmd's log)."""
        found = []
        for proc in glob.glob("/proc/[0-9]*"):
            try:
                with open(os.path.join(proc, "cmdline"), "rb") as f:
                    text = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
                fds = [os.readlink(fd) for fd in glob.glob(os.path.join(proc, "fd", "*"))]
            except OSError:
                continue
            if "slurm_local.sh" in text or proc == "/proc/%d" % os.getpid():
                continue
            if self.dir in text or any(fd.startswith(self.dir + "/") for fd in fds):
                found.append((proc[len("/proc/"):], text))
        return found


class LocalCluster(T.unittest.TestCase):
    def test_start_again_reuses_it(self):
        again = CLUSTER.start()
        self.assertIn("export SLURM_CONF=", again)
        names = {text.split()[0] for _, text in CLUSTER.processes()}
        self.assertLessEqual({"munged", "slurmctld", "slurmd"}, names, CLUSTER.processes())
        run = subprocess.run(["sinfo", "-h", "-o", "%T %c"], stdout=subprocess.PIPE,
                             universal_newlines=True, timeout=60)
        state, cpus = run.stdout.split()
        self.assertEqual(state, "idle")
        # By default a task per CPU when there are fewer than 50 files per CPU.
        inputs = os.path.join(SCRATCH, "auto_inputs")
        files = [os.path.join(inputs, "f%02d.blend" % i) for i in range(5)]
        os.makedirs(inputs)
        for path in files:
            with open(path, "w") as f:
                f.write("x")
        run = submit("rebind", "--out-dir", os.path.join(SCRATCH, "auto"), "--dry-run", *files)
        self.assertEqual(run.returncode, 0)
        shards = -(-len(files) // -(-len(files) // int(cpus)))
        self.assertIn("#SBATCH --array=0-%d\n" % (shards - 1), run.stdout)
        self.assertIn("%s task slots in the partition" % cpus, run.stderr)


class RebindBrokenFileAndSkip(T.unittest.TestCase):
    """12 small files (11 assets and a truncated one) in 4 tasks of 3, two at a time."""

    @classmethod
    def setUpClass(cls):
        cls.inputs = os.path.join(SCRATCH, "rebind_inputs")
        cls.files = assets.write_assets(cls.inputs, 11, truncated=["broken"])
        cls.names = [os.path.basename(p) for p in cls.files]
        cls.good = [n for n in cls.names if n != "broken.blend"]
        cls.input_hashes = hashes(cls.inputs)
        cls.out = os.path.join(SCRATCH, "rebind")
        cls.first = None  # the first run's report

    def run_farm(self, *work):
        return submit("rebind", "--out-dir", self.out, "--files-per-task", 3, "--max-parallel", 2,
                      "--wait", os.path.join(self.inputs, "*.blend"), *work)

    def assert_output_bound(self, name, vertices):
        bpy.ops.wm.open_mainfile(filepath=os.path.join(self.out, "blend", name))
        mod = bpy.data.objects["skin"].modifiers["SubD Affector"]
        self.assertTrue(mod.is_bound, name)
        self.assertEqual((mod.bound_vertex_count, mod.error), (vertices, ""), name)

    def test_1_broken_file_reported_the_others_done(self):
        run = self.run_farm()
        self.assertEqual(run.returncode, 1, "exit status 1: a file failed")
        array, merge = job_ids(run)
        self.assertEqual(len(self.files), 12)
        records = read_json(os.path.join(self.out, "report.json"))
        self.assertEqual(len(records), 12)
        got = by_file(records)
        broken = got["broken.blend"]
        self.assertEqual((broken["status"], broken["object"], broken["vertices_bound"]),
                         ("error", None, 0))
        self.assertIn("broken.blend", broken["message"])
        self.assertEqual(broken["task"], "%s_%d" % (array, shard_of("broken.blend", self.names, 4)))
        for name in self.good:
            rec = got[name]
            self.assertEqual((rec["status"], rec["vertices_bound"], rec["message"]),
                             ("ok", assets.skin_vertex_count(24), ""), name)
            self.assertRegex(rec["state"], r"^[0-9a-f]{64}$")
            self.assertEqual(rec["task"], "%s_%d" % (array, shard_of(name, self.names, 4)))
        summary = read_json(os.path.join(self.out, "summary.json"))
        self.assertEqual(summary["merge_job"], merge)
        self.assertEqual(summary["exit_status"], 1)
        t = summary["totals"]
        self.assertEqual((t["units"], t["ok"], t["failed"], t["not_processed"], t["tasks"]),
                         (12, 11, 1, 0, 4))
        self.assertEqual(t["vertices_bound"], 11 * assets.skin_vertex_count(24))
        # The broken file's task failed in Slurm's eyes too; the other tasks completed.
        shards = {s["shard"]: s for s in status(self.out)["shards"]}
        bad = shard_of("broken.blend", self.names, 4)
        self.assertEqual(shards[bad]["slurm"], "FAILED")
        self.assertEqual({shards[i]["slurm"] for i in shards if i != bad}, {"COMPLETED"})
        self.assertEqual(sum(s["done"] for s in shards.values()), 12)
        with open(os.path.join(self.out, "report.html"), encoding="utf-8") as f:
            html = f.read()
        self.assertIn("1 of 12 failed", html)
        self.assertIn(broken["file"], html)
        # Only the good files were saved, into DIR/blend; the inputs are as they were.
        self.assertEqual(sorted(os.listdir(os.path.join(self.out, "blend"))), self.good)
        self.assertEqual(hashes(self.inputs), self.input_hashes)
        self.assert_output_bound("asset_00.blend", assets.skin_vertex_count(24))
        type(self).first = got
        type(self).first_outputs = hashes(os.path.join(self.out, "blend"))

    def test_2_unchanged_files_are_skipped_unless_forced(self):
        self.assertIsNotNone(self.first, "needs the first run")
        # A cage change in one asset: only that file is rebound. The cage has shape keys, so its
        # rest shape is the Basis key's (what Edit Mode changes); the bind sees that one.
        edited = os.path.join(self.inputs, "asset_03.blend")
        bpy.ops.wm.open_mainfile(filepath=edited)
        cage = bpy.data.objects["cage"]
        cage.data.shape_keys.key_blocks["Basis"].data[0].co.x -= 0.25
        cage.data.vertices[0].co.x -= 0.25
        cage.data.update()
        bpy.ops.wm.save_as_mainfile(filepath=edited)
        run = self.run_farm()
        self.assertEqual(run.returncode, 1)  # the broken file is still broken
        got = by_file(read_json(os.path.join(self.out, "report.json")))
        outputs = hashes(os.path.join(self.out, "blend"))
        self.assertEqual(got["asset_03.blend"]["status"], "ok")
        self.assertNotEqual(got["asset_03.blend"]["state"], self.first["asset_03.blend"]["state"])
        self.assertNotEqual(outputs["asset_03.blend"], self.first_outputs["asset_03.blend"])
        for name in self.good:
            if name == "asset_03.blend":
                continue
            self.assertEqual(got[name]["status"], "skipped", name)
            self.assertEqual(got[name]["state"], self.first[name]["state"], name)
            self.assertEqual(got[name]["vertices_bound"], assets.skin_vertex_count(24))
            self.assertEqual(outputs[name], self.first_outputs[name], name)  # left alone
        t = read_json(os.path.join(self.out, "summary.json"))["totals"]
        self.assertEqual((t["ok"], t["skipped"], t["failed"]), (1, 10, 1))
        self.assert_output_bound("asset_03.blend", assets.skin_vertex_count(24))
        # --force rebinds every file all the same.
        run = self.run_farm("--", "--force")
        self.assertEqual(run.returncode, 1)
        got = by_file(read_json(os.path.join(self.out, "report.json")))
        self.assertEqual({got[n]["status"] for n in self.good}, {"ok"})
        self.assertEqual(got["asset_05.blend"]["state"], self.first["asset_05.blend"]["state"])


class CancelAndResubmit(T.unittest.TestCase):
    """12 files of 46k-vertex skins on the torso cage in 2 tasks of 6, one at a time; the first
    task is cancelled with scancel after its first file."""

    def test_cancelled_task_recovered_with_nothing_lost(self):
        inputs = os.path.join(SCRATCH, "cancel_inputs")
        assets.write_assets(inputs, 12, cage="body", levels=3, prefix="body")
        before = hashes(inputs)
        out = os.path.join(SCRATCH, "cancel")
        run = submit("rebind", "--out-dir", out, "--files-per-task", 6, "--max-parallel", 1,
                     os.path.join(inputs, "*.blend"))
        self.assertEqual(run.returncode, 0)
        array, merge = job_ids(run)

        def first_records():
            found = glob.glob(os.path.join(out, "tasks", "*", "shard-0000.%s_0.records.json"
                                           % array))
            return found and read_json(found[0])
        wait_until(first_records, "the first task's first record", every=0.05)
        subprocess.run(["scancel", "%s_0" % array], check=True, timeout=60)
        wait_until(lambda: os.path.exists(os.path.join(out, "summary.json")) and read_json(
            os.path.join(out, "summary.json")).get("merge_job") == merge, "the merge job")

        task = read_json(glob.glob(os.path.join(out, "tasks", "*", "shard-0000.%s_0.task.json"
                                                % array))[0])
        self.assertEqual(task["state"], "cancelled")
        done_before = {os.path.basename(r["file"]) for r in read_json(
            glob.glob(os.path.join(out, "tasks", "*", "shard-0000.%s_0.records.json" % array))[0])
            if r["status"] == "ok"}
        self.assertTrue(1 <= len(done_before) < 6,
                        "cancelled mid-run: %d of 6 files done" % len(done_before))
        shards = {s["shard"]: s for s in status(out)["shards"]}
        self.assertEqual((shards[0]["slurm"], shards[0]["state"]), ("CANCELLED", "cancelled"))
        self.assertEqual((shards[1]["slurm"], shards[1]["done"]), ("COMPLETED", 6))
        summary = read_json(os.path.join(out, "summary.json"))
        self.assertEqual(summary["exit_status"], 1)
        self.assertEqual(summary["totals"]["not_processed"], 6 - len(done_before))
        missing = [f for f in summary["files"] if not f["processed"]]
        self.assertTrue(all("task %s_0 ended CANCELLED" % array in f["errors"][0]
                            for f in missing), missing)
        self.assertEqual(hashes(inputs), before, "a cancelled task changed an input")

        run = farm("resubmit-failed", out, "--wait", "--poll", "0.5")
        self.assertEqual(run.returncode, 0, "every file rebound after the resubmission")
        self.assertIn("shard 0: task %s_0 cancelled" % array, run.stderr)
        again, _ = job_ids(run)
        self.assertNotEqual(again, array)
        summary = read_json(os.path.join(out, "summary.json"))
        t = summary["totals"]
        self.assertEqual((t["units"], t["failed"], t["not_processed"]), (12, 0, 0))
        records = by_file(read_json(os.path.join(out, "report.json")))
        for name, rec in records.items():
            shard = shard_of(name, list(records), 2)
            if shard == 1:
                self.assertEqual((rec["status"], rec["task"]), ("ok", "%s_1" % array), name)
            elif name in done_before:  # finished before the cancel: not done twice
                self.assertEqual((rec["status"], rec["task"]), ("skipped", "%s_0" % again), name)
            else:
                self.assertEqual((rec["status"], rec["task"]), ("ok", "%s_0" % again), name)
        self.assertEqual(hashes(inputs), before)
        blend = os.path.join(out, "blend")
        self.assertEqual(sorted(os.listdir(blend)), sorted(before))  # no temporary files left
        vertices = records["body_00.blend"]["vertices_bound"]
        self.assertGreater(vertices, 40000)
        for name in (sorted(done_before)[0], sorted(set(before) - done_before)[0]):
            bpy.ops.wm.open_mainfile(filepath=os.path.join(blend, name))
            mod = bpy.data.objects["skin"].modifiers["SubD Affector"]
            self.assertEqual((mod.is_bound, mod.bound_vertex_count, mod.error),
                             (True, vertices, ""), name)
        run = farm("resubmit-failed", out)
        self.assertEqual((run.returncode, run.stdout), (0, ""))
        self.assertIn("nothing to resubmit", run.stderr)


class RegressionArray(T.unittest.TestCase):
    """Two built-in scenes and two asset scene files, in 2 tasks of 2."""

    def test_merged_html_is_the_single_machine_report(self):
        inputs = os.path.join(SCRATCH, "regression_inputs")
        files = assets.write_assets(inputs, 2)
        references = os.path.join(SCRATCH, "references")
        shutil.copytree(REFERENCES, references)

        def regression(*args):
            run = subprocess.run([BLENDER, "-b", "--factory-startup", "--python", REGRESSION,
                                  "--"] + list(args), stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, universal_newlines=True,
                                 timeout=TIMEOUT)
            print(run.stdout[-2000:])
            return run.returncode
        # The asset scenes' references, made here (the built-in scenes' are the committed ones).
        self.assertEqual(regression("--out", os.path.join(SCRATCH, "update"), "--references",
                                    references, "--update", "--files", *files), 0)
        single = os.path.join(SCRATCH, "single")
        work = ["--only", "brow_furrow", "ngon_pyramid", "--references", references]
        expected = regression("--out", single, "--files", *files, *work)
        out = os.path.join(SCRATCH, "regression")
        run = submit("regression", "--out-dir", out, "--files-per-task", 2, "--wait", *files,
                     "--", *work)
        self.assertEqual(run.returncode, expected)
        array, _ = job_ids(run)
        with open(os.path.join(single, "report.html"), encoding="utf-8") as f:
            single_html = f.read()
        with open(os.path.join(out, "regression", "report.html"), encoding="utf-8") as f:
            self.assertEqual(f.read(), single_html)
        self.assertEqual(hashes(os.path.join(out, "regression", "images")),
                         hashes(os.path.join(single, "images")))
        records = read_json(os.path.join(out, "report.json"))
        self.assertEqual([(r["scene"], r["task"]) for r in records], [
            ("brow_furrow", "%s_0" % array), ("ngon_pyramid", "%s_1" % array),
            ("asset_00", "%s_0" % array), ("asset_01", "%s_1" % array)])
        self.assertEqual([r["file"] for r in records[2:]], files)
        single_summary = read_json(os.path.join(single, "summary.json"))
        self.assertEqual([r["status"] == "ok" for r in records],
                         [s["passed"] for s in single_summary["scenes"]])
        with open(os.path.join(out, "report.html"), encoding="utf-8") as f:
            self.assertIn('href="regression/report.html"', f.read())


CLUSTER = None


def main():
    global SCRATCH, CLUSTER
    state = os.environ.get("PTF_FARM_TEST_DIR") or tempfile.mkdtemp(prefix="ptf_farm_slurm_")
    os.makedirs(state, exist_ok=True)
    CLUSTER = Cluster(os.path.join(os.path.abspath(state), "slurm"))
    CLUSTER.stop()  # a cluster a killed earlier run left behind
    SCRATCH = tempfile.mkdtemp(prefix="ptf_farm_test_")
    failed = False
    try:
        CLUSTER.start()
        T.run([LocalCluster, RebindBrokenFileAndSkip, CancelAndResubmit, RegressionArray])
    except SystemExit as e:  # T.run exits 1 when a test failed
        failed = bool(e.code)
    finally:
        CLUSTER.stop()
        left = CLUSTER.processes()
        if left:
            print("FAIL: slurm_local.sh stop left processes running: %s" % left)
            failed = True
        shutil.rmtree(SCRATCH, ignore_errors=True)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
