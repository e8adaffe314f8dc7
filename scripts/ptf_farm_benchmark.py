#!/usr/bin/env python3
"""Measures the farm (scripts/ptf_farm.py) on a Slurm cluster: the per-task overhead (Blender's
start-up with the add-on, opening and saving files, quitting) against the work (rebinding), the
files per task that keep the overhead under 10 %, and the throughput in files per minute.

    python3 scripts/ptf_farm_benchmark.py --blender build/blender-3.4.1/bin/blender \\
        [--out build/farm_benchmark] [--files 24] [--kinds cube:24 body:2 body:3] \\
        [--files-per-task 1 2 4 8 24] [--max-parallel P]

Uses the cluster SLURM_CONF names, or starts the local one (scripts/slurm_local.sh) in OUT/slurm
and stops it afterwards. For each kind of asset (cube:S a cube cage and a UV-sphere skin of S
segments, body:L the benchmarks' torso cage and its skin subdivided L times: see
scripts/ptf_farm_assets.py) it writes --files assets and rebinds them with every --files-per-task
K (--force: nothing skipped), each run into its own folder, and reads the merged summaries. Per
task, from the tasks' own timings: start-up = spawning Blender to the rebind script's first line
(Blender, Python, the add-on); open, work (binding-state digest and rebind) and save per file;
quit = the rest of Blender's wall time. The add-on's share of the start-up is measured apart
(importing and registering it afresh in a running Blender). Writes OUT/farm_benchmark.json and
OUT/farm_benchmark.md (the tables the README quotes) and prints the latter.

Files per task for < 10 % overhead, per kind, two ways: the start-up alone (what batching
amortises: K > 9 (start-up + quit) / (open + work + save)), and everything but the work (start-up,
quit, opening and saving; possible only when opening and saving a file cost less than a ninth of
its work: K > 0.9 (start-up + quit) / (0.1 work - 0.9 (open + save))).
"""
import argparse
import json
import math
import os
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import time

SCRIPTS = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(SCRIPTS)
FARM = os.path.join(SCRIPTS, "ptf_farm.py")
ASSETS = os.path.join(SCRIPTS, "ptf_farm_assets.py")
SLURM_LOCAL = os.path.join(SCRIPTS, "slurm_local.sh")

ADDON_TIMING = """
import addon_utils, sys, time
addon_utils.disable("ptframes_tools")
for name in [m for m in sys.modules if m == "ptframes_tools" or m.startswith("ptframes_tools.")]:
    del sys.modules[name]
start = time.perf_counter()
addon_utils.enable("ptframes_tools", default_set=True)
print("addon-seconds: %.4f" % (time.perf_counter() - start))
"""


def say(text):
    print("[farm-benchmark] %s" % text, file=sys.stderr, flush=True)


def run(command, **kwargs):
    return subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          universal_newlines=True, **kwargs)


def parse_kind(text):
    m = re.fullmatch(r"(cube|body):(\d+)", text)
    if m is None:
        raise argparse.ArgumentTypeError("%r is not cube:SEGMENTS or body:LEVELS" % text)
    return m.group(1), int(m.group(2))


def write_assets(blender, folder, kind, size, count):
    if os.path.isdir(folder) and len(os.listdir(folder)) == count:
        return
    shutil.rmtree(folder, ignore_errors=True)
    option = ["--segments", str(size)] if kind == "cube" else ["--levels", str(size)]
    proc = run([blender, "-b", "--factory-startup", "--python", ASSETS, "--", "--out", folder,
                "--count", str(count), "--cage", kind] + option)
    if proc.returncode != 0:
        sys.exit("writing the assets failed:\n" + proc.stdout[-3000:])


def addon_seconds(blender, repeats=3):
    """Importing and registering the add-on afresh, best of `repeats` Blender runs."""
    found = []
    for _ in range(repeats):
        proc = run([blender, "-b", "--factory-startup", "--python-expr", ADDON_TIMING])
        m = re.search(r"addon-seconds: ([0-9.]+)", proc.stdout)
        if m:
            found.append(float(m.group(1)))
    return min(found) if found else None


