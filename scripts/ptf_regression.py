"""Regression renders of the SubD Affector modifier for look-dev and QA.

Builds the regression scenes from code (ptframes_tools/regression_scenes.py), binds them, poses
them over a few frames, renders fixed cameras with Workbench and compares every image and the
evaluated vertex positions of every deformed object with the references committed under
tests/regression/references/: positions in NAME.json (shared by every Blender), images in
blender-<major.minor>/ (Workbench renders differently across Blender versions). An image matches
when at most 0.1 % of its pixels differ by more than 8 of 255 levels in a channel and the mean
difference is at most 1 level; positions match within 1e-4 (the reasons:
ptframes_tools/regression_compare.py). Writes OUT/report.html (reference, new and difference images
side by side, with the numbers) and OUT/summary.json.

    build/blender/bin/blender -b --factory-startup --python scripts/ptf_regression.py -- \\
        [--out DIR] [--update] [--only NAME ...] [--override-frame-type T] [--references DIR]
        [--files A.blend ... [--frames F ...]] [--list]

--files adds regression scenes saved as .blend files (an asset's own scene: its cameras, its
animation): each is opened, given the same fixed Workbench settings, its SubD Affector modifiers
not bound yet are bound at the frame it opens on, and every frame of its range (or --frames) is
rendered through every camera and compared like the built-in scenes, named after the file (its
name without .blend, characters other than letters, digits, - and _ as _). With --files only the
files run, unless --only names built-in scenes too. --list prints the built-in scenes' names, a
"scene: NAME" line each.

--update rewrites the references of the scenes run from this run's renders and positions.
--override-frame-type forces every SubD Affector modifier to frame type T (the references then
no longer match: a check that the comparison notices a wrong frame type).

Exit status: 0 when everything matches (or the references were updated), 1 on any mismatch or a
scene that could not be run, 2 on usage errors.
"""
import glob
import json
import os
import shutil
import sys
import time
import traceback

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, "scripts"))
from ptframes_tools import regression_compare as compare  # noqa: E402
from ptframes_tools import regression_scenes as scenes  # noqa: E402

DEFAULT_OUT = os.path.join(REPO, "build", "regression")
DEFAULT_REFERENCES = os.path.join(REPO, "tests", "regression", "references")


def say(text):
    print("[ptf_regression] %s" % text, flush=True)


def parse_args(argv):
    """The checked arguments (the parser is plain Python in regression_compare, shared with the
    farm, scripts/ptf_farm.py); usage errors exit with status 2."""
    names = [spec.name for spec in scenes.SCENES]
    parser = compare.build_parser(names, scenes.FRAME_TYPES, DEFAULT_OUT, DEFAULT_REFERENCES)
    args = parser.parse_args(argv)
    compare.check_args(parser, args, names)
    return args


def image_name(scene, frame, camera):
    """Reference and render file name: no scene name holds a '.', so names never collide."""
    return "%s.f%d.%s.png" % (scene, frame, camera)


def prepare_built_in(spec, args):
    """Builds a built-in scene and binds it; returns (bind problems, frames to render)."""
    scenes.build(spec)
    if args.override_frame_type:
        scenes.override_frame_type(args.override_frame_type)
    return scenes.bind_all(), scenes.FRAMES


def prepare_file(path, args):
    """Opens a scene file, applies the fixed render settings and binds what is not bound yet;
    returns (bind problems, frames to render)."""
    import bpy  # only inside Blender; the module's other parts are plain Python
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    scene = bpy.context.scene
    scenes.setup_render(scene)
    if args.override_frame_type:
        scenes.override_frame_type(args.override_frame_type)
    problems = scenes.bind_all(only_unbound=True)
    if not scenes.cameras():
        problems.append("the scene has no camera")
    frames = args.frames or list(range(scene.frame_start, scene.frame_end + 1))
    return problems, frames


def run_scene(report, prepare, args):
    """Builds or opens, binds, poses and renders one scene (its earlier renders in OUT removed
    first); prepare() sets it up (prepare_built_in, prepare_file). Returns its report (with an
    error when the scene could not be run, no checks yet), the evaluated positions (frame ->
    object -> N x 3) and the renders as (frame, camera, file)."""
    image_dir = os.path.join(args.out, "images")
    for old in glob.glob(os.path.join(glob.escape(image_dir), report.name + ".*.png")):
        os.remove(old)
    problems, frames = prepare()
    if problems:
        report.error = "bind failed: " + "; ".join(problems)
        return report, {}, []
    positions, rendered = {}, []
    for frame in frames:
        scenes.set_frame(frame)
        problems = scenes.modifier_errors()
        if problems:
            report.error = "frame %d: %s" % (frame, "; ".join(problems))
            return report, positions, rendered
        positions[frame] = {ob.name: scenes.evaluated_positions(ob)
                            for ob in scenes.deformed_objects()}
        for camera in scenes.cameras():
            name = image_name(report.name, frame, camera.name)
            scenes.render(camera, os.path.join(image_dir, name))
            rendered.append((frame, camera.name, name))
    return report, positions, rendered


