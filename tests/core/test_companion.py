import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.core.city import GoalObject
from controller.core.companion import (
    DISTRACT,
    FOLLOW,
    DogState,
    choose_distract_goal,
    follow_target,
    inward_of,
    move_dog,
)
from controller.core.drive import DriveState, drive_step, wheel_speeds_for_arc
from controller.core.frames import Pose2, Transform2
from controller.core.leash import leash_force
from controller.core.params import Params
from controller.core.proxy import robot_target
from controller.core.room import room_from_dict

P = Params()
ROOM = room_from_dict({"name": "6x6", "boundary": [[-3, -3], [3, -3], [3, 3], [-3, 3]]})


class FakeCity:
    """A city of one wall segment x = wall_x (rays hit it) and some goals (pure-logic test)."""

    def __init__(self, goals=(), wall_x=None):
        self.goals = tuple(goals)
        self.wall_x = wall_x

    def ray_free_distance(self, x, y, dx, dy, max_m):
        n = math.hypot(dx, dy)
        if self.wall_x is None or dx <= 0:
            return max_m
        t = (self.wall_x - x) / (dx / n)
        return max_m if t < 0 or t > max_m else t


# --- RC constraint ---------------------------------------------------------------------------


def test_rc_target_is_the_dog_under_identity():
    t = robot_target(Transform2.identity(), 1.0, 0.5, (0.0, 0.0), (0.0, 0.0), ROOM, P)
    assert t.r_star_xy == pytest.approx((1.0, 0.5))
    assert t.goal_xy == pytest.approx((1.0, 0.5))


@given(st.floats(-math.pi, math.pi), st.floats(-5, 5), st.floats(-5, 5))
def test_rc_target_follows_the_redirection(phi, tx, ty):
    # The user at physical (0.2, -0.1) and the dog 1 m ahead of them in V: whatever T_VP,
    # r* keeps the dog's offset from the user, rotated back by -phi.
    T = Transform2(phi, tx, ty)
    ux, uy = 0.2, -0.1
    vx, vy = T.apply(ux, uy)
    dog = (vx + math.cos(phi + 0.3), vy + math.sin(phi + 0.3))
    t = robot_target(T, *dog, (ux, uy), (ux, uy), ROOM, P)
    assert t.r_star_xy[0] - ux == pytest.approx(math.cos(0.3), abs=1e-9)
    assert t.r_star_xy[1] - uy == pytest.approx(math.sin(0.3), abs=1e-9)


def test_rotating_t_vp_moves_the_goal_by_minus_phi():
    phi = 0.4
    base = robot_target(Transform2.identity(), 1.0, 0.0, (0, 0), (0, 0), ROOM, P)
    # Rotate the world by phi about the user's virtual position (the origin): the dog,
    # fixed in V, now sits at -phi relative to the user in P (haptic proxy distortion).
    turned = robot_target(Transform2(phi, 0, 0), 1.0, 0.0, (0, 0), (0, 0), ROOM, P)
    assert base.r_star_xy == pytest.approx((1.0, 0.0))
    assert turned.r_star_xy == pytest.approx((math.cos(-phi), math.sin(-phi)))


def test_goal_is_kept_inside_the_room_and_within_leash_reach():
    t = robot_target(Transform2.identity(), 10.0, 0.0, (2.0, 0.0), (2.0, 0.0), ROOM, P)
    assert t.r_star_xy == (10.0, 0.0)
    assert ROOM.signed_distance(*t.goal_xy) >= P.robot_room_margin_m - 1e-9
    reach = P.leash_slack_m + P.tug_tension_n / P.leash_stiffness_n_per_m
    assert math.hypot(t.goal_xy[0] - 2.0, t.goal_xy[1]) <= reach + 1e-9
    # And never under the user's feet.
    t = robot_target(Transform2.identity(), 0.05, 0.0, (0.0, 0.0), (0.0, 0.0), ROOM, P)
    assert math.hypot(*t.goal_xy) >= P.robot_min_user_distance_m - 1e-9