def farm_run(blender, folder, out, files_per_task, max_parallel):
    """One rebind run on the cluster; (client wall seconds from submit to the merged report,
    the merged summary)."""
    shutil.rmtree(out, ignore_errors=True)
    command = [sys.executable, FARM, "submit", "rebind", "--out-dir", out, "--blender", blender,
               "--files-per-task", str(files_per_task), "--wait", "--poll", "0.5",
               os.path.join(folder, "*.blend")]
    if max_parallel:
        command += ["--max-parallel", str(max_parallel)]
    start = time.time()
    proc = run(command + ["--", "--force"])
    wall = time.time() - start
    if proc.returncode != 0:
        sys.exit("the farm run failed:\n" + proc.stdout[-3000:])
    with open(os.path.join(out, "summary.json"), encoding="utf-8") as f:
        return wall, json.load(f), start


def mean(values):
    values = [v for v in values if v is not None]
    return statistics.mean(values) if values else None


def per_file(summary):
    """Means over a run's files and tasks: open, work, save per file; start-up and quit per task."""
    files = [f for f in summary["files"] if f["open_seconds"] is not None]
    tasks = summary["tasks"]
    quit_times = [t["blender_seconds"] - t["startup_seconds"] - (t["open_seconds"] or 0)
                  - t["work_seconds"] - (t["save_seconds"] or 0) for t in tasks]
    return {"open": mean([f["open_seconds"] for f in files]),
            "save": mean([f["save_seconds"] for f in files]),
            "work": mean([f["seconds"] - f["open_seconds"] - f["save_seconds"] for f in files]),
            "startup": mean([t["startup_seconds"] for t in tasks]),
            "quit": mean(quit_times)}


def files_per_task(fixed, open_save, work):
    """(K for start-up + quit < 10 % of a task, K for all overhead < 10 %, None when no K)."""
    startup_only = math.floor(9.0 * fixed / (open_save + work)) + 1
    margin = 0.1 * work - 0.9 * open_save
    everything = math.floor(0.9 * fixed / margin) + 1 if margin > 0 else None
    return startup_only, everything