def image_references(args):
    """Where this Blender's reference images are: one folder per Blender series."""
    import bpy  # only inside Blender; the module's other parts are plain Python
    return os.path.join(args.references, "blender-%d.%d" % tuple(bpy.app.version[:2]))


def check_scene(report, positions, rendered, args):
    """Compares a scene's renders and positions with its references (the reference images are
    copied next to the renders, so the report stands on its own)."""
    image_dir = os.path.join(args.out, "images")
    for frame, camera, name in rendered:
        base = name[:-len(".png")]
        reference = os.path.join(image_references(args), name)
        copy = os.path.join(image_dir, base + ".ref.png")
        diff = os.path.join(image_dir, base + ".diff.png")
        if os.path.exists(reference):
            shutil.copyfile(reference, copy)
        result = compare.compare_image_files(reference, os.path.join(image_dir, name), diff)
        report.images.append(compare.ImageCheck(
            frame, camera,
            os.path.join("images", base + ".ref.png") if os.path.exists(copy) else "",
            os.path.join("images", name),
            os.path.join("images", base + ".diff.png") if os.path.exists(diff) else "",
            result))
    reference = compare.read_positions(os.path.join(args.references, report.name + ".json"))
    for frame, objects in sorted(positions.items()):
        for name, pos in sorted(objects.items()):
            ref = None if reference is None else reference.get(frame, {}).get(name)
            report.geometry.append(compare.GeometryCheck(frame, name,
                                                         compare.compare_positions(ref, pos)))


def update_scene(report, positions, rendered, args):
    """Rewrites a scene's references (stale images of the scene removed)."""
    image_dir = os.path.join(args.out, "images")
    images = image_references(args)
    os.makedirs(images, exist_ok=True)
    keep = set()
    for frame, camera, name in rendered:
        shutil.copyfile(os.path.join(image_dir, name), os.path.join(images, name))
        keep.add(name)
        updated = compare.ImageResult(True, message="reference updated")
        report.images.append(compare.ImageCheck(frame, camera, os.path.join("images", name),
                                                os.path.join("images", name), "", updated))
    for path in glob.glob(os.path.join(images, report.name + ".f*.png")):
        if os.path.basename(path) not in keep:
            os.remove(path)
    compare.write_positions(os.path.join(args.references, report.name + ".json"), report.name,
                            positions)
    say("UPDATED references of %s: %d images and %s.json in %s"
        % (report.name, len(rendered), report.name, args.references))


def selected_scenes(args):
    """(empty SceneReport, prepare callable) of every scene this run runs, in report order: the
    built-in ones (all of them, or --only's; none with --files but no --only), then the files."""
    chosen = []
    if args.only or not args.files:
        chosen = [(compare.SceneReport(spec.name, spec.title),
                   lambda spec=spec: prepare_built_in(spec, args))
                  for spec in scenes.SCENES if not args.only or spec.name in args.only]
    chosen += [(compare.SceneReport(name, path, file=path),
                lambda path=path: prepare_file(path, args))
               for name, path in args.file_scenes]
    return chosen


def main(argv):
    args = parse_args(argv)
    if args.list:  # one "scene: NAME" line each, easy to pick out of Blender's own output
        for spec in scenes.SCENES:
            print("scene: %s" % spec.name)
        return 0
    args.out = os.path.abspath(args.out)
    args.references = os.path.abspath(args.references)
    os.makedirs(os.path.join(args.out, "images"), exist_ok=True)
    started = time.time()
    reports = []
    for empty, prepare in selected_scenes(args):
        t0 = time.time()
        try:
            report, positions, rendered = run_scene(empty, prepare, args)
        except Exception:  # a broken scene is a failure of this scene, the others still run
            report, positions, rendered = empty, {}, []
            report.error = "exception: " + traceback.format_exc().strip().splitlines()[-1]
            traceback.print_exc()
        if not report.error:
            (update_scene if args.update else check_scene)(report, positions, rendered, args)
        report.seconds = time.time() - t0
        reports.append(report)
        verdict = "FAIL" if not report.passed else "UPDATED" if args.update else "PASS"
        say("%s %s (%d images, %d geometry checks, %.1f s)"
            % (verdict, report.name, len(report.images), len(report.geometry), report.seconds))
        for line in report.failures():
            say("  FAIL " + line)
    notes = compare.report_notes(args.override_frame_type, args.update, args.references)
    report_path = os.path.join(args.out, "report.html")
    compare.write_report(report_path, compare.TITLE, reports, notes)
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(compare.summary(reports, compare.TITLE, notes), f, indent=1)
    failed = [r.name for r in reports if not r.passed]
    say("report: %s (%.1f s)" % (report_path, time.time() - started))
    if failed:
        say("FAILED: %s" % ", ".join(failed))
        return 1
    say("references updated" if args.update else "all %d scenes match" % len(reports))
    return 0


if __name__ == "__main__":
    # Blender exits 0 after a script's uncaught exception unless --python-exit-code is given.
    try:
        status = main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
    except Exception:
        traceback.print_exc()
        status = 1
    sys.exit(status)
