"""`ahg track-sim`'s participant sees its dog: ``vr/dog`` from the controller, decoded
into what the simulated participant walks with (docs/participant-model.md)."""

import json
import math

import pytest

from controller.core.companion import DISTRACT, FOLLOW
from controller.core.frames import Transform2
from controller.core.stages import ObjectState
from controller.core.step import Outputs
from controller.io.bus import InProcessBus
from controller.io.payloads import encode_dog
from controller.sim.session import SessionConfig
from controller.sim.track_sim import TrackSim, decode_dog

DOG = ObjectState(3.0, -1.5, 0.4, 1.1, DISTRACT, 2.0, 3.5, -1.0, "bench", "rest")


def _outputs(dog: ObjectState | None) -> Outputs:
    return Outputs(
        0.0, Transform2(0.0, 0.0, 0.0), None, None, 0.0, 0, math.nan, None, None, (), dog
    )


def test_the_controllers_payload_decodes_to_the_dog_it_describes():
    dog = decode_dog(json.loads(encode_dog(_outputs(DOG), 1.0e9)))
    assert dog is not None
    assert (dog.x_m, dog.y_m, dog.yaw_rad, dog.speed_mps, dog.mode) == pytest.approx(
        (DOG.x_m, DOG.y_m, DOG.yaw_rad, DOG.speed_mps, DOG.mode)
    )
    assert (dog.target_x_m, dog.target_y_m) == pytest.approx((3.5, -1.0))
    assert (dog.goal_name, dog.goal_kind) == ("bench", "rest")
    assert decode_dog(json.loads(encode_dog(_outputs(None), 1.0e9))) is None


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        ({"position": [float("nan"), 0.0, 0.0]}, "position must be finite"),
        ({"yaw_rad": float("inf")}, "yaw_rad must be finite"),
        ({"speed_mps": -1.0}, "speed_mps must be finite and >= 0"),
        ({"mode": "sleep"}, "mode must be one of"),
        ({"position": "here"}, "vr/dog: position"),
        ({"target": [1.0]}, "vr/dog: target or goal"),
        ({"goal": "bench"}, "vr/dog: target or goal"),
    ],
)
def test_a_bad_payload_names_its_field(change: dict[str, object], problem: str) -> None:
    body = json.loads(encode_dog(_outputs(DOG), 1.0e9)) | change
    with pytest.raises(ValueError, match=problem):
        decode_dog(body)


def test_the_participant_walks_with_the_dog_it_is_sent():
    """Two identical simulated participants in a running session, one sent a distracting
    dog ahead and to its left (in its field of view): their paths part, and a bad payload
    after it changes nothing."""

    def sim() -> tuple[InProcessBus, TrackSim]:
        bus = InProcessBus()
        track = TrackSim(bus, "r", SessionConfig(room="lab-6x6", seed=3))
        bus.publish("ahg/r/state", json.dumps({"session": {"running": True}}).encode())
        return bus, track

    (bus_a, a), (_, b) = sim(), sim()
    start = a.world.participant.pose
    # The dog 4 m away, 40 degrees to the participant's left, in frame V.
    seen = a.T_VP.apply_pose(start)
    bearing = seen.yaw_rad + math.radians(40.0)
    x, y = seen.x_m + 4.0 * math.cos(bearing), seen.y_m + 4.0 * math.sin(bearing)
    dog = ObjectState(x, y, bearing, 1.2, DISTRACT, 0.0, x, y)
    bus_a.publish("ahg/r/vr/dog", encode_dog(_outputs(dog), 1.0e9))
    assert a.dog is not None and a.figures["dogs_received"] == 1
    assert b.dog is None
    for k in range(1, 4 * 90):
        a.tick(k / 90.0)
        b.tick(k / 90.0)
    pa, pb = a.world.participant.pose, b.world.participant.pose
    assert math.hypot(pa.x_m - pb.x_m, pa.y_m - pb.y_m) > 0.3

    bad = json.loads(encode_dog(_outputs(dog), 1.0e9)) | {"mode": FOLLOW, "speed_mps": "fast"}
    errors = bus_a.health().handler_errors
    bus_a.publish("ahg/r/vr/dog", json.dumps(bad).encode())
    assert bus_a.health().handler_errors == errors + 1
    assert a.dog is not None and a.dog.mode == DISTRACT and a.figures["dogs_received"] == 1
