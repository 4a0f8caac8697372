"""The participant model's behaviours (docs/participant-model.md), one at a time.

Pure logic on a virtual clock: a walker in an open space (no room unless the
test is about the boundary), identity ``T_VP``, a far waypoint straight ahead.
"""

from __future__ import annotations

import math
import random

import pytest

from controller.core.frames import Pose2, Transform2
from controller.core.resets import ResetState
from controller.core.room import room_from_dict
from controller.core.shared_view import AVATAR, DOG, ShownBody
from controller.sim.participant import (
    BODIES_TOUCH_M,
    DRAWN,
    DogPercept,
    Participant,
    ParticipantModel,
    draw_model,
    near_collision_distance_m,
)

DT = 1.0 / 90.0
QUIET = {"speed_noise_fraction": 0.0, "sway_deg": 0.0}


def walker(model: ParticipantModel, room: object = None, speed: float | None = None) -> Participant:
    p = Participant(model, random.Random(1), Pose2(0.0, 0.0, 0.0), [(1000.0, 0.0)], room=room)  # type: ignore[arg-type]
    p.speed_mps = model.preferred_speed_mps if speed is None else speed
    return p


def quiet(**fields: float) -> ParticipantModel:
    return ParticipantModel(**{**QUIET, **fields})  # type: ignore[arg-type]


def run(p: Participant, seconds: float, **kwargs: object) -> None:
    for _ in range(round(seconds / DT)):
        p.update(DT, Transform2.identity(), **kwargs)  # type: ignore[arg-type]


def test_draw_is_per_seed_in_the_documented_ranges_and_overrides_apply() -> None:
    a = draw_model(random.Random(3))
    assert a == draw_model(random.Random(3))
    assert a != draw_model(random.Random(4))
    for name, (lo, hi) in DRAWN.items():
        assert lo <= getattr(a, name) <= hi
    b = draw_model(random.Random(3), {"hmd_speed_factor": 0.75, "dog_attraction": 0.0})
    assert b.hmd_speed_factor == 0.75 and b.dog_attraction == 0.0
    # An override does not shift the other draws.
    assert b.comfortable_speed_mps == a.comfortable_speed_mps
    assert b.step_time_s == a.step_time_s


def test_an_unknown_override_is_an_error_naming_it() -> None:
    with pytest.raises(ValueError, match="'walking_sped'"):
        draw_model(random.Random(1), {"walking_sped": 1.0})


def test_hmd_speed_is_comfortable_speed_times_the_factor() -> None:
    m = ParticipantModel(comfortable_speed_mps=1.4, hmd_speed_factor=0.8)
    assert m.preferred_speed_mps == pytest.approx(1.12)


def test_a_side_pull_steers_only_after_one_step() -> None:
    m = quiet(step_time_s=0.5)
    pulled = walker(m)
    free = walker(m)
    left = (0.0, 4.0)  # 4 N to the left
    run(pulled, 0.45, reset=None, pull_n=left)
    run(free, 0.45, reset=None)
    assert pulled.yaw_rad == pytest.approx(free.yaw_rad, abs=1e-12)
    run(pulled, 0.5, reset=None, pull_n=left)
    assert pulled.yaw_rad > 10 * math.pi / 180  # turned toward the pull once felt
    assert pulled.pulled


def test_a_pull_from_behind_slows_and_does_not_steer() -> None:
    m = quiet()
    p = walker(m)
    behind = (-3.0, -0.8)  # mostly backward, a little to the right
    run(p, 3.0, reset=None, pull_n=behind)
    assert p.yaw_rad == pytest.approx(0.0, abs=1e-9)
    assert p.speed_mps < 0.9 * m.preferred_speed_mps


def test_a_pull_from_behind_steers_by_the_swept_fraction() -> None:
    p = walker(quiet(behind_steer_fraction=0.5))
    run(p, 3.0, reset=None, pull_n=(-3.0, -0.8))
    assert p.yaw_rad < -5 * math.pi / 180


def test_led_from_ahead_the_walker_matches_the_leader_pace() -> None:
    m = quiet(leader_speed_weight=1.0)
    p = walker(m)
    dog = DogPercept(2.0, 0.0, 0.5, "follow")
    for _ in range(round(4.0 / DT)):
        ahead = DogPercept(p.x_m + 2.0, dog.y_m, dog.speed_mps, dog.mode)
        p.update(DT, Transform2.identity(), None, (3.0, 0.0), ahead)
    assert p.speed_mps == pytest.approx(0.5, abs=0.05)


