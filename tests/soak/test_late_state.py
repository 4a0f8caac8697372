"""A state the killed controller published, delivered after its successor was spawned,
is not taken for the successor's (a loaded broker delivers seconds late)."""

from __future__ import annotations

import json
from typing import Any, cast

from controller.io.bus import BusMessage
from controller.soak.harness import Soak, SoakConfig, _Instance


def _state(t_unix_s: float) -> BusMessage:
    body = {
        "t": t_unix_s,
        "session": {"running": True},
        "tracking": {"ok": True},
        "loop": {"ticks": 100},
    }
    return BusMessage("ahg/soak/state", json.dumps(body).encode(), 0, False)


def test_a_state_stamped_before_the_spawn_is_not_the_new_process(tmp_path):
    soak = Soak(SoakConfig(workdir=tmp_path))
    soak.instances.append(_Instance(2, cast(Any, None), 50.0, 1_000.0))
    soak._on_state(_state(999.5))  # the killed process's last tick, delivered late
    assert soak.current.last_state is None
    assert not soak._session_running()
    soak._on_state(_state(1_000.2))
    assert soak.current.last_state is not None
    assert soak.current.last_state["running"]
