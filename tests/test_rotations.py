"""The one rotations module: conventions and round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scenes.rotations import (
    axis_angle_to_matrix,
    matrix_to_quat_wxyz,
    matrix_to_rpy,
    quat_wxyz_to_matrix,
    rot_x,
    rot_z,
    rotation_angle,
    rpy_to_matrix,
)

angle = st.floats(-math.pi, math.pi)
pitch = st.floats(-1.5, 1.5)


def test_rpy_is_fixed_axis_x_then_y_then_z():
    R = rpy_to_matrix((math.pi / 2, 0.0, math.pi / 2))
    np.testing.assert_allclose(R, rot_z(math.pi / 2) @ rot_x(math.pi / 2), atol=1e-15)
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-15)  # y → z by the roll


@given(angle, pitch, angle)
def test_rpy_round_trip(r, p, y):
    R = rpy_to_matrix((r, p, y))
    np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-12)
    np.testing.assert_allclose(matrix_to_rpy(R), (r, p, y), atol=1e-9)


def test_rpy_at_gimbal_lock_still_rebuilds_the_matrix():
    R = rpy_to_matrix((0.3, math.pi / 2, 0.5))
    np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-12)


@given(angle, pitch, angle)
def test_quaternion_round_trip_wxyz_with_w_non_negative(r, p, y):
    R = rpy_to_matrix((r, p, y))
    q = matrix_to_quat_wxyz(R)
    assert q[0] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(quat_wxyz_to_matrix(q), R, atol=1e-12)


def test_quaternion_of_a_quarter_turn_about_z():
    np.testing.assert_allclose(
        matrix_to_quat_wxyz(rot_z(math.pi / 2)), [math.sqrt(0.5), 0, 0, math.sqrt(0.5)]
    )


@given(st.floats(0.0, math.pi))
def test_axis_angle_and_rotation_angle(a):
    R = axis_angle_to_matrix([1.0, 2.0, 2.0], a)
    assert rotation_angle(R) == pytest.approx(a, abs=1e-9)
    np.testing.assert_allclose(R @ [1.0, 2.0, 2.0], [1.0, 2.0, 2.0], atol=1e-12)  # the axis stays
