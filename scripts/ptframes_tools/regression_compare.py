"""Comparison and reporting for the SubD Affector regression renders (no bpy: plain Python and
numpy, unit-tested in tests/scripts/test_regression_compare.py).

Images are compared as 8-bit display values (sRGB, what a person looks at), which are close to
perceptually uniform. Per pixel, the difference is the largest absolute difference over R, G and B,
in levels 0..255. An image matches its reference when it has the same size and

- at most ``FAIL_FRACTION`` (0.1 %, 77 pixels of a 320 x 240 render: a 9 x 9 block) of its pixels
  differ by more than ``PIXEL_THRESHOLD`` (8 levels, about 3 % of the range: smaller steps in
  smooth shading are hard to see even when flicking between the images), and
- the mean difference over all pixels and channels is at most ``MEAN_THRESHOLD`` (1 level), so a
  change of lighting or colour that stays under the pixel threshold everywhere still fails (a
  uniform shift of 2 levels, about the smallest visible on the dark background, fails).

The renders are bit-identical from run to run on one machine (checked); the tolerance absorbs
other rasterisers (Mesa versions, CPUs), which shift shading by a level or two and move a few
scattered anti-aliased silhouette pixels, while a changed deformation or shading moves whole
regions: forcing the brow furrow to another frame type changes 0.2 % to 6 % of the pixels by more
than 8 levels (see tests/blender/test_regression.py).

Geometry is compared as evaluated object-space vertex positions: every coordinate within
``POSITION_TOLERANCE`` (absolute, scene units) of its reference, which is stored rounded to
``POSITION_DECIMALS`` decimals (rounding error 5e-7). The core and Blender's meshes work in single
precision, about 1e-6 at these scene sizes, where other CPUs and compilers (FMA, vector width) may
differ; 1e-4 is still far below a visible change (a pixel of the renders spans 1e-2 to 3e-2 units).

PNG files are read and written here with zlib and numpy (8- and 16-bit grey, grey-alpha, RGB and
RGBA, non-interlaced, every filter type), so nothing beyond numpy is needed.
"""
import argparse
import html
import json
import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from . import batch

PIXEL_THRESHOLD = 8
FAIL_FRACTION = 0.001
MEAN_THRESHOLD = 1.0
DIFFERENCE_SCALE = 10

POSITION_DECIMALS = 6
POSITION_TOLERANCE = 1e-4

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


# --- command line ---------------------------------------------------------------------------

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


# --- PNG ------------------------------------------------------------------------------------

def _paeth_row(row, prior, bpp):
    """Undoes the Paeth filter of one row (lists of byte values, row changed in place)."""
    for x in range(len(row)):
        a = row[x - bpp] if x >= bpp else 0
        b = prior[x]
        c = prior[x - bpp] if x >= bpp else 0
        p = a + b - c
        pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
        if pa <= pb and pa <= pc:
            predictor = a
        elif pb <= pc:
            predictor = b
        else:
            predictor = c
        row[x] = (row[x] + predictor) & 0xFF


def _average_row(row, prior, bpp):
    """Undoes the Average filter of one row (lists of byte values, row changed in place)."""
    for x in range(len(row)):
        a = row[x - bpp] if x >= bpp else 0
        row[x] = (row[x] + ((a + prior[x]) >> 1)) & 0xFF


def _unfilter(data, height, stride, bpp):
    """The raw bytes (height x stride) of filtered PNG scanlines."""
    if len(data) != height * (stride + 1):
        raise ValueError("PNG image data has %d bytes, expected %d"
                         % (len(data), height * (stride + 1)))
    out = np.zeros((height, stride), np.uint8)
    prior = np.zeros(stride, np.int64)
    for y in range(height):
        start = y * (stride + 1)
        kind = data[start]
        row = np.frombuffer(data, np.uint8, stride, start + 1).astype(np.int64)
        if kind == 0:
            pass
        elif kind == 1:
            row = np.cumsum(row.reshape(-1, bpp), axis=0).reshape(-1) & 0xFF
        elif kind == 2:
            row = (row + prior) & 0xFF
        elif kind in (3, 4):
            values, above = row.tolist(), prior.tolist()
            (_average_row if kind == 3 else _paeth_row)(values, above, bpp)
            row = np.array(values, np.int64)
        else:
            raise ValueError("PNG row %d has unknown filter type %d" % (y, kind))
        out[y] = row
        prior = row
    return out


