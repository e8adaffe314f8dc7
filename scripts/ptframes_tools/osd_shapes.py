"""OpenSubdiv's regression shapes (regression/shapes/*.h in OpenSubdiv's source package) as OBJ
text, no bpy.

Each shape file is a C++ header holding one OBJ file (with OpenSubdiv's `t` tags) as a string
literal, one source line per OBJ line:

    static const std::string catmark_pawn =
    "v 1.747780 -1.275885 0.524901\\n"
    ...
    ;

shape_obj_text() returns that OBJ text unchanged (tags included), so what ptframes reads is what
OpenSubdiv's own regression tests read.
"""
import glob
import os
import re

#: Where scripts/install_deps.sh unpacks the shapes of Debian's OpenSubdiv source package.
DEFAULT_SHAPES_DIR = os.path.join(os.path.expanduser(os.environ.get("PTF_CACHE", "~/.cache/ptframes")),
                                  "opensubdiv", "shapes")

_LITERAL = re.compile(r'^\s*"((?:[^"\\]|\\.)*)"\s*;?\s*$')


def shape_obj_text(header_text):
    """The OBJ text of one shape header. Raises ValueError when the header holds no string."""
    lines = []
    for raw in header_text.splitlines():
        m = _LITERAL.match(raw)
        if m:
            lines.append(m.group(1).replace("\\n", "\n").replace('\\"', '"').replace("\\t", "\t")
                         .replace("\\\\", "\\"))
    if not lines:
        raise ValueError("no OBJ string literal in the shape header")
    return "".join(lines)


def shape_paths(shapes_dir=DEFAULT_SHAPES_DIR, prefix="catmark_"):
    """The shape headers of one scheme, sorted by name."""
    return sorted(glob.glob(os.path.join(shapes_dir, prefix + "*.h")))


def convert(header_path, obj_path):
    """Writes the shape's OBJ next to nothing else: a temporary file renamed over obj_path."""
    with open(header_path) as f:
        text = shape_obj_text(f.read())
    tmp = obj_path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, obj_path)
