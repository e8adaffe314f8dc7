#!/usr/bin/env python3
"""Batch rebinding and regression renders as Slurm array jobs (plain Python, no bpy).

    ptf_farm.py submit rebind|regression --out-dir DIR [--files-per-task K] [--max-parallel P]
        [--wait] [--dry-run] [--file-list LIST] [--blender PATH] [--partition P] [--account A]
        [--time T] [--mem M] [--cpus-per-task C] [--sbatch-option OPT ...] [FILES ...]
        [-- WORK OPTIONS ... FILES ...]
    ptf_farm.py status DIR [--json]
    ptf_farm.py resubmit-failed DIR [--max-parallel P] [--wait] [--dry-run] [Slurm options]
    ptf_farm.py merge DIR          (what the merge job runs; by hand after a lost merge)
    ptf_farm.py run-task DIR       (what each array task runs; --shard I runs one outside Slurm)

`submit` sorts the .blend files (arguments, globs such as 'shots/**/*.blend', or --file-list
files of one path or glob per line) into shards of K (the way ptf_rebind.py --shard I/N splits
them), submits one array job with one task per shard (`sbatch --array=0-N%P`) and a merge job
after it (`--dependency=afterany:ARRAY`), and prints the two job ids on stdout ("ARRAY MERGE").
Each task runs the patched Blender in background mode on its shard and writes its own report;
the merge job writes DIR/report.json (ptf_rebind.py's records, each with its Slurm "task"),
DIR/report.html and DIR/summary.json. Work options after `--`: for rebind ptf_rebind.py's
(--objects, --modifiers, --in-place, --force); rebound files go to DIR/blend/ unless
--in-place; a file whose binding state is the one DIR/report.json recorded for it is skipped
unless --force. For regression ptf_regression.py's (--only, --references, --update,
--override-frame-type, --frames); FILES are regression scenes saved as .blend files, and
without FILES or --only every built-in scene runs; the merged render report is
DIR/regression/report.html.

`status` shows each shard's Slurm state (sacct, or scontrol show job where the cluster has no
accounting database) and the reports written so far. `resubmit-failed` submits again only the
shards whose files failed or whose task died (cancelled, timed out, killed, crashed, never
started). --dry-run prints the sbatch scripts and each task's command and submits nothing.

Exit status: 0 when submitted (with --wait: when every file or scene succeeded), 1 when any
failed (--wait, merge), 2 on a usage error (also: DIR still has jobs queued or running), 3 when
Slurm could not be reached or refused a job.
"""
import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import time

SCRIPTS = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(SCRIPTS)
sys.path.insert(0, SCRIPTS)
from ptframes_tools import batch, farm  # noqa: E402

FARM_SCRIPT = os.path.abspath(__file__)
DEFAULT_BLENDER = (os.environ.get("PTF_BLENDER")
                   or os.path.join(REPO, "build", "blender", "bin", "blender"))
DEFAULT_REFERENCES = os.path.join(REPO, "tests", "regression", "references")
#: Files per task by default: measured on the local cluster (README, "Farm"), Blender's start-up
#: and quit (about 2 s) stay under 10 % of a task from 46 files of 46k-vertex skins on the
#: benchmarks' torso cage. submit takes fewer when that would leave CPUs of the partition idle.
TARGET_FILES_PER_TASK = 50

USAGE_ERROR, SLURM_ERROR = 2, 3


def say(text):
    """Progress, on stderr (stdout carries what scripts read: job ids, status, scripts)."""
    print("[farm] %s" % text, file=sys.stderr, flush=True)


class SlurmError(Exception):
    """Slurm could not be reached or refused a request (the message says which)."""


