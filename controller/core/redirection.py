"""Redirectors: how much rotation to inject into ``T_VP`` each tick.

Steer-to-center follows Razzaque (2005) as implemented in OpenRDW's
``S2CRedirector``/``SteerToRedirector`` (paper section IV-A builds on it), with
three deliberate differences, all tick-rate independent:

- gains are *absolute* (``min_rotation_gain`` 0.80 is OpenRDW's offset -0.20);
- smoothing is first-order in time (``smoothing_time_s``), not per frame;
- when the user stands still nothing is injected and the smoothing memory is
  cleared, so a stale rotation does not resume when they walk again.

Sign convention. The user's virtual heading is ``yaw_P + phi`` (phi is
``T_VP.yaw_rad``). Injecting ``delta`` turns the virtual world so the user,
holding their intended virtual heading, turns physically by ``-delta``. To
steer the physical heading toward side ``s`` (+1 left / counter-clockwise) we
inject ``delta = -s * magnitude``.
"""

from __future__ import annotations

import math
from typing import Any, Final

from controller.core.frames import wrap_angle
from controller.core.mathfns import atan2, hypot
from controller.core.params import Params
from controller.core.stages import RedirectInput, Redirection, Redirector

__all__ = [
    "INJECT_CURVATURE",
    "INJECT_NONE",
    "INJECT_ROTATION",
    "NoRedirector",
    "Redirection",
    "Redirector",
    "SteerToCenter",
    "distraction_boost",
]

DEG: Final = math.pi / 180.0

INJECT_NONE: Final = 0
INJECT_ROTATION: Final = 1
INJECT_CURVATURE: Final = 2


NO_REDIRECTION: Final = Redirection(0.0, INJECT_NONE, None)


class NoRedirector:
    """Injects nothing (baseline)."""

    def redirect(self, ctx: RedirectInput, memory: Any) -> Redirection:
        return NO_REDIRECTION


class SteerToCenter:
    """Steer-to-center (S2C) with a temporary target and bearing/distance damping."""

    def redirect(self, ctx: RedirectInput, memory: Any) -> Redirection:
        """``memory``: the smoothed injection rate (rad/s) of the previous tick."""
        params = ctx.params
        dt_s = ctx.dt_s
        if dt_s <= 0.0:
            return NO_REDIRECTION
        x_m = ctx.x_m
        y_m = ctx.y_m
        yaw_rad = ctx.yaw_rad
        moved_m = ctx.moved_m
        turned_rad = ctx.turned_rad
        smoothed_rate_rad_s = 0.0 if memory is None else memory
        hx = math.cos(yaw_rad)
        hy = math.sin(yaw_rad)
        tx, ty = ctx.room.center_xy
        dx = tx - x_m
        dy = ty - y_m
        cross = hx * dy - hy * dx
        dot = hx * dx + hy * dy
        bearing = atan2(abs(cross), dot)  # unsigned angle heading -> target, [0, pi]
        if bearing > params.bearing_threshold_deg * DEG:
            # Centre (nearly) behind: steer toward a temporary target off to the
            # side the centre is on (left when exactly behind), as OpenRDW does.
            side = 1.0 if cross >= 0.0 else -1.0
            d = params.temp_target_distance_m
            tx = x_m - side * hy * d
            ty = y_m + side * hx * d
            dx = tx - x_m
            dy = ty - y_m
            cross = hx * dy - hy * dx
            dot = hx * dx + hy * dy
            bearing = atan2(abs(cross), dot)
        distance = hypot(dx, dy)
        steer = 1.0 if cross >= 0.0 else -1.0  # +1: the target is to the left

        curvature = 0.0
        if moved_m / dt_s > params.movement_threshold_mps:
            curvature = min(
                moved_m / params.curvature_radius_m, params.curvature_cap_deg_s * DEG * dt_s
            )
        rotation = 0.0
        if abs(turned_rad) / dt_s >= params.rotation_threshold_deg_s * DEG:
            toward = (turned_rad > 0.0) == (steer > 0.0)
            gain_offset = (
                1.0 - params.min_rotation_gain if toward else params.max_rotation_gain - 1.0
            )
            rotation = min(abs(turned_rad) * gain_offset, params.rotation_cap_deg_s * DEG * dt_s)
        magnitude = max(curvature, rotation)
        if ctx.distracting and ctx.room.convex and not ctx.room.obstacles:
            # Only in a convex room without obstacles. In lab-6x6-pillar, boosted, the walker
            # was steered round the pillar and the dragged robot ended inside it in 7 of 10
            # sessions (seeds 1..10, with the reset heading of resets.clear_of_nearest_wall;
            # before it a reset loop, 1990 BiPs in 120 s); docs/guidance.md, "Rooms with
            # obstacles".
            magnitude = distraction_boost(magnitude, moved_m, dt_s, params)
        if magnitude <= 0.0:
            return Redirection(0.0, INJECT_NONE, 0.0, (tx, ty))
        kind = INJECT_CURVATURE if curvature > rotation else INJECT_ROTATION

        damping_bearing = params.damping_bearing_deg * DEG
        if bearing < damping_bearing:
            magnitude *= math.sin(0.5 * math.pi * bearing / damping_bearing)
        if distance < params.damping_distance_m:
            magnitude *= distance / params.damping_distance_m

        proposed_rate = -steer * magnitude / dt_s
        tau = params.smoothing_time_s
        alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt_s / tau)
        rate = smoothed_rate_rad_s + alpha * (proposed_rate - smoothed_rate_rad_s)
        return Redirection(rate * dt_s, kind, rate, (tx, ty))


def distraction_boost(magnitude_rad: float, moved_m: float, dt_s: float, params: Params) -> float:
    """The injection (rad this tick, unsigned) while the dog distracts (docs/guidance.md).

    ``magnitude_rad`` times ``distract_redirection_gain``, at least
    ``distract_baseline_deg_s`` while the user walks, capped at
    ``distract_redirection_cap_deg_s`` but never below ``magnitude_rad`` itself
    (the boost never weakens steer-to-center). Paper section IV-B: distract mode
    lets the system "apply stronger redirection" (Peck et al. 2009).
    """
    boosted = magnitude_rad * params.distract_redirection_gain
    if moved_m > params.movement_threshold_mps * dt_s:
        boosted = max(boosted, params.distract_baseline_deg_s * DEG * dt_s)
    cap = params.distract_redirection_cap_deg_s * DEG * dt_s
    return max(magnitude_rad, min(boosted, cap))


def wrapped_turn(previous_yaw_rad: float, yaw_rad: float) -> float:
    """Heading change between two yaws, wrapped to [-pi, pi)."""
    return wrap_angle(yaw_rad - previous_yaw_rad)
