"""The farm (scripts/ptf_farm.py): batch rebinding and regression renders as Slurm array jobs,
everything but running Slurm and Blender (plain Python, no bpy; tests/scripts/test_farm.py).

A farm run has an output folder DIR:

    DIR/farm.json                    the manifest: the work, its options, the units (files or
                                     scenes) in order, the shard count, every submission's job ids
    DIR/jobs/RUN/array-N.sh, merge-N.sh   the sbatch scripts of submission N
    DIR/logs/RUN/JOB_TASK.log        each task's console (Blender's), merge-JOB.log the merge's
    DIR/tasks/RUN/shard-S.ATTEMPT.task.json      what task attempt ATTEMPT (the Slurm task id,
                                                 JOB_TASK) of shard S did: state, exit, times
    DIR/tasks/RUN/shard-S.ATTEMPT.records.json   its ptf_rebind.py --report (rewritten as files
                                                 finish), .timings.json its --timings
    DIR/tasks/RUN/shard-S.ATTEMPT.regression/    its ptf_regression.py --out
    DIR/blend/                       rebound files (ptf_rebind.py --output-dir DIR/blend)
    DIR/report.json, DIR/report.html the merged records (each with its "task") and the summary
    DIR/summary.json                 totals, tasks, slowest files, exit status, the merge job's id
    DIR/regression/                  regression: the merged report.html, summary.json, images/

Units are split into shards as ptf_rebind.py --shard I/N splits files (batch.select_shard: every
N-th unit from I), so task I of the array runs exactly what `ptf_rebind.py --files ALL --shard
I/N` would. RUN is one `submit`; `resubmit-failed` adds submissions (new attempts of some shards)
to the same run, and the merge takes, for every unit, the records of the latest attempt that has
any (so a shard cancelled half-way and run again loses nothing).
"""
import glob
import html
import json
import math
import os
import re
import shlex
import shutil
import socket
import time

from . import batch

FORMAT = 1
WORKS = ("rebind", "regression")

#: Slurm job states of a job or task that has not ended yet.
ACTIVE_STATES = frozenset({
    "PENDING", "RUNNING", "CONFIGURING", "COMPLETING", "REQUEUED", "REQUEUE_FED", "REQUEUE_HOLD",
    "RESIZING", "SUSPENDED", "STAGE_OUT", "SIGNALING", "RESV_DEL_HOLD", "STOPPED"})

SLOWEST = 10


class FarmError(Exception):
    """A problem with an output folder or its manifest (the message says which)."""


# --- inputs ---------------------------------------------------------------------------------

def read_list_file(path):
    """The entries of a list file: one path or glob per line, blank lines and lines starting
    with # left out, relative entries taken from the list file's folder."""
    folder = os.path.dirname(os.path.abspath(path))
    with open(path, encoding="utf-8") as f:
        lines = [line.strip() for line in f]
    return [line if os.path.isabs(line) else os.path.join(folder, line)
            for line in lines if line and not line.startswith("#")]


def expand_inputs(items, list_files=()):
    """(paths, problems) of the farm's inputs: every item a path or a glob pattern (** matches
    folders recursively), plus the entries of the list files. A pattern matching nothing, a
    path that does not exist and an unreadable list file are problems (one line each)."""
    entries, problems = list(items), []
    for path in list_files:
        try:
            entries += read_list_file(path)
        except OSError as e:
            problems.append("cannot read the list file %s: %s" % (path, e.strerror or e))
    paths = []
    for entry in entries:
        if glob.has_magic(entry):
            found = sorted(p for p in glob.glob(entry, recursive=True) if os.path.isfile(p))
            if not found:
                problems.append("%s matches no file" % entry)
            paths += found
        elif os.path.isfile(entry):
            paths.append(entry)
        else:
            problems.append("%s: no such file" % entry)
    return paths, problems


def rebind_units(files):
    """The units of a rebind: one per file (sorted, duplicates removed, as ptf_rebind.py)."""
    return [{"file": path, "scene": None} for path in batch.unique_sorted_files(files)]


def regression_units(scene_names, file_scenes):
    """The units of a regression run, in the order ptf_regression.py reports them: the built-in
    scenes, then (scene name, path) of every scene file."""
    return ([{"file": None, "scene": name} for name in scene_names]
            + [{"file": path, "scene": name} for name, path in file_scenes])


def unit_key(unit):
    """What identifies a unit in records: a file's real path, or a built-in scene's name."""
    return os.path.realpath(unit["file"]) if unit["file"] else "scene:" + unit["scene"]


def unit_label(unit):
    return unit["file"] or "scene %s" % unit["scene"]


# --- shards ---------------------------------------------------------------------------------