# --- wheel speeds for an arc ---------------------------------------------------------------


def test_wheel_ratio_is_2r_plus_d_over_2r_minus_d():
    d = 0.19
    for r in (0.5, 1.0, 3.0):
        left, right = wheel_speeds_for_arc(0.4, r, d)
        assert right / left == pytest.approx((2 * r + d) / (2 * r - d))
        assert (left + right) / 2 == pytest.approx(0.4)
    # Negative radius turns right: the left wheel is the outer one.
    left, right = wheel_speeds_for_arc(0.4, -1.0, d)
    assert left > right


def test_inner_wheel_stops_at_half_separation_and_reverses_below():
    d = 0.19
    left, right = wheel_speeds_for_arc(0.3, d / 2, d)
    assert left == pytest.approx(0.0, abs=1e-12) and right == pytest.approx(0.6)
    left, _ = wheel_speeds_for_arc(0.3, d / 4, d)
    assert left < 0
    assert wheel_speeds_for_arc(0.3, math.inf, d) == (0.3, 0.3)


# --- drive -----------------------------------------------------------------------------------


def test_drive_follows_an_arc_and_saturates_keeping_curvature():
    p = P.updated({"robot_max_accel_mps2": 5.0})
    state = DriveState()
    pose = Pose2(0.0, 0.0, 0.0)
    for _ in range(200):
        state, cmd = drive_step(state, pose, (2.0, 1.0), p, 0.19, 1 / 90)
    kappa = 2 * 1.0 / (2.0**2 + 1.0**2)
    assert cmd.curvature_per_m == pytest.approx(kappa)
    assert max(abs(cmd.left_mps), abs(cmd.right_mps)) == pytest.approx(p.robot_max_speed_mps)
    v = (cmd.left_mps + cmd.right_mps) / 2
    omega = (cmd.right_mps - cmd.left_mps) / 0.19
    assert omega / v == pytest.approx(kappa)


def test_drive_turns_in_place_for_a_goal_behind():
    state, cmd = DriveState(), None
    for _ in range(100):
        state, cmd = drive_step(state, Pose2(0, 0, 0), (-1.0, 0.1), P, 0.19, 1 / 90)
    assert cmd.turning_in_place
    assert cmd.left_mps == pytest.approx(-cmd.right_mps)


def test_drive_stops_in_tolerance_with_hysteresis():
    # The paper's drive (no feed-forward: a goal that jumps reads as a moving goal there).
    P = Params().updated({"drive_feedforward": False})
    tol = P.robot_goal_tolerance_m
    state = DriveState(holding=False, left_mps=0.2, right_mps=0.2)
    state, cmd = drive_step(state, Pose2(0, 0, 0), (0.5 * tol, 0.0), P, 0.19, 1 / 90)
    assert state.holding
    # A goal sliding out to 1.5x the tolerance does not restart it ...
    for _ in range(50):
        state, cmd = drive_step(state, Pose2(0, 0, 0), (1.5 * tol, 0.0), P, 0.19, 1 / 90)
    assert cmd.left_mps == cmd.right_mps == 0.0
    # ... beyond twice the tolerance it does.
    state, cmd = drive_step(state, Pose2(0, 0, 0), (2.5 * tol, 0.0), P, 0.19, 1 / 90)
    assert not state.holding and cmd.left_mps > 0


def test_drive_stops_at_once_without_pose_or_goal():
    state = DriveState(holding=False, left_mps=0.4, right_mps=0.4)
    _, cmd = drive_step(state, None, (1.0, 0.0), P, 0.19, 1 / 90)
    assert (cmd.left_mps, cmd.right_mps) == (0.0, 0.0)
    _, cmd = drive_step(state, Pose2(0, 0, 0), None, P, 0.19, 1 / 90)
    assert (cmd.left_mps, cmd.right_mps) == (0.0, 0.0)


# --- leash -----------------------------------------------------------------------------------


