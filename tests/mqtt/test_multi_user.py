"""Two users live against a real mosquitto: per-user topics, per-user staleness, e-stop."""

import asyncio
import contextlib
import json
import time

import aiomqtt
import pytest

from controller.commands.run import LiveRig
from controller.core.frames import Pose2
from controller.io.payloads import Topics, encode_pose
from controller.runtime.labfile import lab_from_dict
from tests.mqtt.helpers import Listener, running
from tests.waiting import AsyncSignal, on_ticks

ROOM = "multi1"


@pytest.fixture(scope="module")
def assets():
    from controller.core.city import load_city
    from controller.core.room import load_room

    return load_room("lab-6x6"), load_city("city")


def two_user_rig(url, assets):
    lab = lab_from_dict(
        {
            "room": "lab-6x6",
            "mqtt": {"url": url, "room": ROOM},
            "users": [{"id": "u1", "robot_port": "mqtt"}, {"id": "u2", "robot_port": "mqtt"}],
            # Poses share this test's event loop with the rig: on a loaded machine a 0.1 s
            # gap happens, and would (rightly) stop u1's robot too.
            "params": {"tracking_timeout_s": 0.5},
        }
    )
    return LiveRig(lab, room=assets[0], city=assets[1])


POSES = {  # user -> (hmd, leash, robot) standing apart in lab-6x6 (frame P)
    "u1": (Pose2(2.0, 2.0, 0.0), Pose2(2.3, 1.8, 0.0), Pose2(3.0, 2.4, 0.5)),
    "u2": (Pose2(4.0, 4.0, 3.1), Pose2(3.7, 4.2, 3.1), Pose2(3.0, 3.6, 3.6)),
}


async def publish(client, topics_by_user, users, stop, sent, rate_hz=90.0):
    """Publish each of ``users``' poses (a mutable set: drop a user to make them stale);
    ``sent[user]`` is the stamp (wall s) of the user's newest pose published."""
    while not stop.is_set():
        now = time.time()
        for user in list(users):
            sent[user] = now
            for body, pose, z in zip(
                ("hmd", "leash", "robot"), POSES[user], (1.7, 1.0, 0.0), strict=True
            ):
                with contextlib.suppress(aiomqtt.MqttError):
                    await client.publish(
                        topics_by_user[user].tracking(body), encode_pose(now, pose, z)
                    )
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), 1.0 / rate_hz)


def latest(seen, topic):
    bodies = seen.bodies(topic)
    return bodies[-1] if bodies else None