class Slurm:
    """The Slurm commands the farm uses: sbatch, sacct, scontrol."""

    def run(self, command, check=True):
        try:
            proc = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  universal_newlines=True, timeout=120)
        except FileNotFoundError:
            raise SlurmError("%s not found: install Slurm's clients, or start the local "
                             "cluster: eval \"$(scripts/slurm_local.sh start)\"" % command[0])
        except subprocess.TimeoutExpired:
            raise SlurmError("%s did not answer in 120 s" % " ".join(command[:2]))
        if check and proc.returncode != 0:
            raise SlurmError("%s failed: %s" % (" ".join(command[:2]),
                                                (proc.stderr or proc.stdout).strip()))
        return proc

    def submit(self, script):
        """Submits an sbatch script file; returns the job id."""
        proc = self.run(["sbatch", "--parsable", script])
        try:
            return farm.parse_sbatch_id(proc.stdout)
        except ValueError as e:
            raise SlurmError(str(e))

    def states(self, jobs):
        """({(job id, task index or None): state}, where from) of jobs and their array tasks:
        sacct where the cluster keeps accounting (slurmdbd), and scontrol show job for the jobs
        sacct does not know (no accounting database, as on the local cluster, or not recorded
        yet; the controller keeps ended jobs for MinJobAge)."""
        jobs = sorted(set(jobs), key=int)
        if not jobs:
            return {}, "no jobs"
        states, sources, errors = {}, [], []
        proc = self.run(["sacct", "-n", "-P", "-X", "-j", ",".join(jobs),
                         "-o", "JobID,State,ExitCode,Elapsed,NodeList"], check=False)
        if proc.returncode == 0 and "disabled" not in proc.stdout + proc.stderr:
            states = farm.parse_sacct(proc.stdout)
            sources.append("sacct")
        known = {job for job, _ in states}
        for job in jobs:
            if job in known:
                continue
            proc = self.run(["scontrol", "show", "job", "-o", job], check=False)
            if proc.returncode == 0:
                states.update(farm.parse_scontrol_jobs(proc.stdout))
                if "scontrol show job" not in sources:
                    sources.append("scontrol show job")
            elif "Invalid job id" not in proc.stderr:  # not an unknown job: no answer at all
                errors.append((proc.stderr or proc.stdout).strip().splitlines()[-1:])
        if sources:
            return states, " + ".join(sources)
        if errors and errors[0]:
            return states, "nowhere: Slurm did not answer (%s)" % errors[0][0]
        return states, "nowhere: Slurm no longer knows these jobs"

    def cpus(self, partition=None):
        """CPUs of the partition (the default one when None), None when Slurm cannot say."""
        command = ["sinfo", "-h", "-o", "%C"] + (["-p", partition] if partition else [])
        try:
            proc = self.run(command, check=False)
        except SlurmError:
            return None
        totals = [int(line.split("/")[-1]) for line in proc.stdout.split()
                  if re.fullmatch(r"\d+/\d+/\d+/\d+", line)]
        return sum(totals) if proc.returncode == 0 and totals else None

    def max_array_size(self):
        """The cluster's MaxArraySize (task indices must be smaller), None when unknown."""
        try:
            proc = self.run(["scontrol", "show", "config"], check=False)
        except SlurmError:
            return None
        for line in proc.stdout.splitlines():
            name, _, value = line.partition("=")
            if name.strip() == "MaxArraySize" and value.strip().isdigit():
                return int(value.strip())
        return None


def job_ids(manifest):
    ids = []
    for submission in manifest["submissions"]:
        ids += [submission["array_job"], submission["merge_job"]]
    return ids


def slurm_states(slurm, manifest, quiet=False):
    """Slurm's states of the manifest's jobs ({} with a note when Slurm cannot be asked)."""
    try:
        return slurm.states(job_ids(manifest))
    except SlurmError as e:
        if not quiet:
            say("%s: going by the reports alone" % e)
        return {}, "unavailable"


# --- command-line parsing -------------------------------------------------------------------

def positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a whole number" % text)
    if value < 1:
        raise argparse.ArgumentTypeError("must be at least 1, not %d" % value)
    return value


def add_slurm_options(parser, defaults):
    """Options passed through to sbatch, and how to run the submission. defaults: False for
    resubmit-failed (only what is given overrides the run's own)."""
    slurm = parser.add_argument_group("Slurm (passed through to sbatch)")
    slurm.add_argument("--partition", help="sbatch --partition")
    slurm.add_argument("--account", help="sbatch --account")
    slurm.add_argument("--time", help="sbatch --time, per task (e.g. 30:00)")
    slurm.add_argument("--mem", help="sbatch --mem, per task (e.g. 4G)")
    slurm.add_argument("--cpus-per-task", type=positive_int, default=1 if defaults else None,
                       help="CPUs per task; Blender runs with as many threads (default 1)")
    slurm.add_argument("--sbatch-option", action="append", default=[], metavar="OPT",
                       help="any other sbatch option, e.g. --sbatch-option=--qos=nightly "
                            "(repeatable)")
    slurm.add_argument("--max-parallel", type=positive_int, metavar="P",
                       help="at most P tasks at once (sbatch --array=...%%P)")
    parser.add_argument("--wait", action="store_true",
                        help="block until the merge job ends; exit 0 when everything succeeded, "
                             "1 when anything failed")
    parser.add_argument("--poll", type=float, default=5.0, metavar="SECONDS",
                        help="with --wait: how often to ask Slurm (default 5)")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the sbatch scripts and each task's command, submit nothing")


