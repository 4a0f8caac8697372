"""A static prop: the robot holds the physical place of a virtual object (``ahg.objects`` ``prop``).

The classic passive-haptic proxy (Insko 2001; paper section II), as a second
kind of object of interest beside the dog. The prop is the labelled city
object of kind ``prop.kind`` (benches by default; the city's labels file
names them) nearest to the user's virtual position within
``prop.search_radius_m``; the robot goes to ``r* = T_VP^-1 prop_V``, so it
stands where the bench is *relative to the user* and the user can touch it.
The robot is not leashed to a prop. With no such object near, the prop is
``idle`` and the robot stays where it is.

Hysteresis: the held prop is kept until another one is nearer by
``SWITCH_MARGIN_M``, so the robot does not hop between two benches at the
same distance.
"""

from __future__ import annotations

import math
from typing import Final

from controller.core.events import EV_DOG_MODE, Event
from controller.core.mathfns import hypot
from controller.core.params import stage_param
from controller.core.stages import ObjectInput, ObjectState, ObjectUpdate

__all__ = ["HOLD", "IDLE", "StaticProp"]

HOLD: Final = "hold"
IDLE: Final = "idle"
SWITCH_MARGIN_M: Final = 1.0
"""Another prop must be this much nearer (m, frame V) to take over the robot."""


class StaticProp:
    """The robot as the physical stand-in of the nearest virtual object of one kind."""

    leashed = False
    PARAMS = (
        stage_param(
            "prop.kind",
            "bench",
            label="Prop kind",
            group="prop",
            choices=("bench", "hydrant", "lamppost"),
            live=False,
            doc="The kind of labelled city object the robot stands in for.",
        ),
        stage_param(
            "prop.search_radius_m",
            6.0,
            label="Prop search radius (m)",
            unit="m",
            group="prop",
            lo=0.5,
            hi=30.0,
            step=0.5,
            doc="Only objects this close to the user (in V) are represented.",
        ),
    )

    def update(self, ctx: ObjectInput, state: ObjectState | None) -> ObjectUpdate:
        kind = ctx.params.value("prop.kind")
        radius = ctx.params.value("prop.search_radius_m")
        ux, uy = ctx.user_V.x_m, ctx.user_V.y_m
        best = None
        best_d = math.inf
        held_d = math.inf
        for goal in getattr(ctx.city, "goals", ()):
            if goal.kind != kind:
                continue
            d = hypot(goal.x_m - ux, goal.y_m - uy)
            if state is not None and goal.name == state.goal_name:
                held_d = d
            if d < best_d:
                best, best_d = goal, d
        held = state is not None and state.mode == HOLD
        if held and held_d <= radius and held_d <= best_d + SWITCH_MARGIN_M:
            assert state is not None
            return ObjectUpdate(state, (), False, True)
        if best is None or best_d > radius:
            if state is not None and state.mode == IDLE:
                return ObjectUpdate(state, (), False, False)
            x, y = (state.x_m, state.y_m) if state is not None else (ux, uy)
            idle = ObjectState(x, y, 0.0, 0.0, IDLE, ctx.t_s, x, y)
            return ObjectUpdate(idle, (Event(EV_DOG_MODE, ctx.t_s, {"mode": IDLE}),), False, False)
        gx, gy = float(best.x_m), float(best.y_m)
        prop = ObjectState(gx, gy, 0.0, 0.0, HOLD, ctx.t_s, gx, gy, best.name, best.kind)
        event = Event(EV_DOG_MODE, ctx.t_s, {"mode": HOLD, "goal": best.name, "goal_kind": kind})
        return ObjectUpdate(prop, (event,), False, True)
