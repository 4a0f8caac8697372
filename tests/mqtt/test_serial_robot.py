"""`ahg run`'s robot link from the lab file: the serial driver to the robot emulator (TCP)."""

import json
import subprocess
import sys
import time

import aiomqtt

from controller.core.frames import Pose2
from controller.io.payloads import Topics, encode_pose
from tests.mqtt.helpers import make_rig, running
from tests.waiting import apaced


async def test_lab_robot_port_drives_the_emulator(broker):
    from controller.core.city import load_city
    from controller.core.room import load_room

    emulator = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "controller",
            "robot-emulator",
            "--listen",
            "0",
            "--pose-hz",
            "30",
        ],  # runs until the test terminates it (a fixed --seconds ran out on a loaded machine)
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        url = emulator.stdout.readline().strip()
        assert url.startswith("socket://")
        topics = Topics("serial1")
        rig = make_rig(
            broker.url,
            "serial1",
            (load_room("lab-4x4"), load_city("city")),
            link=None,
            robot_port=url,
        )
        assert type(rig.link).__name__ == "SerialRobotLink"
        async with running(rig), aiomqtt.Client("127.0.0.1", broker.port) as peer:
            await peer.publish(
                topics.command("session"),
                json.dumps({"id": "s1", "action": "start", "participant": "p"}).encode(),
                qos=1,
            )
            async for _ in apaced(150):  # a tracker's 90 Hz for about 1.7 s
                now = time.time()
                await peer.publish(topics.tracking("hmd"), encode_pose(now, Pose2(2, 2, 0)))
                await peer.publish(topics.tracking("robot"), encode_pose(now, Pose2(3.3, 1.0, 2)))
            assert rig.controller.snapshot().session.running
            health = rig.link.health()
            assert health.connected
    finally:
        emulator.terminate()
        out, _ = emulator.communicate(timeout=10)
    lines = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert any(line["left_cmd"] != 0 or line["right_cmd"] != 0 for line in lines), (
        "drive frames from the controller reached the emulated robot"
    )