def slurm_options(args, base=None):
    """The manifest's "slurm" from the options (over `base`, a run's own, for resubmission)."""
    options = dict(base or {})
    for name in ("partition", "account", "time", "mem", "cpus_per_task", "max_parallel"):
        value = getattr(args, name)
        if value is not None:
            options[name] = value
    if args.sbatch_option:
        options["extra"] = list(args.sbatch_option)
    options.setdefault("extra", [])
    return options


def submit_parser():
    parser = argparse.ArgumentParser(
        prog="ptf_farm.py submit",
        usage="ptf_farm.py submit rebind|regression --out-dir DIR [options] [FILES ...] "
              "[-- WORK OPTIONS ... FILES ...]",
        description="Submits a rebind or regression run as one Slurm array job (one task per "
                    "shard of --files-per-task units) and a merge job after it; prints their "
                    "ids. Work options after --: ptf_rebind.py's or ptf_regression.py's.")
    parser.add_argument("work", choices=farm.WORKS, help="what the tasks do")
    parser.add_argument("files", nargs="*", metavar="FILES",
                        help=".blend files or glob patterns (quote them: the farm expands ** too)")
    parser.add_argument("--out-dir", required=True, metavar="DIR",
                        help="the run's folder: reports, logs, rebound files (DIR/blend)")
    parser.add_argument("--files-per-task", type=positive_int, metavar="K",
                        help="units per task: Blender starts once per task (default: %d, or "
                             "fewer so that every CPU of the partition gets a task)"
                             % TARGET_FILES_PER_TASK)
    parser.add_argument("--file-list", action="append", default=[], metavar="LIST",
                        help="a file of .blend paths or globs, one a line (repeatable)")
    parser.add_argument("--blender", default=DEFAULT_BLENDER,
                        help="the patched Blender, at the same path on every node (default: "
                             "$PTF_BLENDER, else build/blender/bin/blender)")
    parser.add_argument("--python", default=sys.executable,
                        help="the Python 3 the tasks run this script with (default: this one)")
    add_slurm_options(parser, defaults=True)
    return parser


#: ptf_rebind.py options the farm sets itself, and why.
FARM_REBIND_OPTIONS = {
    "output": "with many files the farm saves into DIR/blend (or give --in-place)",
    "output_dir": "rebound files go to DIR/blend (or give --in-place)",
    "report": "the farm writes each task's report and merges them into DIR/report.json",
    "shard": "the farm makes the shards (--files-per-task)",
    "skip_unchanged": "the farm skips what DIR/report.json records as unchanged (--force to "
                      "rebind everything)",
    "timings": "the farm records each task's timings",
}


def rebind_work(work_argv, error):
    """(normalised ptf_rebind.py options, files named among them) of the work options."""
    parser = batch.build_parser()
    parser.prog = "ptf_farm.py submit rebind ... --"
    parser.usage = "ptf_farm.py submit rebind --out-dir DIR ... -- [ptf_rebind.py options] FILES"
    parser.add_argument("paths", nargs="*", help=argparse.SUPPRESS)
    ns = parser.parse_intermixed_args(work_argv)
    for name, why in FARM_REBIND_OPTIONS.items():
        value = getattr(ns, name)
        if value not in (None, False, [], batch.ALL):
            error("--%s is the farm's: %s" % (name.replace("_", "-"), why))
    options = ["--objects", ns.objects, "--modifiers", ns.modifiers]
    options += ["--in-place"] if ns.in_place else []
    options += ["--force"] if ns.force else []
    return options, list(ns.files or []) + ns.paths


