"""OpenRDW's resetters: the 2:1 turn (180° physical, 360° virtual) and the APF reset.

Both are "turn by a fixed physical angle in a fixed direction while the
virtual world turns so that the virtual heading comes back to where it was":
the virtual heading change is ``direction * 2π * progress / required`` and the
reset ends once the physical turn ``progress`` reaches ``required`` (no
tolerance: OpenRDW ends it when the injected rotation is complete).

- ``two-one-turn`` (Williams et al. 2007, OpenRDW's ``TwoOneTurnResetter``):
  180° clockwise physically (OpenRDW turns clockwise by default), the world
  turns another 180°, 360° virtually.
- ``apf`` (Bachmann et al. 2019, OpenRDW's ``APF_Resetter``): the user ends
  facing the APF direction (the potential field's force at the start of the
  reset), turning the *long* way round, away from the side it is on: a
  direction ``θ`` to the left means ``2π - θ`` to the right physically while
  the world turns ``θ``, so the virtual turn is again 360°. The direction is
  Messinger et al.'s force when that redirector runs, else Thomas &
  Rosenberg's negative gradient (OpenRDW refuses non-APF redirectors here).

``ResetState`` is ``controller.core.resets``'s; ``required_rad`` is the physical
turn, ``target_yaw_rad`` the heading it ends at.
"""

from __future__ import annotations

import math
from typing import Final

from controller.core.frames import TAU, wrap_angle
from controller.core.mathfns import atan2
from controller.core.resets import ResetState
from controller.core.stages import ResetInput

__all__ = [
    "OPENRDW_KINDS",
    "ApfReset",
    "TwoOneTurn",
    "is_done_openrdw",
    "start_apf",
    "start_two_one_openrdw",
    "virtual_turn_openrdw",
]

OPENRDW_KINDS: Final = ("two-one-turn", "apf")


def start_two_one_openrdw(
    t_s: float, yaw_rad: float, virtual_yaw_rad: float, manual: bool, kind: str = "two-one-turn"
) -> ResetState:
    """A 2:1 turn: 180° clockwise from ``yaw_rad``."""
    return ResetState(
        kind,
        t_s,
        wrap_angle(yaw_rad - math.pi),
        -1.0,
        math.pi,
        0.0,
        virtual_yaw_rad,
        yaw_rad,
        manual,
    )


def start_apf(
    t_s: float,
    yaw_rad: float,
    virtual_yaw_rad: float,
    direction_xy: tuple[float, float],
    manual: bool,
    kind: str = "apf",
) -> ResetState:
    """An APF reset toward ``direction_xy`` (unit, frame P), the long way round.

    A vanishing direction (``(0, 0)``) falls back to the 2:1 turn's 180°.
    """
    fx, fy = direction_xy
    if fx == 0.0 and fy == 0.0:
        return start_two_one_openrdw(t_s, yaw_rad, virtual_yaw_rad, manual, kind)
    hx = math.cos(yaw_rad)
    hy = math.sin(yaw_rad)
    cross = hx * fy - hy * fx
    theta = atan2(abs(cross), hx * fx + hy * fy)  # unsigned, [0, pi]
    # OpenRDW: rotate away from the side the force is on; Sign(0) counts as the
    # right (clockwise), so a force straight ahead or behind turns left.
    direction = -1.0 if cross > 0.0 else 1.0
    required = TAU - theta
    return ResetState(
        kind, t_s, atan2(fy, fx), direction, required, 0.0, virtual_yaw_rad, yaw_rad, manual
    )


def virtual_turn_openrdw(reset: ResetState) -> float:
    """Virtual heading change (rad) for the physical progress so far: 360° at the end."""
    if reset.required_rad <= 0.0:
        return reset.direction * TAU
    return reset.direction * TAU * min(reset.progress_rad / reset.required_rad, 1.0)


def is_done_openrdw(reset: ResetState) -> bool:
    """Done when the physical turn is complete."""
    return reset.progress_rad >= reset.required_rad - 1e-9


class TwoOneTurn:
    """``two-one-turn``: OpenRDW's 2:1 turn, 180° clockwise physically, 360° virtually
    (module docstring); a user-user reset turns the same way (as OpenRDW)."""

    def start(self, ctx: ResetInput) -> ResetState:
        return start_two_one_openrdw(
            ctx.t_s, ctx.yaw_rad, ctx.virtual_yaw_rad, ctx.cause == "manual"
        )

    def virtual_turn(self, reset: ResetState, tolerance_rad: float) -> float:
        return virtual_turn_openrdw(reset)

    def is_done(self, reset: ResetState, yaw_rad: float, tolerance_rad: float) -> bool:
        return is_done_openrdw(reset)


class ApfReset:
    """``apf``: OpenRDW's APF reset (module docstring); the force is Messinger's with
    ``apf-messinger``, Thomas & Rosenberg's gradient with any other redirector."""

    def start(self, ctx: ResetInput) -> ResetState:
        from controller.core.apf import apf_direction

        direction = apf_direction(
            ctx.params.redirector, ctx.room, ctx.x_m, ctx.y_m, ctx.yaw_rad, ctx.others_xy
        )
        return start_apf(
            ctx.t_s, ctx.yaw_rad, ctx.virtual_yaw_rad, direction, ctx.cause == "manual"
        )

    def virtual_turn(self, reset: ResetState, tolerance_rad: float) -> float:
        return virtual_turn_openrdw(reset)

    def is_done(self, reset: ResetState, yaw_rad: float, tolerance_rad: float) -> bool:
        return is_done_openrdw(reset)