def shard_count(unit_count, files_per_task):
    """Tasks needed for `unit_count` units at `files_per_task` each (at least one)."""
    return max(1, math.ceil(unit_count / files_per_task))


def shard_units(manifest, index):
    """The units of shard `index` (batch.select_shard: every N-th unit from `index`)."""
    return batch.select_shard(manifest["units"], batch.Shard(index, manifest["shard_count"]))


def array_spec(indices, max_parallel=None):
    """sbatch's --array value for task indices: ranges joined by commas, %P when throttled."""
    indices = sorted(set(indices))
    parts, start = [], None
    for i, index in enumerate(indices):
        if start is None:
            start = index
        if i + 1 == len(indices) or indices[i + 1] != index + 1:
            parts.append(str(start) if start == index else "%d-%d" % (start, index))
            start = None
    return ",".join(parts) + ("%%%d" % max_parallel if max_parallel else "")


def parse_array_indices(text):
    """Task indices of an --array value or a Slurm array task list ("0-3,7%2", "[2-5%2]")."""
    text = text.strip().strip("[]").split("%")[0]
    indices = []
    for part in filter(None, text.split(",")):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?(?::(\d+))?", part)
        if m is None:
            raise ValueError("%r is not a task index list" % text)
        first, last, step = int(m.group(1)), int(m.group(2) or m.group(1)), int(m.group(3) or 1)
        indices += range(first, last + 1, step)
    return indices


# --- the manifest ---------------------------------------------------------------------------

def manifest_path(out_dir):
    return os.path.join(out_dir, "farm.json")


def new_manifest(work, out_dir, units, files_per_task, blender, python, scripts, work_args,
                 slurm_options):
    """A new run's manifest (see the module docstring); no submission yet."""
    return {
        "format": FORMAT,
        "work": work,
        "run": time.strftime("%Y%m%d-%H%M%S") + "-%04x" % (os.getpid() & 0xFFFF),
        "created": time.time(),
        "out_dir": out_dir,
        "blender": blender,
        "python": python,
        "scripts": scripts,
        "work_args": list(work_args),
        "units": units,
        "files_per_task": files_per_task,
        "shard_count": shard_count(len(units), files_per_task),
        "slurm": dict(slurm_options),
        "submissions": [],
    }


def read_manifest(out_dir):
    """The manifest of an output folder; FarmError when there is none or it is not one."""
    path = manifest_path(out_dir)
    try:
        with open(path, encoding="utf-8") as f:
            manifest = json.load(f)
    except FileNotFoundError:
        raise FarmError("%s has no farm run (no %s): submit one first" % (out_dir, path))
    except (OSError, ValueError) as e:
        raise FarmError("cannot read %s: %s" % (path, e))
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise FarmError("%s is not a farm manifest of format %d" % (path, FORMAT))
    return manifest


def write_manifest(manifest):
    return batch.write_json(manifest_path(manifest["out_dir"]), manifest)


def run_folder(out_dir, kind, run):
    """DIR/KIND/RUN (KIND: tasks, logs or jobs)."""
    return os.path.join(out_dir, kind, run)


def attempt_paths(out_dir, run, shard, attempt):
    """The files of one task attempt (see the module docstring)."""
    base = os.path.join(run_folder(out_dir, "tasks", run), "shard-%04d.%s" % (shard, attempt))
    return {"task": base + ".task.json", "records": base + ".records.json",
            "timings": base + ".timings.json", "regression": base + ".regression"}


def blend_dir(out_dir):
    """Where rebound files go unless --in-place."""
    return os.path.join(out_dir, "blend")


def in_place(manifest):
    return "--in-place" in manifest["work_args"]


def destinations(manifest, units):
    """Where the rebind of `units` saves each file (the files themselves with --in-place)."""
    if in_place(manifest):
        return [unit["file"] for unit in units]
    folder = blend_dir(manifest["out_dir"])
    return [os.path.join(folder, os.path.basename(unit["file"])) for unit in units]


# --- what a task runs -----------------------------------------------------------------------

def blender_command(manifest, units, paths, threads=0, previous_reports=()):
    """The patched Blender's command line for one task attempt on `units` (its shard): rebind
    with ptf_rebind.py --files, regression with ptf_regression.py --only / --files, each writing
    its own report to `paths` (attempt_paths). threads > 0 limits Blender to the task's CPUs.
    previous_reports: the rebind's --skip-unchanged reports, oldest first."""
    scripts = manifest["scripts"]
    command = [manifest["blender"], "-b", "--factory-startup"]
    if threads > 0:
        command += ["-t", str(threads)]
    if manifest["work"] == "rebind":
        command += ["--python", os.path.join(scripts, "ptf_rebind.py"), "--",
                    "--files"] + [unit["file"] for unit in units]
        if not in_place(manifest):
            command += ["--output-dir", blend_dir(manifest["out_dir"])]
        command += ["--report", paths["records"], "--timings", paths["timings"]]
        for report in previous_reports:
            command += ["--skip-unchanged", report]
    else:
        command += ["--python", os.path.join(scripts, "ptf_regression.py"), "--",
                    "--out", paths["regression"]]
        scenes = [unit["scene"] for unit in units if not unit["file"]]
        files = [unit["file"] for unit in units if unit["file"]]
        if scenes:
            command += ["--only"] + scenes
        if files:
            command += ["--files"] + files
    return command + list(manifest["work_args"])


