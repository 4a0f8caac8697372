"""Events the step emits: resets, BiPs, mode changes, errors.

An event is a value: its ``kind`` (one of the ``EV_*`` names below, or an
``error`` raised at the edges), the session time it happened and a small
JSON-ready ``data`` mapping (frames and units in the keys). Events are rare,
so most ticks return the shared empty tuple.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Final

__all__ = [
    "EV_BIP",
    "EV_DOG_MODE",
    "EV_ERROR",
    "EV_GUIDANCE",
    "EV_RESET_END",
    "EV_RESET_START",
    "Event",
]

EV_RESET_START: Final = "reset_start"
EV_RESET_END: Final = "reset_end"
EV_BIP: Final = "bip"
EV_ERROR: Final = "error"
EV_DOG_MODE: Final = "dog_mode"
EV_GUIDANCE: Final = "guidance"


@dataclass(frozen=True, slots=True)
class Event:
    kind: str
    t_s: float
    data: Mapping[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The data with ``kind`` and ``t_s``; the event's own keys win over the data's."""
        return {**self.data, "kind": self.kind, "t_s": self.t_s}
