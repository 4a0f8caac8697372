"""The live controller against a real mosquitto: peers, bad input, commands, reconnection."""

import asyncio
import contextlib
import json
import time

import aiomqtt
import pytest

from controller.core.frames import Pose2
from controller.io.mqtt_bus import BrokerConfig, MqttBus
from controller.io.payloads import Topics, encode_pose
from tests.mqtt.helpers import Listener, cli, make_rig, publish_poses, running
from tests.waiting import LOOP_PERIOD_S, AsyncSignal, on_ticks


@pytest.fixture(scope="module")
def assets():
    from controller.core.city import load_city
    from controller.core.room import load_room

    return load_room("lab-4x4"), load_city("city")


async def test_tracking_commands_and_outputs_through_the_broker(broker, assets):
    topics = Topics("live1")
    rig = make_rig(broker.url, "live1", assets)
    async with (
        Listener(broker.port, "ahg/live1/#") as seen,
        running(rig),
        aiomqtt.Client("127.0.0.1", broker.port) as peer,
    ):
        stop = asyncio.Event()
        poses = asyncio.create_task(publish_poses(peer, topics, stop))
        await peer.publish(
            topics.command("session"),
            json.dumps({"id": "s1", "action": "start", "participant": "p01"}).encode(),
            qos=1,
        )
        acks = await seen.wait_for(lambda: seen.bodies(topics.ack))
        assert acks[0]["id"] == "s1"
        assert acks[0]["ok"] is True
        await seen.wait_for(
            lambda: (
                rig.link.sent
                and seen.bodies(topics.redirection)
                # a dog of the session (messages of ticks before its start can come last)
                and any(d["present"] for d in seen.bodies(topics.dog))
                and any(s["tracking"]["hmd"] for s in seen.bodies(topics.state))
            ),
            what="the session's outputs",
        )
        stop.set()
        await poses
        snap = rig.controller.snapshot()
        assert snap.session.running
        assert rig.link.sent, "fresh tracking through the broker drives the robot"
        redirection = seen.bodies(topics.redirection)[-1]
        assert len(redirection["matrix"]) == 4
        assert seen.bodies(topics.dog)[-1]["present"] is True
        states = [s for s in seen.bodies(topics.state) if s["tracking"]["hmd"]]
        assert states[-1]["tracking"]["hmd"]["x_m"] == pytest.approx(2.0)
        assert states[-1]["mqtt"]["bus"]["connected"] is True
        assert any(s.get("status") == "online" for s in seen.bodies(topics.status))
        events = seen.bodies(topics.events)
        assert any(e["kind"] == "session" and e["action"] == "start" for e in events)
    # Clean shutdown: a retained "offline".
    async with Listener(broker.port, topics.status) as status:
        got = await status.wait_for(lambda: status.bodies(topics.status))
        assert got[-1]["status"] == "offline"
        assert got[-1]["reason"] == "shutdown"