async def test_two_users_through_the_broker(broker, assets):
    room = Topics(ROOM)
    # u1 publishes on today's room-level topics, u2 on its own.
    tracking = {"u1": room, "u2": room.for_user("u2")}
    drive = {
        "legacy": room.robot_drive,
        "u1": room.for_user("u1").robot_drive,
        "u2": room.for_user("u2").robot_drive,
    }
    rig = two_user_rig(broker.url, assets)
    assert rig.controller.user_ids == ("u1", "u2")
    async with (
        Listener(broker.port, f"ahg/{ROOM}/#") as seen,
        running(rig),
        aiomqtt.Client("127.0.0.1", broker.port) as peer,
    ):
        stop = asyncio.Event()
        users = {"u1", "u2"}
        sent: dict[str, float] = {}
        poses = asyncio.create_task(publish(peer, tracking, users, stop, sent))
        await peer.publish(
            room.command("session"),
            json.dumps(
                {"id": "s1", "action": "start", "participant": "P1", "participants": {"u2": "P2"}}
            ).encode(),
            qos=1,
        )

        def driving(name):
            body = latest(seen, drive[name])
            return body is not None and body["stop"] is False

        def both_tracked():
            states = seen.bodies(room.state)
            return states and [u["tracking"]["ok"] for u in states[-1].get("users", [])] == [
                True,
                True,
            ]

        await seen.wait_for(
            lambda: (
                driving("legacy")
                and driving("u1")
                and driving("u2")
                and both_tracked()
                and seen.bodies(room.for_user("u2").redirection)
                and seen.bodies(room.for_user("u2").dog)
            ),
            what="every user live (drive, tracking, outputs)",
        )
        ack = seen.bodies(room.ack)[0]
        assert ack["id"] == "s1" and ack["ok"] is True
        state = seen.bodies(room.state)[-1]
        assert [u["user"] for u in state["users"]] == ["u1", "u2"]
        assert [u["participant"] for u in state["users"]] == ["P1", "P2"]
        assert state["users"][1]["tracking"]["hmd"]["x_m"] == pytest.approx(4.0)
        assert state["tracking"]["hmd"]["x_m"] == pytest.approx(2.0), "top level is u1's"
        # u1's outputs under both names; u2's differ from u1's (their own T_VP and place).
        assert seen.bodies(room.redirection) and seen.bodies(room.for_user("u1").redirection)
        u2_state = state["users"][1]["outputs"]
        assert u2_state["user_P"]["x_m"] == pytest.approx(4.0)

        # u2's tracking stops: u2's robot is stopped, u1's keeps driving.
        # A stop frame is not enough (a loaded machine can stall every pose past the
        # timeout for a moment): wait for one sent after u2's last pose went stale.
        users.discard("u2")
        timeout_s = rig.controller.params.tracking_timeout_s

        def stopped_for_good():
            body = latest(seen, drive["u2"])
            return body is not None and body["stop"] and body["t"] > sent["u2"] + timeout_s

        await seen.wait_for(stopped_for_good, what="u2 stopped after going stale")
        mark = len(seen.messages)
        await seen.wait_for(
            lambda: (
                sum(1 for t, *_ in seen.messages[mark:] if t == drive["u2"]) > 20
                and sum(1 for t, *_ in seen.messages[mark:] if t == drive["legacy"]) > 20
            ),
            what="20 drive frames of each user",
        )
        later = seen.messages[mark:]
        u2_later = [json.loads(p) for t, p, _ in later if t == drive["u2"]]
        u1_later = [json.loads(p) for t, p, _ in later if t == drive["legacy"]]
        assert u2_later and all(d["stop"] for d in u2_later), "stale u2 still driven"
        assert sum(not d["stop"] for d in u1_later) > 0.8 * len(u1_later), "u1 stopped with u2"
        assert rig.controller.snapshot().users[1].tracking_ok is False

        # A pose for an unknown user is refused and counted by topic.
        await peer.publish(
            f"ahg/{ROOM}/u9/tracking/hmd", encode_pose(time.time(), Pose2(1, 1, 0), 1.7)
        )
        await seen.wait_for(lambda: rig.bridge.rejected_by_topic.get("u9/tracking/hmd"))
        assert rig.bridge.rejected_by_topic["u9/tracking/hmd"] == 1

        # u2 back; a reset on u2's own topic resets u2; an e-stop on it stops every robot.
        users.add("u2")
        await seen.wait_for(lambda: driving("u2"), what="u2 driven again")
        await peer.publish(
            room.for_user("u2").command("reset"), json.dumps({"id": "r2"}).encode(), qos=1
        )
        await peer.publish(
            room.for_user("u2").command("estop"), json.dumps({"id": "e2"}).encode(), qos=1
        )
        acks = await seen.wait_for(
            lambda: (
                {a["id"]: a for a in seen.bodies(room.ack) if a["id"] in ("r2", "e2")}
                if len([a for a in seen.bodies(room.ack) if a["id"] in ("r2", "e2")]) == 2
                else None
            ),
            what="the acks of r2 and e2",
        )
        assert acks["r2"]["ok"] and acks["r2"]["user"] == "u2"
        assert acks["e2"]["ok"] and acks["e2"]["estop"] is True
        await seen.wait_for(
            lambda: not driving("legacy") and not driving("u1") and not driving("u2"),
            what="every robot stopped by the e-stop",
        )
        mark = len(seen.messages)
        await seen.wait_for(
            lambda: sum(1 for t, *_ in seen.messages[mark:] if t in drive.values()) > 30,
            what="30 drive frames under the e-stop",
        )
        after = [json.loads(p) for t, p, _ in seen.messages[mark:] if t in drive.values()]
        assert after and all(d["stop"] for d in after), "a robot moved under the e-stop"
        stop.set()
        await poses


async def test_every_users_hmd_pose_wakes_a_tick(broker, assets):
    """u2's pose alone starts a tick: with a 100 s period nothing else would tick the loop
    (woken ticks are then 50 s apart at least, the burst guard: one pose is the test)."""
    lab = lab_from_dict(
        {
            "room": "lab-6x6",
            "mqtt": {"url": broker.url, "room": "wake2"},
            "users": [{"id": "u1"}, {"id": "u2"}],
        }
    )
    rig = LiveRig(lab, room=assets[0], city=assets[1], rate_hz=0.01)
    u2 = Topics("wake2").for_user("u2")
    ticked = AsyncSignal()
    on_ticks(rig.controller, ticked)
    async with running(rig), aiomqtt.Client("127.0.0.1", broker.port) as peer:
        controller = rig.controller
        # The first tick runs at once; the next deadline tick is 100 s later.
        await ticked.wait(lambda: controller.loop_stats.ticks >= 1, what="the first tick")
        ticks = controller.loop_stats.ticks
        await peer.publish(u2.tracking("hmd"), encode_pose(time.time(), Pose2(1.25, 2.0, 0.0)))

        def took():
            pose = controller.snapshot().users[1].tracking.hmd
            return pose is not None and pose.x_m == pytest.approx(1.25)

        await ticked.wait(took, what="a tick started by u2's pose")
        assert controller.loop_stats.ticks == ticks + 1
        assert controller.snapshot().users[0].tracking.hmd is None  # u1 sent nothing
