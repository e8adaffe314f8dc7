"""Images of the regression renders: read, written and compared with OpenImageIO (no bpy).

Images are compared as 8-bit display values (sRGB, what a person looks at), which are close to
perceptually uniform. Per pixel, the difference is the largest absolute difference over R, G and B,
in levels 0..255. An image matches its reference when it has the same size and

- at most ``FAIL_FRACTION`` (0.1 %, 77 pixels of a 320 x 240 render: a 9 x 9 block) of its pixels
  differ by more than ``PIXEL_THRESHOLD`` (8 levels, about 3 % of the range: smaller steps in
  smooth shading are hard to see even when flicking between the images), and
- the mean difference over all pixels and channels is at most ``MEAN_THRESHOLD`` (1 level), so a
  change of lighting or colour that stays under the pixel threshold everywhere still fails (a
  uniform shift of 2 levels, about the smallest visible on the dark background, fails).

The counts and means are OpenImageIO's own (``ImageBufAlgo.compare``, what ``idiff`` reports).
The renders are bit-identical from run to run on one machine (checked); the tolerance absorbs
other rasterisers (Mesa versions, CPUs), which shift shading by a level or two and move a few
scattered anti-aliased silhouette pixels, while a changed deformation or shading moves whole
regions: forcing the brow furrow to another frame type changes 0.2 % to 6 % of the pixels by more
than 8 levels (see tests/blender/test_regression.py).
"""
import os
from dataclasses import dataclass

import numpy as np
import OpenImageIO as oiio

PIXEL_THRESHOLD = 8
FAIL_FRACTION = 0.001
MEAN_THRESHOLD = 1.0
DIFFERENCE_SCALE = 10


def rgb8(pixels):
    """An image array (height, width, channels) as (height, width, 3) 8-bit RGB: grey expanded,
    alpha dropped, 16 bits rounded."""
    if pixels.dtype == np.uint16:
        pixels = ((pixels.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
    if pixels.shape[2] in (1, 2):
        pixels = np.repeat(pixels[:, :, :1], 3, axis=2)
    return np.ascontiguousarray(pixels[:, :, :3], np.uint8)


def read_image(path):
    """The pixels of an image file (any format OpenImageIO reads, detected by its contents) as
    (height, width, 3) 8-bit RGB. Raises ValueError naming the file when it cannot be read."""
    buf = oiio.ImageBuf(path)
    pixels = None if buf.has_error else buf.get_pixels(oiio.UINT8)
    if pixels is None or buf.has_error or pixels.ndim != 3:
        raise ValueError("%s is not a readable image: %s" % (path, buf.geterror() or "no pixels"))
    return rgb8(pixels)


def _image_buf(pixels):
    """An 8-bit RGB ImageBuf holding an image array."""
    pixels = rgb8(pixels)
    height, width, channels = pixels.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(width, height, channels, oiio.UINT8))
    buf.set_pixels(oiio.ROI.All, pixels)
    return buf


def _write(buf, path):
    """Writes an ImageBuf as 8 bits per channel, whole or not at all (a temporary file of the same
    format beside it, then renamed)."""
    stem, ext = os.path.splitext(path)
    tmp = stem + ".tmp" + ext
    if not buf.write(tmp, oiio.UINT8):
        raise ValueError("cannot write %s: %s" % (path, buf.geterror()))
    os.replace(tmp, path)


def write_image(path, pixels):
    """Writes an image array (height, width, channels) as an 8-bit RGB file of the format its
    extension names."""
    _write(_image_buf(pixels), path)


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
    """Compares two image arrays by the metric of this module."""
    a, b = _image_buf(reference), _image_buf(image)
    spec_a, spec_b = a.spec(), b.spec()
    if (spec_a.width, spec_a.height) != (spec_b.width, spec_b.height):
        return ImageResult(False, message="size %dx%d, reference %dx%d" % (
            spec_b.width, spec_b.height, spec_a.width, spec_a.height))
    # Levels are integers: "more than 8 levels" is a difference above 8.5 / 255.
    threshold = (PIXEL_THRESHOLD + 0.5) / 255.0
    result = oiio.ImageBufAlgo.compare(a, b, threshold, threshold)
    differing = int(result.nfail)
    fraction = differing / float(spec_a.width * spec_a.height)
    mean = float(result.meanerror) * 255.0
    largest = int(round(float(result.maxerror) * 255.0))
    passed = fraction <= FAIL_FRACTION and mean <= MEAN_THRESHOLD
    message = ("%d pixels (%.3f%%) differ by more than %d levels (allowed %.3f%%), "
               "max %d, mean %.3f levels (allowed %.1f)"
               % (differing, 100.0 * fraction, PIXEL_THRESHOLD, 100.0 * FAIL_FRACTION,
                  largest, mean, MEAN_THRESHOLD))
    return ImageResult(passed, differing, fraction, largest, mean, message)


def compare_image_files(reference_path, image_path, difference_path=None):
    """Compares two image files; writes the difference image (|new - reference| x
    DIFFERENCE_SCALE) when a path is given and the sizes agree. A missing reference fails."""
    if not os.path.exists(reference_path):
        return ImageResult(False, message="no reference %s (run with --update)"
                           % os.path.basename(reference_path))
    reference, image = read_image(reference_path), read_image(image_path)
    result = compare_pixels(reference, image)
    if difference_path is not None and reference.shape == image.shape:
        difference = oiio.ImageBufAlgo.absdiff(_image_buf(reference), _image_buf(image))
        _write(oiio.ImageBufAlgo.mul(difference, float(DIFFERENCE_SCALE)), difference_path)
    return result
