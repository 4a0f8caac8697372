"""Built-in robot models (``ahg.robots``; docs/architecture.md, "Adding a robot").

A :class:`~controller.core.stages.RobotModel` names a body (its effective
wheel separation and footprint) and the drive that moves it; ``defaults``
are the parameter values the robot brings (its limits), applied by
:func:`apply_robot_defaults` when a session selects it.
"""

from __future__ import annotations

from typing import Final

from controller.core.drive import drive_step
from controller.core.params import Params
from controller.core.stages import RobotModel
from controller.core.wheels import ELEGOO_V4, WheelMapping

__all__ = ["ELEGOO_V4_ROBOT", "GENERIC_DD_ROBOT", "apply_robot_defaults"]

ELEGOO_V4_ROBOT: Final = RobotModel(
    name="elegoo-v4",
    description="ELEGOO Smart Robot Car V4: differential (skid-steer) drive, arc follower "
    "(paper section IV-C-2); limits from controller/core/wheels.py",
    mapping=ELEGOO_V4,
    # The V4 chassis is about 0.26 m x 0.20 m (wheels included): a 0.16 m circle holds it.
    radius_m=0.16,
    drive=drive_step,
    defaults=(),
)
"""The paper's robot (an ELEGOO UNO robot car kit); its limits are the schema's defaults."""


GENERIC_DD_ROBOT: Final = RobotModel(
    name="generic-dd",
    description="A faster generic differential-drive robot (docs/guidance.md): its limits are "
    "the parameters robot_max_speed_mps (default 1.5 m/s) and robot_max_accel_mps2 "
    "(2.0 m/s²); motors to 3.5 m/s, so any limit the schema allows is reachable",
    mapping=WheelMapping(
        # Commands are fractions of 3.5 m/s: the schema's top limit (3.0 m/s) plus headroom
        # for the drive to correct; the controller's limit, not the motor, bounds the robot.
        max_wheel_speed_mps=3.5,
        # Closed-loop motor drivers of lab robots have almost no deadband.
        deadband_fraction=0.02,
        # An assumed lab-grade base about 0.4 m wide: a third of a metre between the wheels.
        wheel_separation_m=0.35,
    ),
    radius_m=0.25,
    drive=drive_step,
    defaults=(("robot_max_speed_mps", 1.5), ("robot_max_accel_mps2", 2.0)),
)
"""A generic fast differential drive, so a lab can see what robot speed its participants
need: sweep ``robot_max_speed_mps`` with ``robot = "generic-dd"``. An assumption, not a
product: 1.5 m/s is above a brisk walk (1.4 m/s) and within what lab bases reach
(Clearpath's Jackal is sold as 2.0 m/s)."""


def apply_robot_defaults(params: Params) -> Params:
    """``params`` with the selected robot's ``defaults`` applied (explicit values win
    only when given after this call)."""
    from controller.core import registry

    robot: RobotModel = registry.robots.get(params.robot)
    if not robot.defaults:
        return params
    return params.updated(dict(robot.defaults))