def shell_line(command):
    return " ".join(shlex.quote(part) for part in command)


def sbatch_lines(manifest, job_name, output, extra_lines=()):
    """#SBATCH lines: job name, console file, the pass-through options of the manifest's
    "slurm" (partition, account, time, mem, cpus per task, any extra sbatch options)."""
    slurm = manifest["slurm"]
    lines = ["#SBATCH --job-name=%s" % job_name, "#SBATCH --output=%s" % shlex.quote(output)]
    lines += list(extra_lines)
    for option in ("partition", "account", "time", "mem"):
        if slurm.get(option):
            lines.append("#SBATCH --%s=%s" % (option, shlex.quote(str(slurm[option]))))
    for option in slurm.get("extra", []):
        lines.append("#SBATCH %s" % option)
    return lines


def array_script(manifest, farm_script, indices):
    """The array job's sbatch script for task indices `indices` (one task per shard)."""
    out_dir, run = manifest["out_dir"], manifest["run"]
    count, units = manifest["shard_count"], len(manifest["units"])
    cpus = int(manifest["slurm"].get("cpus_per_task") or 1)
    job = "ptf-%s" % manifest["work"]
    lines = ["#!/bin/bash",
             "# ptframes farm: %s, run %s: %d unit(s) in %d shard(s) of up to %d; this job runs "
             "shard(s) %s." % (manifest["work"], run, units, count, manifest["files_per_task"],
                               array_spec(indices)),
             "# Each task runs ptf_farm.py run-task, which runs the patched Blender in background",
             "# mode on the task's shard (units listed in %s) and writes its own" % manifest_path(out_dir),
             "# report into %s (the command: ptf_farm.py submit --dry-run)."
             % run_folder(out_dir, "tasks", run)]
    lines += sbatch_lines(manifest, job, os.path.join(run_folder(out_dir, "logs", run), "%A_%a.log"),
                          ["#SBATCH --array=%s" % array_spec(indices,
                                                             manifest["slurm"].get("max_parallel")),
                           "#SBATCH --cpus-per-task=%d" % cpus])
    lines += ["exec %s" % shell_line([manifest["python"], farm_script, "run-task", out_dir])]
    return "\n".join(lines) + "\n"


def merge_script(manifest, farm_script, array_job):
    """The merge job's sbatch script: after every task of `array_job` ended, however it ended."""
    out_dir, run = manifest["out_dir"], manifest["run"]
    lines = ["#!/bin/bash",
             "# ptframes farm: merges the task reports of run %s into %s/report.json," % (run, out_dir),
             "# report.html and summary.json once every task of job %s has ended." % array_job]
    lines += sbatch_lines(manifest, "ptf-%s-merge" % manifest["work"],
                          os.path.join(run_folder(out_dir, "logs", run), "merge-%j.log"),
                          ["#SBATCH --dependency=afterany:%s" % array_job,
                           "#SBATCH --cpus-per-task=1"])
    lines += ["exec %s" % shell_line([manifest["python"], farm_script, "merge", out_dir])]
    return "\n".join(lines) + "\n"


def previous_reports(manifest, shard):
    """The reports a rebind attempt of `shard` skips unchanged files by: the last merged
    report, then the records of the shard's earlier attempts, oldest first (later win)."""
    reports = [os.path.join(manifest["out_dir"], "report.json")]
    return reports + [a["paths"]["records"] for a in load_attempts(manifest, shard)]


# --- attempts and records -------------------------------------------------------------------

def _read_json(path):
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def new_attempt(manifest, shard, attempt, units, command):
    """The task report of an attempt that is starting."""
    return {"attempt": attempt, "job": attempt.split("_")[0], "shard": shard,
            "run": manifest["run"], "host": socket.gethostname(), "pid": os.getpid(),
            "units": [unit_key(u) for u in units], "state": "running", "started": time.time(),
            "ended": None, "exit_status": None, "signal": None, "command": command,
            "blender_seconds": None, "startup_seconds": None}


