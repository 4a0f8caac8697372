"""When guidance starts: the time-to-boundary trigger (docs/guidance.md).

The paper starts guidance when the user is near a wall and heading toward it
(``guidance_trigger = "distance"``: within ``guidance_trigger_distance_m``).
At walking speed that leaves little time: from 1 m at 1.2 m/s, a reset buffer
of 0.5 m is reached in about 0.4 s, less than a step's reaction time, so the
dog and the robot have no time to lead the user away.

``guidance_trigger = "time"`` predicts instead. The user's walking velocity
is estimated from the tracked positions (finite differences, first-order
low-pass with time constant ``guidance_velocity_tau_s``, so one noisy sample
does not fire it), and the time to reach the reset buffer along that velocity
is found by sphere tracing the room's signed distance (exact for any room
shape, obstacles included: the signed distance is a true Euclidean distance,
so a step of its value never jumps over the buffer). Guidance starts when
that time drops below ``guidance_lead_s`` and stops once it rises above
``guidance_lead_s + guidance_release_s`` (hysteresis: a walker whose
predicted time wobbles around the lead does not make the dog flip modes).

Everything here is pure and runs on the step's virtual clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final

from controller.core.mathfns import hypot
from controller.core.params import Params
from controller.core.values import Value

__all__ = [
    "TriggerState",
    "estimate_velocity",
    "frozen",
    "time_to_boundary_s",
    "update_trigger",
]

TRACE_MAX_STEPS: Final = 48
"""Sphere-tracing steps before giving up (the trace ends earlier at the horizon)."""
TRACE_MIN_STEP_M: Final = 0.03
"""Smallest tracing step, so a path grazing a wall does not creep: overshoots the
buffer by at most this (0.025 s at 1.2 m/s)."""
TRACE_HIT_M: Final = 1e-3
MAX_STEP_JUMP_M: Final = 0.5
"""A tracked position that moved more than this in one tick is a tracking jump, not
walking (6.7 m/s at 90 Hz is faster than anyone walks): the estimate ignores it."""


class TriggerState(Value):
    """The trigger's memory: the filtered walking velocity (m/s, frame P), the last
    tracked position (``nan`` before the first), whether guidance is wanted, and the
    latest predicted time to the reset buffer (s, ``inf`` when not approaching it)."""

    _fields = ("vx_mps", "vy_mps", "last_x_m", "last_y_m", "active", "time_to_boundary_s")
    __slots__ = _fields
    vx_mps: Final[float]
    vy_mps: Final[float]
    last_x_m: Final[float]
    last_y_m: Final[float]
    active: Final[bool]
    time_to_boundary_s: Final[float]

    def __init__(
        self,
        vx_mps: float = 0.0,
        vy_mps: float = 0.0,
        last_x_m: float = math.nan,
        last_y_m: float = math.nan,
        active: bool = False,
        time_to_boundary_s: float = math.inf,
    ) -> None:
        self.vx_mps = vx_mps
        self.vy_mps = vy_mps
        self.last_x_m = last_x_m
        self.last_y_m = last_y_m
        self.active = active
        self.time_to_boundary_s = time_to_boundary_s


def estimate_velocity(
    state: TriggerState, x_m: float, y_m: float, dt_s: float, tau_s: float
) -> tuple[float, float]:
    """The low-passed walking velocity after the tracked position ``(x_m, y_m)``.

    ``alpha = 1 - exp(-dt / tau)``, so the filter's time constant does not
    depend on the tick rate; ``tau_s = 0`` takes the raw difference. The first
    sample, a zero ``dt_s`` and a jump beyond ``MAX_STEP_JUMP_M`` keep the
    previous estimate.
    """
    if not (dt_s > 0.0) or math.isnan(state.last_x_m):
        return state.vx_mps, state.vy_mps
    dx = x_m - state.last_x_m
    dy = y_m - state.last_y_m
    if dx * dx + dy * dy > MAX_STEP_JUMP_M * MAX_STEP_JUMP_M:
        return state.vx_mps, state.vy_mps
    alpha = 1.0 if tau_s <= 0.0 else 1.0 - math.exp(-dt_s / tau_s)
    return (
        state.vx_mps + alpha * (dx / dt_s - state.vx_mps),
        state.vy_mps + alpha * (dy / dt_s - state.vy_mps),
    )


def time_to_boundary_s(
    signed_distance: Callable[[float, float], float],
    x_m: float,
    y_m: float,
    vx_mps: float,
    vy_mps: float,
    buffer_m: float,
    horizon_s: float,
    min_speed_mps: float,
    signed_m: float = math.nan,
) -> float:
    """Seconds until a walker at ``(x_m, y_m)`` moving at ``(vx, vy)`` reaches the
    reset buffer (signed distance ``buffer_m``), or ``inf``.

    ``inf`` when slower than ``min_speed_mps`` or not there within
    ``horizon_s``. Already inside the buffer: 0 if moving outward (toward the
    nearest wall), else ``inf`` (walking back in). ``signed_m``, when given, is
    ``signed_distance(x_m, y_m)`` already computed by the caller.
    """
    speed = hypot(vx_mps, vy_mps)
    if not (speed >= min_speed_mps) or speed == 0.0:
        return math.inf
    ux = vx_mps / speed
    uy = vy_mps / speed
    if math.isnan(signed_m):
        signed_m = signed_distance(x_m, y_m)
    start = signed_m - buffer_m
    if start <= TRACE_HIT_M:
        probe = signed_distance(x_m + ux * TRACE_MIN_STEP_M, y_m + uy * TRACE_MIN_STEP_M)
        return 0.0 if probe - buffer_m < start else math.inf
    horizon_m = speed * horizon_s
    s = 0.0
    gap = start
    for _ in range(TRACE_MAX_STEPS):
        s += max(gap, TRACE_MIN_STEP_M)
        if s > horizon_m:
            return math.inf
        gap = signed_distance(x_m + ux * s, y_m + uy * s) - buffer_m
        if gap <= TRACE_HIT_M:
            return s / speed
    return math.inf


def update_trigger(
    state: TriggerState,
    signed_distance: Callable[[float, float], float],
    x_m: float,
    y_m: float,
    dt_s: float,
    params: Params,
    signed_m: float = math.nan,
    wanted: bool = True,
) -> TriggerState:
    """One tick of the time-to-boundary trigger (module docstring).

    ``signed_m``: the user's signed distance, when the caller has it. With
    ``wanted`` False (the distance trigger, or no guidance in this condition)
    only the velocity is filtered: no trace, the trigger stays inactive.
    """
    vx, vy = estimate_velocity(state, x_m, y_m, dt_s, params.guidance_velocity_tau_s)
    if not wanted:
        return TriggerState(vx, vy, x_m, y_m, False, math.inf)
    lead = params.guidance_lead_s
    release = lead + params.guidance_release_s
    ttb = time_to_boundary_s(
        signed_distance,
        x_m,
        y_m,
        vx,
        vy,
        params.reset_buffer_m,
        release,
        params.movement_threshold_mps,
        signed_m,
    )
    active = ttb < release if state.active else ttb < lead
    return TriggerState(vx, vy, x_m, y_m, active, ttb)


def frozen(state: TriggerState) -> TriggerState:
    """The trigger while tracking is lost: no estimate from a gap, guidance off."""
    return TriggerState(0.0, 0.0, math.nan, math.nan, False, math.inf)