async def test_mosquitto_cli_clients_as_peers(broker, assets):
    topics = Topics("cli1")
    rig = make_rig(broker.url, "cli1", assets)
    async with running(rig):
        sub = await asyncio.create_subprocess_exec(
            "mosquitto_sub",
            "-h",
            "127.0.0.1",
            "-p",
            str(broker.port),
            "-v",
            "-t",
            topics.status,
            "-t",
            topics.ack,
            "-C",
            "3",
            "-W",
            "60",
            stdout=asyncio.subprocess.PIPE,
        )
        assert sub.stdout is not None
        # Its first line is the retained status: from then on it is subscribed.
        first = await asyncio.wait_for(sub.stdout.readline(), 60)
        assert first.decode().startswith(topics.status + " ")
        for body in (
            '{"id":"p1","params":{"curvature_radius_m":9.5}}',
            '{"id":"p2","params":{"curvature_radius_m":900}}',
        ):
            rc, _out, err = await cli(
                "mosquitto_pub",
                "-h",
                "127.0.0.1",
                "-p",
                str(broker.port),
                "-q",
                "1",
                "-t",
                topics.command("params"),
                "-m",
                body,
            )
            assert rc == 0, err
        out, _ = await asyncio.wait_for(sub.communicate(), 60)
        acks = [json.loads(line.split(" ", 1)[1]) for line in out.decode().splitlines()]
        assert [(a["id"], a["ok"]) for a in acks] == [("p1", True), ("p2", False)]
        assert "curvature_radius_m" in acks[1]["reason"]
        assert "bounds [1, 50]" in acks[1]["reason"]
        assert rig.controller.params.curvature_radius_m == 9.5
        # A bad pose from mosquitto_pub is refused and counted.
        rc, _out, err = await cli(
            "mosquitto_pub",
            "-h",
            "127.0.0.1",
            "-p",
            str(broker.port),
            "-t",
            topics.tracking("hmd"),
            "-m",
            "not json",
        )
        assert rc == 0, err
        # The retained status is readable with mosquitto_sub.
        rc, out, err = await cli(
            "mosquitto_sub",
            "-h",
            "127.0.0.1",
            "-p",
            str(broker.port),
            "-t",
            topics.status,
            "-C",
            "1",
            "-W",
            "5",
        )
        assert json.loads(out)["status"] == "online"
        rc, out, err = await cli(
            "mosquitto_sub",
            "-h",
            "127.0.0.1",
            "-p",
            str(broker.port),
            "-t",
            topics.state,
            "-C",
            "1",
            "-W",
            "5",
        )
        state = json.loads(out)
        assert state["mqtt"]["rejected_by_topic"] == {"tracking/hmd": 1}


NOW = time.time


def bad_payloads():
    """(topic suffix, payload, retain, expected problem) of every kind of bad input."""
    now = NOW()
    ok_pose = {"t": now, "position": [1, 1, 1.7], "wxyz": [1, 0, 0, 0]}

    def pose(**over):
        return json.dumps({**ok_pose, **over}).encode()

    return [
        ("tracking/hmd", b"{not json", False, "invalid JSON"),
        ("tracking/hmd", b"[1,2,3]", False, "expected a JSON object"),
        (
            "tracking/hmd",
            b'{"t": %f, "position": [NaN, 0, 0], "wxyz": [1,0,0,0]}' % now,
            False,
            "NaN is not valid JSON",
        ),
        (
            "tracking/hmd",
            b'{"t": %f, "position": [1e999, 0, 0], "wxyz": [1,0,0,0]}' % now,
            False,
            "must be finite",
        ),
        ("tracking/hmd", pose(t=now + 30), False, "in the future"),
        ("tracking/hmd", pose(t=now - 30), False, "s old"),
        ("tracking/hmd", pose(t="yesterday"), False, "t must be a number"),
        ("tracking/leash", pose(wxyz=[0, 0, 0, 0]), False, "unit quaternion"),
        ("tracking/leash", pose(position=[1, 1]), False, "array of 3 numbers"),
        ("tracking/robot", pose(speed=3), False, "unknown key 'speed'"),
        ("tracking/robot", b"x" * 5000, False, "exceeds the 4096-byte limit"),
        ("tracking/robot", b"\xff\xfe\xfd", False, "not UTF-8"),
        ("tracking/tail", pose(), False, "unknown tracked body 'tail'"),
        ("cmd/estop", b'{"id": "e1"}', True, "retained commands are refused"),
        ("cmd/jump", b'{"id": "j1"}', False, "unknown command 'jump'"),
        ("cmd/params", b'{"params": {"tug_tension_n": 2}}', False, "missing 'id'"),
        ("cmd/estop", b'{"id": "e2", "engage": "yes"}', False, "engage must be true or false"),
    ]


