"""console/assigned.py: unchanged assignments are skipped, changed poses reach viser's
scene as the public setter would send them (a real viser server, no browser)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import viser

from console.app import start_viser
from console.assigned import Assigned, wxyz_mrad, xyz_mm
from controller.core.frames import wxyz_from_yaw


class _Handle:
    """A stand-in node that counts assignments (pure logic of the record)."""

    def __init__(self) -> None:
        self.writes: list[tuple[str, Any]] = []

    def __setattr__(self, name: str, value: Any) -> None:
        if name != "writes":
            self.writes.append((name, value))
        object.__setattr__(self, name, value)


def test_an_unchanged_value_is_not_assigned_again_and_a_changed_one_is() -> None:
    record = Assigned()
    node = _Handle()
    record.put(node, "visible", True)
    record.put(node, "visible", True)
    record.put(node, "visible", False)
    record.put(node, "color", (1, 2, 3))
    record.put(node, "color", (1, 2, 3))
    assert node.writes == [("visible", True), ("visible", False), ("color", (1, 2, 3))]
    assert (record.assigned, record.skipped) == (3, 2)


def test_arrays_compare_by_shape_type_and_contents() -> None:
    record = Assigned()
    node = _Handle()
    a = np.zeros((1, 2, 3), np.float32)
    record.put(node, "points", a)
    record.put(node, "points", a.copy())  # equal contents: skipped
    record.put(node, "points", a.astype(np.float64))  # another dtype: assigned
    record.put(node, "points", np.zeros((2, 2, 3), np.float64))  # another shape: assigned
    b = a.copy()
    b[0, 1, 2] = 1.0
    record.put(node, "points", b)
    assert len(node.writes) == 4


def test_another_node_at_a_forgotten_nodes_place_is_assigned() -> None:
    record = Assigned()
    first = _Handle()
    record.put(first, "visible", True)
    record.forget(first)
    record.put(first, "visible", True)  # forgotten: assigned again
    assert first.writes == [("visible", True), ("visible", True)]
    second = _Handle()
    record.put(second, "visible", True)  # never the first's record, whatever its id
    assert second.writes == [("visible", True)]


def test_rounding_keeps_a_millimetre_and_a_milliradian() -> None:
    assert xyz_mm(1.23449, -0.0004, 0.07) == (1.234, -0.0, 0.07)
    w, x, y, z = wxyz_mrad(0.12345)
    assert (x, y) == (0.0, 0.0)
    assert wxyz_mrad(0.12345) == wxyz_from_yaw(0.123)
    assert math.isclose(w * w + z * z, 1.0)


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    s = start_viser("127.0.0.1", 0, label=None)
    try:
        yield s
    finally:
        s.stop()


def _queued(server: viser.ViserServer, monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The scene messages queued from now on (the writers capture this queue)."""
    sent: list[Any] = []
    original = server.scene._queue_scene_message

    def capture(message: Any) -> None:
        sent.append(message)
        original(message)

    monkeypatch.setattr(server.scene, "_queue_scene_message", capture)
    return sent


def test_a_direct_pose_write_queues_what_the_setter_queues(
    server: viser.ViserServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    sent = _queued(server, monkeypatch)
    by_setter = server.scene.add_frame("/a", show_axes=False)
    direct = server.scene.add_frame("/b", show_axes=False)
    sent.clear()
    by_setter.position = (1.0, 2.0, 0.5)
    by_setter.wxyz = wxyz_from_yaw(0.3)
    public = [(type(m), m.position if hasattr(m, "position") else m.wxyz) for m in sent]
    sent.clear()
    record = Assigned()
    record.put(direct, "position", (1.0, 2.0, 0.5))
    record.put(direct, "wxyz", wxyz_from_yaw(0.3))
    record.put(direct, "wxyz", wxyz_from_yaw(0.3))  # unchanged: nothing queued
    ours = [(type(m), m.position if hasattr(m, "position") else m.wxyz) for m in sent]
    assert ours == public and len(ours) == 2
    assert {m.name for m in sent} == {"/b"}
    assert tuple(direct.position) == (1.0, 2.0, 0.5)
    assert np.allclose(direct.wxyz, wxyz_from_yaw(0.3))


def test_the_direct_path_refuses_a_removed_node_as_the_setter_does(
    server: viser.ViserServer,
) -> None:
    node = server.scene.add_frame("/gone", show_axes=False)
    record = Assigned()
    record.put(node, "position", (0.0, 0.0, 0.0))
    node.remove()
    with pytest.raises(RuntimeError):
        record.put(node, "position", (1.0, 0.0, 0.0))
    with pytest.raises(RuntimeError):
        node.position = (1.0, 0.0, 0.0)


def test_without_direct_poses_the_setter_is_used(
    server: viser.ViserServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    node = server.scene.add_frame("/c", show_axes=False)
    sent = _queued(server, monkeypatch)
    record = Assigned(direct_poses=False)
    record.put(node, "position", (3.0, 0.0, 0.0))
    assert [type(m).__name__ for m in sent] == ["SetPositionMessage"]
    assert tuple(node.position) == (3.0, 0.0, 0.0)