def load_attempts(manifest, shard=None):
    """Every task attempt of the manifest's run (or of one shard), oldest first: its task
    report with "paths", "records" (None when it wrote none) and "timings" (None likewise)."""
    folder = run_folder(manifest["out_dir"], "tasks", manifest["run"])
    pattern = "shard-*.task.json" if shard is None else "shard-%04d.*.task.json" % shard
    attempts = []
    for path in glob.glob(os.path.join(glob.escape(folder), pattern)):
        task = _read_json(path)
        if not isinstance(task, dict) or task.get("run") != manifest["run"]:
            continue
        task["paths"] = attempt_paths(manifest["out_dir"], manifest["run"], task["shard"],
                                      task["attempt"])
        task["records"], task["timings"] = attempt_records(manifest, task)
        attempts.append(task)
    attempts.sort(key=lambda a: (a["started"], a["attempt"]))
    return attempts


def attempt_records(manifest, task):
    """(records, timings) an attempt wrote so far: a rebind's ptf_rebind.py report and timings,
    or a regression's records made from its ptf_regression.py summary (written at its end)."""
    paths = task["paths"]
    if manifest["work"] == "rebind":
        records = _read_json(paths["records"])
        return (records if isinstance(records, list) else None), _read_json(paths["timings"])
    summary = _read_json(os.path.join(paths["regression"], "summary.json"))
    if not isinstance(summary, dict):
        return None, None
    return regression_records(summary), None


def regression_records(summary):
    """One record per scene of a ptf_regression.py summary: file (None for a built-in scene),
    scene, status ok / error, seconds, message (the failed checks), checks, failed_checks."""
    records = []
    for scene in summary["scenes"]:
        checks = scene["images"] + scene["geometry"]
        failed = [c for c in checks if not c["passed"]]
        lines = ([scene["error"]] if scene["error"] else []) + [
            "frame %d %s: %s" % (c["frame"], "camera " + c["camera"] if "camera" in c
                                 else c["object"], c["message"]) for c in failed]
        records.append({"file": scene["file"] or None, "scene": scene["name"],
                        "status": "ok" if scene["passed"] else "error",
                        "seconds": scene["seconds"], "message": "; ".join(lines),
                        "checks": len(checks), "failed_checks": len(failed)})
    return records


def record_key(manifest, rec):
    """The unit a record is about (see unit_key)."""
    if manifest["work"] == "regression" and not rec.get("file"):
        return "scene:" + rec["scene"]
    return os.path.realpath(rec["file"])


def unit_timings(attempt):
    """{real path: (open, work, save seconds)} of a rebind attempt's timings."""
    found = {}
    for entry in (attempt.get("timings") or {}).get("files", []):
        found[os.path.realpath(entry["file"])] = (entry["open_seconds"] or 0.0,
                                                  entry["work_seconds"], entry["save_seconds"])
    return found


def attempt_state(attempt, slurm_states):
    """What became of an attempt: its own word when it finished (finished, cancelled, crashed),
    else Slurm's state of its task when Slurm knows it has ended (the task died without a word:
    killed, timed out, out of memory, node failure), else "running"."""
    if attempt["state"] != "running":
        return attempt["state"]
    job, _, index = attempt["attempt"].partition("_")
    slurm = slurm_states.get((job, int(index))) if index.isdigit() else None
    if slurm is not None and slurm["state"] not in ACTIVE_STATES:
        return slurm["state"].lower()
    return "running"


def not_processed(manifest, unit, shard, attempt, slurm_states):
    """The record of a unit no attempt reported on, saying why as far as is known."""
    if attempt is None:
        why = "its task (shard %d) never started" % shard
        state = latest_slurm_state(manifest, shard, slurm_states)
        if state:
            why += " (Slurm: %s)" % state
    else:
        state = attempt_state(attempt, slurm_states)
        if state == "running":
            why = "task %s is still running" % attempt["attempt"]
        elif state == "finished":
            why = "task %s finished without a record of it" % attempt["attempt"]
        elif state == "crashed" and attempt.get("error"):
            why = "task %s: %s" % (attempt["attempt"], attempt["error"])
        elif state == "crashed":
            why = "Blender died (signal %s) in task %s before reaching it" % (
                attempt.get("signal"), attempt["attempt"])
        else:
            why = "task %s ended %s before reaching it" % (attempt["attempt"], state.upper())
    rec = {"file": unit["file"], "status": "error", "seconds": 0.0,
           "message": "not processed: " + why,
           "task": attempt["attempt"] if attempt else None}
    if manifest["work"] == "rebind":
        rec.update({"object": None, "modifier": None, "vertices_bound": 0})
    else:
        rec.update({"scene": unit["scene"], "checks": 0, "failed_checks": 0})
    return rec


