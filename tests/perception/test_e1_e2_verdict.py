"""E1 box blur, E2 temporal history and the central-square verdict."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from payload.perception.e1 import box_blur_unsafe
from payload.perception.e2 import TemporalHistory
from payload.perception.verdict import SiteVote, central_square, safe_fraction, square_is_safe, video_verdict

bool_masks = arrays(np.bool_, st.tuples(st.integers(1, 40), st.integers(1, 40)))
kernels = st.sampled_from([1, 3, 5, 7, 15])


def test_e1_merges_scattered_pixels_into_one_region():
    m = np.zeros((64, 64), bool)
    m[16:48:2, 16:48:2] = True  # a sparse grid: 1 pixel in 4 inside the hazard
    out = box_blur_unsafe(m, 15, 0.1)
    assert out[18:46, 18:46].all()  # the hazard is now one contiguous unsafe region
    assert not out[:5].any() and not out[:, :5].any()  # far away stays safe


def test_e1_keeps_but_does_not_grow_an_isolated_pixel():
    m = np.zeros((32, 32), bool)
    m[16, 16] = True
    out = box_blur_unsafe(m, 15, 0.1)
    assert out.sum() == 1 and out[16, 16]


def test_e1_threshold_zero_is_dilation_by_the_box():
    rng = np.random.default_rng(1)
    m = rng.random((50, 60)) < 0.02
    expected = cv2.dilate(
        m.astype(np.uint8), np.ones((15, 15), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0
    ).astype(bool)
    assert np.array_equal(box_blur_unsafe(m, 15, 0.0), expected)


@settings(max_examples=100, deadline=None)
@given(bool_masks, kernels, st.floats(0, 0.99))
def test_e1_only_adds_unsafe_pixels_and_matches_the_definition(m, k, t):
    out = box_blur_unsafe(m, k, t)
    assert out.shape == m.shape and out.dtype == bool
    assert np.all(out[m])  # never removes an unsafe pixel
    r = k // 2
    padded = np.pad(m, r, mode="reflect") if min(m.shape) > r else None
    if padded is not None:  # brute force: count of unsafe pixels in the reflected k x k box
        counts = np.zeros(m.shape, int)
        for dy in range(k):
            for dx in range(k):
                counts += padded[dy : dy + m.shape[0], dx : dx + m.shape[1]]
        assert np.array_equal(out, m | (counts > t * k * k))


def test_e1_rejects_bad_kernel():
    with pytest.raises(ValueError, match="odd"):
        box_blur_unsafe(np.zeros((4, 4), bool), 4)


@settings(max_examples=60, deadline=None)
@given(st.lists(arrays(np.bool_, (5, 6)), min_size=1, max_size=15), st.integers(1, 6))
def test_e2_is_the_union_of_the_last_n_masks(seq, n):
    h = TemporalHistory(n)
    for i, m in enumerate(seq):
        out = h.push(m)
        expected = np.logical_or.reduce(seq[max(0, i - n + 1) : i + 1])
        assert np.array_equal(out, expected)
    assert len(h) == min(n, len(seq))


def test_e2_keeps_a_one_frame_hazard_for_n_frames():
    h = TemporalHistory(5)
    hazard = np.ones((2, 2), bool)
    clear = np.zeros((2, 2), bool)
    outs = [h.push(m).any() for m in [hazard, clear, clear, clear, clear, clear]]
    assert outs == [True, True, True, True, True, False]


def test_e2_reset_and_shape_change():
    h = TemporalHistory(3)
    h.push(np.ones((2, 2), bool))
    h.reset()
    assert not h.push(np.zeros((2, 2), bool)).any()
    h.push(np.ones((2, 2), bool))
    assert not h.push(np.zeros((3, 3), bool)).any()  # new resolution: history restarts
    with pytest.raises(ValueError):
        TemporalHistory(0)


def translation(dx: float, dy: float) -> np.ndarray:
    """A view whose mask pixel (x, y) sees the ground cell (x + dx, y + dy): a camera moved by (dx, dy)."""
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def seen_from(ground: np.ndarray, dx: int, dy: int, shape: tuple[int, int]) -> np.ndarray:
    """The part of a ground-fixed boolean map that a view at offset (dx, dy) sees (False off the map)."""
    h, w = shape
    out = np.zeros(shape, bool)
    ys, xs = np.mgrid[0:h, 0:w]
    gy, gx = ys + dy, xs + dx
    inside = (gy >= 0) & (gy < ground.shape[0]) & (gx >= 0) & (gx < ground.shape[1])
    out[inside] = ground[gy[inside], gx[inside]]
    return out


def test_registered_e2_keeps_a_one_frame_hazard_where_it_lies_on_the_ground_as_the_camera_moves():
    ground = np.zeros((40, 60), bool)
    ground[12, 20] = True  # one hazard, seen only in the first frame (then it flickers out)
    h = TemporalHistory(5)
    for k in range(6):
        dx, dy = 2 * k, k  # the camera drifts 2 px east and 1 px south per frame
        mask = seen_from(ground, dx, dy, (20, 30)) if k == 0 else np.zeros((20, 30), bool)
        out = h.push(mask, translation(dx, dy))
        want = seen_from(ground, dx, dy, (20, 30)) if k < 5 else np.zeros((20, 30), bool)
        assert out.sum() == (k < 5) and np.array_equal(out, want), k  # at (20 - dx, 12 - dy) in frame k


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            arrays(np.bool_, (6, 7)), st.integers(-3, 3), st.integers(-3, 3), st.sampled_from([1.0, -1.0])
        ),
        min_size=1,
        max_size=8,
    ),
    st.integers(1, 5),
)
def test_registered_e2_is_the_union_of_the_last_n_masks_each_moved_onto_the_current_view(seq, n):
    """Oracle: each earlier mask placed on a ground canvas at its offset and read back at the current
    offset; what an earlier view did not see adds nothing. A view's overall sign means nothing."""
    h = TemporalHistory(n)
    for i, (mask, dx, dy, sign) in enumerate(seq):
        out = h.push(mask, sign * translation(dx, dy))
        want = np.zeros_like(mask)
        for past, px, py, _ in seq[max(0, i - n + 1) : i + 1]:
            canvas = np.zeros((30, 30), bool)
            canvas[10 + py : 16 + py, 10 + px : 17 + px] = past
            want |= seen_from(canvas, 10 + dx, 10 + dy, mask.shape)
        assert np.array_equal(out, want)


