"""The regression run's report (no bpy): per scene the image and geometry checks, as a JSON
summary that reports of scenes run apart merge from (the farm's tasks) and as an HTML page with
the reference, new and difference images side by side."""
import html
import os
from dataclasses import dataclass, field
from typing import List, Optional

from .regression_geometry import POSITION_TOLERANCE, GeometryResult
from .regression_images import (DIFFERENCE_SCALE, FAIL_FRACTION, MEAN_THRESHOLD, PIXEL_THRESHOLD,
                                ImageResult)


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
