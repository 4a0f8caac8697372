import math

from hypothesis import given
from hypothesis import strategies as st

from controller.core.frames import Pose2, Transform2, wrap_angle
from controller.core.shared_view import AVATAR, DOG, ShownBody, TrackedUser, shown_body, shown_to

coord = st.floats(-50, 50, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
speed = st.floats(-3, 3, allow_nan=False)
transforms = st.builds(Transform2, angle, coord, coord)
poses = st.builds(Pose2, coord, coord, angle)


def close(a, b, tol=1e-9):
    return abs(a - b) <= tol * (1 + abs(a) + abs(b))


@given(transforms, poses, poses, speed, speed)
def test_distances_and_bearings_are_the_physical_ones(T, viewer, other, vx, vy):
    """Co-located: the shown body is where the physical body is relative to the viewer.
    Its distance from the viewer's virtual position is the physical distance, and its
    bearing relative to the viewer's virtual heading is the physical one."""
    shown = shown_body(T, "u2", AVATAR, other, vx, vy)
    me = T.apply_pose(viewer)
    d_P = math.hypot(other.x_m - viewer.x_m, other.y_m - viewer.y_m)
    d_V = math.hypot(shown.x_m - me.x_m, shown.y_m - me.y_m)
    assert close(d_P, d_V, 1e-9)
    assert close(math.hypot(vx, vy), math.hypot(shown.vx_mps, shown.vy_mps), 1e-9)
    if d_P > 1e-3:
        bearing_P = math.atan2(other.y_m - viewer.y_m, other.x_m - viewer.x_m) - viewer.yaw_rad
        bearing_V = math.atan2(shown.y_m - me.y_m, shown.x_m - me.x_m) - me.yaw_rad
        assert abs(wrap_angle(bearing_P - bearing_V)) < 1e-6
    assert abs(wrap_angle(shown.yaw_rad - other.yaw_rad - T.yaw_rad)) < 1e-9


@given(transforms, poses, speed, speed, st.floats(0, 2, allow_nan=False))
def test_velocity_maps_like_a_displacement(T, pose, vx, vy, dt):
    """Moving for ``dt`` in P and mapping is moving for ``dt`` at the mapped velocity in V."""
    shown = shown_body(T, "u2", DOG, pose, vx, vy)
    later = shown_body(T, "u2", DOG, Pose2(pose.x_m + vx * dt, pose.y_m + vy * dt, pose.yaw_rad))
    assert abs(later.x_m - (shown.x_m + shown.vx_mps * dt)) < 1e-9 * (1 + abs(later.x_m))
    assert abs(later.y_m - (shown.y_m + shown.vy_mps * dt)) < 1e-9 * (1 + abs(later.y_m))


@given(poses, speed, speed)
def test_identity_redirection_shows_the_physical_pose(pose, vx, vy):
    shown = shown_body(Transform2(), "u3", AVATAR, pose, vx, vy)
    assert shown == ShownBody("u3", AVATAR, pose.x_m, pose.y_m, wrap_angle(pose.yaw_rad), vx, vy)


def test_viewer_sees_every_other_user_and_robot_but_not_itself():
    T = Transform2(0.5, 10.0, -3.0)
    users = [
        TrackedUser("u1", Pose2(1.0, 1.0, 0.0), robot=Pose2(1.5, 1.0, 0.0)),
        TrackedUser("u2", Pose2(3.0, 2.0, 1.0), 0.5, 0.0, Pose2(3.5, 2.0, 0.2), 0.1, 0.0),
        TrackedUser("u3", Pose2(2.0, 4.0, 0.0)),
    ]
    shown = shown_to("u1", T, users)
    assert [(b.user_id, b.kind) for b in shown] == [("u2", AVATAR), ("u2", DOG), ("u3", AVATAR)]
    assert shown[1] == shown_body(T, "u2", DOG, Pose2(3.5, 2.0, 0.2), 0.1, 0.0)
    assert shown[0] == shown_body(T, "u2", AVATAR, Pose2(3.0, 2.0, 1.0), 0.5, 0.0)


def test_untracked_and_non_finite_bodies_are_not_drawn():
    users = [
        TrackedUser("u1", Pose2(0.0, 0.0, 0.0)),
        TrackedUser("u2", None, robot=Pose2(1.0, 1.0, 0.0)),
        TrackedUser("u3", Pose2(math.nan, 0.0, 0.0), robot=Pose2(0.0, math.inf, 0.0)),
    ]
    assert [(b.user_id, b.kind) for b in shown_to("u1", Transform2(), users)] == [("u2", DOG)]
    assert shown_to("u1", Transform2(), users[:1]) == ()
