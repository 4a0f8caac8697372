"""The shipped mosquitto configuration and ACL: credentials and denials against a real broker."""

import asyncio
import json
import logging
from pathlib import Path

import aiomqtt
import pytest

from controller.io.mqtt_bus import BrokerConfig, MqttBus
from controller.io.payloads import Topics
from tests.mqtt.broker import MOSQUITTO, Broker, free_port, passwd_file, run_as_me
from tests.mqtt.helpers import Listener, cli, make_rig, running
from tests.waiting import AsyncSignal

ASSETS = Path(__file__).resolve().parents[2] / "assets" / "mosquitto"
USERS = {
    "controller": "c-pw",
    "operator": "o-pw",
    "tracker": "t-pw",
    "renderer": "r-pw",
    "viewer": "v-pw",
    "simlab": "s-pw",
}


class ShippedBroker(Broker):
    """mosquitto started from assets/mosquitto/mosquitto.conf with a test port and paths."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.port = free_port()
        self.log = workdir / "mosquitto.log"
        passwd = passwd_file(workdir / "passwd", USERS)
        text = (ASSETS / "mosquitto.conf").read_text()
        assert "listener 1883 127.0.0.1" in text
        assert "allow_anonymous false" in text
        text = text.replace("listener 1883 127.0.0.1", f"listener {self.port} 127.0.0.1")
        text = text.replace("/etc/mosquitto/ahg/passwd", str(passwd))
        text = text.replace("/etc/mosquitto/ahg/acl", str(ASSETS / "acl"))
        text = f"{run_as_me()}\n{text}\nlog_dest file {self.log}\nlog_type all\n"
        self.conf = workdir / "mosquitto.conf"
        self.conf.write_text(text)
        self.proc = None


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    assert Path(MOSQUITTO).exists()
    b = ShippedBroker(tmp_path_factory.mktemp("secure"))
    b.start()
    yield b
    b.stop()


@pytest.fixture(scope="module")
def assets():
    from controller.core.city import load_city
    from controller.core.room import load_room

    return load_room("lab-4x4"), load_city("city")


class _Hook(logging.Handler):
    """A log handler that calls ``hook`` on every record (on the logging thread)."""

    def __init__(self, hook):
        super().__init__(logging.WARNING)
        self.hook = hook

    def emit(self, record):
        self.hook()


def creds(user):
    return {"username": user, "password": USERS[user]}


async def test_anonymous_and_wrong_password_are_refused(secure):
    for options in (
        {},
        {"username": "operator", "password": "wrong"},
        {"username": "nobody", "password": "x"},
    ):
        with pytest.raises(aiomqtt.MqttError):
            async with aiomqtt.Client("127.0.0.1", secure.port, **options):
                pass
    # The bus keeps retrying and says why, without raising.
    bus = MqttBus(
        BrokerConfig.from_url(secure.url, username="operator", password="wrong", backoff_max_s=0.1)
    )
    stop = asyncio.Event()
    # The bus logs each new failure ("...; retrying") as it records it: the first refused
    # attempt's warning is the signal (re-checked once the bus's task has recorded it).
    refused = AsyncSignal()
    handler = _Hook(refused.notify)
    logging.getLogger("ahg.mqtt").addHandler(handler)
    task = asyncio.create_task(bus.run(stop))
    try:
        await refused.wait(lambda: bus.health().last_error, what="the first refused attempt")
    finally:
        logging.getLogger("ahg.mqtt").removeHandler(handler)
    health = bus.health()
    stop.set()
    await task
    assert not health.connected
    assert health.connects == 0
    assert "not authorized" in health.last_error.lower() or "bad user" in health.last_error.lower()


async def test_acl_operators_command_viewers_and_renderers_only_read(secure, assets):
    topics = Topics("sec1")
    rig = make_rig(
        secure.url, "sec1", assets, mqtt={"username": "controller", "password": USERS["controller"]}
    )
    async with running(rig), Listener(secure.port, "ahg/sec1/#", **creds("viewer")) as seen:
        assert rig.bus.connected
        # A viewer and the renderer cannot command: the broker drops it, no ack comes.
        for user in ("viewer", "renderer", "tracker"):
            async with aiomqtt.Client("127.0.0.1", secure.port, **creds(user)) as c:
                await c.publish(
                    topics.command("estop"), json.dumps({"id": f"from-{user}"}).encode(), qos=1
                )
        # mosquitto_pub with viewer credentials: denied too.
        rc, _out, err = await cli(
            "mosquitto_pub",
            "-h",
            "127.0.0.1",
            "-p",
            str(secure.port),
            "-u",
            "viewer",
            "-P",
            USERS["viewer"],
            "-q",
            "1",
            "-t",
            topics.command("estop"),
            "-m",
            '{"id":"from-cli"}',
        )
        # The renderer cannot impersonate the controller's outputs.
        async with aiomqtt.Client("127.0.0.1", secure.port, **creds("renderer")) as c:
            await c.publish(topics.redirection, b'{"spoof": true}', qos=1)
            await c.publish(topics.status, b'{"status": "spoofed"}', qos=1, retain=True)
        assert rig.controller.snapshot().estop is False
        # An operator can, and gets the ack. The broker handled the denied messages
        # before this one, so by its ack anything they could have caused has shown.
        rc, _out, err = await cli(
            "mosquitto_pub",
            "-h",
            "127.0.0.1",
            "-p",
            str(secure.port),
            "-u",
            "operator",
            "-P",
            USERS["operator"],
            "-q",
            "1",
            "-t",
            topics.command("estop"),
            "-m",
            '{"id":"op-1"}',
        )
        assert rc == 0, err
        acks = await seen.wait_for(lambda: seen.bodies(topics.ack), 30.0)
        assert [a["id"] for a in acks] == ["op-1"], "only the operator's command was obeyed"
        assert rig.controller.snapshot().estop is True
        assert all("spoof" not in r for r in seen.bodies(topics.redirection))
        assert all(s.get("status") != "spoofed" for s in seen.bodies(topics.status))
        # The controller's outputs reach the viewer; a tracker may publish poses.
        assert seen.bodies(topics.redirection)
        assert any(s.get("status") == "online" for s in seen.bodies(topics.status))
    log = secure.log.read_text()
    assert "Denied PUBLISH" in log
