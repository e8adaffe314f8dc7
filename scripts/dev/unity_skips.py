#!/usr/bin/env python3
"""Files to compile outside Blender's unity builds, read off a failed build's log.

    ninja -k 0 ... 2>&1 | tee build.log
    scripts/dev/unity_skips.py build.log BLENDER_SOURCE_ROOT

For every unity translation unit that failed, prints each source file that was being compiled when
an error came (it redefines a name an earlier file of its batch defines), and, when its errors sit
only in headers (a macro of an earlier file broke them), the file included just before it too. The
paths, relative to Blender's source root, go into ptf_unity_skip of
blender_modifier/<series>/unity_build.cmake. Run again after the next build: removing files re-forms
the batches after them.
"""
import os
import re
import sys

ANSI = re.compile(r"\x1b\[[0-9;]*m")
FAILED = re.compile(r"^FAILED: (\S*/Unity/unity_\d+_(?:c|cxx)\.(?:c|cxx)\.o)")
INCLUDED = re.compile(r"^In file included from (\S*/Unity/unity_\d+_(?:c|cxx)\.(?:c|cxx)):(\d+):")
ERROR = re.compile(r"^(\S+?):\d+:\d+: error:")


def batch_sources(unity_file):
    """The sources a unity file includes, by line number."""
    sources = {}
    with open(unity_file) as f:
        for number, line in enumerate(f, 1):
            m = re.match(r'#include "(.*)"', line)
            if m:
                sources[number] = m.group(1)
    return sources


def main(log_path, source_root, build_dir="."):
    lines = [ANSI.sub("", text.rstrip("\n")) for text in open(log_path, errors="replace")]
    skips = []
    unity, current, errors = None, None, {}  # errors: unity line -> error files

    def flush():
        if not unity:
            return
        sources = batch_sources(os.path.join(build_dir, unity))
        real = {n: os.path.realpath(p) for n, p in sources.items()}
        by_path = {p: n for n, p in real.items()}
        for line_no, files in errors.items():
            # An error inside one of the batch's sources names its culprit itself (clang repeats
            # no include stack for a file it already showed).
            own = sorted(by_path[f] for f in files if f in by_path)
            if own:
                chosen = own
            elif line_no in sources:  # only in headers: an earlier file's macro leaked
                chosen = [line_no]
            else:
                continue
            if not own:
                earlier = [n for n in sources if n < line_no]
                if earlier:
                    chosen.insert(0, max(earlier))
            for n in chosen:
                rel = os.path.relpath(real[n], os.path.realpath(source_root))
                if rel not in skips:
                    skips.append(rel)

    for line in lines:
        if FAILED.match(line):
            flush()
            unity, current, errors = None, None, {}
            continue
        m = INCLUDED.match(line)
        if m:
            unity, current = m.group(1), int(m.group(2))
            continue
        e = ERROR.match(line)
        if e and current is not None:
            errors.setdefault(current, set()).add(os.path.realpath(os.path.join(build_dir, e.group(1))))
    flush()
    print("\n".join(skips))


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(*sys.argv[1:])
