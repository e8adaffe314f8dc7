"""Converts OpenSubdiv's catmark regression shapes to OBJ files (tags kept), for the shape suite.

    python3 scripts/convert_osd_shapes.py OUT_DIR [--shapes DIR]

DIR defaults to where scripts/install_deps.sh unpacks them (~/.cache/ptframes/opensubdiv/shapes).
Fails, naming the cause, when there are none: the suite must not pass on an empty folder.
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ptframes_tools import osd_shapes  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("--shapes", default=osd_shapes.DEFAULT_SHAPES_DIR,
                    help="folder of OpenSubdiv's regression/shapes/*.h (default: %(default)s)")
    args = ap.parse_args()
    headers = osd_shapes.shape_paths(args.shapes)
    if not headers:
        sys.exit("no catmark_*.h in %s: run scripts/install_deps.sh, which fetches them from "
                 "Debian's opensubdiv source package" % args.shapes)
    os.makedirs(args.out_dir, exist_ok=True)
    for h in headers:
        name = os.path.splitext(os.path.basename(h))[0]
        osd_shapes.convert(h, os.path.join(args.out_dir, name + ".obj"))
    print("converted %d shapes from %s into %s" % (len(headers), args.shapes, args.out_dir))


if __name__ == "__main__":
    main()
