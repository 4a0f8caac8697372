import math

from hypothesis import given
from hypothesis import strategies as st

from controller.core.frames import (
    Pose2,
    Transform2,
    within_disc,
    wrap_angle,
    wxyz_from_yaw,
    yaw_from_wxyz,
)

coord = st.floats(-100, 100, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
transforms = st.builds(Transform2, angle, coord, coord)


def close(a, b, tol=1e-9):
    return abs(a - b) <= tol * (1 + abs(a) + abs(b))


def angle_close(a, b, tol=1e-9):
    return abs(wrap_angle(a - b)) <= tol


@given(transforms, coord, coord)
def test_inverse_undoes_apply(T, x, y):
    u, v = T.apply(x, y)
    x2, y2 = T.apply_inverse(u, v)
    assert close(x, x2, 1e-9) and close(y, y2, 1e-9)
    x3, y3 = T.inverse().apply(u, v)
    assert close(x, x3, 1e-9) and close(y, y3, 1e-9)


@given(transforms, transforms, coord, coord)
def test_compose_is_apply_twice(A, B, x, y):
    direct = A.apply(*B.apply(x, y))
    composed = A.compose(B).apply(x, y)
    assert close(direct[0], composed[0], 1e-9) and close(direct[1], composed[1], 1e-9)


@given(transforms, angle, coord, coord)
def test_rotation_about_pivot_keeps_pivot_fixed(T, delta, x, y):
    px, py = T.apply(x, y)
    R = T.rotated_about(delta, px, py)
    qx, qy = R.apply(x, y)
    assert close(px, qx, 1e-9) and close(py, qy, 1e-9)
    assert angle_close(R.yaw_rad, T.yaw_rad + delta, 1e-9)


@given(transforms, st.builds(Pose2, coord, coord, angle))
def test_pose_heading_adds_yaw(T, pose):
    out = T.apply_pose(pose)
    assert angle_close(out.yaw_rad, pose.yaw_rad + T.yaw_rad, 1e-9)


@given(angle)
def test_quaternion_yaw_round_trip(yaw):
    assert angle_close(yaw_from_wxyz(*wxyz_from_yaw(yaw)), yaw, 1e-9)


@given(transforms, coord, coord)
def test_matrix_matches_apply(T, x, y):
    m = T.matrix4()
    u = m[0][0] * x + m[0][1] * y + m[0][3]
    v = m[1][0] * x + m[1][1] * y + m[1][3]
    ex, ey = T.apply(x, y)
    assert close(u, ex) and close(v, ey)


def test_wrap_angle_range():
    for a in (-7.0, -math.pi, 0.0, math.pi, 7.0):
        w = wrap_angle(a)
        assert -math.pi <= w < math.pi


@given(coord, coord, coord, coord, st.floats(0.01, 50, allow_nan=False))
def test_within_disc_keeps_inside_points_and_pulls_outside_ones_to_the_rim(x, y, cx, cy, r):
    px, py = within_disc(x, y, cx, cy, r)
    d = math.hypot(x - cx, y - cy)
    if d <= r:
        assert (px, py) == (x, y)
    else:
        assert close(math.hypot(px - cx, py - cy), r, 1e-9)
        # on the segment from the centre to the point: same direction
        assert (px - cx) * (x - cx) + (py - cy) * (y - cy) > 0.0