def read_png(path):
    """The pixels of a PNG file: an array (height, width, channels), uint8 or uint16."""
    with open(path, "rb") as f:
        blob = f.read()
    if not blob.startswith(_PNG_SIGNATURE):
        raise ValueError("%s is not a PNG file" % path)
    pos, header, chunks = len(_PNG_SIGNATURE), None, []
    while pos + 8 <= len(blob):
        length, kind = struct.unpack(">I4s", blob[pos:pos + 8])
        body = blob[pos + 8:pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            chunks.append(body)
        elif kind == b"IEND":
            break
    if header is None:
        raise ValueError("%s has no PNG header" % path)
    width, height, depth, color, _compression, _filter, interlace = header
    if color not in _PNG_CHANNELS or depth not in (8, 16) or interlace != 0:
        raise ValueError("%s: unsupported PNG (colour type %d, depth %d, interlace %d)"
                         % (path, color, depth, interlace))
    channels = _PNG_CHANNELS[color]
    bpp = channels * depth // 8
    raw = _unfilter(zlib.decompress(b"".join(chunks)), height, width * bpp, bpp)
    if depth == 16:
        return raw.view(">u2").astype(np.uint16).reshape(height, width, channels)
    return raw.reshape(height, width, channels)


def write_png(path, pixels):
    """Writes an array (height, width, 3 or 4) of uint8 as an 8-bit RGB(A) PNG file."""
    pixels = np.ascontiguousarray(pixels, np.uint8)
    height, width, channels = pixels.shape
    color = {3: 2, 4: 6}[channels]
    rows = np.zeros((height, width * channels + 1), np.uint8)
    rows[:, 1:] = pixels.reshape(height, -1)

    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    blob = (_PNG_SIGNATURE
            + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, color, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows.tobytes(), 9))
            + chunk(b"IEND", b""))
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(blob)
    os.replace(tmp, path)


