"""The simulated lab behind ``ahg demo`` (controller/runtime/lab.py)."""

from controller.core.params import Params
from controller.runtime.lab import simulated_controller
from controller.sim.planner import AHEAD_GOALS, AheadPlanner
from controller.sim.session import SessionConfig


def test_an_explore_session_starts_on_a_goal_searched_ahead() -> None:
    """No route search in the tick that starts a session (docs/architecture.md, "Loop
    timing"): the first explore goal is one the lab's worker searched beforehand."""
    config = SessionConfig(params=Params(), task="explore", duration_s=60.0)
    _, lab = simulated_controller(config)
    try:
        planner = lab.planner
        assert isinstance(planner, AheadPlanner)
        assert planner.wait_ready(AHEAD_GOALS, 120.0), "the search worker did not answer in time"
        lab.new_worlds("haptics")
        assert planner.inline_searches == 0
    finally:
        lab.close()


def test_a_navigate_lab_plans_in_process() -> None:
    """The navigate task's one route is the city's kept search: no worker."""
    _, lab = simulated_controller(SessionConfig(params=Params(), task="navigate"))
    assert not isinstance(lab.planner, AheadPlanner)
    lab.close()
