"""The guidance behaviours inside the one step (pure core, virtual clock, scripted walker)."""

import itertools
import math

import pytest

from controller.core.events import EV_GUIDANCE, EV_RESET_END, EV_RESET_START
from controller.core.frames import Pose2, Transform2, wrap_angle
from controller.core.params import Params
from controller.core.presets import apply_guidance
from controller.core.robots import ELEGOO_V4_ROBOT
from controller.core.room import room_from_dict
from controller.core.step import USER_RADIUS_M, Inputs, World, initial_state, step

DT = 1 / 90
DEG = math.pi / 180
ROOM = room_from_dict({"name": "4x4", "boundary": [[-2, -2], [2, -2], [2, 2], [-2, 2]]})
PREDICTIVE = apply_guidance(Params(), "predictive")
PAPER = apply_guidance(Params(), "paper")
CORRIDOR_HALF_M = ELEGOO_V4_ROBOT.radius_m + USER_RADIUS_M + PREDICTIVE.robot_walker_gap_m


class OpenCity:
    """A city with no geometry and no labelled goals: every distract ray is free."""

    goals = ()

    def ray_free_distance(self, x, y, dx, dy, max_m):
        return max_m


def run(params, heading_rad, seconds, start=(0.0, 0.0), robot=True):
    """A walker at 1.2 m/s along ``heading_rad`` (frame P), who turns in place at 90 deg/s
    during resets, and walks on along its new heading; a unicycle robot executes the
    commands exactly. Returns the outputs per tick."""
    state = initial_state(World(ROOM, OpenCity()), Transform2(0.4, 5.0, -3.0))
    x, y = start
    yaw = heading_rad
    rx, ry, ryaw = x + 0.9, y + 0.3, yaw
    outs = []
    out = None
    t = 0.0
    for _ in range(int(seconds / DT)):
        t += DT
        if out is not None and out.reset is not None:
            error = wrap_angle(out.reset.target_yaw_rad - yaw)
            yaw = wrap_angle(yaw + math.copysign(min(abs(error), math.pi / 2 * DT), error))
        else:
            x += 1.2 * DT * math.cos(yaw)
            y += 1.2 * DT * math.sin(yaw)
        if out is not None:
            v = 0.5 * (out.drive.left_mps + out.drive.right_mps)
            w = (out.drive.right_mps - out.drive.left_mps) / 0.19
            rx += v * DT * math.cos(ryaw)
            ry += v * DT * math.sin(ryaw)
            ryaw += w * DT
        pose = Pose2(x, y, yaw)
        inputs = Inputs(t, pose, True, False, pose, Pose2(rx, ry, ryaw) if robot else None)
        state, out = step(state, inputs, params, DT)
        outs.append((state, out))
    return outs


def first_time(outs, kind):
    for _, out in outs:
        for event in out.events:
            if event.kind == kind:
                return event.t_s
    return None


def test_time_trigger_leads_the_reset_by_the_lead_time():
    # From x = -1.2 straight at the wall x = 2 (its buffer from x = 1.5: 2.7 m, 2.25 s at
    # 1.2 m/s): the time trigger (2.5 s lead) fires as soon as the walk is seen; the paper's
    # distance trigger 1 m from the wall, 0.5 m (0.42 s) before the buffer.
    outs = run(PREDICTIVE.updated({"redirector": "none"}), 0.0, 3.0, start=(-1.2, 0.0))
    guided = first_time(outs, EV_GUIDANCE)
    reset = first_time(outs, EV_RESET_START)
    assert reset is not None
    assert guided is not None
    # The velocity filter (0.3 s) sees the walk a few tenths of a second late.
    assert reset - guided >= 1.75
    outs = run(PAPER.updated({"redirector": "none"}), 0.0, 3.0, start=(-1.2, 0.0))
    guided = first_time(outs, EV_GUIDANCE)
    reset = first_time(outs, EV_RESET_START)
    assert reset - guided == pytest.approx(0.5 / 1.2, abs=0.03)


@pytest.mark.parametrize(("params", "ahead"), [(PREDICTIVE, True), (PAPER, False)])
def test_distract_goal_after_a_freeze_turn_reset(params, ahead):
    # Into the wall, a freeze-turn reset, the user turned to the centre: with the goal held in
    # P the dog is ahead of the user when the reset ends; held in V (the paper's) the goal
    # turned with the user and the dog, there already, is behind them.
    outs = run(params.updated({"redirector": "none"}), 0.2, 6.0, start=(-1.0, 0.0))
    for _state, out in outs:
        if any(e.kind == EV_RESET_END for e in out.events):
            gx, gy = out.r_star_xy  # where the dog is, in the room
            u = out.user_P
            bearing = wrap_angle(math.atan2(gy - u.y_m, gx - u.x_m) - u.yaw_rad)
            assert (abs(bearing) < math.pi / 2) == ahead
            return
    pytest.fail("no reset ended")


