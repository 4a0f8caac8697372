"""Guidance presets: named sets of parameter values (docs/guidance.md).

A preset is applied on top of the defaults by ``ahg sim``, ``ahg run``,
``ahg demo`` and ``ahg sweep`` (``--guidance NAME``); explicit parameters
given after it (a config file, a sweep cell, the console) win. The schema's
defaults are the ``predictive`` preset, so a bare ``Params()`` is the new
behaviour; ``paper`` restores every guidance behaviour of Williams et al.
so the two can be compared on the same participants.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final

from controller.core.params import SCHEMA, Params

__all__ = ["DEFAULT_GUIDANCE", "GUIDANCE_PRESETS", "apply_guidance", "preset_of"]

GUIDANCE_PRESETS: dict[str, Mapping[str, object]] = {
    "predictive": {
        "guidance_trigger": SCHEMA["guidance_trigger"].default,
        "distract_goal_frame": SCHEMA["distract_goal_frame"].default,
        "companion_within_robot_limits": SCHEMA["companion_within_robot_limits"].default,
        "companion_robot_gap_m": SCHEMA["companion_robot_gap_m"].default,
        "companion_drawn_inward_m": SCHEMA["companion_drawn_inward_m"].default,
        "dog_side": SCHEMA["dog_side"].default,
        "tug_max_bearing_deg": SCHEMA["tug_max_bearing_deg"].default,
        "tug_max_rc_error_m": SCHEMA["tug_max_rc_error_m"].default,
        "drive_feedforward": SCHEMA["drive_feedforward"].default,
        "pose_to_wheel_delay_s": SCHEMA["pose_to_wheel_delay_s"].default,
        "distract_redirection_gain": SCHEMA["distract_redirection_gain"].default,
        "distract_baseline_deg_s": SCHEMA["distract_baseline_deg_s"].default,
        "distract_redirection_cap_deg_s": SCHEMA["distract_redirection_cap_deg_s"].default,
    },
    "paper": {
        # Section IV-C: guidance when near a wall and heading toward it.
        "guidance_trigger": "distance",
        # The goal of figure 4 is a point of the city.
        "distract_goal_frame": "V",
        # The dog runs at its own pace; the robot follows as it can.
        "companion_within_robot_limits": False,
        # ... and is drawn wherever it runs, however far from the robot.
        "companion_robot_gap_m": 0.0,
        "companion_drawn_inward_m": 0.0,
        "dog_side": "fixed",
        "tug_max_bearing_deg": 180.0,
        "tug_max_rc_error_m": SCHEMA["tug_max_rc_error_m"].hi,
        # Section IV-C-2: speed proportional to the distance to the goal.
        "drive_feedforward": False,
        "pose_to_wheel_delay_s": 0.0,
        # Section IV-B names stronger redirection while the dog distracts as the reason
        # for distract mode; the implementation described applies S2C unchanged.
        "distract_redirection_gain": 1.0,
        "distract_baseline_deg_s": 0.0,
        "distract_redirection_cap_deg_s": SCHEMA["rotation_cap_deg_s"].default,
    },
}
"""Preset name -> parameter values. Both name the same parameters."""

DEFAULT_GUIDANCE: Final = "predictive"


def apply_guidance(params: Params, name: str) -> Params:
    """``params`` with the preset ``name`` applied; ``KeyError`` naming the presets."""
    try:
        values = GUIDANCE_PRESETS[name]
    except KeyError:
        known = ", ".join(sorted(GUIDANCE_PRESETS))
        raise KeyError(f"unknown guidance preset {name!r}; known: {known}") from None
    return params.updated(values)


def preset_of(params: Params) -> str:
    """The name of the preset whose values ``params`` has, or ``"custom"``."""
    for name, values in GUIDANCE_PRESETS.items():
        if all(getattr(params, key) == value for key, value in values.items()):
            return name
    return "custom"
