"""frame_types: presets, stroke blending, smoothing and preview colours (plain Python)."""
import unittest

from ptframes_tools import frame_types as ft


class FrameTypes(unittest.TestCase):
    def test_presets_are_the_memos(self):
        self.assertEqual(ft.weights_of('POLY'), (1.0, 1.0))
        self.assertEqual(ft.weights_of('LIMIT'), (0.0, 0.0))
        self.assertEqual(ft.weights_of('POLY_TRANSLATION'), (1.0, 0.0))
        with self.assertRaises(ValueError):
            ft.weights_of('SMOOTH')

    def test_blend_towards_clamps(self):
        self.assertAlmostEqual(ft.blend_towards(0.2, 1.0, 0.5), 0.6)
        self.assertEqual(ft.blend_towards(0.2, 1.0, 2.0), 1.0)
        self.assertEqual(ft.blend_towards(0.2, 1.0, -1.0), 0.2)

    def test_smooth_narrows_a_step_and_keeps_range(self):
        w = [0.0] * 5 + [1.0] * 5
        ring = [[j for j in (i - 1, i + 1) if 0 <= j < 10] for i in range(10)]
        s = ft.smooth(w, ring, iterations=3, factor=0.5)
        self.assertLess(max(abs(s[i + 1] - s[i]) for i in range(9)), 1.0)
        self.assertTrue(all(0.0 <= x <= 1.0 for x in s))
        # Only movable vertices change.
        s = ft.smooth(w, ring, iterations=3, factor=0.5, movable={4})
        self.assertEqual([i for i in range(10) if s[i] != w[i]], [4])

    def test_preview_colours(self):
        self.assertEqual(ft.preview_color(0, 0)[:3], ft.PREVIEW_COLORS['LIMIT'])
        self.assertEqual(ft.preview_color(1, 0)[:3], ft.PREVIEW_COLORS['POLY_TRANSLATION'])
        self.assertEqual(ft.preview_color(1, 1)[:3], ft.PREVIEW_COLORS['POLY'])
        self.assertEqual(ft.classify(1, 0), 'POLY_TRANSLATION')
        self.assertEqual(ft.classify(0.5, 0), 'MIXED')


if __name__ == "__main__":
    unittest.main()
