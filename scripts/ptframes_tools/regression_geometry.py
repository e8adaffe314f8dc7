"""Geometry of the regression scenes: evaluated object-space vertex positions against their
reference files (no bpy).

Every coordinate must be within ``POSITION_TOLERANCE`` (absolute, scene units) of its reference,
which is stored rounded to ``POSITION_DECIMALS`` decimals (rounding error 5e-7). The core and
Blender's meshes work in single precision, about 1e-6 at these scene sizes, where other CPUs and
compilers (FMA, vector width) may differ; 1e-4 is still far below a visible change (a pixel of the
renders spans 1e-2 to 3e-2 units).
"""
import json
import os
from dataclasses import dataclass

import numpy as np

POSITION_DECIMALS = 6
POSITION_TOLERANCE = 1e-4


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