def test_r_star_moves_only_as_the_robot_can():
    # S2C turning T_VP every tick, resets, guidance: r* = T_VP^-1 dog_V never moves faster,
    # accelerates harder or turns faster than the robot's limits allow. The pace alone: held
    # to the robot (companion_robot_gap_m), r* also moves with the robot itself, which the
    # drift compensation may drive slightly above the nominal limit
    # (test_the_dog_is_held_where_the_robot_is).
    p = PREDICTIVE.updated({"companion_robot_gap_m": 0.0})
    outs = run(p, 0.3, 20.0)
    stars = [out.r_star_xy for _, out in outs]
    speeds = [math.dist(a, b) / DT for a, b in itertools.pairwise(stars)]
    assert max(speeds) <= p.robot_max_speed_mps * p.companion_speed_fraction + 1e-9
    accels = [abs(b - a) / DT for a, b in itertools.pairwise(speeds)]
    assert max(accels) <= p.robot_max_accel_mps2 + 1e-6
    # The paper's dog is not bound: its r* jumps with the redirection and its own 1.6 m/s.
    outs = run(PAPER, 0.3, 20.0)
    stars = [out.r_star_xy for _, out in outs]
    speeds = [math.dist(a, b) / DT for a, b in itertools.pairwise(stars)]
    assert max(speeds) > PAPER.robot_max_speed_mps


def test_tug_goal_never_behind_a_walking_user():
    p = PREDICTIVE
    outs = run(p, 0.3, 20.0)
    checked = 0
    stepped_aside = 0
    for state, out in outs:
        u = out.user_P
        walking = math.hypot(state.trigger.vx_mps, state.trigger.vy_mps) >= (
            p.movement_threshold_mps
        )
        if out.reset is not None or not walking or out.robot_goal_xy is None:
            continue
        gx, gy = out.robot_goal_xy
        if ROOM.signed_distance(gx, gy) < p.robot_room_margin_m + 1e-6:
            continue  # clamped into the room: the room wins
        bearing = wrap_angle(math.atan2(gy - u.y_m, gx - u.x_m) - u.yaw_rad)
        if abs(bearing) > math.radians(p.tug_max_bearing_deg) + 1e-6:
            # Only where the robot stepped out of the walker's way (clearance wins too):
            # then the goal is on the edge of the walker's corridor, beside the user.
            lateral = abs(-math.sin(u.yaw_rad) * (gx - u.x_m) + math.cos(u.yaw_rad) * (gy - u.y_m))
            assert lateral == pytest.approx(CORRIDOR_HALF_M, abs=1e-3)
            stepped_aside += 1
        checked += 1
    assert checked > 500
    assert stepped_aside < checked  # the cone holds on most ticks


def test_no_tug_while_the_robot_is_far_from_r_star():
    # No robot motion at all (commands ignored, robot parked far away): the goal stays
    # within the leash's slack of the hand, so the robot is never asked to pull.
    # The dog not held to the robot (companion_robot_gap_m 0), or r* would never be far.
    p = PREDICTIVE.updated({"companion_robot_gap_m": 0.0})
    state = initial_state(World(ROOM, OpenCity()))
    robot = Pose2(-1.8, -1.8, 0.0)
    far = 0
    t = 0.0
    for i in range(200):
        t += DT
        user = Pose2(-1.0 + 1.2 * DT * i, 0.5, 0.0)
        state, out = step(state, Inputs(t, user, True, False, user, robot), p, DT)
        if out.rc_error_m > p.tug_max_rc_error_m + 0.3:
            far += 1
            hx, hy = user.xy
            assert math.dist(out.robot_goal_xy, (hx, hy)) <= p.leash_slack_m + 1e-6
    assert far > 100


@pytest.mark.parametrize("params", [PREDICTIVE, PAPER.updated({"companion_robot_gap_m": 0.3})])
def test_the_dog_is_held_where_the_robot_is(params):
    # A robot parked in a corner (commands ignored) while the user walks, resets and is
    # guided: the dog drawn is never farther than companion_robot_gap_m from the robot's
    # body (r* = T_VP^-1 dog_V, frame P), paced in P or moving in V (the paper's); let go
    # (0, the paper preset's), it runs off as before.
    gap = params.companion_robot_gap_m
    assert gap > 0.0
    assert PAPER.companion_robot_gap_m == 0.0
    robot = Pose2(-1.5, -1.5, 0.0)
    for held, p in ((True, params), (False, params.updated({"companion_robot_gap_m": 0.0}))):
        state = initial_state(World(ROOM, OpenCity()), Transform2(0.4, 5.0, -3.0))
        t = 0.0
        farthest = 0.0
        yaw = 0.3
        x = y = 0.0
        out = None
        for _ in range(int(12.0 / DT)):
            t += DT
            if out is not None and out.reset is not None:
                error = wrap_angle(out.reset.target_yaw_rad - yaw)
                yaw = wrap_angle(yaw + math.copysign(min(abs(error), math.pi / 2 * DT), error))
            else:
                x += 1.2 * DT * math.cos(yaw)
                y += 1.2 * DT * math.sin(yaw)
            user = Pose2(x, y, yaw)
            state, out = step(state, Inputs(t, user, True, False, user, robot), p, DT)
            farthest = max(farthest, math.dist(out.r_star_xy, robot.xy))
        if held:
            assert farthest <= gap + 1e-9
        else:
            assert farthest > 1.0


