#!/usr/bin/env python3
"""Writes the brow-furrow scene as OBJ files (no Blender needed).

A cage strip of NX x 2 quads whose middle row sinks by DEPTH (deepest in the middle): the fold of
a brow furrow, as in the memo's Figure 1. The skin is a fine grid 0.25 above the strip.

    brow_furrow_scene.py OUT_DIR [--nx 8] [--depth 1.0] [--skin 96x48]

Writes OUT_DIR/cage_rest.obj, OUT_DIR/cage_posed.obj, OUT_DIR/skin.obj.
"""
import argparse
import os

from ptframes_tools.brow_furrow import furrow_strip, grid  # scripts/ is this file's folder


def write_obj(path, verts, faces):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        for v in verts:
            f.write("v %.9g %.9g %.9g\n" % v)
        for face in faces:
            f.write("f " + " ".join(str(k + 1) for k in face) + "\n")
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("--nx", type=int, default=8)
    ap.add_argument("--depth", type=float, default=1.0)
    ap.add_argument("--skin", default="96x48")
    a = ap.parse_args()
    sx, sy = (int(x) for x in a.skin.split("x"))
    os.makedirs(a.out_dir, exist_ok=True)
    write_obj(os.path.join(a.out_dir, "cage_rest.obj"), *furrow_strip(a.nx, 0.0))
    write_obj(os.path.join(a.out_dir, "cage_posed.obj"), *furrow_strip(a.nx, a.depth))
    write_obj(os.path.join(a.out_dir, "skin.obj"), *grid(0.0, float(a.nx), sx, 0.2, 1.8, sy, 0.25))


if __name__ == "__main__":
    main()
