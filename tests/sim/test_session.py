import json
import math
import subprocess
import sys

import pytest

from controller.core.city import load_city
from controller.core.params import Params
from controller.core.room import load_room
from controller.sim.pathfile import PathFileError, load_recorded_path
from controller.sim.planner import RoutePlanner
from controller.sim.session import SessionConfig, SimSession, run_session

REQUIRED_KEYS = {
    "bips",
    "reset_count",
    "completed",
    "completion_time_s",
    "sim_time_s",
    "wall_time_s",
    "virtual_distance_m",
    "physical_distance_m",
    "virtual_distance_between_resets_average",
    "time_elapsed_between_resets_average",
    "sum_injected_rotation_g_r_deg",
    "sum_injected_rotation_g_c_deg",
    "distance_to_boundary_average",
    "min_distance_to_boundary_m",
    "rc_error_m_p50",
    "rc_error_m_p95",
    "rc_error_follow_m_p95",
    "rc_error_distract_m_p95",
    "leash_tension_n_p95",
    "distract_count",
    "guidance_count",
    "robot_inside_room",
}


@pytest.fixture(scope="module")
def world():
    city = load_city("city")
    return {"room": load_room("lab-4x4"), "city": city, "planner": RoutePlanner(city)}


def session(world, **config):
    params = config.pop("params", {})
    return run_session(SessionConfig(params=Params().updated(params), **config), **world)


def strip(result):
    return {k: v for k, v in result.items() if k != "wall_time_s"}


@pytest.mark.parametrize("condition", ["haptics", "none"])
def test_same_seed_same_result_different_seeds_differ(world, condition):
    a = session(world, seed=4, duration_s=60, params={"condition": condition})
    b = session(world, seed=4, duration_s=60, params={"condition": condition})
    c = session(world, seed=5, duration_s=60, params={"condition": condition})
    assert strip(a) == strip(b)
    assert strip(a) != strip(c)


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("condition", ["haptics", "none"])
def test_navigate_task_reaches_the_goal_and_robot_stays_in_the_room(world, seed, condition):
    r = session(world, seed=seed, params={"condition": condition})
    assert r["completed"] is True
    assert 0 < r["completion_time_s"] <= 330
    assert r["bips"] == r["reset_count"] > 0  # a 4 x 4 m room cannot hold an 80 m walk
    assert r["virtual_distance_m"] > 60
    if condition == "haptics":
        assert r["robot_inside_room"] is True
        assert r["distract_count"] >= r["guidance_count"] > 0
        assert r["rc_error_m_p50"] is not None
    else:
        assert r["robot_inside_room"] is None and r["distract_count"] == 0


@pytest.mark.parametrize("room_name", ["lab-6x6", "l-shaped", "lab-6x6-pillar"])
def test_robot_stays_inside_other_rooms(world, room_name):
    w = dict(world, room=load_room(room_name))
    r = session(w, seed=2, task="explore", duration_s=120)
    assert r["robot_inside_room"] is True


def test_s2c_bends_the_physical_path_toward_the_centre(world, tmp_path):
    # A straight 30 m virtual path in a big room: with S2C the user curves back toward the
    # centre, so they stay closer to it than without redirection.
    big = tmp_path / "big.toml"
    big.write_text('name = "big"\nboundary = [[-50, -50], [50, -50], [50, 50], [-50, 50]]\n')
    pos = tmp_path / "pos.csv"
    ivl = tmp_path / "ivl.csv"
    sx, sy = world["city"].task.start_xy
    pos.write_text("\n".join(f"{sx + x}, {sy}" for x in range(0, 31, 2)))
    ivl.write_text("\n".join("1.6" for _ in range(15)))
    w = dict(world, room=load_room(big))

    def farthest(redirector):
        s = SimSession(
            SessionConfig(
                params=Params().updated({"redirector": redirector, "condition": "none"}),
                virtual_path=str(pos),
                sampling_intervals=str(ivl),
            ),
            **w,
        )
        worst = 0.0
        while not s.done:
            out = s.tick()
            worst = max(worst, math.hypot(*out.user_P.xy))
        return worst, s

    with_s2c, _ = farthest("s2c")
    without, _s = farthest("none")
    assert without == pytest.approx(30.0, abs=1.5)
    assert with_s2c < without - 3.0


