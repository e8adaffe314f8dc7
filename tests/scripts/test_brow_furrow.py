"""The shared brow-furrow geometry (scripts/ptframes_tools/brow_furrow.py), without Blender."""
import math
import os
import sys
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts"))
from ptframes_tools import brow_furrow  # noqa: E402


class BrowFurrow(unittest.TestCase):
    def test_strip_sinks_its_middle_row_deepest_in_the_middle(self):
        verts, faces = brow_furrow.furrow_strip(8, 1.0)
        self.assertEqual((len(verts), len(faces)), (27, 16))
        self.assertEqual([v[2] for v in verts[:9] + verts[18:]], [0.0] * 18)
        self.assertAlmostEqual(verts[9 + 4][2], -1.0, places=12)
        self.assertAlmostEqual(verts[9 + 2][2], -math.sin(math.pi / 4), places=12)

    def test_grid_spans_its_box_with_counter_clockwise_quads(self):
        verts, faces = brow_furrow.grid(0.0, 8.0, 4, 0.2, 1.8, 2, 0.25)
        self.assertEqual((verts[0], verts[-1]), ((0.0, 0.2, 0.25), (8.0, 1.8, 0.25)))
        for f in faces:  # positive signed area seen from +Z
            a = sum(verts[f[k]][0] * verts[f[(k + 1) % 4]][1] - verts[f[(k + 1) % 4]][0] * verts[f[k]][1]
                    for k in range(4))
            self.assertGreater(a, 0.0)


if __name__ == "__main__":
    unittest.main()
