"""decode_glyph reads a black-and-white PNG with OpenCV and anything else with Pillow: both
must give the mask Pillow gives."""

import io

import numpy as np
import pytest
from PIL import Image

from calli.formats import decode_glyph, encode_glyph


@pytest.mark.parametrize("mode", ["1", "L", "RGB", "P", "LA", "RGBA", "I;16"])
def test_every_png_kind_reads_as_pillow_reads_it(mode):
    rng = np.random.default_rng(1)
    m = rng.random((48, 70)) < 0.3
    im = Image.fromarray(np.where(m, 0, 255).astype(np.uint8)).convert(mode)
    buf = io.BytesIO()
    im.save(buf, "PNG")
    data = buf.getvalue()
    want = np.asarray(Image.open(io.BytesIO(data)).convert("L")) < 128
    np.testing.assert_array_equal(decode_glyph(data), want)


def test_grey_levels_and_our_own_png():
    rng = np.random.default_rng(2)
    grey = (rng.random((30, 40)) * 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(grey).save(buf, "PNG")
    np.testing.assert_array_equal(decode_glyph(buf.getvalue()), grey < 128)
    m = rng.random((33, 65)) < 0.5
    np.testing.assert_array_equal(decode_glyph(encode_glyph(m)), m)
