"""The parsed-city cache (controller/core/city_cache.py) and the planner's kept search."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from controller.core import city as city_module
from controller.core.assets import ASSETS_DIR
from controller.core.city import City, load_city
from controller.sim.planner import RoutePlanner

SHIPPED = ASSETS_DIR / "city"


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("AHG_CACHE_DIR", str(folder))
    return folder


@pytest.fixture
def own_city(tmp_path: Path) -> Path:
    """A copy of the shipped city and its labels, to change."""
    folder = tmp_path / "assets"
    folder.mkdir()
    shutil.copy(SHIPPED / "city.glb", folder / "city.glb")
    shutil.copy(SHIPPED / "city.labels.toml", folder / "city.labels.toml")
    return folder / "city.glb"


def _no_parse(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object) -> None:
        raise AssertionError("parsed the mesh although the cache holds it")

    monkeypatch.setattr(city_module, "_parse", refuse)


def _same(a: City, b: City) -> None:
    assert (a.name, a.source, a.goals, a.task, a.bounds_xy) == (
        b.name,
        b.source,
        b.goals,
        b.task,
        b.bounds_xy,
    )
    np.testing.assert_array_equal(a.obstacle_vertices, b.obstacle_vertices)
    np.testing.assert_array_equal(a.obstacle_faces, b.obstacle_faces)
    np.testing.assert_array_equal(a.obstacle_normals, b.obstacle_normals)
    assert a.obstacle_scale == b.obstacle_scale
    np.testing.assert_array_equal(a.occupancy(0.5).blocked, b.occupancy(0.5).blocked)
    assert a.occupancy(0.5).origin_xy == b.occupancy(0.5).origin_xy
    for ray in ((40.0, 20.0, 1.0, 0.0), (40.0, 100.0, 1.0, 0.3), (80.0, 0.0, 0.0, -1.0)):
        assert a.ray_free_distance(*ray, 100.0) == b.ray_free_distance(*ray, 100.0)


def test_a_second_load_reads_the_cache_and_gives_the_same_city(
    cache: Path, own_city: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    parsed = load_city(own_city)
    assert [p.name.split("-")[0] for p in cache.iterdir()] == ["city"]
    _no_parse(monkeypatch)
    cached = load_city(own_city)
    _same(parsed, cached)


def test_a_cached_city_parses_its_scene_when_drawn(cache: Path, own_city: Path) -> None:
    load_city(own_city)
    cached = load_city(own_city)
    assert "scene" not in cached._lazy  # a cache hit has no scene until asked
    assert "goal_hydrant_0" in cached.scene.geometry
    assert cached.scene.geometry["goal_hydrant_0"].bounds[1, 2] == pytest.approx(0.85)


def test_a_changed_labels_file_or_mesh_is_parsed_again(cache: Path, own_city: Path) -> None:
    assert load_city(own_city).name == "grid-4x4"
    labels = own_city.with_name("city.labels.toml")
    labels.write_text(labels.read_text().replace('"grid-4x4"', '"renamed"'))
    assert load_city(own_city).name == "renamed"
    own_city.write_bytes(b"not a mesh")
    with pytest.raises(city_module.CityError, match="cannot read mesh"):
        load_city(own_city)
    assert len(list(cache.iterdir())) == 2


def test_an_unusable_entry_is_ignored_and_rewritten(
    cache: Path, own_city: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    parsed = load_city(own_city)
    (entry,) = cache.iterdir()
    entry.write_bytes(b"PK\x03\x04 torn")
    _same(parsed, load_city(own_city))
    _no_parse(monkeypatch)
    _same(parsed, load_city(own_city))  # the rewritten entry is whole again


def test_an_entry_under_another_key_is_not_taken(cache: Path, own_city: Path) -> None:
    load_city(own_city)
    labels = own_city.with_name("city.labels.toml")
    original = labels.read_text()
    labels.write_text(original.replace('"grid-4x4"', '"other"'))
    load_city(own_city)
    first, second = sorted(cache.iterdir(), key=lambda p: p.stat().st_mtime_ns)
    # A file copied over another entry's name (same 32 hex digits) still carries its own key.
    shutil.copy(second, first)
    labels.write_text(original)
    assert load_city(own_city).name == "grid-4x4"


def test_the_cache_can_be_off_or_unwritable(
    tmp_path: Path, own_city: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("AHG_CACHE_DIR", "off")
    assert load_city(own_city).name == "grid-4x4"
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("AHG_CACHE_DIR", str(blocker / "cache"))  # under a file: mkdir fails
    assert load_city(own_city).name == "grid-4x4"
    assert load_city(own_city).name == "grid-4x4"


def test_the_planner_keeps_the_task_goal_search_and_plans_the_same_route(
    cache: Path, own_city: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    city = load_city(own_city)
    task = city.task
    assert task is not None
    fresh = RoutePlanner(city).plan(task.start_xy, task.goal_xy)
    assert sorted(p.name.split("-")[0] for p in cache.iterdir()) == ["city", "route"]

    import scipy.sparse.csgraph

    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("searched although the cache holds the search")

    monkeypatch.setattr(scipy.sparse.csgraph, "dijkstra", refuse)
    assert RoutePlanner(load_city(own_city)).plan(task.start_xy, task.goal_xy) == fresh
    # Another goal is searched (and not kept).
    with pytest.raises(AssertionError, match="searched"):
        RoutePlanner(city).plan(task.start_xy, (task.goal_xy[0] - 40.0, task.goal_xy[1]))


def test_a_torn_kept_search_is_searched_again(cache: Path, own_city: Path) -> None:
    city = load_city(own_city)
    task = city.task
    assert task is not None
    fresh = RoutePlanner(city).plan(task.start_xy, task.goal_xy)
    (route,) = cache.glob("route-*")
    route.write_bytes(route.read_bytes()[:100])
    assert RoutePlanner(city).plan(task.start_xy, task.goal_xy) == fresh


def test_the_planner_keeps_the_nearest_free_cell_transform(
    cache: Path, own_city: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    city = load_city(own_city)
    planner = RoutePlanner(city)
    blocked = np.argwhere(~planner._grid.free)
    iy, ix = (int(v) for v in blocked[len(blocked) // 2])
    fresh = planner._nearest_free(*planner.center(ix, iy), "start")
    kept = planner._nearest_cells()
    assert len(list(cache.glob("route-*"))) == 1

    from scipy import ndimage

    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("computed although the cache holds the transform")

    monkeypatch.setattr(ndimage, "distance_transform_edt", refuse)
    again = RoutePlanner(load_city(own_city))
    assert again._nearest_free(*planner.center(ix, iy), "start") == fresh
    for a, b in zip(again._nearest_cells(), kept, strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.dtype == b.dtype
    # A torn entry is computed again.
    (entry,) = cache.glob("route-*")
    entry.write_bytes(entry.read_bytes()[:100])
    with pytest.raises(AssertionError, match="computed"):
        RoutePlanner(city)._nearest_cells()
