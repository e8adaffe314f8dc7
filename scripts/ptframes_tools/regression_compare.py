"""The SubD Affector regression check's API (no bpy: plain Python, numpy and OpenImageIO,
unit-tested in tests/scripts/test_regression_compare.py): the command line of
scripts/ptf_regression.py here, and from its parts

- regression_images: images read, written and compared with OpenImageIO (the image metric),
- regression_geometry: evaluated vertex positions against their reference files,
- regression_report: the JSON summary and the HTML report.
"""
import argparse
import os
import re

from . import batch
from .regression_geometry import (POSITION_DECIMALS, POSITION_TOLERANCE,  # noqa: F401
                                  GeometryResult, compare_positions, read_positions,
                                  rounded_positions, write_positions)
from .regression_images import (DIFFERENCE_SCALE, FAIL_FRACTION, MEAN_THRESHOLD,  # noqa: F401
                                PIXEL_THRESHOLD, ImageResult, compare_image_files, compare_pixels,
                                read_image, rgb8, write_image)
from .regression_report import (TITLE, GeometryCheck, ImageCheck, SceneReport,  # noqa: F401
                                report_notes, scene_reports, summary, write_report)


def build_parser(scene_names, frame_types, default_out, default_references):
    """The parser of scripts/ptf_regression.py's arguments (the farm, scripts/ptf_farm.py,
    checks its work options with it too). scene_names: the built-in scenes (--only's choices)."""
    ap = argparse.ArgumentParser(
        prog="blender -b --factory-startup --python scripts/ptf_regression.py --",
        description="SubD Affector regression renders: compare with (or --update) the references.")
    ap.add_argument("--out", default=default_out,
                    help="output folder for renders and report.html (default %(default)s)")
    ap.add_argument("--references", default=default_references,
                    help="reference folder (default %(default)s)")
    ap.add_argument("--update", action="store_true",
                    help="rewrite the references from this run instead of comparing")
    ap.add_argument("--only", nargs="+", metavar="NAME", choices=scene_names,
                    help="run only these scenes (%s)" % ", ".join(scene_names))
    ap.add_argument("--override-frame-type", choices=frame_types,
                    help="force every SubD Affector modifier to this frame type")
    ap.add_argument("--files", nargs="+", metavar="FILE",
                    help="also run these .blend files as regression scenes")
    ap.add_argument("--frames", nargs="+", type=int, metavar="F",
                    help="frames to render of the --files scenes (default: each file's range)")
    ap.add_argument("--list", action="store_true",
                    help="print the built-in scenes' names and exit")
    return ap


def check_args(parser, args, scene_names):
    """Checks what argparse alone cannot (usage errors exit 2 through parser.error) and sets
    args.file_scenes: (scene name, absolute path) of every --files file, sorted by path."""
    if args.update and args.override_frame_type:
        parser.error("--update with --override-frame-type would store wrong references")
    if args.frames and not args.files:
        parser.error("--frames goes with --files (the built-in scenes have their own frames)")
    args.file_scenes = []
    taken = {name: "the built-in scene %s" % name for name in scene_names}
    for path in batch.unique_sorted_files(args.files or []):
        if not os.path.isfile(path):
            parser.error("%s: no such file" % path)
        name = file_scene_name(path)
        if name in taken:
            parser.error("%s and %s would both be the scene %s: rename one"
                         % (taken[name], path, name))
        taken[name] = path
        args.file_scenes.append((name, path))


def file_scene_name(path):
    """The scene name of a .blend file: its name without .blend, characters other than letters,
    digits, '-' and '_' as '_' (image names are SCENE.fFRAME.CAMERA.png)."""
    stem = os.path.basename(path)
    if stem.lower().endswith(".blend"):
        stem = stem[:-len(".blend")]
    return re.sub(r"[^A-Za-z0-9_-]", "_", stem) or "_"
