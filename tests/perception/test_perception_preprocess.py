"""Preprocessing: centre crop, exact coordinate maps, 8-bit quantization through one LUT."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.errors import InputError, ModelError
from payload.model.backend import TensorSpec
from payload.model.metadata import ModelMetadata
from payload.perception.preprocess import (
    apply_lut,
    check_input_spec,
    crop_geometry,
    crop_resize,
    input_lut,
    to_gray,
    to_rgb,
)

sizes = st.integers(min_value=8, max_value=4000)
model_sizes = st.integers(min_value=4, max_value=640)


def spec(shape=(1, 512, 512, 1), dtype=np.uint8, scale=1 / 255, zp=0) -> TensorSpec:
    return TensorSpec("image", shape, np.dtype(dtype), scale, zp)


def test_1080p_to_512_crops_the_centre_square():
    g = crop_geometry(1920, 1080, 512, 512)
    assert (g.x0, g.y0, g.crop_w, g.crop_h, g.k) == (420, 0, 1080, 1080, 2)
    u, v = g.to_source(-0.5, -0.5)  # the model's outer corner is the crop's outer corner
    assert (u, v) == (419.5, -0.5)
    u, v = g.to_source(511.5, 511.5)
    assert (u, v) == pytest.approx((1499.5, 1079.5))


@settings(max_examples=200, deadline=None)
@given(sizes, sizes, model_sizes, model_sizes)
def test_crop_has_model_aspect_and_lies_inside_the_source(sw, sh, mw, mh):
    g = crop_geometry(sw, sh, mw, mh)
    assert g.x0 >= 0 and g.x0 + g.crop_w <= sw and g.y0 >= 0 and g.y0 + g.crop_h <= sh
    assert g.crop_w % g.k == 0 and g.crop_h % g.k == 0
    assert g.crop_w == sw or g.crop_h == sh or g.k > 1  # the largest crop (up to the k trim)
    if g.crop_w >= 50 and g.crop_h >= 50:  # aspect preserved up to rounding of the crop
        assert g.crop_w / g.crop_h == pytest.approx(mw / mh, rel=0.05)


@settings(max_examples=200, deadline=None)
@given(
    sizes,
    sizes,
    model_sizes,
    model_sizes,
    st.floats(-1000, 5000, allow_nan=False),
    st.floats(-1000, 5000, allow_nan=False),
)
def test_coordinate_maps_round_trip(sw, sh, mw, mh, u, v):
    g = crop_geometry(sw, sh, mw, mh)
    x, y = g.to_model(u, v)
    uu, vv = g.to_source(x, y)
    assert uu == pytest.approx(u, abs=1e-6) and vv == pytest.approx(v, abs=1e-6)
    xx, yy = g.to_model(*g.to_source(x, y))
    assert xx == pytest.approx(x, abs=1e-6) and yy == pytest.approx(y, abs=1e-6)


@pytest.mark.parametrize("src", [(1920, 1080), (1280, 720), (640, 480), (512, 512), (300, 500), (1000, 999)])
@pytest.mark.parametrize("axis", [0, 1])
def test_resize_follows_the_coordinate_map(src, axis):
    """On a linear ramp across the crop, each model pixel holds the ramp at its mapped source coordinate.

    The ramp rises about 2 grey levels per model pixel, so a map off by half a model pixel would
    shift the mean error by about 1 level (a quarter pixel by 0.5); uint8 rounding in the two
    resize steps bounds each pixel's error by 1.5.
    """
    sw, sh = src
    mw = mh = 128
    g = crop_geometry(sw, sh, mw, mh)
    n, start, length = (sw, g.x0, g.crop_w) if axis == 1 else (sh, g.y0, g.crop_h)
    slope = 250.0 / length

    def ramp(c):
        return np.clip((c - start) * slope, 0, 250)

    line = ramp(np.arange(n, dtype=np.float64)).round()
    img = np.broadcast_to(line[None, :] if axis == 1 else line[:, None], (sh, sw)).astype(np.uint8)
    out = crop_resize(np.ascontiguousarray(img), g).astype(np.float64)
    xs, ys = np.meshgrid(np.arange(mw), np.arange(mh))
    u, v = g.to_source(xs, ys)
    err = (out - ramp(u if axis == 1 else v))[1:-1, 1:-1]  # the outermost pixels clamp at the border
    assert np.abs(err).max() <= 1.5
    assert abs(err.mean()) < 0.4  # rounding of the uint8 steps biases by up to ~0.3


def test_gray_conversions():
    bgr = np.zeros((4, 5, 3), np.uint8)
    bgr[..., 2] = 255  # pure red
    assert to_gray(bgr)[0, 0] == 76  # OpenCV BT.601: 0.299 * 255
    bgra = np.dstack([bgr, np.full((4, 5), 7, np.uint8)])
    assert np.array_equal(to_gray(bgra), to_gray(bgr))
    gray = np.arange(20, dtype=np.uint8).reshape(4, 5)
    assert to_gray(gray) is gray
    assert np.array_equal(to_gray(gray[:, :, None]), gray)
    with pytest.raises(InputError, match="uint8"):
        to_gray(np.zeros((4, 5), np.float32))
    with pytest.raises(InputError, match="shape"):
        to_gray(np.zeros((4, 5, 2), np.uint8))


def test_rgb_conversions():
    """Colour models get RGB: BGR(A) frames swapped, a gray frame repeated into all three."""
    bgr = np.zeros((4, 5, 3), np.uint8)
    bgr[..., 2] = 255  # pure red in OpenCV's BGR
    bgr[..., 0] = 10
    assert to_rgb(bgr)[0, 0].tolist() == [255, 0, 10]
    bgra = np.dstack([bgr, np.full((4, 5), 7, np.uint8)])
    assert np.array_equal(to_rgb(bgra), to_rgb(bgr))
    gray = np.arange(20, dtype=np.uint8).reshape(4, 5)
    assert np.array_equal(to_rgb(gray), np.dstack([gray] * 3))
    assert np.array_equal(to_rgb(gray[:, :, None]), np.dstack([gray] * 3))
    with pytest.raises(InputError, match="uint8"):
        to_rgb(np.zeros((4, 5, 3), np.float32))
    with pytest.raises(InputError, match="shape"):
        to_rgb(np.zeros((4, 5, 2), np.uint8))


@settings(max_examples=40, deadline=None)
@given(
    st.integers(8, 300),
    st.integers(8, 300),
    st.integers(4, 96),
    st.integers(4, 96),
    st.integers(0, 2**32 - 1),
)
def test_rgb_crop_resize_is_the_gray_path_on_each_plane(sw, sh, mw, mh, seed):
    """A colour model's input is, plane by plane, exactly what a gray model would get from that
    plane alone: the crop, box average and bilinear step are the same map for every channel."""
    rng = np.random.default_rng(seed)
    bgr = rng.integers(0, 256, (sh, sw, 3), dtype=np.uint8)
    g = crop_geometry(sw, sh, mw, mh)
    rgb = crop_resize(bgr, g, 3)
    assert rgb.shape == (mh, mw, 3) and rgb.dtype == np.uint8
    for c, plane in enumerate((2, 1, 0)):  # R, G, B come from OpenCV's channels 2, 1, 0
        assert np.array_equal(rgb[..., c], crop_resize(np.ascontiguousarray(bgr[..., plane]), g, 1))


def test_crop_resize_channels_other_than_grey_or_rgb_are_refused():
    g = crop_geometry(32, 32, 16, 16)
    with pytest.raises(ModelError, match=r"expected 1 \(grey\) or 3 \(RGB\)"):
        crop_resize(np.zeros((32, 32, 3), np.uint8), g, 2)


def test_apply_lut_maps_every_rgb_channel_alike():
    lut = (255 - np.arange(256)).astype(np.uint8)
    img = np.array([[[0, 100, 255]]], np.uint8)
    assert apply_lut(img, lut).tolist() == [[[255, 155, 0]]]


@settings(max_examples=100, deadline=None)
@given(
    st.sampled_from([np.uint8, np.int8]),
    st.floats(1e-6, 1.0),
    st.integers(-128, 255),
    st.floats(1e-7, 0.1),
    st.floats(-2.0, 2.0),
)
def test_lut_is_the_affine_quantization_of_the_metadata_normalization(dtype, scale, zp, in_scale, in_offset):
    info = np.iinfo(dtype)
    zp = int(np.clip(zp, info.min, info.max))
    meta = ModelMetadata(input_scale=in_scale, input_offset=in_offset)
    lut = input_lut(meta, spec(dtype=dtype, scale=scale, zp=zp))
    assert lut.dtype == np.dtype(dtype) and lut.shape == (256,)
    real = np.arange(256) * in_scale + in_offset
    # dequantizing the table gives back the training-time float, to within half a step (or clipped)
    deq = (lut.astype(np.float64) - zp) * scale
    inside = (lut > info.min) & (lut < info.max)
    assert np.all(np.abs(deq[inside] - real[inside]) <= scale / 2 + 1e-9)
    assert np.all(np.diff(lut.astype(int)) >= 0)  # monotone


def test_lut_absorbs_the_papers_double_division_by_255():
    """Trained on pixel/255/255: a model quantized for that range still gets the full 0..255 code range."""
    meta = ModelMetadata(input_scale=1 / 255 / 255)
    lut = input_lut(meta, spec(dtype=np.int8, scale=1 / 255 / 255, zp=-128))
    assert lut[0] == -128 and lut[255] == 127
    assert np.array_equal(lut.astype(int), np.arange(256) - 128)
    naive = input_lut(ModelMetadata(input_scale=1 / 255), spec(dtype=np.int8, scale=1 / 255 / 255, zp=-128))
    assert (naive == 127).sum() > 250  # hard-coding /255 would saturate nearly every pixel


def test_apply_lut_int8():
    lut = (np.arange(256) - 128).astype(np.int8)
    img = np.array([[0, 128, 255]], np.uint8)
    out = apply_lut(img, lut)
    assert out.dtype == np.int8 and out.tolist() == [[-128, 0, 127]]


def test_check_input_spec():
    assert check_input_spec(spec()) == (512, 512)
    assert check_input_spec(spec(shape=(1, 96, 128))) == (96, 128)
    with pytest.raises(ModelError, match="8-bit"):
        check_input_spec(spec(dtype=np.float32))
    with pytest.raises(ModelError, match="dynamic"):
        check_input_spec(spec(shape=(1, -1, -1, 1)))
    with pytest.raises(ModelError, match="has 3 channels but its metadata says channels 1"):
        check_input_spec(spec(shape=(1, 64, 64, 3)))
    with pytest.raises(ModelError, match="grayscale"):
        check_input_spec(spec(shape=(1, 64, 64, 2)))
    with pytest.raises(ModelError, match="quantization"):
        input_lut(ModelMetadata(), spec(scale=0.0))


def test_check_input_spec_for_a_colour_model():
    """The metadata's channels decide: [1, H, W, 3] is right for channels 3, a gray input is not."""
    assert check_input_spec(spec(shape=(1, 64, 96, 3)), 3) == (64, 96)
    with pytest.raises(ModelError, match="has 1 channel but its metadata says channels 3"):
        check_input_spec(spec(shape=(1, 64, 64, 1)), 3)
    with pytest.raises(ModelError, match="RGB"):
        check_input_spec(spec(shape=(1, 64, 64)), 3)
    with pytest.raises(ModelError, match="channels 2"):
        check_input_spec(spec(shape=(1, 64, 64, 2)), 2)