async def test_malformed_payloads_of_every_kind(broker, assets):
    topics = Topics("bad1")
    rig = make_rig(broker.url, "bad1", assets)
    cases = bad_payloads()
    async with (
        Listener(broker.port, "ahg/bad1/#") as seen,
        running(rig),
        aiomqtt.Client("127.0.0.1", broker.port) as peer,
    ):
        for suffix, payload, retain, _problem in cases:
            await peer.publish(topics.prefix + suffix, payload, qos=1, retain=retain)
        await peer.publish(topics.command("estop"), b"", qos=1, retain=True)  # clear it
        # One event per topic per second: the first problem on each topic is reported.
        first = {}
        for suffix, _p, _r, problem in cases:
            first.setdefault(topics.prefix + suffix, problem)

        def errors():
            return [e for e in seen.bodies(topics.events) if e["kind"] == "error"]

        def all_in():
            acks = {a["id"] for a in seen.bodies(topics.ack)}
            states = seen.bodies(topics.state)
            return (
                rig.bridge.figures()["rejected"] == len(cases)
                and {e["topic"] for e in errors()} == set(first)
                and {"e1", "j1", "e2", None} <= acks
                and states
                and states[-1]["mqtt"]["rejected"] == len(cases)
            )

        await seen.wait_for(all_in, 30.0)
        figures = rig.bridge.figures()
        assert figures["rejected"] == len(cases)
        reported = {e["topic"]: e["problem"] for e in errors()}
        assert set(reported) == set(first)
        for topic, problem in first.items():
            assert problem in reported[topic], topic
        acks = {a["id"]: a for a in seen.bodies(topics.ack)}
        assert "retained" in acks["e1"]["reason"]
        assert "unknown command 'jump'" in acks["j1"]["reason"]
        assert "engage" in acks["e2"]["reason"]
        assert acks[None]["ok"] is False
        snap = rig.controller.snapshot()
        assert snap.estop is False, "no refused command was applied"
        assert snap.tracking.hmd is None, "no refused pose reached the controller"
        assert not rig.link.sent
        state = seen.bodies(topics.state)[-1]
        assert state["mqtt"]["rejected"] == len(cases)


async def test_broker_restart_mid_session(own_broker, assets):
    """The controller reconnects and carries on; its loop keeps ticking through the outage."""
    topics = Topics("restart1")
    rig = make_rig(own_broker.url, "restart1", assets, bus_options={"backoff_max_s": 0.3})

    peer_bus = MqttBus(BrokerConfig.from_url(own_broker.url, backoff_max_s=0.3))
    peer_stop = asyncio.Event()

    def tick_poses():
        now = time.time()
        for body, pose in (
            ("hmd", Pose2(2.0, 2.0, 0.0)),
            ("leash", Pose2(2.3, 1.8, 0.0)),
            ("robot", Pose2(3.0, 2.4, 0.5)),
        ):
            peer_bus.publish(topics.tracking(body), encode_pose(now, pose), latest_only=True)

    async def pose_loop():
        while not peer_stop.is_set():
            tick_poses()
            with contextlib.suppress(TimeoutError):  # a tracker's 90 Hz, until the stop
                await asyncio.wait_for(peer_stop.wait(), LOOP_PERIOD_S)

    # The loop keeps ticking with or without a broker: its ticks are when to look.
    ticked = AsyncSignal()
    on_ticks(rig.controller, ticked)
    until = ticked.wait
    async with running(rig):
        peer_task = asyncio.create_task(peer_bus.run(peer_stop))
        poses = asyncio.create_task(pose_loop())
        peer_bus.publish(
            topics.command("session"),
            json.dumps({"id": "s1", "action": "start", "participant": "p01"}).encode(),
            qos=1,
        )
        controller = rig.controller
        await until(lambda: controller.snapshot().session.running and len(rig.link.sent) > 30)
        await asyncio.to_thread(own_broker.stop)
        ticks_before = controller.loop_stats.ticks
        # The loop keeps ticking without a broker, and tracking goes stale.
        await until(
            lambda: (
                not rig.bus.connected
                and not controller.snapshot().tracking_ok
                and controller.loop_stats.ticks > ticks_before + 45
            )
        )
        stale_sent = len(rig.link.sent)
        stale_ticks = controller.loop_stats.ticks
        await until(lambda: controller.loop_stats.ticks > stale_ticks + 20)
        assert len(rig.link.sent) == stale_sent, "no drive commands on stale tracking"
        await asyncio.to_thread(own_broker.start)
        await until(
            lambda: rig.bus.connected and peer_bus.connected and len(rig.link.sent) > stale_sent
        )
        assert rig.bus.health().connects == 2
        assert len(rig.link.sent) > stale_sent, "drive commands resume after the reconnect"
        assert rig.controller.snapshot().session.running
        # Subscriptions were renewed: a command after the restart is answered.
        async with Listener(own_broker.port, topics.prefix + "#") as seen:
            got = await seen.wait_for(lambda: seen.bodies(topics.status))
            assert got[-1]["status"] == "online", "status republished on reconnect"
            peer_bus.publish(
                topics.command("params"),
                json.dumps({"id": "p-after", "params": {"tug_tension_n": 2.5}}).encode(),
                qos=1,
            )
            acks = await seen.wait_for(lambda: seen.bodies(topics.ack))
            assert acks[-1]["id"] == "p-after"
            assert acks[-1]["ok"] is True
        # How long ticks took through the outage is a figure of the machine: the soak's
        # broker fault reports the overruns (docs/reliability.md), ahg bench mqtt the latency.
        assert controller.snapshot().counters["errors"] == 0
        peer_stop.set()
        await poses
        await peer_task