def test_path_replay_follows_the_file(world, tmp_path):
    big = tmp_path / "big.toml"
    big.write_text('name = "big"\nboundary = [[-50, -50], [50, -50], [50, 50], [-50, 50]]\n')
    sx, sy = world["city"].task.start_xy
    points = [(sx, sy), (sx + 5, sy), (sx + 5, sy + 5), (sx + 10, sy + 5)]
    pos = tmp_path / "pos.csv"
    ivl = tmp_path / "ivl.csv"
    pos.write_text("# x, y\n" + "\n".join(f"{x}, {y}" for x, y in points) + "\n")
    ivl.write_text("5\n5\n5\n5\n")  # one trailing interval, as OpenRDW writes them
    s = SimSession(
        SessionConfig(
            params=Params().updated({"redirector": "none", "condition": "none"}),
            virtual_path=str(pos),
            sampling_intervals=str(ivl),
        ),
        **dict(world, room=load_room(big)),
    )
    visited = []
    while not s.done:
        out = s.tick()
        visited.append(out.user_V.xy)
    # Each recorded point is passed within the walker's waypoint radius, in order.
    index = 0
    for px, py in points[1:]:
        while (
            index < len(visited)
            and math.hypot(visited[index][0] - px, visited[index][1] - py) > 1.0
        ):
            index += 1
        assert index < len(visited), f"never came near ({px}, {py})"
    # And at the recorded pace: 3 legs of 5 m in 5 s each (1 m/s).
    assert s.t_s == pytest.approx(15.0, rel=0.25)


@pytest.mark.parametrize(
    ("positions", "intervals", "message"),
    [
        ("1, 2\n3, abc\n", "1\n", r"pos.csv:2: 'abc' is not a number"),
        ("1, 2\n3, nan\n", "1\n", r"pos.csv:2: 'nan' is not a finite number"),
        ("1, 2, 3\n", "1\n", r"pos.csv:1: expected 2 comma-separated numbers"),
        ("1, 2\n3, 4\n", "0\n", r"ivl.csv:1: interval 0 s must be positive"),
        ("1, 2\n3, 4\n5, 6\n", "1\n", r"ivl.csv: has 1 interval\(s\) but .* has 3 positions"),
        ("1, 2\n", "1\n", r"pos.csv: needs at least 2 positions"),
    ],
)
def test_bad_path_files_name_the_file_and_line(tmp_path, positions, intervals, message):
    pos = tmp_path / "pos.csv"
    ivl = tmp_path / "ivl.csv"
    pos.write_text(positions)
    ivl.write_text(intervals)
    with pytest.raises(PathFileError, match=message):
        load_recorded_path(pos, ivl)


def test_cli_sim_json_has_the_documented_keys():
    proc = subprocess.run(
        [sys.executable, "-m", "controller", "sim", "--json", "--seed", "2"],
        capture_output=True,
        text=True,
        check=True,
    )
    result = json.loads(proc.stdout)
    assert set(result) >= REQUIRED_KEYS
    assert result["completed"] is True