def test_a_distracting_dog_in_view_draws_the_heading_one_out_of_view_does_not() -> None:
    m = quiet(dog_attraction=0.5)
    seen = walker(m)
    behind = walker(m)
    for _ in range(round(2.0 / DT)):
        seen.update(
            DT, Transform2.identity(), None, None, DogPercept(seen.x_m + 3.0, 3.0, 1.5, "distract")
        )
        behind.update(
            DT,
            Transform2.identity(),
            None,
            None,
            DogPercept(behind.x_m - 3.0, 3.0, 1.5, "distract"),
        )
    assert seen.yaw_rad > 0.1
    assert behind.yaw_rad == pytest.approx(0.0, abs=1e-9)


def _reset(direction: float = 1.0) -> ResetState:
    return ResetState("freeze-turn", 0.0, math.pi, direction, math.pi, 0.0, 0.0, 0.0, False)


def test_a_reset_reaction_then_stop_then_turn_in_place_until_it_ends() -> None:
    m = quiet(reaction_time_s=0.3)
    p = walker(m)
    speed0 = p.speed_mps
    run(p, 0.25, reset=_reset(+1.0))
    assert p.speed_mps == pytest.approx(speed0, rel=0.05)  # not noticed yet
    assert p.yaw_rad == pytest.approx(0.0, abs=1e-9)
    run(p, 1.0, reset=_reset(+1.0))
    assert p.speed_mps == 0.0
    assert p.yaw_rad > 0.2  # turning left, as asked
    x_stopped = p.x_m
    yaw_end = p.yaw_rad
    run(p, 0.25, reset=None)  # the indicator is gone: still turning until noticed
    assert p.yaw_rad > yaw_end
    assert p.x_m == pytest.approx(x_stopped)


def test_walking_at_a_wall_stops_short_of_it() -> None:
    room = room_from_dict(
        {"name": "box", "boundary": [[-1.0, -3.0], [1.5, -3.0], [1.5, 3.0], [-1.0, 3.0]]}
    )
    m = quiet(comfortable_speed_mps=1.46, hmd_speed_factor=1.0)
    p = walker(m, room)
    closest = math.inf
    for _ in range(round(5.0 / DT)):
        p.update(DT, Transform2.identity(), None)
        closest = min(closest, room.signed_distance(p.x_m, p.y_m))
    assert closest >= m.stop_margin_m - 0.02
    assert closest < 0.5  # it did walk up to the wall


def test_without_anticipation_a_fast_walker_overruns_the_indicator() -> None:
    room = room_from_dict(
        {"name": "box", "boundary": [[-1.0, -3.0], [1.5, -3.0], [1.5, 3.0], [-1.0, 3.0]]}
    )
    m = quiet(comfortable_speed_mps=1.46, hmd_speed_factor=1.0, boundary_anticipation_m=0.0)
    p = walker(m, room)
    for _ in range(round(5.0 / DT)):
        d = room.signed_distance(p.x_m, p.y_m)
        p.update(DT, Transform2.identity(), _reset() if d < 0.5 else None)
    assert room.signed_distance(p.x_m, p.y_m) < 0.0


# --- bodies seen (Moussaid et al. 2011 heuristics against the avatars and dogs shown) ----


def pair(model: ParticipantModel, gap_m: float, lateral_m: float = 0.0) -> list[Participant]:
    """Two walkers ``gap_m`` apart walking toward each other (open space, identity T_VP),
    the second ``lateral_m`` to the side of the first's line."""
    a = Participant(model, random.Random(1), Pose2(0.0, 0.0, 0.0), [(1000.0, 0.0)])
    b = Participant(
        model, random.Random(2), Pose2(gap_m, lateral_m, math.pi), [(-1000.0, lateral_m)]
    )
    for p in (a, b):
        p.speed_mps = model.preferred_speed_mps
    return [a, b]


def avatar(x_m: float, y_m: float, vx_mps: float = 0.0, vy_mps: float = 0.0) -> ShownBody:
    return ShownBody("u2", AVATAR, x_m, y_m, math.atan2(vy_mps, vx_mps), vx_mps, vy_mps)


def body(p: Participant) -> ShownBody:
    v = p.speed_mps
    return avatar(p.x_m, p.y_m, v * math.cos(p.yaw_rad), v * math.sin(p.yaw_rad))


def closest_approach(walkers: list[Participant], seconds: float, see: bool = True) -> float:
    """Step both walkers together (each sees the other where it was before the tick)."""
    closest = math.inf
    for _ in range(round(seconds / DT)):
        seen = [body(w) for w in walkers]
        for k, w in enumerate(walkers):
            others = [seen[1 - k]] if see else []
            w.update(DT, Transform2.identity(), None, None, None, others)
        a, b = walkers
        closest = min(closest, math.hypot(a.x_m - b.x_m, a.y_m - b.y_m))
    return closest


