"""The drive's evasion supervisor (controller/core/drive.py, evade)."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from controller.core.drive import STOP, DriveCommand, Mover, Tether, evade
from controller.core.frames import Pose2

V_MAX = 0.5
ACCEL = 1.0  # the controller's limit (Params.robot_max_accel_mps2), what evade predicts with
WHEEL_ACCEL = 4.0  # the simulated ELEGOO's wheels (controller/sim/robot_physics.py)
TRACK = 0.19
TOUCH = 0.41  # ELEGOO radius 0.16 + a user's 0.25
DT = 1.0 / 90.0


def run(
    pose: Pose2,
    command: DriveCommand,
    walker: Mover,
    seconds: float,
    horizon_s: float = 1.5,
) -> float:
    """Drive under ``command`` through ``evade`` (kinematic robot, wheel speeds reached at
    ``ACCEL``) with the walker going straight on; the closest centre distance."""
    x, y, yaw = pose.x_m, pose.y_m, pose.yaw_rad
    left = right = 0.0
    wx, wy = walker.x_m, walker.y_m
    closest = math.inf
    for _ in range(round(seconds / DT)):
        me = Pose2(x, y, yaw)
        now = walker._replace(x_m=wx, y_m=wy)
        out = evade(command, me, 0.5 * (left + right), (now,), horizon_s, V_MAX, ACCEL, TRACK)
        step = WHEEL_ACCEL * DT
        left += max(-step, min(step, out.left_mps - left))
        right += max(-step, min(step, out.right_mps - right))
        v = 0.5 * (left + right)
        yaw += (right - left) / TRACK * DT
        x += v * math.cos(yaw) * DT
        y += v * math.sin(yaw) * DT
        wx += walker.vx_mps * DT
        wy += walker.vy_mps * DT
        closest = min(closest, math.hypot(x - wx, y - wy))
    return closest


def test_a_command_that_keeps_clear_is_returned_unchanged() -> None:
    forward = DriveCommand(0.3, 0.3, 0.0, False)
    far = Mover(5.0, 5.0, 0.0, 0.0, TOUCH)
    assert evade(forward, Pose2(0.0, 0.0, 0.0), 0.3, (far,), 1.0, V_MAX, ACCEL, TRACK) is forward
    walking_away = Mover(0.6, 0.0, 1.2, 0.0, TOUCH)
    assert evade(STOP, Pose2(0.0, 0.0, 0.0), 0.0, (walking_away,), 1.0, V_MAX, ACCEL, TRACK) is STOP
    # Off (horizon 0) or nobody there.
    close = Mover(0.45, 0.0, -1.2, 0.0, TOUCH)
    assert evade(forward, Pose2(0.0, 0.0, 0.0), 0.3, (close,), 0.0, V_MAX, ACCEL, TRACK) is forward
    assert evade(forward, Pose2(0.0, 0.0, 0.0), 0.3, (), 1.0, V_MAX, ACCEL, TRACK) is forward


def test_a_robot_does_not_drive_into_a_user_standing_ahead() -> None:
    user = Mover(0.8, 0.0, 0.0, 0.0, TOUCH)
    forward = DriveCommand(0.5, 0.5, 0.0, False)
    assert run(Pose2(0.0, 0.0, 0.0), forward, user, 3.0) > TOUCH
    blind = run(Pose2(0.0, 0.0, 0.0), forward, user, 3.0, horizon_s=0.0)
    assert blind < TOUCH  # without the supervisor it does


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-math.pi, math.pi),
    st.floats(-0.12, 0.12),
    st.floats(1.0, 1.4),
)
def test_a_walker_coming_straight_at_a_standing_robot_is_let_past(yaw, lateral, speed) -> None:
    """A walker 3 m off at 1.0-1.4 m/s, nearly dead on (within 12 cm), whatever way the
    robot faces: it gets out of the way in time (a 0.5 m/s robot cannot outrun them;
    1 cm of slack for the 90 Hz steps)."""
    walker = Mover(3.0, lateral, -speed, 0.0, TOUCH)
    assert run(Pose2(0.0, 0.0, yaw), STOP, walker, 4.0) > TOUCH - 0.01
    assert run(Pose2(0.0, 0.0, yaw), STOP, walker, 4.0, horizon_s=0.0) < TOUCH


def test_two_robots_closing_on_each_other_both_give_way() -> None:
    """Each runs evade against the other at its velocity: head on, they do not touch."""
    clearance = 2 * 0.16 + 0.2
    a = [0.0, 0.0, 0.0, 0.0, 0.0]  # x, y, yaw, left, right
    b = [1.2, 0.05, math.pi, 0.0, 0.0]
    closest = math.inf
    for _ in range(round(4.0 / DT)):
        outs = []
        for me, other in ((a, b), (b, a)):
            v_other = 0.5 * (other[3] + other[4])
            mover = Mover(
                other[0],
                other[1],
                v_other * math.cos(other[2]),
                v_other * math.sin(other[2]),
                clearance,
            )
            forward = DriveCommand(0.4, 0.4, 0.0, False)
            pose = Pose2(me[0], me[1], me[2])
            outs.append(
                evade(forward, pose, 0.5 * (me[3] + me[4]), (mover,), 1.5, V_MAX, ACCEL, TRACK)
            )
        for me, out in zip((a, b), outs, strict=True):
            step = WHEEL_ACCEL * DT
            me[3] += max(-step, min(step, out.left_mps - me[3]))
            me[4] += max(-step, min(step, out.right_mps - me[4]))
            v = 0.5 * (me[3] + me[4])
            me[2] += (me[4] - me[3]) / TRACK * DT
            me[0] += v * math.cos(me[2]) * DT
            me[1] += v * math.sin(me[2]) * DT
        closest = min(closest, math.hypot(a[0] - b[0], a[1] - b[1]))
    assert closest > 2 * 0.16


def dragged_run(aware: bool, seconds: float = 4.0) -> float:
    """The own user (their leash's handle, 1.75 m to the robot's left) walks off along
    +x at 1.2 m/s with the leash at its maximum stretch, and another user stands where
    the leash will drag the robot: the closest centre distance to that user, with the
    leash dragging the robot after the handle, and ``evade`` told of the leash or not."""
    reach = 1.75  # 1 m slack + 15 N / 20 N/m
    x, y, yaw = 0.0, 0.0, 0.0
    hx, hy, hvx = 0.0, reach, 1.2
    other = Mover(1.5, 1.2, 0.0, 0.0, TOUCH)
    left = right = 0.0
    closest = math.inf
    for _ in range(round(seconds / DT)):
        tether = Tether(hx, hy, hvx, 0.0, reach) if aware else None
        out = evade(
            STOP, Pose2(x, y, yaw), 0.5 * (left + right), (other,), 1.5, V_MAX, ACCEL, TRACK, tether
        )
        step = WHEEL_ACCEL * DT
        left += max(-step, min(step, out.left_mps - left))
        right += max(-step, min(step, out.right_mps - right))
        v = 0.5 * (left + right)
        yaw += (right - left) / TRACK * DT
        x += v * math.cos(yaw) * DT
        y += v * math.sin(yaw) * DT
        hx += hvx * DT
        d = math.hypot(x - hx, y - hy)
        if d > reach:  # the leash drags the robot after the handle
            x = hx + (x - hx) * reach / d
            y = hy + (y - hy) * reach / d
        closest = min(closest, math.hypot(x - other.x_m, y - other.y_m))
    return closest


def test_a_robot_the_leash_drags_gets_off_the_hands_path() -> None:
    # Told of the leash, the robot drives off the curve it is dragged along (1 cm of
    # slack for the 90 Hz steps); not told, it stands (nobody comes at it) and is
    # dragged into the user.
    assert dragged_run(aware=False) < TOUCH - 0.3
    assert dragged_run(aware=True) > TOUCH - 0.01
