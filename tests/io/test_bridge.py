"""The controller bridge on the in-process bus, on a virtual clock (no broker, no sleeping)."""

import asyncio
import json

import pytest

from controller.core.frames import Pose2
from controller.core.params import Params
from controller.core.step import World
from controller.io.bridge import BusRobotLink, BusTrackingSource, ControllerBridge, run_live
from controller.io.bus import InProcessBus, ThreadSafeWake
from controller.io.payloads import Topics, encode_pose
from controller.runtime.app import Controller
from tests.waiting import DEADLINE_S, AsyncSignal, on_ticks

DT = 1 / 90
WALL0 = 1_700_000_000.0
ROOM = "lab"
T = Topics(ROOM)


class Clock:
    def __init__(self):
        self.t = 0.0

    def mono(self):
        return self.t

    def wall(self):
        return WALL0 + self.t


class Link:
    def __init__(self):
        self.sent = []
        self.stops = 0

    def send(self, left, right):
        self.sent.append((left, right))

    def stop(self):
        self.stops += 1

    def health(self):
        from controller.ports.link import LinkHealth

        return LinkHealth(connected=True)

    def close(self):
        pass


@pytest.fixture(scope="module")
def world():
    from controller.core.city import load_city
    from controller.core.room import load_room

    return World(load_room("lab-4x4"), load_city("city"), 0.19)


@pytest.fixture
def rig(world):
    clock = Clock()
    bus = InProcessBus()
    source = BusTrackingSource(clock=clock.mono, wall=clock.wall)
    link = Link()
    controller = Controller(world, Params(), source, link, clock=clock.mono)
    bridge = ControllerBridge(controller, bus, ROOM, source=source, wall=clock.wall).attach()
    seen = []
    bus.subscribe("ahg/#", seen.append)
    return clock, bus, controller, bridge, link, seen


def on(seen, topic):
    return [json.loads(m.payload) for m in seen if m.topic == topic]


def tick(clock, controller, n=1):
    for _ in range(n):
        clock.t += DT
        controller.tick(clock.t)


HMD_AT = Pose2(2.0, 2.0, 0.0)
ROBOT_AT = Pose2(2.9, 2.3, 0.0)


def publish_poses(clock, bus, hmd=HMD_AT, robot=ROBOT_AT):
    bus.publish(T.tracking("hmd"), encode_pose(clock.wall(), hmd, 1.7))
    bus.publish(T.tracking("leash"), encode_pose(clock.wall(), Pose2(2.3, 1.8, 0.0), 1.0))
    bus.publish(T.tracking("robot"), encode_pose(clock.wall(), robot))


def cmd(bus, kind, **body):
    bus.publish(T.command(kind), json.dumps(body).encode(), qos=1)


def test_tracking_reaches_the_controller_and_outputs_are_published(rig):
    clock, bus, controller, _bridge, link, seen = rig
    cmd(bus, "session", id="s1", action="start", participant="p01", condition="haptics")
    for _ in range(30):
        publish_poses(clock, bus)
        tick(clock, controller)
    snap = controller.snapshot()
    assert snap.tracking_ok
    assert snap.tracking.hmd._values() == pytest.approx((2.0, 2.0, 0.0))
    assert link.sent, "fresh tracking in a running session drives the robot"
    assert on(seen, T.ack)[0] == {
        "id": "s1",
        "kind": "session",
        "ok": True,
        "number": 1,
        "t": pytest.approx(WALL0 + DT, abs=1e-6),
    }
    redirections = on(seen, T.redirection)
    assert len(redirections) == 30
    assert len(redirections[-1]["matrix"]) == 4
    dogs = on(seen, T.dog)
    assert dogs[-1]["present"] is True
    assert dogs[-1]["mode"] in ("follow", "distract")
    states = on(seen, T.state)
    assert 9 <= len(states) <= 11, "state at 30 Hz from a 90 Hz loop"
    assert states[-1]["session"]["participant"] == "p01"
    events = on(seen, T.events)
    assert any(e["kind"] == "session" for e in events)
    assert [e["seq"] for e in events] == sorted(e["seq"] for e in events)