def latest_slurm_state(manifest, shard, slurm_states):
    """Slurm's state of the latest submitted task of `shard` ("" when unknown)."""
    for submission in reversed(manifest["submissions"]):
        if shard in submission["shards"]:
            state = slurm_states.get((submission["array_job"], shard))
            return state["state"] if state else ""
    return ""


def merge(manifest, slurm_states=None):
    """The merged view of a run: (records, summary). Records: for every unit in order, the
    records of the latest attempt that reported on it (each with its "task"), or a
    not-processed error. slurm_states: {(job id, task index): {"state": ...}} as far as known."""
    slurm_states = slurm_states or {}
    attempts = load_attempts(manifest)
    by_shard, reported = {}, {}
    for attempt in attempts:
        by_shard.setdefault(attempt["shard"], []).append(attempt)
        mine = reported[attempt["attempt"]] = {}
        for rec in attempt["records"] or []:
            mine.setdefault(record_key(manifest, rec), []).append(rec)
    position = {unit_key(unit): i for i, unit in enumerate(manifest["units"])}
    records, files = [], []
    for shard in range(manifest["shard_count"]):
        shard_attempts = by_shard.get(shard, [])
        for unit in shard_units(manifest, shard):
            key = unit_key(unit)
            found, source = None, None
            for attempt in reversed(shard_attempts):
                if key in reported[attempt["attempt"]]:
                    found, source = reported[attempt["attempt"]][key], attempt
                    break
            if found is None:
                latest = shard_attempts[-1] if shard_attempts else None
                found = [not_processed(manifest, unit, shard, latest, slurm_states)]
            else:
                found = [dict(r, task=source["attempt"]) for r in found]
            timing = unit_timings(source).get(key) if source else None
            files.append((position[key], file_entry(manifest, unit, shard, found, timing)))
            records.append((position[key], found))
    records.sort(key=lambda item: item[0])
    files = [f for _, f in sorted(files, key=lambda item: item[0])]
    merged = [r for _, found in records for r in found]
    tasks = [task_entry(manifest, a, slurm_states) for a in attempts]
    return merged, make_summary(manifest, files, tasks)


def file_entry(manifest, unit, shard, records, timing):
    """One unit of the summary: status (error when any record failed, skipped when all were
    skipped, else ok), vertices bound, seconds (open + work + save when timed, else the
    records' own), the errors, the task."""
    statuses = {r["status"] for r in records}
    status = "error" if "error" in statuses else "skipped" if statuses == {"skipped"} else "ok"
    seconds = sum(timing) if timing else sum(r["seconds"] for r in records)
    return {"unit": unit, "label": unit_label(unit), "shard": shard, "status": status,
            "processed": not any(r["message"].startswith("not processed") for r in records),
            "vertices_bound": sum(r.get("vertices_bound", 0) for r in records),
            "seconds": round(seconds, 4),
            "open_seconds": timing[0] if timing else None,
            "save_seconds": timing[2] if timing else None,
            "records": len(records),
            "errors": [r["message"] for r in records if r["status"] == "error"],
            "task": records[0].get("task")}


def task_entry(manifest, attempt, slurm_states):
    """One attempt in the summary: its state, its times, and its overhead: Blender's wall time
    not spent working on files (start-up with the add-on, opening and saving files, quitting)."""
    timed = unit_timings(attempt)
    work = sum(t[1] for t in timed.values())
    if manifest["work"] == "regression":
        work = sum(r["seconds"] for r in attempt["records"] or [])
    wall = attempt.get("blender_seconds")
    overhead = wall - work if wall is not None else None
    return {"attempt": attempt["attempt"], "shard": attempt["shard"],
            "state": attempt_state(attempt, slurm_states), "host": attempt.get("host"),
            "units": len(attempt["units"]), "reported": len({
                record_key(manifest, r) for r in attempt["records"] or []}),
            "started": attempt["started"], "ended": attempt.get("ended"),
            "blender_seconds": wall, "startup_seconds": attempt.get("startup_seconds"),
            "open_seconds": round(sum(t[0] for t in timed.values()), 4) if timed else None,
            "work_seconds": round(float(work), 4),
            "save_seconds": round(sum(t[2] for t in timed.values()), 4) if timed else None,
            "overhead_seconds": round(overhead, 4) if overhead is not None else None,
            "overhead_fraction": (round(overhead / wall, 4) if overhead is not None and wall > 0
                                  else None),
            "exit_status": attempt.get("exit_status"),
            "log": os.path.join(run_folder(manifest["out_dir"], "logs", manifest["run"]),
                                "%s.log" % attempt["attempt"])}


