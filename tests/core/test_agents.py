"""Several agents in one room (step_agents) and the static prop."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.core.drive import DriveCommand, keep_clear
from controller.core.frames import Pose2, Transform2
from controller.core.params import Params
from controller.core.proxy import behind_own_user, keep_apart
from controller.core.room import room_from_dict
from controller.core.step import Inputs, World, initial_state, step, step_agents

DT = 1 / 90
ROOM = room_from_dict({"name": "6x6", "boundary": [[-3, -3], [3, -3], [3, 3], [-3, 3]]})


def test_one_agent_is_exactly_step():
    params = Params().updated({"condition": "none"})
    a = initial_state(World(ROOM))
    b = initial_state(World(ROOM))
    for i in range(30):
        inp = Inputs(i * DT, Pose2(-1 + 0.013 * i, 0.2, 0.1))
        (a,), (out_a,) = step_agents((a,), (inp,), params, DT)
        b, out_b = step(b, inp, params, DT)
        # repr, not ==: a NaN field equals itself in a tuple only while it is the same object,
        # and the compiled core boxes each NaN anew (docs/architecture.md, "Compiled core").
        assert repr(out_a) == repr(out_b)


def test_users_walking_at_each_other_are_reset_away_from_each_other():
    params = Params().updated({"condition": "none", "redirector": "none"})
    states = (initial_state(World(ROOM), user_id="u1"), initial_state(World(ROOM), user_id="u2"))
    causes = {}
    for i in range(90):
        x = -1.5 + 1.2 * DT * i
        inputs = (Inputs(i * DT, Pose2(x, 0.0, 0.0)), Inputs(i * DT, Pose2(-x, 0.0, math.pi)))
        states, outs = step_agents(states, inputs, params, DT)
        for out in outs:
            for event in out.events:
                if event.kind == "bip":
                    causes[event.data["user"]] = (event.data["cause"], out.t_s, out.reset)
        if len(causes) == 2:
            break
    assert set(causes) == {"u1", "u2"}
    for uid, (cause, _, reset) in causes.items():
        assert cause == "user", uid
        # u1 (at negative x) turns to face -x, away from u2; u2 the other way.
        expected = math.pi if uid == "u1" else 0.0
        assert math.cos(reset.target_yaw_rad - expected) == pytest.approx(1.0, abs=1e-9)
    # Both were reset before they came closer than the reset distance.
    gap = 2 * (1.5 - 1.2 * DT * i)
    assert gap >= params.user_collision_distance_m - 2 * 1.2 * DT - 1e-9


def _facing_within(x, y, heading, others, limit):
    c, s = math.cos(heading), math.sin(heading)
    return any(
        math.hypot(ox - x, oy - y) < limit and c * (ox - x) + s * (oy - y) > 0.0
        for ox, oy in others
    )


@pytest.mark.parametrize("cause", ["boundary", "user"])
def test_a_reset_between_a_wall_and_a_user_turns_along_the_wall(cause):
    from controller.core.resets import reset_heading
    from controller.core.stages import ResetInput
    from controller.core.walls import boundary_reset_wanted

    params = Params()
    # 0.45 m from the bottom wall (inside the 0.5 m buffer), another user 0.9 m above:
    # the centre is behind that user and "away from them" is the wall.
    x, y = 0.2, -2.55
    other = (0.2, -1.65)
    ctx = ResetInput(params, ROOM, 0.0, x, y, -math.pi / 2, 0.0, cause, other, (other,))
    heading = reset_heading(ctx)
    assert not _facing_within(x, y, heading, (other,), params.user_collision_distance_m)
    wx, wy, _ = ROOM.nearest_wall_point(x, y)
    assert not boundary_reset_wanted(
        params.reset_check,
        ROOM,
        params.reset_buffer_m,
        ROOM.signed_distance(x, y),
        x,
        y,
        heading,
        wx,
        wy,
    )
    # The preferred heading (centre, or away from the user) turned as little as it takes.
    assert abs(math.sin(heading)) < math.sin(math.radians(10.0))


def test_alone_or_clear_a_reset_heading_is_unchanged():
    from controller.core.resets import reset_heading
    from controller.core.stages import ResetInput

    params = Params()
    alone = ResetInput(params, ROOM, 0.0, 0.2, -2.55, -math.pi / 2, 0.0)
    assert reset_heading(alone) == pytest.approx(math.atan2(2.55, -0.2))
    far = ResetInput(
        params, ROOM, 0.0, 0.2, -2.55, -math.pi / 2, 0.0, "boundary", None, ((2.5, 2.5),)
    )
    assert reset_heading(far) == reset_heading(alone)


def test_users_walking_apart_are_not_reset():
    params = Params().updated({"condition": "none", "redirector": "none"})
    states = (initial_state(World(ROOM), user_id="u1"), initial_state(World(ROOM), user_id="u2"))
    for i in range(60):
        x = -0.3 - 1.0 * DT * i
        inputs = (Inputs(i * DT, Pose2(x, 0.0, math.pi)), Inputs(i * DT, Pose2(-x, 0.0, 0.0)))
        states, outs = step_agents(states, inputs, params, DT)
        assert all(o.reset is None for o in outs)


xy = st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5))


@settings(max_examples=200, deadline=None)
@given(goal=xy, users=st.lists(xy, max_size=2), robots=st.lists(xy, max_size=2))
def test_kept_apart_goals_stay_inside_the_room(goal, users, robots):
    gx, gy = keep_apart(goal, tuple(users), 0.45, tuple(robots), 0.52, ROOM, 0.3)
    assert ROOM.signed_distance(gx, gy) >= 0.3 - 1e-6


@settings(max_examples=200, deadline=None)
@given(goal=xy, other=xy)
def test_a_goal_is_kept_off_one_other_robot(goal, other):
    g = keep_apart(goal, (), 0.45, (other,), 0.52, ROOM, 0.3)
    if ROOM.signed_distance(*other) > 0.3 + 0.52 + 0.52:  # room enough around it to step aside
        assert math.dist(g, other) >= 0.52 - 1e-6


@settings(max_examples=300, deadline=None)
@given(goal=xy, user=xy, other=xy)
def test_a_goal_kept_behind_its_user_is_no_nearer_the_other_user(goal, user, other):
    g = behind_own_user(goal, user, (other,), 3.0)
    near = 1e-9 < math.dist(user, other) < 3.0
    if near:
        assert math.dist(g, other) >= math.dist(user, other) - 1e-9
    d = max(math.dist(user, other), 1e-300)
    ahead = (
        (goal[0] - user[0]) * (other[0] - user[0]) + (goal[1] - user[1]) * (other[1] - user[1])
    ) / d
    if not near or ahead <= 1e-9:
        assert math.dist(g, goal) <= 1e-9  # far users, goals already behind: as they are
    else:
        # Moved straight back along the line between the users, onto the user's square line.
        cross = (g[0] - goal[0]) * (other[1] - user[1]) - (g[1] - goal[1]) * (other[0] - user[0])
        assert cross == pytest.approx(0.0, abs=1e-9)


def test_behind_own_user_off_or_alone_leaves_the_goal():
    assert behind_own_user((1.0, 0.0), (0.0, 0.0), ((2.0, 0.0),), 0.0) == (1.0, 0.0)
    assert behind_own_user((1.0, 0.0), (0.0, 0.0), (), 3.0) == (1.0, 0.0)
    assert behind_own_user((1.0, 0.5), (0.0, 0.0), ((2.0, 0.0),), 3.0) == (0.0, 0.5)


@pytest.mark.parametrize("side_m", [0.0, 3.0])
def test_a_robot_facing_another_user_is_sent_behind_its_own(side_m):
    # u1 at (-1.2, 0) faces u2 at (1.2, 0), 2.4 m away; u1's robot, and the dog held to it,
    # are ahead of u1, toward u2.
    params = Params().updated({"redirector": "none", "robot_other_user_side_m": side_m})
    states = (
        initial_state(World(ROOM, _City()), user_id="u1"),
        initial_state(World(ROOM, _City()), user_id="u2"),
    )
    u1, u2 = Pose2(-1.2, 0.0, 0.0), Pose2(1.2, 0.0, math.pi)
    r1, r2 = Pose2(-0.5, 0.1, 0.0), Pose2(1.2, 0.5, math.pi)
    for i in range(5):
        inputs = (Inputs(i * DT, u1, robot=r1), Inputs(i * DT, u2, robot=r2))
        states, outs = step_agents(states, inputs, params, DT)
    goal = outs[0].robot_goal_xy
    if side_m > 0.0:
        assert goal[0] <= u1.x_m + 1e-9
        assert math.dist(goal, u2.xy) >= math.dist(u1.xy, u2.xy) - 1e-9
    else:  # session 6: the goal stays ahead, between the two users
        assert goal[0] > u1.x_m + 0.2


def test_keep_clear_stops_forward_motion_toward_another_robot():
    forward = DriveCommand(0.4, 0.4, 0.0, False)
    pose = Pose2(0.0, 0.0, 0.0)
    blocked = keep_clear(forward, pose, (), 0.41, ((0.5, 0.0),), 0.52)
    assert blocked.left_mps + blocked.right_mps == 0.0
    # Driving away from it is allowed.
    away = keep_clear(forward, Pose2(0.0, 0.0, math.pi), (), 0.41, ((0.5, 0.0),), 0.52)
    assert away == forward
    # Far from everyone nothing changes.
    assert keep_clear(forward, pose, ((3.0, 3.0),), 0.41, (), 0.52) == forward


class _Goal:
    def __init__(self, name, kind, x, y):
        self.name, self.kind, self.x_m, self.y_m = name, kind, x, y


class _City:
    goals = (
        _Goal("goal_bench_1", "bench", 12.0, 1.0),
        _Goal("goal_bench_2", "bench", 30.0, 0.0),
        _Goal("goal_hydrant_1", "hydrant", 10.5, 0.0),
    )


def test_a_prop_puts_r_star_at_the_virtual_bench_relative_to_the_user():
    params = Params().updated({"object_of_interest": "prop"})
    T = Transform2(0.3, 10.0, -0.5)
    state = initial_state(World(ROOM, _City()), T)
    user = Pose2(0.0, 0.0, 0.0)
    state, out = step(state, Inputs(0.0, user, robot=Pose2(1.0, 1.0, 0.0)), params, DT)
    assert out.dog is not None and out.dog.mode == "hold"
    assert out.dog.goal_name == "goal_bench_1"
    rx, ry = out.r_star_xy
    assert T.apply(rx, ry) == pytest.approx((12.0, 1.0))
    assert out.leash.tension_n == 0.0  # a prop is not leashed
    assert out.guidance_active is False


def test_a_prop_with_nothing_near_is_idle_and_the_robot_stays():
    params = Params().updated({"object_of_interest": "prop", "prop.search_radius_m": 1.0})
    state = initial_state(World(ROOM, _City()), Transform2(0.0, -50.0, 0.0))
    state, out = step(
        state, Inputs(0.0, Pose2(0.0, 0.0, 0.0), robot=Pose2(1.0, 1.0, 0.0)), params, DT
    )
    assert out.dog.mode == "idle"
    assert out.drive.left_mps == 0.0 and out.drive.right_mps == 0.0