def test_leash_is_zero_while_slack_and_pulls_toward_the_robot():
    assert leash_force(0, 0, 0.5, 0, 1.0, 20.0, 15.0).tension_n == 0.0
    f = leash_force(0, 0, 0.0, 1.5, 1.0, 20.0, 15.0)
    assert f.tension_n == pytest.approx(10.0)
    assert (f.fx_n, f.fy_n) == pytest.approx((0.0, 10.0))
    assert leash_force(0, 0, 3.0, 4.0, 1.0, 20.0, 15.0).tension_n == 15.0


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))
def test_leash_force_points_from_hand_to_robot(hx, hy, rx, ry):
    f = leash_force(hx, hy, rx, ry, 1.0, 20.0, 15.0)
    assert 0.0 <= f.tension_n <= 15.0
    if f.tension_n > 0:
        assert f.fx_n * (rx - hx) + f.fy_n * (ry - hy) > 0
        assert math.hypot(f.fx_n, f.fy_n) == pytest.approx(f.tension_n)


# --- dog -------------------------------------------------------------------------------------


def test_follow_target_is_ahead_and_to_the_side():
    x, y = follow_target(Pose2(1.0, 2.0, math.pi / 2), P)
    assert x == pytest.approx(1.0 - P.dog_side_offset_m)
    assert y == pytest.approx(2.0 + P.dog_lead_m)


def test_dog_moves_within_its_limits_and_arrives():
    dog = DogState(0, 0, 0, 0, FOLLOW, 0, 0, 0)
    speeds = []
    for _ in range(400):
        dog = move_dog(dog, 3.0, 0.0, P, 1 / 90)
        speeds.append(dog.speed_mps)
    assert max(speeds) <= P.dog_speed_mps + 1e-9
    assert all(b - a <= P.dog_accel_mps2 / 90 + 1e-9 for a, b in itertools.pairwise(speeds))
    assert dog.x_m == pytest.approx(3.0, abs=0.03)


def test_goal_free_ray_is_the_vector_end():
    # User at physical (2, 0) in a room centred at the origin; T_VP identity.
    goal = choose_distract_goal(FakeCity(), Transform2.identity(), (2.0, 0.0), (0.0, 0.0), P)
    assert goal.how == "free" and (goal.x_m, goal.y_m) == pytest.approx((0.0, 0.0))


def test_goal_vector_is_laid_at_the_virtual_user():
    T = Transform2(math.pi / 2, 10.0, 0.0)
    goal = choose_distract_goal(FakeCity(), T, (2.0, 0.0), (0.0, 0.0), P)
    ux, uy = T.apply(2.0, 0.0)
    # The physical vector (-2, 0) rotated by 90 degrees is (0, -2).
    assert (goal.x_m, goal.y_m) == pytest.approx((ux, uy - 2.0))


def test_goal_blocked_ray_stops_short_of_the_building():
    # The user at physical (-2, 0): the vector to the centre ends at x = 0, and a wall
    # at x = -1 stands in the way.
    city = FakeCity(wall_x=-1.0)
    goal = choose_distract_goal(city, Transform2.identity(), (-2.0, 0.0), (0.0, 0.0), P)
    assert goal.how == "blocked"
    assert goal.x_m == pytest.approx(-1.0 - P.goal_clearance_m)


def test_goal_snaps_to_a_labelled_object_nearby():
    hydrant = GoalObject("goal_hydrant_3", "hydrant", 0.5, 0.8)
    far = GoalObject("goal_bench_1", "bench", 5.0, 5.0)
    city = FakeCity([far, hydrant])
    goal = choose_distract_goal(city, Transform2.identity(), (2.0, 0.0), (0.0, 0.0), P)
    assert goal.how == "object" and goal.name == "goal_hydrant_3" and goal.kind == "hydrant"
    # Out of the snap radius: not taken.
    p = P.updated({"goal_snap_radius_m": 0.5})
    goal = choose_distract_goal(city, Transform2.identity(), (2.0, 0.0), (0.0, 0.0), p)
    assert goal.how == "free"