def make_summary(manifest, files, tasks):
    """Totals of a merged run (see merge)."""
    count = {s: sum(f["status"] == s for f in files) for s in ("ok", "error", "skipped")}
    not_run = sum(not f["processed"] for f in files)
    started = [t["started"] for t in tasks]
    ended = [t["ended"] for t in tasks if t["ended"]]
    wall = max(ended) - min(started) if started and ended else None
    done = count["ok"] + count["skipped"] + count["error"] - not_run
    timed = [t for t in tasks if t["blender_seconds"]]
    totals = {
        "units": len(files), "ok": count["ok"], "failed": count["error"],
        "skipped": count["skipped"], "not_processed": not_run,
        "vertices_bound": sum(f["vertices_bound"] for f in files),
        "work_seconds": round(float(sum(t["work_seconds"] for t in tasks)), 3),
        "blender_seconds": round(sum(t["blender_seconds"] for t in timed), 3),
        "overhead_seconds": round(sum(t["overhead_seconds"] for t in timed), 3),
        "startup_seconds_mean": _mean([t["startup_seconds"] for t in timed]),
        "tasks": len(tasks), "shards": manifest["shard_count"],
        "wall_seconds": round(wall, 3) if wall is not None else None,
        "units_per_minute": round(60.0 * done / wall, 2) if wall else None,
    }
    slowest = sorted((f for f in files if f["processed"] and f["status"] != "skipped"),
                     key=lambda f: -f["seconds"])[:SLOWEST]
    return {"work": manifest["work"], "run": manifest["run"], "out_dir": manifest["out_dir"],
            "merged": time.time(), "merge_job": os.environ.get("SLURM_JOB_ID"),
            "exit_status": 1 if count["error"] else 0, "totals": totals,
            "files": [dict(f, unit=unit_key(f["unit"])) for f in files],
            "slowest": [f["label"] for f in slowest], "tasks": tasks}


def _mean(values):
    values = [v for v in values if v is not None]
    return round(sum(values) / len(values), 4) if values else None


# --- the HTML summary -----------------------------------------------------------------------

_STYLE = """
body { font-family: sans-serif; margin: 1.5em; }
table { border-collapse: collapse; margin-bottom: 1.2em; }
td, th { border: 1px solid #ccc; padding: 3px 8px; text-align: left; vertical-align: top; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.ok { color: #186a18; font-weight: bold; }
.skipped { color: #555; font-weight: bold; }
.error { color: #b01818; font-weight: bold; }
"""


def _e(value):
    return html.escape("" if value is None else str(value))


def _num(value, digits=3):
    if value is None:
        return '<td class="num">&ndash;</td>'
    if isinstance(value, float):
        return '<td class="num">%.*f</td>' % (digits, value)
    if isinstance(value, int) and not isinstance(value, bool):
        return '<td class="num">%d</td>' % value
    return '<td class="num">%s</td>' % _e(value)


def _status(status):
    return '<td class="%s">%s</td>' % (_e(status), _e(status.upper()))


def _link(out_dir, path, text):
    return '<a href="%s">%s</a>' % (_e(os.path.relpath(path, out_dir)), _e(text))


