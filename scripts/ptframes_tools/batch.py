"""Batch rebinding of SubD Affector modifiers: everything but Blender itself.

Argument parsing, shard selection, name matching, report records and the atomic save path live
here, in plain Python without bpy, so that they can be tested with python3 alone. The Blender
entry point is scripts/ptf_rebind.py; it imports this module as ``ptframes_tools.batch``.
"""
import argparse
import collections
import fnmatch
import glob
import hashlib
import json
import os
import re
import secrets
import shutil

PROG = "ptf_rebind.py"

USAGE = """
  blender -b FILE.blend --python scripts/ptf_rebind.py --
      [--objects GLOB] [--modifiers GLOB] [--output OUT.blend | --in-place]
      [--report REPORT.json] [--shard I/N]
  blender -b --factory-startup --python scripts/ptf_rebind.py --
      --files A.blend [B.blend ...] [--objects GLOB] [--modifiers GLOB]
      [--output-dir DIR | --in-place] [--report REPORT.json] [--shard I/N]
  either form also: [--skip-unchanged PREVIOUS.json [--force]] [--timings TIMINGS.json]"""

DESCRIPTION = """\
Rebinds SubD Affector modifiers: each modifier whose object name matches --objects and whose
name matches --modifiers is unbound (when bound) and bound again to its affector's current
shape. Without --output, --output-dir or --in-place nothing is saved (a dry run)."""

EPILOG = """\
A file is saved only when every modifier rebound in it succeeded, never over itself unless
--in-place is given, and always through a temporary file in the destination folder that then
replaces the destination, so an interrupted run leaves the original intact. Objects linked from
a library are skipped: rebind them in their own file.

--shard I/N (0-based, 0 <= I < N) processes every N-th item starting at I: the files (sorted,
duplicates removed) with --files, else the matching objects sorted by name. In the single-file
form shards share one file: run them one after another with --in-place, or give each its own
--output.

--skip-unchanged PREVIOUS.json (repeatable) leaves a file alone when every matching modifier in
it was rebound (status ok or skipped) in one of these reports against the same binding state,
and the file's destination exists: the state is a content hash of what the binding depends on
(the affector's topology, positions and creases as evaluated, the skin's rest mesh and shape
keys and the modifiers before it with their settings, both objects' transforms, the modifier's
settings; not what drives the modifiers before it, such as an armature's pose). Every record then carries
its "state"; a report that does not exist yet skips nothing, so a pipeline can pass the same path
to --report and --skip-unchanged on every run. A file with any change is rebound whole. --force
rebinds everything all the same (and still records the states).

--timings TIMINGS.json writes when the script started and, per file, the seconds spent opening,
working on and saving it (the farm's overhead figures, scripts/ptf_farm.py). The report and the
timings are rewritten as files finish (at most once a second), so an interrupted run leaves the
records of the files it finished.

Exit status: 0 when everything rebound (or was skipped), 1 when anything failed, 2 on a usage
error."""

Shard = collections.namedtuple("Shard", "index count")
Shard.__doc__ = "Shard `index` (0-based) of `count`: the items whose position % count == index."

ALL = Shard(0, 1)


def script_argv(argv):
    """The arguments after Blender's ``--`` separator (none without it)."""
    return list(argv[argv.index("--") + 1:]) if "--" in argv else []