def list_scenes(blender):
    """The built-in regression scenes, from the patched Blender (ptf_regression.py --list)."""
    command = [blender, "-b", "--factory-startup", "--python",
               os.path.join(SCRIPTS, "ptf_regression.py"), "--", "--list"]
    proc = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          universal_newlines=True, timeout=300)
    names = [line[len("scene: "):].strip() for line in proc.stdout.splitlines()
             if line.startswith("scene: ")]
    if proc.returncode != 0 or not names:
        raise SlurmError("%s could not list the regression scenes:\n%s"
                         % (blender, proc.stdout[-2000:]))
    return names


def regression_work(work_argv, paths, blender, error):
    """(normalised ptf_regression.py options, units) of the work options and the scene files."""
    from ptframes_tools import frame_types, regression_compare as compare
    names = list_scenes(blender)
    parser = compare.build_parser(names, tuple(frame_types.FRAME_TYPES), None,
                                  DEFAULT_REFERENCES)
    parser.prog = "ptf_farm.py submit regression ... --"
    parser.add_argument("paths", nargs="*", help=argparse.SUPPRESS)
    ns = parser.parse_intermixed_args(work_argv)
    if ns.out is not None:
        error("--out is the farm's: renders go into DIR/tasks, merged into DIR/regression")
    if ns.list:
        error("--list: run ptf_regression.py --list itself")
    more, problems = farm.expand_inputs(ns.paths + (ns.files or []))
    if problems:
        error("; ".join(problems))
    ns.files = paths + more or None
    compare.check_args(parser, ns, names)
    scenes = [name for name in names if name in ns.only] if ns.only else (
        [] if ns.files else names)
    options = ["--references", os.path.abspath(ns.references)]
    options += ["--update"] if ns.update else []
    options += ["--override-frame-type", ns.override_frame_type] if ns.override_frame_type else []
    options += ["--frames"] + [str(f) for f in ns.frames] if ns.frames else []
    return options, farm.regression_units(scenes, ns.file_scenes)


def split_work(argv):
    """(the farm's arguments, the work's arguments after the first --)."""
    if "--" in argv:
        at = argv.index("--")
        return argv[:at], argv[at + 1:]
    return argv, []


# --- submitting -----------------------------------------------------------------------------

def script_paths(manifest, number):
    folder = farm.run_folder(manifest["out_dir"], "jobs", manifest["run"])
    return (os.path.join(folder, "array-%d.sh" % number),
            os.path.join(folder, "merge-%d.sh" % number))


def print_dry_run(manifest, shards):
    """The scripts a submission would submit, and what each of its tasks would run."""
    array_path, merge_path = script_paths(manifest, len(manifest["submissions"]) + 1)
    print("# --- %s" % array_path)
    print(farm.array_script(manifest, FARM_SCRIPT, shards), end="")
    print("# --- %s" % merge_path)
    print(farm.merge_script(manifest, FARM_SCRIPT, "<array job id>"), end="")
    print("# --- what each task runs (ptf_farm.py run-task, SLURM_ARRAY_TASK_ID = shard):")
    cpus = int(manifest["slurm"].get("cpus_per_task") or 1)
    for shard in shards:
        paths = farm.attempt_paths(manifest["out_dir"], manifest["run"], shard,
                                   "<array job id>_%d" % shard)
        previous = [os.path.join(manifest["out_dir"], "report.json")]
        command = farm.blender_command(manifest, farm.shard_units(manifest, shard), paths, cpus,
                                       previous if manifest["work"] == "rebind" else ())
        print("# task %d: %s" % (shard, farm.shell_line(command)))


def submit_shards(slurm, manifest, shards, kind):
    """Writes the scripts of a new submission of `shards`, submits the array and the merge job
    after it, records the submission in the manifest; returns (array id, merge id)."""
    number = len(manifest["submissions"]) + 1
    array_path, merge_path = script_paths(manifest, number)
    for kind_folder in ("jobs", "logs", "tasks"):
        os.makedirs(farm.run_folder(manifest["out_dir"], kind_folder, manifest["run"]),
                    exist_ok=True)
    write_text(array_path, farm.array_script(manifest, FARM_SCRIPT, shards))
    farm.write_manifest(manifest)  # the tasks read it: before they can start
    array_job = slurm.submit(array_path)
    write_text(merge_path, farm.merge_script(manifest, FARM_SCRIPT, array_job))
    try:
        merge_job = slurm.submit(merge_path)
    except SlurmError as e:
        raise SlurmError("%s (array job %s runs all the same: merge by hand with ptf_farm.py "
                         "merge %s once it ends)" % (e, array_job, manifest["out_dir"]))
    manifest["submissions"].append({"number": number, "kind": kind, "array_job": array_job,
                                    "merge_job": merge_job, "shards": sorted(shards),
                                    "submitted": time.time(), "slurm": manifest["slurm"]})
    farm.write_manifest(manifest)
    return array_job, merge_job