def rgb8(pixels):
    """An image as (height, width, 3) 8-bit RGB: grey expanded, alpha dropped, 16 bits rounded."""
    if pixels.dtype == np.uint16:
        pixels = ((pixels.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
    if pixels.shape[2] in (1, 2):
        pixels = np.repeat(pixels[:, :, :1], 3, axis=2)
    return np.ascontiguousarray(pixels[:, :, :3])


# --- images ---------------------------------------------------------------------------------

@dataclass
class ImageResult:
    """How an image compares with its reference (differences in 8-bit levels)."""
    passed: bool
    differing_pixels: int = 0
    differing_fraction: float = 0.0
    max_difference: int = 0
    mean_difference: float = 0.0
    message: str = ""


def compare_pixels(reference, image):
    """Compares two images (arrays as read_png returns) by the metric of this module."""
    reference, image = rgb8(reference), rgb8(image)
    if reference.shape != image.shape:
        return ImageResult(False, message="size %dx%d, reference %dx%d" % (
            image.shape[1], image.shape[0], reference.shape[1], reference.shape[0]))
    delta = np.abs(reference.astype(np.int16) - image.astype(np.int16))
    per_pixel = delta.max(axis=2)
    differing = int(np.count_nonzero(per_pixel > PIXEL_THRESHOLD))
    fraction = differing / per_pixel.size
    mean = float(delta.mean())
    passed = fraction <= FAIL_FRACTION and mean <= MEAN_THRESHOLD
    message = ("%d pixels (%.3f%%) differ by more than %d levels (allowed %.3f%%), "
               "max %d, mean %.3f levels (allowed %.1f)"
               % (differing, 100.0 * fraction, PIXEL_THRESHOLD, 100.0 * FAIL_FRACTION,
                  int(per_pixel.max()), mean, MEAN_THRESHOLD))
    return ImageResult(passed, differing, fraction, int(per_pixel.max()), mean, message)


def difference_pixels(reference, image):
    """The absolute difference of two same-sized images, scaled by DIFFERENCE_SCALE, as RGB8."""
    delta = np.abs(rgb8(reference).astype(np.int32) - rgb8(image).astype(np.int32))
    return np.clip(delta * DIFFERENCE_SCALE, 0, 255).astype(np.uint8)


def compare_image_files(reference_path, image_path, difference_path=None):
    """Compares two PNG files; writes the difference image when a path is given and the sizes
    agree. A missing reference fails."""
    if not os.path.exists(reference_path):
        return ImageResult(False, message="no reference %s (run with --update)"
                           % os.path.basename(reference_path))
    reference, image = read_png(reference_path), read_png(image_path)
    result = compare_pixels(reference, image)
    if difference_path is not None and reference.shape[:2] == image.shape[:2]:
        write_png(difference_path, difference_pixels(reference, image))
    return result


# --- geometry -------------------------------------------------------------------------------

@dataclass
class GeometryResult:
    """How evaluated vertex positions compare with their reference."""
    passed: bool
    max_deviation: float = 0.0
    vertex: int = -1
    message: str = ""


def rounded_positions(positions):
    """Positions (N x 3) as lists of floats rounded to POSITION_DECIMALS (for the JSON files)."""
    array = np.round(np.asarray(positions, np.float64).reshape(-1, 3), POSITION_DECIMALS)
    array[array == 0.0] = 0.0  # no "-0.0" in the files
    return array.tolist()


def compare_positions(reference, positions, tolerance=POSITION_TOLERANCE):
    """Compares positions (N x 3) with reference positions: the largest coordinate deviation."""
    if reference is None:
        return GeometryResult(False, float("inf"), message="no reference (run with --update)")
    reference = np.asarray(reference, np.float64).reshape(-1, 3)
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    if reference.shape != positions.shape:
        return GeometryResult(False, float("inf"), message="%d vertices, reference %d"
                              % (len(positions), len(reference)))
    if len(positions) == 0:
        return GeometryResult(True, 0.0, message="no vertices")
    deviation = np.abs(positions - reference).max(axis=1)
    vertex = int(np.argmax(deviation))
    worst = float(deviation[vertex])
    passed = bool(np.all(np.isfinite(positions))) and worst <= tolerance
    return GeometryResult(passed, worst, vertex, "max deviation %.3g at vertex %d (allowed %.0e)"
                          % (worst, vertex, tolerance))


def write_positions(path, scene, frames):
    """Writes a scene's reference positions: frames maps frame -> object name -> N x 3 positions.
    One vertex per line, so that a change shows as a readable diff."""
    def vertex_lines(positions):
        return ",\n".join("[%s]" % ",".join(repr(c) for c in p)
                          for p in rounded_positions(positions))

    frame_texts = []
    for frame, objects in sorted(frames.items()):
        object_texts = ["%s:[\n%s\n]" % (json.dumps(name), vertex_lines(positions))
                        for name, positions in sorted(objects.items())]
        frame_texts.append('"%d":{\n%s\n}' % (frame, ",\n".join(object_texts)))
    text = ('{"scene":%s,\n"decimals":%d,\n"frames":{\n%s\n}}\n'
            % (json.dumps(scene), POSITION_DECIMALS, ",\n".join(frame_texts)))
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def read_positions(path):
    """A scene's reference positions as written by write_positions (frame keys as ints), or None
    when there is no such file."""
    if not os.path.exists(path):
        return None
    with open(path) as f:
        data = json.load(f)
    return {int(frame): objects for frame, objects in data["frames"].items()}


# --- report ---------------------------------------------------------------------------------

@dataclass
class ImageCheck:
    """One rendered image of a scene: paths relative to the report's folder."""
    frame: int
    camera: str
    reference: str
    image: str
    difference: Optional[str]
    result: ImageResult


@dataclass
class GeometryCheck:
    """The evaluated positions of one deformed object at one frame."""
    frame: int
    obj: str
    result: GeometryResult


@dataclass
class SceneReport:
    """Every check of one regression scene; error is set when the scene could not be run. file
    is the .blend file of a scene read from a file ("" for one built in code); seconds what
    running it took."""
    name: str
    title: str
    images: List[ImageCheck] = field(default_factory=list)
    geometry: List[GeometryCheck] = field(default_factory=list)
    error: str = ""
    file: str = ""
    seconds: float = 0.0

    @property
    def passed(self):
        return (not self.error and all(c.result.passed for c in self.images)
                and all(c.result.passed for c in self.geometry))

    def failures(self):
        """One line per failed check."""
        lines = ["%s: %s" % (self.name, self.error)] if self.error else []
        lines += ["%s frame %d camera %s: image %s"
                  % (self.name, c.frame, c.camera, c.result.message)
                  for c in self.images if not c.result.passed]
        lines += ["%s frame %d %s: geometry %s" % (self.name, c.frame, c.obj, c.result.message)
                  for c in self.geometry if not c.result.passed]
        return lines


TITLE = "SubD Affector regression renders"


def summary(scenes, title=TITLE, notes=()):
    """A JSON-ready summary of the checks (for scripts and tests). It holds everything the HTML
    report shows (scene_reports reads it back), so that reports of scenes run apart, e.g. by the
    farm's tasks (scripts/ptf_farm.py), merge into the report one run would have written."""
    return {
        "passed": all(s.passed for s in scenes),
        "title": title,
        "notes": list(notes),
        "thresholds": {"pixel_threshold": PIXEL_THRESHOLD, "fail_fraction": FAIL_FRACTION,
                       "mean_threshold": MEAN_THRESHOLD, "position_tolerance": POSITION_TOLERANCE},
        "scenes": [{
            "name": s.name,
            "title": s.title,
            "file": s.file,
            "seconds": round(s.seconds, 3),
            "passed": s.passed,
            "error": s.error,
            "images": [{"frame": c.frame, "camera": c.camera, "passed": c.result.passed,
                        "reference": c.reference, "image": c.image, "difference": c.difference,
                        "differing_pixels": c.result.differing_pixels,
                        "differing_fraction": c.result.differing_fraction,
                        "max_difference": c.result.max_difference,
                        "mean_difference": c.result.mean_difference,
                        "message": c.result.message} for c in s.images],
            "geometry": [{"frame": c.frame, "object": c.obj, "passed": c.result.passed,
                          "max_deviation": c.result.max_deviation, "vertex": c.result.vertex,
                          "message": c.result.message} for c in s.geometry],
        } for s in scenes],
    }


def scene_reports(data):
    """The SceneReports of a summary() (the inverse of summary's "scenes")."""
    return [SceneReport(
        s["name"], s["title"],
        [ImageCheck(c["frame"], c["camera"], c["reference"], c["image"], c["difference"],
                    ImageResult(c["passed"], c["differing_pixels"], c["differing_fraction"],
                                c["max_difference"], c["mean_difference"], c["message"]))
         for c in s["images"]],
        [GeometryCheck(c["frame"], c["object"],
                       GeometryResult(c["passed"], c["max_deviation"], c["vertex"], c["message"]))
         for c in s["geometry"]],
        s["error"], s["file"], s["seconds"]) for s in data["scenes"]]


def report_notes(override_frame_type=None, update=False, references=""):
    """The notes at the top of a report: what the run changed on purpose."""
    notes = []
    if override_frame_type:
        notes.append("Every SubD Affector modifier was forced to frame type %s."
                     % override_frame_type)
    if update:
        notes.append("References rewritten in %s." % references)
    return notes


_STYLE = """
body { font-family: sans-serif; margin: 1.5em; }
table { border-collapse: collapse; margin-bottom: 1em; }
td, th { border: 1px solid #ccc; padding: 4px 8px; vertical-align: top; text-align: left; }
td.pass, span.pass { color: #186a18; font-weight: bold; }
td.fail, span.fail { color: #b01818; font-weight: bold; }
img { display: block; image-rendering: pixelated; }
.numbers { font-size: 90%; max-width: 22em; }
"""


def _verdict(passed):
    return '<span class="%s">%s</span>' % (("pass", "PASS") if passed else ("fail", "FAIL"))


def _img(path):
    if not path:
        return "<em>none</em>"
    src = html.escape(path.replace(os.sep, "/"))
    return '<a href="%s"><img src="%s" alt="%s"></a>' % (src, src, src)


def write_report(path, title, scenes, notes=()):
    """Writes the HTML report: per scene and frame the reference, new and difference images side
    by side with the numbers, then the geometry checks."""
    out = ["<!DOCTYPE html>", '<html><head><meta charset="utf-8">',
           "<title>%s</title><style>%s</style></head><body>" % (html.escape(title), _STYLE),
           "<h1>%s</h1>" % html.escape(title)]
    for note in notes:
        out.append("<p>%s</p>" % html.escape(note))
    out.append("<p>Images: a pixel differs when a channel differs by more than %d of 255 levels; "
               "an image fails when more than %.2f%% of its pixels differ or the mean difference "
               "exceeds %.1f levels. Difference images are |new &minus; reference| &times; %d. "
               "Geometry: every coordinate within %.0e of the reference.</p>"
               % (PIXEL_THRESHOLD, 100.0 * FAIL_FRACTION, MEAN_THRESHOLD, DIFFERENCE_SCALE,
                  POSITION_TOLERANCE))
    out.append("<table><tr><th>scene</th><th>result</th><th>failed checks</th></tr>")
    for s in scenes:
        failed = sum(not c.result.passed for c in s.images + s.geometry) + bool(s.error)
        out.append('<tr><td><a href="#%s">%s</a></td><td>%s</td><td>%d of %d</td></tr>'
                   % (html.escape(s.name), html.escape(s.name), _verdict(s.passed), failed,
                      len(s.images) + len(s.geometry)))
    out.append("</table>")
    for s in scenes:
        out.append('<h2 id="%s">%s: %s %s</h2>'
                   % (html.escape(s.name), html.escape(s.name), html.escape(s.title),
                      _verdict(s.passed)))
        if s.error:
            out.append('<p class="fail">%s</p>' % html.escape(s.error))
        if s.images:
            out.append("<table><tr><th>frame</th><th>camera</th><th>reference</th><th>new</th>"
                       "<th>difference &times;%d</th><th>numbers</th></tr>" % DIFFERENCE_SCALE)
            for c in s.images:
                out.append('<tr><td>%d</td><td>%s</td><td>%s</td><td>%s</td><td>%s</td>'
                           '<td class="numbers">%s<br>%s</td></tr>'
                           % (c.frame, html.escape(c.camera), _img(c.reference), _img(c.image),
                              _img(c.difference), _verdict(c.result.passed),
                              html.escape(c.result.message)))
            out.append("</table>")
        if s.geometry:
            out.append("<table><tr><th>frame</th><th>object</th><th>result</th>"
                       "<th>numbers</th></tr>")
            for c in s.geometry:
                out.append("<tr><td>%d</td><td>%s</td><td>%s</td><td>%s</td></tr>"
                           % (c.frame, html.escape(c.obj), _verdict(c.result.passed),
                              html.escape(c.result.message)))
            out.append("</table>")
    out.append("</body></html>\n")
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write("\n".join(out))
    os.replace(tmp, path)
