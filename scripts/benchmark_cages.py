#!/usr/bin/env python3
"""Writes the real-shaped benchmark cages as OBJ files (no Blender needed).

    benchmark_cages.py OUT_DIR [--shapes DIR]

OUT_DIR/body.obj      quad-dominant torso tube: 716 quads, 84 extraordinary vertices, 3 boundaries
OUT_DIR/uvsphere.obj  Blender's UV sphere layout, 64 x 32 (two valence-64 poles of triangles)
OUT_DIR/catmark_car.obj, OUT_DIR/catmark_pawn.obj
                      OpenSubdiv's regression shapes (with their crease tags), from the shapes of
                      OpenSubdiv's source package (scripts/install_deps.sh fetches them); skipped
                      with a note when that folder is missing
Blender's Suzanne is added by scripts/ptf_benchmark_blender.py (--export-cages), which has it.
"""
import argparse
import os
import sys

from ptframes_tools import cages, osd_shapes  # scripts/ is this file's folder


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("--shapes", default=osd_shapes.DEFAULT_SHAPES_DIR,
                    help="OpenSubdiv's regression/shapes folder (default: %(default)s)")
    args = ap.parse_args()
    os.makedirs(args.out_dir, exist_ok=True)
    cages.write_obj(os.path.join(args.out_dir, "body.obj"), *cages.body_cage())
    cages.write_obj(os.path.join(args.out_dir, "uvsphere.obj"), *cages.uv_sphere())
    for name in ("catmark_car", "catmark_pawn"):
        header = os.path.join(args.shapes, name + ".h")
        if os.path.exists(header):
            osd_shapes.convert(header, os.path.join(args.out_dir, name + ".obj"))
        else:
            print("benchmark_cages.py: %s not found (run scripts/install_deps.sh)" % header,
                  file=sys.stderr)


if __name__ == "__main__":
    main()