def write_text(path, text):
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
    batch.atomic_save(path, write)


def check_array_size(slurm, shards, error):
    limit = slurm.max_array_size()
    if limit is not None and max(shards) >= limit:
        error("%d tasks, but this cluster's MaxArraySize is %d (task indices must be below it): "
              "raise --files-per-task" % (max(shards) + 1, limit))


def wait_for_merge(slurm, out_dir, merge_job, poll):
    """Blocks until the merge job has ended; returns the run's exit status from DIR/summary.json
    (1 when the merge job ended without writing it)."""
    say("waiting for merge job %s (Ctrl-C stops waiting, not the jobs)" % merge_job)
    try:
        while True:
            states, _ = slurm.states([merge_job])
            state = states.get((merge_job, None))
            if state is None or state["state"] not in farm.ACTIVE_STATES:
                break
            time.sleep(poll)
    except KeyboardInterrupt:
        say("stopped waiting; the jobs go on: ptf_farm.py status %s" % out_dir)
        return 130
    summary = read_summary(out_dir)
    if summary is None or summary.get("merge_job") != merge_job:
        say("merge job %s ended (%s) without writing %s/summary.json: see its log in %s/logs"
            % (merge_job, state["state"] if state else "unknown to Slurm", out_dir, out_dir))
        return 1
    say(summary_line(summary))
    return summary["exit_status"]