def test_stale_tracking_stops_the_robot(rig):
    clock, bus, controller, _bridge, link, _seen = rig
    cmd(bus, "session", id="s1", action="start", participant="p01")
    publish_poses(clock, bus)
    tick(clock, controller, 2)
    sent = len(link.sent)
    assert sent == 2
    tick(clock, controller, 12)  # 133 ms without poses: past tracking_timeout_s = 0.1
    snap = controller.snapshot()
    assert not snap.tracking_ok
    assert len(link.sent) < sent + 12
    stops = link.stops
    sent = len(link.sent)
    tick(clock, controller, 5)
    assert len(link.sent) == sent, "no drive command while tracking is stale"
    assert link.stops >= stops + 5
    publish_poses(clock, bus)
    tick(clock, controller)
    assert controller.snapshot().tracking_ok


def test_age_counts_transit_time(rig):
    clock, bus, controller, _bridge, _link, _seen = rig
    bus.publish(T.tracking("hmd"), encode_pose(clock.wall() - 0.5, Pose2(1, 1, 0)))
    tick(clock, controller)
    snap = controller.snapshot()
    assert snap.tracking.hmd_age_s == pytest.approx(0.5 + DT, abs=1e-6)
    assert not snap.tracking_ok


@pytest.mark.parametrize(
    ("topic", "payload", "problem"),
    [
        ("tracking/hmd", b"{oops", "invalid JSON"),
        ("tracking/hmd", b'{"t": 1, "position": [0,0,0], "wxyz": [1,0,0,0]}', "s old"),
        ("tracking/robot", b'{"t": 1.7e9, "position": [0,0,NaN], "wxyz": [1,0,0,0]}', "NaN"),
        ("tracking/leash", b"x" * 5000, "exceeds"),
        ("tracking/elbow", b"{}", "unknown tracked body 'elbow'"),
    ],
)
def test_bad_tracking_is_dropped_counted_and_reported(rig, topic, payload, problem):
    clock, bus, controller, bridge, _link, seen = rig
    bus.publish(T.prefix + topic, payload)
    bus.publish(T.prefix + topic, payload)
    tick(clock, controller, 3)
    assert bridge.rejected == 2
    assert bridge.rejected_by_topic == {topic: 2}
    errors = [e for e in on(seen, T.events) if e["kind"] == "error"]
    assert len(errors) == 1, "one error event per topic per second"
    assert errors[0]["topic"] == T.prefix + topic
    assert problem in errors[0]["problem"]
    state = on(seen, T.state)[-1]
    assert state["mqtt"]["rejected"] == 2
    assert state["mqtt"]["rejected_by_topic"] == {topic: 2}
    assert controller.snapshot().tracking.hmd is None


@pytest.mark.parametrize(
    ("kind", "body", "ack_id", "reason"),
    [
        ("params", {"id": "p1", "params": {"curvature_radius_m": 500}}, "p1", "outside its bounds"),
        ("params", {"id": "p2", "params": {"nope": 1}}, "p2", "unknown parameter"),
        ("params", {"params": {"curvature_radius_m": 9}}, None, "missing 'id'"),
        ("dance", {"id": "d1"}, "d1", "unknown command 'dance'"),
        ("reset", {"id": "r1"}, "r1", "no session is running"),
        ("session", {"id": "s1", "action": "start", "condition": "maybe"}, "s1", "condition"),
    ],
)
def test_refused_commands_are_acked_with_a_reason(rig, kind, body, ack_id, reason):
    clock, bus, controller, _bridge, _link, seen = rig
    before = controller.params
    cmd(bus, kind, **body)
    tick(clock, controller)
    acks = on(seen, T.ack)
    assert len(acks) == 1
    assert acks[0]["id"] == ack_id
    assert acks[0]["ok"] is False
    assert reason in acks[0]["reason"]
    assert controller.params == before


