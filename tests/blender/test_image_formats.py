"""Blender reads every image format it writes, each recognised as that format.

Blender 4.3 detects a file's format by asking each OpenImageIO reader whether the bytes are its
format (OpenImageIO 2.5's `ImageInput::valid_file(IOProxy*)`); Debian 12 has OpenImageIO 2.4,
where blender_modifier/4.3/openimageio_2.4.patch answers it by opening the data through the proxy.
Stubbing that answer out would make every image unreadable or misdetected; this test writes a small
image in each format the build can write and loads it back: the format must be detected and the
pixels (lossless formats: exactly; JPEG: within its loss) must come back.
"""
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402

W, H = 8, 4


def pattern():
    """RGBA floats of a W x H image whose every pixel differs (smooth, so JPEG keeps it)."""
    px = []
    for y in range(H):
        for x in range(W):
            px += [x / (W - 1), y / (H - 1), (x + y) / (W + H - 2), 1.0]
    return px


class ImageFormats(T.unittest.TestCase):
    def test_every_written_format_reads_back_as_itself(self):
        T.reset()
        enum = bpy.types.ImageFormatSettings.bl_rna.properties['file_format'].enum_items
        writable = [e.identifier for e in enum]
        tried = []
        for fmt in ('PNG', 'JPEG', 'BMP', 'TIFF', 'TARGA', 'OPEN_EXR'):
            if fmt not in writable:
                continue
            img = bpy.data.images.new("src_" + fmt, W, H, alpha=True,
                                      float_buffer=fmt == 'OPEN_EXR')
            img.pixels[:] = pattern()
            img.file_format = fmt
            path = os.path.join(T.temp_dir(), "image_" + fmt.lower())
            img.filepath_raw = path
            img.save()
            # The extension is left off: the format must come from the bytes, not the name.
            loaded = bpy.data.images.load(path)
            loaded.reload()
            self.assertEqual(tuple(loaded.size), (W, H), fmt)
            self.assertEqual(loaded.file_format, fmt, fmt)
            got = list(loaded.pixels[:])
            want = pattern()
            # No alpha in the file for these; byte formats store the same values both ways.
            channels = [c for c in range(len(want))
                        if not (c % 4 == 3 and fmt in ('JPEG', 'BMP'))]
            errors = [abs(got[c] - want[c]) for c in channels]
            if fmt == 'JPEG':  # lossy, chroma subsampled: on average close
                self.assertLess(sum(errors) / len(errors), 0.1, fmt)
            else:  # within one 8-bit level (OpenEXR: half floats, closer still)
                self.assertLess(max(errors), 1.0 / 255 + 1e-6, fmt)
            tried.append(fmt)
        print("formats written and read back:", ", ".join(tried))
        self.assertIn('PNG', tried)
        self.assertIn('JPEG', tried)


if __name__ == "__main__":
    T.run([ImageFormats])