def read_summary(out_dir):
    try:
        with open(os.path.join(out_dir, "summary.json"), encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def summary_line(summary):
    t = summary["totals"]
    line = "%s: %d of %d ok, %d failed" % (os.path.join(summary["out_dir"], "report.html"),
                                           t["ok"], t["units"], t["failed"])
    if t["skipped"]:
        line += ", %d skipped (unchanged)" % t["skipped"]
    if t["not_processed"]:
        line += " (%d not processed)" % t["not_processed"]
    return line


def auto_files_per_task(count, args):
    """The default files per task: TARGET_FILES_PER_TASK, or fewer when the partition has more
    task slots (CPUs / CPUs per task) than that would make tasks: a task for every slot."""
    cpus = Slurm().cpus(args.partition)
    slots = (cpus or 0) // args.cpus_per_task
    chosen = TARGET_FILES_PER_TASK
    if slots:
        chosen = max(1, min(TARGET_FILES_PER_TASK, math.ceil(count / slots)))
    say("files per task: %d (%s)" % (chosen, "%d task slots in the partition" % slots if slots
                                     else "the default"))
    return chosen


def cmd_submit(argv):
    farm_argv, work_argv = split_work(argv)
    parser = submit_parser()
    args = parser.parse_intermixed_args(farm_argv)
    out_dir = os.path.abspath(args.out_dir)
    if not (os.path.isfile(args.blender) and os.access(args.blender, os.X_OK)):
        parser.error("--blender %s is not an executable file (build it: scripts/build_blender.sh)"
                     % args.blender)
    if args.work == "rebind":
        work_args, work_paths = rebind_work(work_argv, parser.error)
    else:
        work_args, work_paths = [], []
    paths, problems = farm.expand_inputs(args.files + (work_paths if args.work == "rebind"
                                                       else []), args.file_list)
    if problems:
        parser.error("; ".join(problems))
    if args.work == "rebind":
        if not paths:
            parser.error("no .blend files given (arguments, globs or --file-list)")
        check = work_args + ["--files"] + paths + ["--report", os.path.join(out_dir, "x.json"),
                                                   "--skip-unchanged",
                                                   os.path.join(out_dir, "report.json")]
        if "--in-place" not in work_args:
            check += ["--output-dir", farm.blend_dir(out_dir)]
        batch.parse_args(check)  # ptf_rebind.py's own checks (usage errors exit 2)
        units = farm.rebind_units(paths)
    else:
        try:
            work_args, units = regression_work(work_argv, paths, args.blender, parser.error)
        except SlurmError as e:
            say(str(e))
            return SLURM_ERROR
        if not units:
            parser.error("nothing to render")
    files_per_task = args.files_per_task or auto_files_per_task(len(units), args)
    manifest = farm.new_manifest(args.work, out_dir, units, files_per_task,
                                 os.path.abspath(args.blender), os.path.abspath(args.python),
                                 SCRIPTS, work_args, slurm_options(args))
    shards = list(range(manifest["shard_count"]))
    if args.dry_run:
        print_dry_run(manifest, shards)
        return 0
    slurm = Slurm()
    if os.path.exists(farm.manifest_path(out_dir)):
        try:
            earlier = farm.read_manifest(out_dir)
        except farm.FarmError as e:
            parser.error("%s (remove it, or choose another --out-dir)" % e)
        busy = farm.active_jobs(earlier, slurm_states(slurm, earlier)[0])
        if busy:
            parser.error("%s still has jobs queued or running (%s): wait for them, or scancel "
                         "them" % (out_dir, ", ".join(busy)))
    try:
        check_array_size(slurm, shards, parser.error)
        os.makedirs(out_dir, exist_ok=True)
        array_job, merge_job = submit_shards(slurm, manifest, shards, "submit")
    except SlurmError as e:
        say(str(e))
        return SLURM_ERROR
    say("%s: %d unit(s) in %d task(s), array job %s, merge job %s -> %s"
        % (args.work, len(units), len(shards), array_job, merge_job,
           os.path.join(out_dir, "report.html")))
    return print_jobs_and_wait(slurm, out_dir, array_job, merge_job, args)


def print_jobs_and_wait(slurm, out_dir, array_job, merge_job, args):
    """Prints the two job ids (what pipelines read) and, with --wait, waits for the merge job."""
    print(array_job, merge_job, flush=True)
    if args.wait:
        return wait_for_merge(slurm, out_dir, merge_job, args.poll)
    return 0


def cmd_resubmit(argv):
    parser = argparse.ArgumentParser(
        prog="ptf_farm.py resubmit-failed",
        description="Submits again only the shards of DIR whose files failed or whose task died "
                    "(and a merge job after them); prints the two job ids. Slurm options given "
                    "here replace the run's (e.g. a longer --time after a timeout).")
    parser.add_argument("out_dir", metavar="DIR")
    add_slurm_options(parser, defaults=False)
    args = parser.parse_args(argv)
    out_dir = os.path.abspath(args.out_dir)
    slurm = Slurm()
    try:
        manifest = farm.read_manifest(out_dir)
        states, _ = slurm_states(slurm, manifest) if not args.dry_run else ({}, "")
        again, active, why = farm.shards_to_resubmit(manifest, states)
        if active:
            say("%d shard(s) still queued or running, left alone: %s"
                % (len(active), farm.array_spec(active)))
        if not again:
            say("nothing to resubmit in %s" % out_dir)
            return 0
        for shard in again:
            say("shard %d: %s" % (shard, why[shard]))
        manifest["slurm"] = slurm_options(args, manifest["slurm"])
        if args.dry_run:
            print_dry_run(manifest, again)
            return 0
        check_array_size(slurm, again, parser.error)
        array_job, merge_job = submit_shards(slurm, manifest, again, "resubmit-failed")
    except farm.FarmError as e:
        parser.error(str(e))
    except SlurmError as e:
        say(str(e))
        return SLURM_ERROR
    say("resubmitted %d shard(s) as array job %s, merge job %s" % (len(again), array_job,
                                                                   merge_job))
    return print_jobs_and_wait(slurm, out_dir, array_job, merge_job, args)


# --- status ---------------------------------------------------------------------------------

def cmd_status(argv):
    parser = argparse.ArgumentParser(
        prog="ptf_farm.py status",
        description="Each shard's Slurm state and progress, from Slurm and the reports so far.")
    parser.add_argument("out_dir", metavar="DIR")
    parser.add_argument("--json", action="store_true", help="print it as JSON")
    args = parser.parse_args(argv)
    out_dir = os.path.abspath(args.out_dir)
    try:
        manifest = farm.read_manifest(out_dir)
    except farm.FarmError as e:
        parser.error(str(e))
    states, source = slurm_states(Slurm(), manifest)
    _, live = farm.merge(manifest, states)
    shards = []
    latest = {}
    for task in live["tasks"]:
        latest[task["shard"]] = task
    for shard in range(manifest["shard_count"]):
        files = [f for f in live["files"] if f["shard"] == shard]
        reported = [f for f in files if f["processed"]]
        task = latest.get(shard)
        shards.append({
            "shard": shard, "slurm": farm.latest_slurm_state(manifest, shard, states) or None,
            "task": task["attempt"] if task else None, "state": task["state"] if task else None,
            "units": len(files), "done": len(reported),
            "failed": sum(f["status"] == "error" for f in reported)})
    merged = read_summary(out_dir)
    merged = merged if merged and merged.get("run") == manifest["run"] else None
    jobs = [{"number": s["number"], "kind": s["kind"], "array_job": s["array_job"],
             "merge_job": s["merge_job"], "shards": farm.array_spec(s["shards"]),
             "merge_state": (states.get((s["merge_job"], None)) or {}).get("state")}
            for s in manifest["submissions"]]
    if args.json:
        print(json.dumps({"out_dir": out_dir, "work": manifest["work"], "run": manifest["run"],
                          "slurm_source": source, "submissions": jobs, "shards": shards,
                          "totals": live["totals"],
                          "merged_report": os.path.join(out_dir, "report.json") if merged
                          else None}, indent=2))
        return 0
    t = live["totals"]
    print("%s: %s run %s, %d unit(s) in %d shard(s); Slurm states from %s"
          % (out_dir, manifest["work"], manifest["run"], t["units"], manifest["shard_count"],
             source))
    for job in jobs:
        state = job["merge_state"] or "unknown to Slurm"
        if merged and merged.get("merge_job") == job["merge_job"] and state == "FAILED":
            state += " (it exits 1 when a unit failed: %d did)" % merged["totals"]["failed"]
        print("  submission %d (%s): array job %s (shards %s), merge job %s: %s"
              % (job["number"], job["kind"], job["array_job"], job["shards"], job["merge_job"],
                 state))
    print("%-6s %-12s %-14s %-12s %9s %7s" % ("shard", "slurm", "task", "state", "done", "failed"))
    for s in shards:
        print("%-6d %-12s %-14s %-12s %4d/%-4d %7d" % (
            s["shard"], s["slurm"] or "-", s["task"] or "-", s["state"] or "-", s["done"],
            s["units"], s["failed"]))
    done = t["units"] - t["not_processed"]
    print("%d of %d done: %d ok, %d failed, %d skipped (unchanged)%s"
          % (done, t["units"], t["ok"], t["failed"] - t["not_processed"], t["skipped"],
             "; %.1f units/min" % t["units_per_minute"] if t["units_per_minute"] else ""))
    if merged:
        print("merged report: %s (merge job %s)" % (os.path.join(out_dir, "report.html"),
                                                    merged.get("merge_job") or "run by hand"))
    else:
        print("merged report: not yet")
    return 0


# --- inside the jobs ------------------------------------------------------------------------

def cmd_run_task(argv):
    parser = argparse.ArgumentParser(
        prog="ptf_farm.py run-task",
        description="One task of a run (what the array job runs): the patched Blender on the "
                    "shard of SLURM_ARRAY_TASK_ID, or of --shard outside Slurm.")
    parser.add_argument("out_dir", metavar="DIR")
    parser.add_argument("--shard", type=int, help="run this shard here, outside Slurm")
    args = parser.parse_args(argv)
    out_dir = os.path.abspath(args.out_dir)
    try:
        manifest = farm.read_manifest(out_dir)
    except farm.FarmError as e:
        parser.error(str(e))
    if args.shard is not None:
        shard, attempt = args.shard, "local%d_%d" % (int(time.time()), args.shard)
    elif os.environ.get("SLURM_ARRAY_TASK_ID", "").isdigit():
        shard = int(os.environ["SLURM_ARRAY_TASK_ID"])
        attempt = "%s_%d" % (os.environ.get("SLURM_ARRAY_JOB_ID", "0"), shard)
    else:
        parser.error("not inside a Slurm array task: give --shard I")
    if not 0 <= shard < manifest["shard_count"]:
        parser.error("shard %d: the run has shards 0 to %d" % (shard, manifest["shard_count"] - 1))
    units = farm.shard_units(manifest, shard)
    paths = farm.attempt_paths(out_dir, manifest["run"], shard, attempt)
    os.makedirs(os.path.dirname(paths["task"]), exist_ok=True)
    threads = int(os.environ.get("SLURM_CPUS_PER_TASK", "0") or 0)
    rebind = manifest["work"] == "rebind"
    previous = farm.previous_reports(manifest, shard) if rebind else []
    command = farm.blender_command(manifest, units, paths, threads, previous)
    if rebind:
        # Saves this shard's tasks killed half-way left behind (no other task writes these).
        for dest in farm.destinations(manifest, units):
            for stray in batch.stray_temp_files(dest):
                say("removing %s (a save that never finished)" % stray)
                os.remove(stray)
    task = farm.new_attempt(manifest, shard, attempt, units, command)
    batch.write_json(paths["task"], task)
    say("task %s: shard %d, %d unit(s): %s" % (attempt, shard, len(units), farm.shell_line(command)))

    child, stopped = [], []

    def stop(signum, _frame):
        # Slurm signals every process of the task; outside Slurm pass it on to Blender.
        stopped.append(signum)
        if child and child[0].poll() is None:
            child[0].send_signal(signum)
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)

    spawned = time.time()
    try:
        child.append(subprocess.Popen(command))
    except OSError as e:  # no Blender at that path on this node, say
        task.update({"state": "crashed", "ended": time.time(),
                     "error": "could not start %s on %s: %s" % (command[0], task["host"], e)})
        batch.write_json(paths["task"], task)
        say(task["error"])
        return 1
    status = child[0].wait()
    ended = time.time()
    timings = farm._read_json(paths["timings"]) if rebind else None
    task.update({
        "state": "cancelled" if stopped else "crashed" if status < 0 else "finished",
        "ended": ended, "exit_status": status if status >= 0 else None,
        "signal": -status if status < 0 else (stopped[0] if stopped else None),
        "blender_seconds": round(ended - spawned, 4),
        "startup_seconds": (round(timings["started"] - spawned, 4)
                            if isinstance(timings, dict) and timings.get("started") else None)})
    batch.write_json(paths["task"], task)
    say("task %s %s (Blender exit %s) in %.1f s" % (attempt, task["state"], status,
                                                    ended - spawned))
    if stopped:
        return 128 + stopped[0]
    return 0 if status == 0 else 1