def test_params_estop_and_retained_commands(rig):
    clock, bus, controller, _bridge, _link, seen = rig
    cmd(bus, "params", id="p", params={"curvature_radius_m": 9.5, "tug_tension_n": 2})
    cmd(bus, "estop", id="e")
    bus.publish(T.command("estop"), b'{"id": "old", "engage": false}', qos=1, retain=True)
    tick(clock, controller)
    acks = {a["id"]: a for a in on(seen, T.ack)}
    assert acks["p"]["ok"] is True
    assert controller.params.curvature_radius_m == 9.5
    assert acks["e"] == {
        "id": "e",
        "kind": "estop",
        "ok": True,
        "estop": True,
        "t": pytest.approx(WALL0 + DT, abs=1e-6),
    }
    assert acks["old"]["ok"] is False
    assert "retained" in acks["old"]["reason"]
    assert controller.snapshot().estop is True


def test_status_online_then_offline_and_will(rig):
    _clock, bus, _controller, bridge, _link, seen = rig

    async def main():
        stop = asyncio.Event()
        connected = asyncio.Event()
        bus.on_connect(connected.set)  # after the bridge's own hook (it publishes "online")
        task = asyncio.create_task(bus.run(stop))
        await asyncio.wait_for(connected.wait(), DEADLINE_S)
        stop.set()
        await task

    asyncio.run(main())
    statuses = on(seen, T.status)
    assert [s["status"] for s in statuses] == ["online", "offline"]
    topic, will = bridge.last_will()
    assert topic == T.status
    assert json.loads(will)["status"] == "offline"


def test_bus_robot_link_publishes_drive_commands():
    bus = InProcessBus()
    seen = []
    bus.subscribe(T.robot_drive, seen.append)
    link = BusRobotLink(bus, T, wall=lambda: WALL0)
    link.send(0.2, 0.3)
    link.send(float("nan"), 0.1)
    link.stop()
    bodies = [json.loads(m.payload) for m in seen]
    assert [(b["left_mps"], b["right_mps"], b["stop"]) for b in bodies] == [
        (0.2, 0.3, False),
        (0.0, 0.0, True),
        (0.0, 0.0, True),
    ]
    assert [b["seq"] for b in bodies] == [1, 2, 3]


def test_paced_loop_ticks_on_fresh_hmd_pose(world):
    """A pose published from another thread wakes the paced loop before its deadline."""
    bus = InProcessBus()
    wake = ThreadSafeWake()
    source = BusTrackingSource(wake=wake)
    link = Link()
    # An hour's period: the loop's deadline tick cannot come within the wait's deadline
    # (tests/waiting.py, 60 s), so a second tick at all is the pose waking the loop; no
    # elapsed time is judged (stopping ends the loop's wait at once).
    period_s = 3600.0
    controller = Controller(world, Params(), source, link, rate_hz=1.0 / period_s)
    ControllerBridge(controller, bus, ROOM, source=source).attach()

    async def main():
        import threading
        import time

        ticked = AsyncSignal()  # made in the loop that waits on it
        on_ticks(controller, ticked)
        stop = asyncio.Event()
        task = asyncio.create_task(run_live(controller, bus, stop, wake))
        await ticked.wait(lambda: controller.loop_stats.ticks >= 1, what="the first tick")
        threading.Thread(
            target=bus.publish, args=(T.tracking("hmd"), encode_pose(time.time(), Pose2(1, 1, 0)))
        ).start()
        await ticked.wait(
            lambda: controller.loop_stats.ticks >= 2,
            what="a tick woken by the pose from another thread (the deadline is an hour away)",
        )
        stop.set()
        await task

    asyncio.run(main())
