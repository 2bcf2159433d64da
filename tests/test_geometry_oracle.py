"""`payload.geometry`'s rotation helpers against scipy.spatial.transform (an independent implementation)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from payload import geometry as g

QUATS = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: math.sqrt(sum(c * c for c in q)) > 0.1)


def scipy_wxyz(r: Rotation) -> np.ndarray:
    x, y, z, w = r.as_quat()
    q = np.array([w, x, y, z])
    return -q if w < 0 else q


@settings(max_examples=300, deadline=None)
@given(QUATS)
def test_rotation_to_quaternion_is_scipys_with_w_positive(q):
    r = Rotation.from_quat([q[1], q[2], q[3], q[0]])  # scipy is (x, y, z, w)
    ours = np.array(g.rotation_to_quaternion(r.as_matrix()))
    assert np.linalg.norm(ours) == pytest.approx(1.0, abs=1e-12) and ours[0] >= 0
    expected = scipy_wxyz(r)
    if abs(expected[0]) < 1e-9:  # w = 0: q and -q are both "w >= 0"
        assert min(np.abs(ours - expected).max(), np.abs(ours + expected).max()) < 1e-9
    else:
        np.testing.assert_allclose(ours, expected, atol=1e-9)


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (0, 1, 1), (1, 0, 1)])
@pytest.mark.parametrize("angle", [math.pi, 0.999 * math.pi, 2.5, 0.0, 1e-3])
def test_rotation_to_quaternion_every_branch(axis, angle):
    """Near 180 deg the trace is negative and Shepperd's method picks the largest diagonal element."""
    r = Rotation.from_rotvec(np.asarray(axis, float) / np.linalg.norm(axis) * angle)
    ours = np.array(g.rotation_to_quaternion(r.as_matrix()))
    expected = scipy_wxyz(r)
    assert min(np.abs(ours - expected).max(), np.abs(ours + expected).max()) < 1e-9
    assert np.linalg.norm(ours) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(QUATS)
def test_quaternion_to_rotation_is_scipys(q):
    r = Rotation.from_quat([q[1], q[2], q[3], q[0]])  # scipy normalises too
    np.testing.assert_allclose(g.quaternion_to_rotation(q), r.as_matrix(), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-1.55, 1.55), st.floats(-3.1, 3.1))
def test_rotation_rpy_and_back_are_scipys_zyx(roll, pitch, yaw):
    r = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    np.testing.assert_allclose(g.rotation_rpy(roll, pitch, yaw), r.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(g.rpy_from_rotation(r.as_matrix()), r.as_euler("ZYX")[::-1], atol=1e-9)
    for fn, axis, a in ((g.rot_x, "X", roll), (g.rot_y, "Y", pitch), (g.rot_z, "Z", yaw)):
        np.testing.assert_allclose(fn(a), Rotation.from_euler(axis, a).as_matrix(), atol=1e-12)


def test_scale_intrinsics_scales_focal_and_centre_per_axis():
    intr = g.make_intrinsics(640, 480, fx=500.0, fy=520.0, cx=330.0, cy=250.0)
    s = g.scale_intrinsics(intr, 320, 120)
    assert (s.fx, s.fy, s.cx, s.cy, s.width, s.height) == (250.0, 130.0, 165.0, 62.5, 320, 120)
    assert s.distortion == intr.distortion