async def test_bench_mqtt_reports_its_figures(broker):
    """A short `ahg bench mqtt` run produces every figure (values are not judged here)."""
    from controller.benches.mqtt import measure

    result = await measure(
        broker.url, "bench-test", seconds=1.0, warmup_s=0.3, rate_hz=90.0, options={}
    )
    for key in (
        "broker_rtt_ms_p50",
        "broker_rtt_ms_p99",
        "pose_to_command_ms_p50",
        "pose_to_command_ms_p99",
        "goal_met",
    ):
        assert key in result
    # how many samples a second holds depends on the machine's load: only that there are some
    assert result["rtt_samples"] > 0
    assert result["pose_samples"] > 0


async def test_attach_mqtt_runs_the_simulated_demo_over_a_broker(broker, assets):
    """What `ahg demo --mqtt URL --room NAME` will call: the simulated lab obeys cmd/* and
    publishes its outputs on the broker."""
    from controller.io.bridge import attach_mqtt, run_live
    from controller.runtime.lab import simulated_controller
    from controller.sim.session import SessionConfig

    controller, _lab = simulated_controller(SessionConfig(), room=assets[0], city=assets[1])
    bridge, bus = attach_mqtt(controller, broker.url, "demo1")
    topics = Topics("demo1")
    stop = asyncio.Event()
    async with Listener(broker.port, "ahg/demo1/#") as seen:
        task = asyncio.create_task(run_live(controller, bus, stop))
        try:
            await seen.wait_for(lambda: seen.bodies(topics.status))
            async with aiomqtt.Client("127.0.0.1", broker.port) as peer:
                await peer.publish(
                    topics.command("session"),
                    json.dumps({"id": "d1", "action": "start", "participant": "demo"}).encode(),
                    qos=1,
                )
            acks = await seen.wait_for(lambda: seen.bodies(topics.ack))
            assert acks[0]["ok"] is True
            await seen.wait_for(
                lambda: (
                    controller.snapshot().session.running
                    and seen.bodies(topics.dog)
                    and seen.bodies(topics.dog)[-1]["present"] is True
                    and seen.bodies(topics.state)
                    and seen.bodies(topics.state)[-1]["session"]["participant"] == "demo"
                ),
                30.0,
            )
            assert bridge.rejected == 0
        finally:
            stop.set()
            await asyncio.wait_for(task, 10)