def write_html(path, summary):
    """The HTML summary of a merged run: totals, the slowest files, the tasks (with their
    overhead and their consoles), then every file: status, vertices bound, seconds, errors."""
    out_dir, totals, rebind = summary["out_dir"], summary["totals"], summary["work"] == "rebind"
    verdict = "error" if summary["exit_status"] else "ok"
    out = ["<!DOCTYPE html>", '<html><head><meta charset="utf-8">',
           "<title>ptframes farm: %s %s</title><style>%s</style></head><body>"
           % (_e(summary["work"]), _e(summary["run"]), _STYLE),
           "<h1>ptframes farm: %s, run %s</h1>" % (_e(summary["work"]), _e(summary["run"])),
           '<p class="%s">%s</p>' % (verdict, "every %s succeeded" % (
               "file" if rebind else "scene") if not summary["exit_status"] else
               "%d of %d failed" % (totals["failed"], totals["units"]))]
    if not rebind:
        out.append("<p>The regression renders: %s.</p>" % _link(
            out_dir, os.path.join(out_dir, "regression", "report.html"), "regression/report.html"))
    rows = [("units", totals["units"]), ("ok", totals["ok"]), ("failed", totals["failed"]),
            ("of them not processed", totals["not_processed"]),
            ("skipped (unchanged)", totals["skipped"])]
    if rebind:
        rows.append(("vertices bound", totals["vertices_bound"]))
    rows += [("tasks run (attempts)", totals["tasks"]), ("shards", totals["shards"]),
             ("wall time, first task start to last end (s)", totals["wall_seconds"]),
             ("units per minute", totals["units_per_minute"]),
             ("Blender time in tasks (s)", totals["blender_seconds"]),
             ("of it work on units (s)", totals["work_seconds"]),
             ("of it overhead (s)", totals["overhead_seconds"]),
             ("mean start-up per task, with the add-on (s)", totals["startup_seconds_mean"])]
    out.append("<h2>Totals</h2><table>")
    out += ["<tr><th>%s</th>%s</tr>" % (_e(name), _num(value)) for name, value in rows]
    out.append("</table>")
    files = {f["label"]: f for f in summary["files"]}
    if summary["slowest"]:
        out.append("<h2>Slowest</h2><table><tr><th>file</th><th>seconds</th><th>task</th></tr>")
        out += ["<tr><td>%s</td>%s<td>%s</td></tr>" % (_e(label), _num(files[label]["seconds"]),
                                                       _e(files[label]["task"]))
                for label in summary["slowest"]]
        out.append("</table>")
    out.append("<h2>Tasks</h2><table><tr><th>task</th><th>shard</th><th>state</th>"
               "<th>units</th><th>reported</th><th>Blender s</th><th>start-up s</th>"
               "<th>open s</th><th>work s</th><th>save s</th><th>overhead</th><th>host</th>"
               "<th>console</th></tr>")
    for t in summary["tasks"]:
        fraction = t["overhead_fraction"]
        good = t["state"] == "finished" and not t["exit_status"]
        out.append("<tr><td>%s</td>%s%s%s%s%s%s%s%s%s%s<td>%s</td><td>%s</td></tr>" % (
            _e(t["attempt"]), _num(t["shard"]),
            '<td class="%s">%s</td>' % ("ok" if good else "error", _e(t["state"])),
            _num(t["units"]), _num(t["reported"]), _num(t["blender_seconds"]),
            _num(t["startup_seconds"]), _num(t["open_seconds"]), _num(t["work_seconds"]),
            _num(t["save_seconds"]),
            '<td class="num">%s</td>' % ("%.0f %%" % (100 * fraction) if fraction is not None
                                         else "&ndash;"),
            _e(t["host"]), _link(out_dir, t["log"], os.path.basename(t["log"]))))
    out.append("</table>")
    out.append("<h2>%s</h2><table><tr><th>%s</th><th>status</th>%s<th>seconds</th>"
               "<th>error</th><th>task</th></tr>" % (
                   "Files" if rebind else "Scenes", "file" if rebind else "scene",
                   "<th>vertices bound</th>" if rebind else ""))
    for f in summary["files"]:
        out.append("<tr><td>%s</td>%s%s%s<td>%s</td><td>%s</td></tr>" % (
            _e(f["label"]), _status(f["status"]),
            _num(f["vertices_bound"]) if rebind else "", _num(f["seconds"]),
            "<br>".join(_e(e) for e in f["errors"]), _e(f["task"])))
    out.append("</table></body></html>\n")

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write("\n".join(out))
    return batch.atomic_save(path, write)


# --- regression: the merged render report ---------------------------------------------------

def merge_regression(manifest):
    """Merges the regression renders of the latest attempt of every scene into
    DIR/regression (report.html, summary.json, images/): the same report a single
    ptf_regression.py run over every unit writes, since the HTML comes from the same function
    and the same checks, in the same order. Returns the path of report.html, None when no
    attempt reported any scene."""
    from . import regression_compare as compare  # numpy: only regression runs need it
    latest = {}
    notes, title = [], compare.TITLE
    for attempt in load_attempts(manifest):
        summary = _read_json(os.path.join(attempt["paths"]["regression"], "summary.json"))
        if not isinstance(summary, dict):
            continue
        notes, title = summary.get("notes", notes), summary.get("title", title)
        for report in compare.scene_reports(summary):
            latest[report.name] = (report, attempt["paths"]["regression"])
    if not latest:
        return None
    out = os.path.join(manifest["out_dir"], "regression")
    images = os.path.join(out, "images")
    os.makedirs(images, exist_ok=True)
    reports = []
    for unit in manifest["units"]:
        if unit["scene"] not in latest:
            report = compare.SceneReport(unit["scene"], unit["file"] or unit["scene"],
                                         file=unit["file"] or "")
            report.error = "not run: no task reported this scene"
            reports.append(report)
            continue
        report, source = latest[unit["scene"]]
        for check in report.images:
            for relative in (check.reference, check.image, check.difference):
                if relative:
                    _link_or_copy(os.path.join(source, relative), os.path.join(out, relative))
        reports.append(report)
    compare.write_report(os.path.join(out, "report.html"), title, reports, notes)
    batch.write_json(os.path.join(out, "summary.json"), compare.summary(reports, title, notes))
    return os.path.join(out, "report.html")


