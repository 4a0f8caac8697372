"""Route planning (controller/sim/planner.py): explore goals searched ahead for a live loop."""

import math
import random
from collections.abc import Iterator

import pytest

from controller.core.city import City, load_city
from controller.sim.planner import (
    AHEAD_GOALS,
    EXPLORE_MAX_M,
    EXPLORE_MIN_M,
    AheadPlanner,
    RoutePlanner,
)


@pytest.fixture(scope="module")
def city() -> City:
    return load_city()


@pytest.fixture
def ahead(city: City) -> Iterator[AheadPlanner]:
    planner = AheadPlanner(city)
    yield planner
    planner.close()


def test_a_goal_searched_ahead_gives_the_inline_route(city: City, ahead: AheadPlanner) -> None:
    task = city.task
    assert task is not None
    start = task.start_xy
    ahead.start(start)
    assert ahead.wait_ready(AHEAD_GOALS, 120.0), "the search worker did not answer in time"
    assert ahead.ready_goals() == AHEAD_GOALS
    goal = ahead.explore_goal(random.Random(1), start)
    assert EXPLORE_MIN_M <= math.dist(goal, start) <= EXPLORE_MAX_M
    assert ahead.inline_searches == 0
    assert ahead.plan(start, goal) == RoutePlanner(city).plan(start, goal)
    # The pick asked for two more: one near the start, one near the goal.
    assert ahead.wait_ready(AHEAD_GOALS + 1, 120.0), "the search worker did not answer"
    assert ahead.ready_goals() == AHEAD_GOALS + 1


def test_a_started_planner_has_a_goal_before_its_worker_answers(
    city: City, ahead: AheadPlanner
) -> None:
    """``ahg demo`` starts a session at once: one goal is searched in :meth:`start` itself."""
    task = city.task
    assert task is not None
    ahead.start(task.start_xy)
    assert ahead.ready_goals() >= 1
    ahead.explore_goal(random.Random(2), task.start_xy)
    assert ahead.inline_searches == 0


def test_with_no_goal_in_range_the_pick_is_the_plain_planners(
    city: City, ahead: AheadPlanner
) -> None:
    """Not started (or nothing searched in range yet): the goal the session's generator
    draws, searched inline when planned."""
    task = city.task
    assert task is not None
    plain = RoutePlanner(city).explore_goal(random.Random(3), task.start_xy)
    assert ahead.explore_goal(random.Random(3), task.start_xy) == plain
    assert ahead.inline_searches == 1