def main(argv):
    parser = argparse.ArgumentParser(prog="ptf_farm_benchmark.py", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--blender", required=True, help="the patched Blender")
    parser.add_argument("--out", default=os.path.join(REPO, "build", "farm_benchmark"))
    parser.add_argument("--files", type=int, default=24, help="assets per kind (default 24)")
    parser.add_argument("--kinds", nargs="+", type=parse_kind,
                        default=[("cube", 24), ("body", 2), ("body", 3)],
                        help="asset kinds: cube:SEGMENTS, body:LEVELS (default cube:24 body:2 "
                             "body:3)")
    parser.add_argument("--files-per-task", nargs="+", type=int, default=[1, 2, 4, 8, 24])
    parser.add_argument("--max-parallel", type=int, help="sbatch --array ...%%P")
    args = parser.parse_args(argv)
    blender = os.path.abspath(args.blender)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    started_cluster = None
    if not os.environ.get("SLURM_CONF"):
        started_cluster = os.path.join(out, "slurm")
        proc = subprocess.run([SLURM_LOCAL, "start", started_cluster], stdout=subprocess.PIPE,
                              universal_newlines=True)
        if proc.returncode != 0:
            sys.exit("could not start the local cluster")
        for line in proc.stdout.splitlines():
            name, _, value = line[len("export "):].partition("=")
            os.environ[name] = shlex.split(value)[0]
    try:
        cores = run(["sinfo", "-h", "-o", "%c"]).stdout.split()
        addon = addon_seconds(blender)
        say("add-on import and register: %s s" % addon)
        results = []
        for kind, size in args.kinds:
            label = "%s:%d" % (kind, size)
            folder = os.path.join(out, "assets-%s-%d" % (kind, size))
            write_assets(blender, folder, kind, size, args.files)
            megabytes = mean([os.path.getsize(os.path.join(folder, n)) / 1e6
                              for n in os.listdir(folder)])
            for k in args.files_per_task:
                wall, summary, submitted = farm_run(blender, folder, os.path.join(
                    out, "run-%s-%d-k%d" % (kind, size, k)), k, args.max_parallel)
                t = summary["totals"]
                first_start = min(task["started"] for task in summary["tasks"])
                entry = {"kind": label, "files": args.files, "files_per_task": k,
                         "tasks": t["tasks"], "megabytes_per_file": round(megabytes, 2),
                         "vertices_per_file": t["vertices_bound"] // max(1, t["ok"]),
                         "client_wall_seconds": round(wall, 2),
                         "array_wall_seconds": t["wall_seconds"],
                         "scheduling_latency_seconds": round(first_start - submitted, 2),
                         "files_per_minute": t["units_per_minute"],
                         "files_per_minute_end_to_end": round(60.0 * args.files / wall, 1),
                         "overhead_fraction": round(t["overhead_seconds"] / t["blender_seconds"],
                                                    3)}
                entry.update({key + "_seconds": round(value, 4) if value is not None else None
                              for key, value in per_file(summary).items()})
                results.append(entry)
                say("%s K=%d: %d tasks, %.1f files/min on the array, %.0f %% overhead"
                    % (label, k, t["tasks"], t["units_per_minute"] or 0,
                       100 * entry["overhead_fraction"]))
        figures = []
        for label in dict.fromkeys(r["kind"] for r in results):
            rows = [r for r in results if r["kind"] == label]
            fixed = mean([r["startup_seconds"] + r["quit_seconds"] for r in rows])
            open_save = mean([r["open_seconds"] + r["save_seconds"] for r in rows])
            work = mean([r["work_seconds"] for r in rows])
            k_startup, k_all = files_per_task(fixed, open_save, work)
            figures.append({"kind": label, "vertices_per_file": rows[0]["vertices_per_file"],
                            "megabytes_per_file": rows[0]["megabytes_per_file"],
                            "startup_seconds": round(mean([r["startup_seconds"] for r in rows]), 3),
                            "quit_seconds": round(mean([r["quit_seconds"] for r in rows]), 3),
                            "open_save_seconds": round(open_save, 4),
                            "work_seconds": round(work, 4),
                            "k_startup_under_10_percent": k_startup,
                            "k_all_overhead_under_10_percent": k_all})
        report = {"blender": blender, "cpus": cores, "addon_seconds": addon,
                  "host": os.uname().nodename, "runs": results, "figures": figures,
                  "measured": time.strftime("%Y-%m-%d %H:%M")}
        with open(os.path.join(out, "farm_benchmark.json"), "w") as f:
            json.dump(report, f, indent=2)
        text = markdown(report)
        with open(os.path.join(out, "farm_benchmark.md"), "w") as f:
            f.write(text)
        print(text)
    finally:
        if started_cluster:
            subprocess.run([SLURM_LOCAL, "stop", started_cluster])
    return 0


def markdown(report):
    lines = ["| assets | vertices / file | MB / file | files / task | tasks | files / min (array) "
             "| files / min (submit to report) | start-up s | open + save s / file | work s / file "
             "| overhead |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in report["runs"]:
        lines.append("| %s | %d | %.1f | %d | %d | %.1f | %.1f | %.2f | %.3f | %.3f | %.0f %% |" % (
            r["kind"], r["vertices_per_file"], r["megabytes_per_file"], r["files_per_task"],
            r["tasks"], r["files_per_minute"], r["files_per_minute_end_to_end"],
            r["startup_seconds"], r["open_seconds"] + r["save_seconds"], r["work_seconds"],
            100 * r["overhead_fraction"]))
    lines += ["", "| assets | start-up + quit s / task | open + save s / file | work s / file | "
              "files / task: start-up < 10 % | files / task: all overhead < 10 % |",
              "|---|---:|---:|---:|---:|---:|"]
    for f in report["figures"]:
        lines.append("| %s | %.2f | %.3f | %.3f | %d | %s |" % (
            f["kind"], f["startup_seconds"] + f["quit_seconds"], f["open_save_seconds"],
            f["work_seconds"], f["k_startup_under_10_percent"],
            f["k_all_overhead_under_10_percent"] or "none (open + save > work / 9)"))
    lines += ["", "Add-on import and register: %s s of the start-up. %s CPUs, %s, %s." % (
        report["addon_seconds"], "/".join(report["cpus"]), os.path.basename(
            os.path.dirname(os.path.dirname(report["blender"]))), report["measured"])]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