def parse_shard(text):
    """Shard from "I/N"; raises ValueError, saying what is wrong, unless 0 <= I < N."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text)
    if m is None:
        raise ValueError("%r is not I/N: give two whole numbers, e.g. 0/4 (shard 0 of 4)" % text)
    index, count = int(m.group(1)), int(m.group(2))
    if count < 1:
        raise ValueError("%r: the shard count N must be at least 1" % text)
    if index >= count:
        raise ValueError("%r: the shard index I is 0-based and must be less than N (0 to %d)"
                         % (text, count - 1))
    return Shard(index, count)


def _shard_type(text):
    """argparse type for --shard."""
    try:
        return parse_shard(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e))


def build_parser():
    """The command-line parser (usage errors exit with status 2)."""
    parser = argparse.ArgumentParser(
        prog=PROG, usage=USAGE, description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--files", nargs="+", metavar="FILE",
                        help="the .blend files to process, each opened in turn (instead of the "
                             "file Blender opened)")
    parser.add_argument("--objects", default="*", metavar="GLOB",
                        help="object names to process, an fnmatch pattern (default: *)")
    parser.add_argument("--modifiers", default="*", metavar="GLOB",
                        help="modifier names to process, an fnmatch pattern (default: *)")
    dest = parser.add_mutually_exclusive_group()
    dest.add_argument("--output", metavar="OUT.blend",
                      help="save the rebound file here (single-file form)")
    dest.add_argument("--output-dir", metavar="DIR",
                      help="save each rebound file into DIR under its own name (with --files)")
    dest.add_argument("--in-place", action="store_true",
                      help="save each rebound file over itself")
    parser.add_argument("--report", metavar="REPORT.json",
                        help="write a JSON list of records (file, object, modifier, "
                             "vertices_bound, seconds, status, message)")
    parser.add_argument("--shard", type=_shard_type, default=ALL, metavar="I/N",
                        help="process only shard I of N (see below)")
    parser.add_argument("--skip-unchanged", action="append", default=[], metavar="PREVIOUS.json",
                        help="skip files rebound against the same state in this report "
                             "(repeatable; see below)")
    parser.add_argument("--force", action="store_true",
                        help="with --skip-unchanged: rebind every file all the same")
    parser.add_argument("--timings", metavar="TIMINGS.json",
                        help="write per-file open / work / save seconds (see below)")
    return parser


def same_path(a, b):
    """Whether two paths name the same file (symbolic links resolved; it need not exist)."""
    return os.path.realpath(a) == os.path.realpath(b)


def unique_sorted_files(paths):
    """Absolute paths, duplicates (also through symbolic links) removed, sorted."""
    by_real = {}
    for path in paths:
        by_real.setdefault(os.path.realpath(path), os.path.abspath(path))
    return sorted(by_real.values())


def saves(args):
    """Whether the arguments save anything (else the run is a dry run)."""
    return bool(args.in_place or args.output_dir or args.output)


def output_path(source, args):
    """Where the rebound `source` is saved, None for a dry run."""
    if args.in_place:
        return source
    if args.output_dir:
        return os.path.join(os.path.abspath(args.output_dir), os.path.basename(source))
    if args.output:
        return os.path.abspath(args.output)
    return None


def parse_args(argv, open_file=""):
    """Parsed and checked arguments (`argv`: the script's, see script_argv). `open_file` is the
    .blend file Blender opened, "" for none; the single-file form needs one. Usage errors print
    the usage and exit with status 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.force and not args.skip_unchanged:
        parser.error("--force overrides --skip-unchanged: without it nothing is skipped anyway")
    if args.files:
        if args.output:
            parser.error("--output names one file; with --files use --output-dir DIR")
        if args.output_dir:
            files = unique_sorted_files(args.files)
            seen = {}
            for source in files:
                dest = output_path(source, args)
                if same_path(dest, source):
                    parser.error("--output-dir would write %s over itself: use --in-place to "
                                 "overwrite files" % source)
                if dest in seen:
                    parser.error("%s and %s would both be saved as %s: give files with distinct "
                                 "names" % (seen[dest], source, dest))
                seen[dest] = source
    else:
        if not open_file:
            parser.error("no .blend file is open: run `blender -b FILE.blend --python "
                         "scripts/ptf_rebind.py -- ...`, or pass --files")
        if args.output_dir:
            parser.error("--output-dir goes with --files; for the open file use --output "
                         "OUT.blend")
        if args.output and same_path(args.output, open_file):
            parser.error("--output is the open file itself: use --in-place to overwrite it")
    return args


def operator_message(text):
    """A Blender operator error's text without its "Error: " prefixes and final newline."""
    return re.sub(r"^Error: ", "", text.strip(), flags=re.MULTILINE)


def select_shard(items, shard):
    """The items whose position in `items` is shard.index modulo shard.count."""
    return [item for i, item in enumerate(items) if i % shard.count == shard.index]


def matches(name, pattern):
    """Whether a Blender name matches an fnmatch pattern (case-sensitive, as Blender names are)."""
    return fnmatch.fnmatchcase(name, pattern)


def record(file, object_name, modifier_name, vertices_bound=0, seconds=0.0, error="",
           state=None):
    """One report record: status "error" when `error` (the message) is not empty, else "ok".
    Errors about a whole file (it cannot be opened or saved) have no object and modifier.
    `state` (the binding state's digest, see state_digest) is recorded when given."""
    rec = {
        "file": file,
        "object": object_name,
        "modifier": modifier_name,
        "vertices_bound": int(vertices_bound),
        "seconds": round(float(seconds), 4),
        "status": "error" if error else "ok",
        "message": error,
    }
    if state is not None:
        rec["state"] = state
    return rec


def skipped_record(file, previous, state):
    """The record of a modifier left alone because `previous` (its record in an earlier report)
    has the same binding state: status "skipped", the vertices bound back then."""
    rec = record(file, previous["object"], previous["modifier"], previous["vertices_bound"],
                 state=state)
    rec["status"] = "skipped"
    rec["message"] = "unchanged since its last rebind (state %s)" % state[:12]
    return rec


def state_digest(parts):
    """The binding state: a SHA-256 hex digest of `parts`, (label, value) pairs in order, values
    bytes (hashed as they are) or anything JSON can write (hashed as canonical JSON). Each part's
    label and length go in first, so different part lists never give the same byte stream."""
    digest = hashlib.sha256()
    for label, value in parts:
        if isinstance(value, (bytes, bytearray, memoryview)):
            data = bytes(value)
        else:
            data = json.dumps(value, sort_keys=True, separators=(",", ":")).encode("utf-8")
        digest.update(("%s\0%d\0" % (label, len(data))).encode("utf-8"))
        digest.update(data)
    return digest.hexdigest()


def read_previous_states(paths):
    """{(real path of the file, object, modifier): record} of the records in the reports at
    `paths` that rebound (status ok or skipped) with a recorded state; later reports override
    earlier ones. A report that does not exist is no error (nothing to skip yet); one that cannot
    be read raises ValueError, saying which."""
    found = {}
    for path in paths:
        if not os.path.exists(path):
            continue
        try:
            with open(path, encoding="utf-8") as f:
                records = json.load(f)
            if not isinstance(records, list):
                raise ValueError("not a list of records")
            for rec in records:
                if rec.get("status") in ("ok", "skipped") and rec.get("state") \
                        and rec.get("object") is not None:
                    key = (os.path.realpath(rec["file"]), rec["object"], rec["modifier"])
                    found[key] = rec
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            raise ValueError("cannot read the report %s: %s" % (path, e))
    return found


def unchanged(path, states, previous, dest):
    """The earlier records when every (object, modifier) in `states` ({(object, modifier):
    state} of one file) has the same state in `previous` (see read_previous_states) and the
    destination `dest` exists (None: a dry run, nothing to check); else None. A file without
    matching modifiers is never "unchanged": there is nothing to compare."""
    if not states or (dest is not None and not os.path.exists(dest)):
        return None
    real = os.path.realpath(path)
    earlier = []
    for (object_name, modifier_name), state in states.items():
        rec = previous.get((real, object_name, modifier_name))
        if rec is None or rec["state"] != state:
            return None
        earlier.append(rec)
    return earlier


def failed(records):
    """The records with status "error"."""
    return [r for r in records if r["status"] == "error"]


def skipped(records):
    """The records with status "skipped"."""
    return [r for r in records if r["status"] == "skipped"]


def save_plan(source, records, args):
    """(where to save `source` after its rebind gave `records`, None for nowhere; why not, ""
    when saved or for a dry run). A file with a failure is never saved: its failed modifiers may
    have lost their binding. --in-place leaves a file without matching modifiers as it is;
    --output and --output-dir save it all the same, so that every file that did not fail has
    its output."""
    dest = output_path(source, args)
    if dest is None:
        return None, ""
    if failed(records):
        return None, "not saved: %d failed" % len(failed(records))
    if args.in_place and not records:
        return None, "nothing rebound, left as it is"
    return dest, ""


def progress_line(rec):
    """The console line for one record."""
    where = os.path.basename(rec["file"])
    if rec["object"] is not None:
        where += ": %s / %s" % (rec["object"], rec["modifier"])
    if rec["status"] == "error":
        return "[rebind] %s: FAILED: %s" % (where, rec["message"])
    if rec["status"] == "skipped":
        return "[rebind] %s: skipped, %s" % (where, rec["message"])
    return "[rebind] %s: %d vertices bound in %.2f s" % (where, rec["vertices_bound"], rec["seconds"])


def summary(records):
    """The closing line, "N rebound, M failed" (and ", K skipped (unchanged)" when any were)."""
    bad, left = len(failed(records)), len(skipped(records))
    line = "%d rebound, %d failed" % (len(records) - bad - left, bad)
    return line + (", %d skipped (unchanged)" % left if left else "")


def exit_status(records):
    """1 when any record failed, else 0."""
    return 1 if failed(records) else 0


def temp_path(dest, token):
    """The temporary file a save to `dest` goes through: hidden, in dest's own folder (so that
    os.replace renames within one file system), unique by `token`."""
    folder, name = os.path.split(os.path.abspath(dest))
    return os.path.join(folder, ".%s.%s.tmp" % (name, token))


def stray_temp_files(dest):
    """Temporary files of saves to `dest` that never finished (their process was killed before
    it could remove them; see atomic_save)."""
    folder, name = os.path.split(os.path.realpath(dest))
    pattern = temp_path(os.path.join(glob.escape(folder), glob.escape(name)), "*")
    return sorted(glob.glob(pattern) + glob.glob(pattern + "@"))


def atomic_save(dest, write):
    """Saves through a temporary file: calls write(tmp) for a new file `tmp` beside `dest`, then
    renames it over `dest` (keeping dest's permissions when it exists; a symbolic link's target
    is replaced, not the link). On any failure the temporary file is removed, `dest` is left
    as it was and the exception propagates. Returns the path written."""
    dest = os.path.realpath(dest)
    os.makedirs(os.path.dirname(dest), exist_ok=True)
    tmp = temp_path(dest, "%d-%s" % (os.getpid(), secrets.token_hex(4)))
    try:
        write(tmp)
        if os.path.exists(dest):
            shutil.copymode(dest, tmp)
        os.replace(tmp, dest)
    except BaseException:
        # tmp + "@" is the partial file Blender's own writer renames to tmp when it is done.
        for stray in (tmp, tmp + "@"):
            if os.path.lexists(stray):
                os.remove(stray)
        raise
    return dest


def write_json(path, data):
    """Writes `data` as indented JSON (atomically, see atomic_save); returns the path."""
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
    return atomic_save(path, write)


def write_report(path, records):
    """Writes the records as a JSON list (atomically, see atomic_save)."""
    return write_json(path, records)