def test_registered_e2_follows_a_turning_camera():
    """A camera turned by 90 degrees sees the same ground cell at the rotated pixel (oracle: np.rot90)."""
    first = np.zeros((8, 8), bool)
    first[1, 5] = True
    quarter = np.array([[0.0, -1.0, 7.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # (x, y) -> ground (7 - y, x)
    h = TemporalHistory(3)
    h.push(first, np.eye(3))
    out = h.push(np.zeros((8, 8), bool), quarter)
    assert np.array_equal(out, np.rot90(first, 1))


def test_e2_without_a_view_is_the_image_union_as_before():
    """A frame without a view (no pose, a rejected frame) is taken in image coordinates, and so is
    everything when the current frame has none."""
    a, b = np.zeros((4, 4), bool), np.zeros((4, 4), bool)
    a[0, 0], b[3, 3] = True, True
    h = TemporalHistory(3)
    h.push(a)  # no view
    out = h.push(b, translation(1, 0))
    assert out[0, 0] and out[3, 3]  # the viewless mask is not moved
    h = TemporalHistory(3)
    h.push(a, translation(1, 0))
    assert np.array_equal(h.push(b), a | b)  # the current frame has no view: as the paper's E2
    h = TemporalHistory(3)
    h.push(a, np.zeros((3, 3)))  # not invertible: taken without registration
    assert np.array_equal(h.push(b, translation(1, 0)), a | b)


def test_central_square_fraction_and_pixels():
    assert central_square((100, 200), 0.5) == (25, 75, 75, 125)
    assert central_square((100, 200), 10) == (45, 55, 95, 105)
    assert central_square((100, 200), 1.0) == (0, 100, 50, 150)
    assert central_square((100, 200), 1000) == (0, 100, 50, 150)  # clipped to the frame
    assert central_square((9, 9), 0.01) == (4, 5, 4, 5)  # at least one pixel


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 300), st.integers(1, 300), st.floats(0.01, 400))
def test_central_square_is_centred_and_square(h, w, side):
    y0, y1, x0, x1 = central_square((h, w), side)
    assert y1 - y0 == x1 - x0 >= 1
    assert y0 >= 0 and y1 <= h and x0 >= 0 and x1 <= w
    assert abs((y0 + y1) - h) <= 1 and abs((x0 + x1) - w) <= 1


def test_majority_rule_and_tie_is_unsafe():
    unsafe = np.zeros((10, 10), bool)
    box = (0, 10, 0, 10)
    unsafe[:5] = True
    assert safe_fraction(unsafe, box) == 0.5 and not square_is_safe(0.5)
    unsafe[4] = False
    assert safe_fraction(unsafe, box) == pytest.approx(0.6) and square_is_safe(0.6)


def test_site_vote_is_the_fraction_of_safe_frames():
    v = SiteVote()
    assert v.prediction == 0.0 and not v.verdict  # no frame yet: not safe
    for ok in [True, False, True, True]:
        v.update(ok)
    assert v.prediction == pytest.approx(0.75) and v.verdict
    v.update(False)
    v.update(False)
    assert v.prediction == pytest.approx(0.5) and v.verdict  # >= 0.5 is safe
    v.update(False)
    assert not v.verdict
    assert video_verdict(0.5) and not video_verdict(0.49)
    v.reset()
    assert v.frames == 0
    v.update(False)
    assert v.prediction == 0.0 and not v.verdict  # after a reset only the frames since count


def test_registered_e2_keeps_a_lone_unsafe_pixel_when_the_view_zooms_out():
    """The camera climbs to twice its height: each current pixel covers 2 x 2 earlier pixels, and
    a lone unsafe pixel at any of the four positions must still be unsafe (not sampled away)."""
    zoom_out = np.diag([2.0, 2.0, 1.0])  # current pixel (x, y) sees the ground cell (2x, 2y)
    for y, x in [(10, 10), (10, 11), (11, 10), (11, 11), (7, 13)]:
        first = np.zeros((24, 24), bool)
        first[y, x] = True
        h = TemporalHistory(2)
        h.push(first, np.eye(3))
        out = h.push(np.zeros((24, 24), bool), zoom_out)
        assert out[y // 2, x // 2] or out[(y + 1) // 2, (x + 1) // 2], (y, x)
        assert out.sum() <= 4  # at most the pixels round it


def test_registered_e2_takes_a_view_it_cannot_map_onto_the_current_frame_unmoved():
    """A current frame whose lower rows lie behind an earlier view's horizon (the homography's w
    changes sign at y = 4): that earlier mask is taken in image coordinates, never dropped."""
    first = np.zeros((8, 8), bool)
    first[2, 3] = True
    through_horizon = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -0.25, 1.0]])
    h = TemporalHistory(2)
    h.push(first, np.linalg.inv(through_horizon))  # current -> earlier pixels is `through_horizon`
    assert np.array_equal(h.push(np.zeros((8, 8), bool), np.eye(3)), first)