def test_cli_reports_bad_room_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nboundary = [[0, 0], [1, 0]]\n')
    proc = subprocess.run(
        [sys.executable, "-m", "controller", "sim", "--room", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert str(bad) in proc.stderr and "Traceback" not in proc.stderr


def test_two_users_share_a_room_each_with_their_own_redirection_and_robot():
    from controller.sim.session import SessionConfig, SimSession

    session = SimSession(SessionConfig(room="lab-6x6", users=2, seed=3, duration_s=15.0))
    while not session.done:
        session.tick()
    result = session.result()
    assert result["users_count"] == 2
    assert [u["user"] for u in result["users"]] == ["u1", "u2"]
    assert result["bips"] == sum(u["bips"] for u in result["users"])
    assert all(u["robot_inside_room"] for u in result["users"])
    assert result["robot_robot_contacts"] == 0
    a, b = session.states
    assert a.user_id == "u1" and b.user_id == "u2"
    assert a.T_VP != b.T_VP  # each user has their own redirection
    # Different people: different random streams.
    assert result["users"][0]["preferred_speed_mps"] != result["users"][1]["preferred_speed_mps"]


@pytest.mark.parametrize("avoid", [True, False])
def test_users_who_see_each_other_do_not_walk_into_each_other(avoid):
    # Both start on the same virtual route, so their physical paths cross at once.
    over = () if avoid else (("user_avoid_horizon_m", 0.0),)
    config = SessionConfig(room="lab-6x6", users=2, seed=1, duration_s=8.0, participant=over)
    session = SimSession(config)
    closest = math.inf
    while not session.done:
        session.tick()
        a, b = (w.participant.pose for w in session.worlds)
        closest = min(closest, math.hypot(a.x_m - b.x_m, a.y_m - b.y_m))
    if avoid:
        assert closest > 0.6  # two 0.25 m bodies and a margin
    else:
        assert closest < 0.5  # without avoidance they touch


@pytest.mark.parametrize("inward", [True, False])
def test_a_walker_setting_off_after_a_reset_sees_the_dog_drawn_inward_of_its_robot(inward):
    # A contact traced in session 8 (lab-6x6, two users, seed 5): 2.9 s after a reset u1
    # sets off and turns toward its robot, 0.75 m ahead and to its left, with the dog
    # drawn 0.15 m beyond it at the edge of the walker's view (55 deg), so the walker
    # never avoids it and walks into the robot at 26.2 s. Drawn inward of the robot
    # (companion_drawn_inward_m), the dog is in view and walked round: no contact with
    # either user's own robot by then.
    from controller.core.presets import apply_guidance
    from controller.core.robots import apply_robot_defaults

    params = apply_robot_defaults(apply_guidance(Params(), "predictive"))  # as ahg sim's
    if not inward:
        params = params.updated({"companion_drawn_inward_m": 0.0})
    config = SessionConfig(room="lab-6x6", users=2, seed=5, duration_s=27.0, params=params)
    session = SimSession(config)
    while not session.done:
        session.tick()
    assert (session.robot_own_user_contacts == 0) == inward


def test_one_user_reports_a_users_list_of_one():
    from controller.sim.session import SessionConfig, run_session

    result = run_session(SessionConfig(duration_s=5.0))
    assert result["users_count"] == 1
    (user,) = result["users"]
    assert user["bips"] == result["bips"] and user["user"] == "u1"


def test_two_users_are_recorded_one_file_each_and_reported_per_user(tmp_path):
    from controller.sim.record import run_recorded_session
    from controller.sim.session import SessionConfig
    from controller.study.sessions import summarize_recording

    config = SessionConfig(room="lab-6x6", users=2, seed=2, duration_s=10.0)
    result = run_recorded_session(config, tmp_path / "s.mcap")
    assert [p.rsplit("/", 1)[-1] for p in result["recordings"]] == ["s.mcap", "s.u2.mcap"]
    for path, user in zip(result["recordings"], result["users"], strict=True):
        row = summarize_recording(path)
        assert row["bips"] == user["bips"]
        assert row["user_reset_count"] == user["user_reset_count"]
    # User-user resets are their own kind, counted per user and in the total.
    assert result["user_reset_count"] == sum(u["user_reset_count"] for u in result["users"])
    assert result["user_reset_count"] > 0
    assert all(u["user_reset_count"] <= u["bips"] for u in result["users"])