def cmd_merge(argv):
    parser = argparse.ArgumentParser(
        prog="ptf_farm.py merge",
        description="Merges DIR's task reports into DIR/report.json, report.html and "
                    "summary.json (what the merge job runs); exit 1 when anything failed.")
    parser.add_argument("out_dir", metavar="DIR")
    args = parser.parse_args(argv)
    out_dir = os.path.abspath(args.out_dir)
    try:
        manifest = farm.read_manifest(out_dir)
    except farm.FarmError as e:
        parser.error(str(e))
    states, _ = slurm_states(Slurm(), manifest, quiet=True)
    records, summary = farm.merge(manifest, states)
    if manifest["work"] == "regression":
        regression = farm.merge_regression(manifest)
        if regression:
            say("regression report: %s" % regression)
    batch.write_json(os.path.join(out_dir, "report.json"), records)
    farm.write_html(os.path.join(out_dir, "report.html"), summary)
    batch.write_json(os.path.join(out_dir, "summary.json"), summary)  # last: --wait reads it
    say(summary_line(summary))
    return summary["exit_status"]


COMMANDS = {"submit": cmd_submit, "status": cmd_status, "resubmit-failed": cmd_resubmit,
            "run-task": cmd_run_task, "merge": cmd_merge}


def main(argv):
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        print(__doc__.strip(), file=sys.stdout if argv and argv[0] in ("-h", "--help")
              else sys.stderr)
        if argv and argv[0] not in ("-h", "--help"):
            print("ptf_farm.py: error: unknown command %r (%s)" % (argv[0], ", ".join(COMMANDS)),
                  file=sys.stderr)
        return 0 if argv and argv[0] in ("-h", "--help") else USAGE_ERROR
    return COMMANDS[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
