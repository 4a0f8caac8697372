"""The batch pool: order, one start-up per worker, errors, in-process fallback."""

from __future__ import annotations

import os

import pytest

from controller.study.pool import default_workers, map_pool

_LOADED: dict[str, object] = {}


def _load(tag: str) -> None:
    _LOADED.setdefault("loads", [])
    _LOADED["loads"].append(os.getpid())  # type: ignore[attr-defined]
    _LOADED["tag"] = tag


def _work(x: int) -> tuple[int, object, int]:
    loads = _LOADED.get("loads", [])
    return x * x, _LOADED.get("tag"), len(loads)  # type: ignore[arg-type]


def _boom(x: int) -> int:
    if x == 3:
        raise RuntimeError("item 3 failed")
    return x


def test_results_in_input_order_and_initializer_once_per_worker() -> None:
    _LOADED.clear()
    out = map_pool(_work, list(range(20)), workers=2, initializer=_load, initargs=("city",))
    assert [o[0] for o in out] == [x * x for x in range(20)]
    # Every item saw the initialised world, and no worker loaded it more than once.
    assert {o[1] for o in out} == {"city"}
    assert max(o[2] for o in out) == 1


def test_one_worker_runs_here() -> None:
    _LOADED.clear()
    out = map_pool(_work, [1, 2, 3], workers=1, initializer=_load, initargs=("here",))
    assert out == [(1, "here", 1), (4, "here", 1), (9, "here", 1)]
    assert _LOADED["loads"] == [os.getpid()]


def test_error_in_an_item_propagates() -> None:
    with pytest.raises(RuntimeError, match="item 3 failed"):
        map_pool(_boom, list(range(6)), workers=2)


def test_bad_worker_count() -> None:
    with pytest.raises(ValueError, match="workers must be at least 1"):
        map_pool(_work, [1], workers=0)
    assert default_workers() >= 1


def _seen_started(x: int) -> tuple[int, object]:
    return x, _LOADED.get("started")


def test_on_started_runs_once_here_after_the_workers_started() -> None:
    _LOADED.clear()
    calls: list[int] = []

    def started() -> None:
        calls.append(os.getpid())
        _LOADED["started"] = True  # set in this process only

    out = map_pool(_seen_started, list(range(8)), workers=2, on_started=started)
    assert calls == [os.getpid()]
    # The workers existed before the hook ran, so none of them sees what it set.
    assert out == [(x, None) for x in range(8)]


def test_on_started_not_called_when_items_run_here() -> None:
    calls: list[int] = []
    assert map_pool(_work, [1, 2], workers=1, on_started=lambda: calls.append(1))[0][0] == 1
    assert calls == []