def test_near_collision_distance_is_where_the_predicted_gap_falls_below_the_limit() -> None:
    # Standing 5 m ahead, walked into at 1 m/s: the gap is 1 m after 4 m.
    assert near_collision_distance_m(5.0, 0.0, -1.0, 0.0, 1.0, 1.0) == pytest.approx(4.0)
    # Both walk at each other at 1 m/s (closing at 2 m/s): 2 s, so 2 m walked.
    assert near_collision_distance_m(5.0, 0.0, -2.0, 0.0, 1.0, 1.0) == pytest.approx(2.0)
    # Passing 1.5 m to the side never comes within 1 m; moving apart neither.
    assert near_collision_distance_m(5.0, 1.5, -1.0, 0.0, 1.0, 1.0) == math.inf
    assert near_collision_distance_m(5.0, 0.0, 1.0, 0.0, 1.0, 1.0) == math.inf
    # Already closer than the limit: blocked only while approaching.
    assert near_collision_distance_m(0.8, 0.0, -1.0, 0.0, 1.0, 1.0) == 0.0
    assert near_collision_distance_m(0.8, 0.0, 1.0, 0.0, 1.0, 1.0) == math.inf


def test_head_on_walkers_pass_each_other_instead_of_colliding() -> None:
    model = quiet()
    blind = closest_approach(pair(model, 8.0, 0.1), 8.0, see=False)
    assert blind < 0.2  # without avoidance they walk into each other
    walkers = pair(model, 8.0, 0.1)
    seeing = closest_approach(walkers, 8.0)
    assert seeing > 0.5  # bodies (2 x 0.25 m) never touch
    assert walkers[0].x_m > 6.0 and walkers[1].x_m < 2.0  # and both got past


def test_a_standing_avatar_on_the_way_is_walked_round_and_the_route_resumed() -> None:
    model = quiet()
    p = walker(model)
    standing = [avatar(4.0, 0.05)]
    closest = math.inf
    for _ in range(round(8.0 / DT)):
        p.update(DT, Transform2.identity(), None, None, None, standing)
        closest = min(closest, math.hypot(p.x_m - 4.0, p.y_m - 0.05))
    assert closest > 0.7
    assert p.x_m > 8.0 and abs(p.yaw_rad) < math.radians(5.0)  # past it, on its way again


def test_avoidance_is_inert_alone_out_of_view_and_switched_off() -> None:
    model = quiet()
    alone = walker(model)
    run(alone, 5.0, reset=None)
    behind = walker(model)
    run(behind, 5.0, reset=None, shown=[avatar(-1.0, 0.0, 1.0, 0.0)])  # follows, out of view
    assert behind.pose == alone.pose
    off = walker(quiet(user_avoid_horizon_m=0.0))
    run(off, 5.0, reset=None, shown=[avatar(3.0, 0.0)])
    assert off.pose == alone.pose


def closest_to(p: Participant, seconds: float, body: ShownBody) -> float:
    closest = math.inf
    for _ in range(round(seconds / DT)):
        p.update(DT, Transform2.identity(), None, None, None, [body])
        closest = min(closest, math.hypot(p.x_m - body.x_m, p.y_m - body.y_m))
    return closest


def test_a_dog_on_the_way_is_walked_round_closer_than_an_avatar() -> None:
    """A dog is avoided as bodies touching (the walker's radius plus the dog's), an
    avatar at the near-collision distance of people (about 1 m)."""
    model = quiet()
    blind = walker(model)
    dog = ShownBody("u2", DOG, 4.0, 0.05, 0.0, 0.0, 0.0)
    closest = math.inf
    for _ in range(round(8.0 / DT)):
        blind.update(DT, Transform2.identity(), None)
        closest = min(closest, math.hypot(blind.x_m - 4.0, blind.y_m - 0.05))
    assert closest < 0.1  # not shown, it is walked into
    p = walker(model)
    to_dog = closest_to(p, 8.0, dog)
    touch = 0.5 * BODIES_TOUCH_M + model.dog_body_radius_m
    assert to_dog > touch - 0.05  # bodies never overlap (a tick's step of slack)
    assert p.x_m > 8.0 and abs(p.yaw_rad) < math.radians(5.0)  # past it, on its way
    to_avatar = closest_to(walker(model), 8.0, dog._replace(kind=AVATAR))
    assert to_avatar > model.user_avoid_distance_m - 0.3 > to_dog


def test_a_dog_walking_alongside_is_no_obstacle() -> None:
    """Its own dog beside and ahead, moving with it, predicts no collision."""
    model = quiet()
    alone = walker(model)
    run(alone, 3.0, reset=None)
    p = walker(model)
    for _ in range(round(3.0 / DT)):
        v = p.speed_mps
        dog = ShownBody("u1", DOG, p.x_m + 0.9, p.y_m + 0.3, p.yaw_rad, v, 0.0)
        p.update(DT, Transform2.identity(), None, None, None, [dog])
    assert p.pose == alone.pose
