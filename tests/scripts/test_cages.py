"""The real-shaped benchmark cages (scripts/ptframes_tools/cages.py) and OpenSubdiv's shape-file
reader (osd_shapes.py), without Blender."""
import math
import os
import sys
import tempfile
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts"))
from ptframes_tools import cages, osd_shapes  # noqa: E402


def edges_of(faces):
    count = {}
    for f in faces:
        for k in range(len(f)):
            a, b = f[k], f[(k + 1) % len(f)]
            count.setdefault((min(a, b), max(a, b)), []).append((a, b))
    return count


def boundary_loops(faces):
    """Number of closed loops of edges used by one face."""
    nxt = {}
    for e, uses in edges_of(faces).items():
        if len(uses) == 1:
            a, b = uses[0]
            nxt[a] = b
    seen, loops = set(), 0
    for start in nxt:
        if start in seen:
            continue
        loops += 1
        v = start
        while v not in seen:
            seen.add(v)
            v = nxt[v]
    return loops


class BodyCage(unittest.TestCase):
    def setUp(self):
        self.verts, self.faces = cages.body_cage()

    def test_quad_dominant_with_the_extraordinary_vertices_of_a_character_cage(self):
        self.assertEqual(len(self.faces), 716)
        self.assertTrue(all(len(f) == 4 for f in self.faces))
        interior = {}
        boundary = {v for e, uses in edges_of(self.faces).items() if len(uses) == 1 for v in e}
        valence = {}
        for a, b in edges_of(self.faces):
            valence[a] = valence.get(a, 0) + 1
            valence[b] = valence.get(b, 0) + 1
        for v, n in valence.items():
            if v not in boundary:
                interior[n] = interior.get(n, 0) + 1
        self.assertEqual((interior.get(3), interior.get(5)), (42, 42))
        self.assertEqual(set(interior) - {3, 4, 5}, set())

    def test_manifold_consistently_wound_with_three_open_boundaries(self):
        for e, uses in edges_of(self.faces).items():
            self.assertLessEqual(len(uses), 2, e)
            if len(uses) == 2:  # opposite directions: one orientation
                self.assertEqual(uses[0], uses[1][::-1], e)
        self.assertEqual(boundary_loops(self.faces), 3)

    def test_every_quad_is_convex(self):
        # Surface Deform refuses concave polygons; the edge rotations are relaxed away.
        def sub(a, b):
            return [a[i] - b[i] for i in range(3)]

        def cross(a, b):
            return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]

        for f in self.faces:
            p = [self.verts[i] for i in f]
            turns = [cross(sub(p[(k + 1) % 4], p[k]), sub(p[(k + 2) % 4], p[(k + 1) % 4])) for k in range(4)]
            normal = [sum(t[i] for t in turns) for i in range(3)]
            for t in turns:
                self.assertGreater(sum(t[i] * normal[i] for i in range(3)), 0.0, f)


class UvSphere(unittest.TestCase):
    def test_blenders_layout_with_two_valence_64_poles(self):
        verts, faces = cages.uv_sphere()
        self.assertEqual((len(verts), len(faces)), (1986, 2048))
        self.assertEqual(sum(1 for f in faces if len(f) == 3), 128)
        self.assertEqual(cages.valence_histogram(verts, faces), {4: 1984, 64: 2})
        for v in verts:
            self.assertAlmostEqual(math.sqrt(sum(c * c for c in v)), 1.0, places=12)
        self.assertEqual(boundary_loops(faces), 0)


class OsdShapes(unittest.TestCase):
    HEADER = ('//  Copyright line\n'
              'static const std::string catmark_example =\n'
              '"# a comment\\n"\n'
              '"v 0 0 0\\n"\n'
              '"v 1 0 0\\n"\n'
              '"v 1 1 0\\n"\n'
              '"f 1 2 3\\n"\n'
              '"t crease 2/1/0 0 1 4.5\\n"\n'
              '"t interpolateboundary 1/0/0 2\\n"\n'
              ';\n')

    def test_header_gives_the_obj_text_with_its_tags(self):
        self.assertEqual(osd_shapes.shape_obj_text(self.HEADER),
                         "# a comment\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nt crease 2/1/0 0 1 4.5\n"
                         "t interpolateboundary 1/0/0 2\n")

    def test_a_header_without_a_string_is_refused(self):
        with self.assertRaises(ValueError):
            osd_shapes.shape_obj_text("// nothing here\nint x = 1;\n")

    def test_convert_writes_the_obj_atomically(self):
        with tempfile.TemporaryDirectory() as d:
            header = os.path.join(d, "catmark_example.h")
            with open(header, "w") as f:
                f.write(self.HEADER)
            out = os.path.join(d, "catmark_example.obj")
            osd_shapes.convert(header, out)
            with open(out) as f:
                self.assertIn("t crease 2/1/0 0 1 4.5", f.read())
            self.assertEqual(sorted(os.listdir(d)), ["catmark_example.h", "catmark_example.obj"])
            self.assertEqual(osd_shapes.shape_paths(d), [header])


if __name__ == "__main__":
    unittest.main()