def test_goal_against_the_shipped_city_uses_real_rays():
    from controller.core.city import load_city

    city = load_city("city")
    # From the task start, looking along a street: the vector's end is free.
    sx, sy = city.task.start_xy
    T = Transform2(0.0, sx - 2.0, sy)  # physical (2, 0) -> start intersection
    goal = choose_distract_goal(
        city, T, (2.0, 0.0), (0.0, 0.0), P.updated({"goal_snap_radius_m": 0.0})
    )
    assert goal.how in ("free", "blocked")
    assert city.is_free(goal.x_m, goal.y_m)
    assert DISTRACT == "distract"


def test_keep_inside_removes_forward_motion_toward_a_close_wall():
    from controller.core.drive import DriveCommand, keep_inside

    towards = DriveCommand(0.4, 0.5, 0.5, False)
    near_wall = Pose2(2.85, 0.0, 0.0)  # 15 cm from the +x wall of the 6 x 6 room, facing it
    safe = keep_inside(towards, near_wall, ROOM.signed_distance, 0.15, 0.19)
    assert safe.left_mps + safe.right_mps == pytest.approx(0.0)
    assert safe.right_mps - safe.left_mps == pytest.approx(0.1)  # the turn is kept
    away = Pose2(2.85, 0.0, math.pi)
    assert keep_inside(towards, away, ROOM.signed_distance, 0.15, 0.19) == towards
    centre = Pose2(0.0, 0.0, 0.0)
    assert keep_inside(towards, centre, ROOM.signed_distance, 0.15, 0.19) == towards


def test_segment_clear_sees_the_reflex_corner_of_an_l():
    from controller.core.room import load_room

    ell = load_room("l-shaped")  # 6 x 6 with the (0..3, 0..3) quadrant removed
    assert not ell.convex and ROOM.convex
    assert ell.segment_clear(-1.0, 2.0, -1.0, -2.0, 0.05)
    assert not ell.segment_clear(-0.5, 2.0, 2.0, -0.5, 0.05)  # cuts across the missing corner


def test_a_dog_near_its_user_is_drawn_inward_of_its_robot():
    # A user at the origin facing +x: a robot ahead and to the left (y > 0) has its dog
    # drawn the gap straight toward the heading line (y falls, x kept), one ahead and to
    # the right likewise (y rises), never past the line; a robot behind the user, or on
    # the line, toward the user; a robot at the user, where it is.
    user = Pose2(0.0, 0.0, 0.0)
    assert inward_of((0.6, 0.5), user, 0.15) == pytest.approx((0.6, 0.35))
    assert inward_of((0.6, -0.5), user, 0.15) == pytest.approx((0.6, -0.35))
    assert inward_of((0.6, 0.05), user, 0.15) == pytest.approx((0.6, 0.0))
    assert inward_of((0.6, 0.0), user, 0.15) == pytest.approx((0.45, 0.0))
    assert inward_of((-0.6, 0.8), user, 0.15) == pytest.approx((-0.51, 0.68))
    assert inward_of((0.0, 0.0), user, 0.15) == (0.0, 0.0)
    # The same for any heading: the rule is in the user's own axes.
    turned = Pose2(1.0, 2.0, math.pi / 2)  # facing +y; its left is -x
    assert inward_of((0.5, 2.6), turned, 0.15) == pytest.approx((0.65, 2.6))


@given(
    st.floats(-3.0, 3.0),
    st.floats(-3.0, 3.0),
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 0.5),
)
def test_the_dog_drawn_inward_stays_within_the_gap_and_no_farther_from_the_line(rx, ry, yaw, gap):
    user = Pose2(0.0, 0.0, yaw)
    dx, dy = inward_of((rx, ry), user, gap)
    assert math.dist((dx, dy), (rx, ry)) <= gap + 1e-9

    def lateral(x, y):
        return abs(-math.sin(yaw) * x + math.cos(yaw) * y)

    assert lateral(dx, dy) <= lateral(rx, ry) + 1e-9
