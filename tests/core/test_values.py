"""The native value classes' shared ``repr``, equality and hash (controller/core/values.py)."""

import copy
import pickle
from typing import NamedTuple

import pytest

import controller.core
from controller.core.clearance import GoalLimits, Walker
from controller.core.drive import DriveState, Mover, Tether
from controller.core.leash import LeashForce
from controller.core.proxy import ProxyTarget
from controller.core.trigger import TriggerState
from controller.core.values import Value
from controller.sim.participant import DogPercept


class _WalkerTuple(NamedTuple):
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float


def test_repr_is_a_named_tuples():
    walker = Walker(0.5, -1.25, 1.2, 0.0)
    assert repr(walker) == repr(_WalkerTuple(0.5, -1.25, 1.2, 0.0)).replace(
        "_WalkerTuple", "Walker"
    )
    assert repr(DogPercept(1.0, 2.0, 0.5, "follow")) == (
        "DogPercept(x_m=1.0, y_m=2.0, speed_mps=0.5, mode='follow')"
    )
    assert repr(ProxyTarget((1.0, 2.0), (3.0, 4.0))) == (
        "ProxyTarget(r_star_xy=(1.0, 2.0), goal_xy=(3.0, 4.0))"
    )


def test_equal_means_same_class_and_equal_fields():
    assert Walker(0.0, 1.0, 2.0, 3.0) == Walker(0.0, 1.0, 2.0, 3.0)
    assert Walker(0.0, 1.0, 2.0, 3.0) != Walker(0.0, 1.0, 2.0, 3.5)
    assert hash(Walker(0.0, 1.0, 2.0, 3.0)) == hash(Walker(0.0, 1.0, 2.0, 3.0))
    # another class with the same field values is not equal, nor is a plain tuple
    assert Mover(0.0, 1.0, 2.0, 3.0, 4.0) != Tether(0.0, 1.0, 2.0, 3.0, 4.0)
    assert Walker(0.0, 1.0, 2.0, 3.0) != (0.0, 1.0, 2.0, 3.0)


def test_the_fields_are_the_slots():
    for cls in (Walker, GoalLimits, ProxyTarget, DogPercept, DriveState, TriggerState):
        assert issubclass(cls, Value)
        if "__slots__" in vars(cls):  # pure; a compiled class has a fixed layout instead
            assert cls.__slots__ == cls._fields


@pytest.mark.skipif(not controller.core.build_info()["compiled"], reason="pure: Final is mypy's")
def test_compiled_values_are_immutable():
    walker = Walker(0.0, 1.0, 2.0, 3.0)
    with pytest.raises(AttributeError):
        walker.x_m = 5.0  # type: ignore[misc]


def test_replace_and_pickle_keep_every_field():
    state = DriveState(holding=False, bias=0.1)
    moved = state._replace(left_mps=0.3, goal_x_m=1.5)
    assert (moved.holding, moved.bias, moved.left_mps, moved.goal_x_m) == (False, 0.1, 0.3, 1.5)
    assert state.left_mps == 0.0  # the original is unchanged
    for value in (moved, TriggerState(1.2, 0.0), LeashForce(1.0, 0.5, -0.5, 0.9)):
        again = pickle.loads(pickle.dumps(value))
        assert type(again) is type(value)
        assert repr(again) == repr(value)
        assert repr(copy.deepcopy(value)) == repr(value)