def test_near_its_user_the_dog_is_drawn_inward_and_the_robot_still_led():
    # A walker passing a parked robot (commands ignored) ahead and to their left: while
    # the robot is within companion_drawn_inward_m of them, the dog is drawn inward of
    # it (toward the walker's heading line, in view), but the robot is still sent to the
    # dog that leads it (r*, within the gap); farther off, or with the rule off (0), the
    # dog is drawn where it leads.
    from controller.core.companion import inward_of
    from controller.core.frames import transform_point_inverse

    robot = Pose2(0.6, 0.6, 0.0)
    for within in (PREDICTIVE.companion_drawn_inward_m, 0.0):
        p = PREDICTIVE.updated({"companion_drawn_inward_m": within})
        state = initial_state(World(ROOM, OpenCity()), Transform2(0.4, 5.0, -3.0))
        t = 0.0
        inward = 0
        for i in range(int(2.0 / DT)):
            t += DT
            user = Pose2(-1.4 + 1.2 * DT * i, -0.1, 0.0)
            state, out = step(state, Inputs(t, user, True, False, user, robot), p, DT)
            drawn = transform_point_inverse(out.T_VP, out.dog.x_m, out.dog.y_m)
            assert math.dist(drawn, robot.xy) <= p.companion_robot_gap_m + 1e-9
            assert math.dist(out.r_star_xy, robot.xy) <= p.companion_robot_gap_m + 1e-9
            if math.dist(user.xy, robot.xy) < within:
                assert drawn == pytest.approx(inward_of(robot.xy, user, p.companion_robot_gap_m))
                inward += math.dist(drawn, out.r_star_xy) > 0.05
            else:
                assert drawn == pytest.approx(out.r_star_xy)
        assert (inward > 30) == (within > 0.0)


def test_the_held_dog_does_not_hold_the_robot_back():
    # The robot is the dog's body, not its anchor: a robot that executes its commands
    # covers the same ground after a walker and its guidance with the dog held to it as
    # with the dog let go (its goal, r* within the gap, still leads it).
    p = PREDICTIVE.updated({"redirector": "none"})
    moved = []
    for gap in (0.0, p.companion_robot_gap_m):
        state, out = run(p.updated({"companion_robot_gap_m": gap}), 0.0, 4.0, start=(-1.5, -1.0))[
            -1
        ]
        moved.append(math.dist(state.robot_P.xy, (-1.5 + 0.9, -1.0 + 0.3)))
        if gap > 0.0:
            assert math.dist(out.r_star_xy, state.robot_P.xy) <= gap + 0.05
    assert moved[0] > 0.8
    assert moved[1] == pytest.approx(moved[0], abs=0.1)


def test_redirection_is_stronger_only_while_the_dog_distracts():
    # Paper IV-B: distract mode lets the system apply stronger redirection. The scripted
    # walker's physical path does not depend on T_VP, so two runs that differ only in the
    # distraction's baseline rotation see the same poses and dog modes (no smoothing memory).
    strong = PREDICTIVE.updated({"smoothing_time_s": 0.0})
    weak = strong.updated({"distract_baseline_deg_s": 0.0})
    a = run(strong, 0.0, 2.0, start=(-1.5, -1.0))
    b = run(weak, 0.0, 2.0, start=(-1.5, -1.0))
    boosted = 0
    for (prev_a, _), (_, out_a), (_, out_b) in zip(a, a[1:], b[1:], strict=False):
        distracting = prev_a.dog is not None and prev_a.dog.mode == "distract"
        if out_a.reset is not None or out_b.reset is not None:
            continue
        if not distracting:
            assert out_a.injected_rad == pytest.approx(out_b.injected_rad)
        else:
            assert abs(out_a.injected_rad) >= abs(out_b.injected_rad) - 1e-12
            assert abs(out_a.injected_rad) <= strong.distract_redirection_cap_deg_s * DEG * DT
            boosted += abs(out_a.injected_rad) > abs(out_b.injected_rad) + 1e-6
    assert boosted > 30  # a third of a second of walking at the boosted rate, at least