def _link_or_copy(source, dest):
    """dest becomes the file source (a hard link when the file system allows, else a copy)."""
    if not os.path.exists(source):
        return
    tmp = dest + ".%d.tmp" % os.getpid()
    try:
        os.link(source, tmp)
    except OSError:
        shutil.copyfile(source, tmp)
    os.replace(tmp, dest)


# --- Slurm's answers ------------------------------------------------------------------------

def _task_state(state, exit_code="", elapsed="", node=""):
    return {"state": state.split()[0] if state else "UNKNOWN", "exit_code": exit_code,
            "elapsed": elapsed, "node": node}


def parse_sacct(text):
    """{(job id, task index or None): state} from `sacct -n -P -X -o
    JobID,State,ExitCode,Elapsed,NodeList`: "123_4" a task, "123_[5-9%2]" tasks not started,
    "124" a job; "CANCELLED by 0" is CANCELLED."""
    states = {}
    for line in text.splitlines():
        fields = line.strip().split("|")
        if len(fields) < 2 or not fields[0]:
            continue
        job_id, state = fields[0], _task_state(*fields[1:5])
        m = re.fullmatch(r"(\d+)_(\[?[\d,\-%:]+\]?)", job_id)
        if m:
            for index in parse_array_indices(m.group(2)):
                states[(m.group(1), index)] = state
        elif re.fullmatch(r"\d+", job_id):
            states[(job_id, None)] = state
    return states


def parse_scontrol_jobs(text):
    """The same from `scontrol show job -o JOB` (one line per job or array task; tasks not
    started share one line, ArrayTaskId=5-9%2)."""
    states = {}
    for line in text.splitlines():
        fields = dict(m.groups() for m in re.finditer(r"(?:^|\s)([A-Za-z/:_]+)=(\S*)", line))
        if "JobId" not in fields or "JobState" not in fields:
            continue
        state = _task_state(fields["JobState"], fields.get("ExitCode", ""),
                            fields.get("RunTime", ""), fields.get("NodeList", ""))
        if fields.get("ArrayJobId") and fields.get("ArrayTaskId"):
            for index in parse_array_indices(fields["ArrayTaskId"]):
                states[(fields["ArrayJobId"], index)] = state
        else:
            states[(fields["JobId"], None)] = state
    return states


def parse_sbatch_id(text):
    """The job id `sbatch --parsable` printed ("123" or "123;cluster")."""
    m = re.match(r"\s*(\d+)", text)
    if m is None:
        raise ValueError("sbatch printed no job id: %r" % text.strip())
    return m.group(1)


# --- resubmission ---------------------------------------------------------------------------

def shards_to_resubmit(manifest, slurm_states):
    """(shards to run again, shards still queued or running, why per shard): a shard goes again
    when its latest attempt did not finish (cancelled, crashed, killed by Slurm, never started),
    or any of its units failed or has no record; not while Slurm still has its task."""
    _, summary = merge(manifest, slurm_states)
    attempts = {}
    for attempt in load_attempts(manifest):
        attempts[attempt["shard"]] = attempt  # oldest first: the last one stays
    failing = {}
    for f in summary["files"]:
        if f["status"] == "error":
            failing.setdefault(f["shard"], []).append(f["label"])
    again, active, why = [], [], {}
    for shard in range(manifest["shard_count"]):
        state = latest_slurm_state(manifest, shard, slurm_states)
        attempt = attempts.get(shard)
        if state in ACTIVE_STATES:
            active.append(shard)
            continue
        ended = attempt_state(attempt, slurm_states) if attempt else None
        if attempt is None:
            why[shard] = "never ran" + (" (%s)" % state if state else "")
        elif ended == "running":  # no word of its end, and Slurm no longer knows the task
            why[shard] = "task %s never reported its end" % attempt["attempt"]
        elif ended != "finished":
            why[shard] = "task %s %s" % (attempt["attempt"], ended)
        elif shard in failing:
            why[shard] = "%d failed: %s" % (len(failing[shard]), ", ".join(
                os.path.basename(label) for label in failing[shard]))
        else:
            continue
        again.append(shard)
    return again, active, why


def active_jobs(manifest, slurm_states):
    """Job ids of the manifest's submissions that Slurm still has queued or running."""
    jobs = set()
    for submission in manifest["submissions"]:
        for shard in submission["shards"]:
            state = slurm_states.get((submission["array_job"], shard))
            if state and state["state"] in ACTIVE_STATES:
                jobs.add(submission["array_job"])
        state = slurm_states.get((submission["merge_job"], None))
        if state and state["state"] in ACTIVE_STATES:
            jobs.add(submission["merge_job"])
    return sorted(jobs, key=int)
