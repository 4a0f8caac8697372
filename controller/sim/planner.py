"""Route planning for the simulated participant, in the virtual city (frame V).

The walker plans like a pedestrian: along streets and sidewalks, around
buildings, keeping a clearance from walls. The city's occupancy grid is
inflated by ``clearance_m``; a Dijkstra search (scipy's C implementation)
runs on the 8-connected free cells from the goal, so one search serves any
start; the cell path is then shortened by line-of-sight ("string pulling")
into a few waypoints a walker aims at in turn.

This works on any city the loader accepts (the shipped grid or a user's GLB),
because it only needs the occupancy grid.

Start-up (docs/architecture.md, "Start-up"): scipy's import costs about
0.25 CPU-s, half of an ``ahg sim --duration-s 1``. So the inflation is a
numpy dilation by the disc of cells within ``clearance_m`` (the same cells
as scipy's exact Euclidean distance transform thresholded at
``clearance_m``; a test compares them), the nearest-free-cell transform is
computed (with scipy) only when a route starts or ends off the free cells,
and both it and the Dijkstra search for the city's own task goal are kept in
the cache (controller/core/city_cache.py), keyed by the free grid's bytes and
the scipy version, so a session on a known city does not import scipy at all
(a walker pushed against a façade replans from the kept transform: before it
was kept, a quarter of a study's sessions imported scipy's ndimage for it,
~0.3 CPU-s in each worker).
Other goals (``--task explore``) run the search, and import scipy, when asked.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from controller.core import city_cache
from controller.core.errors import InputError
from controller.core.mathfns import hypot

__all__ = ["EXPLORE_MAX_M", "EXPLORE_MIN_M", "AheadPlanner", "PlanError", "RoutePlanner"]

log = logging.getLogger("ahg.sim.planner")

EXPLORE_MIN_M: Final = 20.0
EXPLORE_MAX_M: Final = 60.0
"""An explore goal is a random walkable point this far from where the walker is (m,
straight line): a few blocks of the shipped city, a minute or so of walking."""


class PlanError(InputError):
    """No route exists (start or goal blocked, or disconnected)."""


@dataclass(frozen=True, slots=True)
class _Grid:
    free: np.ndarray  # (ny, nx) bool: walkable after inflation
    origin_xy: tuple[float, float]  # centre of cell (0, 0), metres
    resolution_m: float


ROUTE_CACHE_VERSION: Final = 1
"""Bump when the search (graph, weights) changes: it is part of the kept search's key."""


def inflate_free(blocked: np.ndarray, resolution_m: float, clearance_m: float) -> np.ndarray:
    """Cells farther than ``clearance_m`` from every blocked cell centre: scipy's
    ``distance_transform_edt(~blocked) * resolution_m > clearance_m``, computed as
    a dilation of ``blocked`` by the disc of cell offsets within ``clearance_m``
    (the same ``sqrt(d2) * resolution_m`` comparison, so the same cells)."""
    ny, nx = blocked.shape
    if not blocked.any():
        return np.ones_like(blocked, dtype=bool)
    reach = math.floor(clearance_m / resolution_m) + 1
    near = blocked.copy()
    for dy in range(-reach, reach + 1):
        for dx in range(-reach, reach + 1):
            d_m = np.sqrt(np.float64(dx * dx + dy * dy)) * resolution_m
            if (dx == 0 and dy == 0) or d_m > clearance_m or abs(dy) >= ny or abs(dx) >= nx:
                continue
            # near[y, x] |= blocked[y + dy, x + dx], where that cell exists.
            ys, yd = slice(max(0, dy), ny + min(0, dy)), slice(max(0, -dy), ny + min(0, -dy))
            xs, xd = slice(max(0, dx), nx + min(0, dx)), slice(max(0, -dx), nx + min(0, -dx))
            near[yd, xd] |= blocked[ys, xs]
    return ~near


class RoutePlanner:
    """Plans waypoint routes on a city's occupancy grid.

    ``clearance_m`` is the distance kept from obstacle footprints: 0.8 m puts
    a walker on a sidewalk rather than brushing the façade.
    """

    def __init__(self, city: object, resolution_m: float = 0.5, clearance_m: float = 0.8) -> None:
        occ = city.occupancy(resolution_m)  # type: ignore[attr-defined]
        blocked = np.asarray(occ.blocked, dtype=bool)
        self._grid = _Grid(
            inflate_free(blocked, occ.resolution_m, clearance_m),
            tuple(occ.origin_xy),
            occ.resolution_m,
        )
        # The raw obstacle footprint for collision checks. Both grids also as lists of rows:
        # a list index costs a fraction of a numpy scalar index, and the line-of-sight and
        # collision checks index cell by cell (the tick's replanning, route shortening).
        self._blocked = blocked
        self._blocked_list = blocked.tolist()
        self._free_list: list[list[bool]] = self._grid.free.tolist()
        self._any_free = bool(self._grid.free.any())
        self._nearest: tuple[np.ndarray, np.ndarray] | None = None
        self._graph: Any = None
        self._cache: dict[int, np.ndarray] = {}
        # The city's own task goal: its search is kept on disk (module docstring).
        task = getattr(city, "task", None)
        self._kept_goal: int | None = None
        if task is not None:
            free = self._grid.free
            ix, iy = self.cell(*task.goal_xy)
            if 0 <= iy < free.shape[0] and 0 <= ix < free.shape[1] and free[iy, ix]:
                self._kept_goal = iy * free.shape[1] + ix
        self._grid_key = city_cache.digest(
            f"ahg-route {ROUTE_CACHE_VERSION} scipy {city_cache.package_version('scipy')}",
            repr(self._grid.free.shape),
            np.ascontiguousarray(self._grid.free).tobytes(),
        )

    def prepare(self) -> RoutePlanner:
        """Import the search's modules and build its graph now instead of at the first
        route that needs them. A live loop (``ahg demo``) plans during its sessions: an
        import there holds the loop ~0.3 s and leaves thousands of new objects for the
        collector after its start-up freeze (docs/architecture.md, "Loop timing")."""
        import scipy.sparse.csgraph  # noqa: F401

        if self._graph is None:
            self._graph = self._build_graph(self._grid.free)
        if self._grid.free.any():
            self._nearest_cells()
        return self

    def _predecessors(self, goal_index: int) -> np.ndarray:
        """Dijkstra's predecessor of every cell on its cheapest path to ``goal_index``."""
        predecessors = self._cache.get(goal_index)
        if predecessors is not None:
            return predecessors
        kept = goal_index == self._kept_goal
        key = city_cache.digest(self._grid_key, str(goal_index))
        if kept:
            stored = city_cache.read_arrays("route", key)
            if stored is not None and stored.get("predecessors") is not None:
                predecessors = stored["predecessors"]
                if predecessors.shape == (self._grid.free.size,):
                    self._cache[goal_index] = predecessors
                    return predecessors
        from scipy.sparse.csgraph import dijkstra

        if self._graph is None:
            self._graph = self._build_graph(self._grid.free)
        searched = dijkstra(self._graph, indices=goal_index, return_predecessors=True)
        predecessors = np.asarray(searched[1])
        self._cache[goal_index] = predecessors
        if kept:
            city_cache.write_arrays("route", key, {"predecessors": predecessors})
        return predecessors

    @staticmethod
    def _build_graph(free: np.ndarray) -> object:
        from scipy.sparse import coo_matrix

        ny, nx = free.shape
        index = np.arange(ny * nx).reshape(ny, nx)
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        weights: list[np.ndarray] = []
        for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
            y0, y1 = max(0, -dy), ny - max(0, dy)
            x0, x1 = max(0, -dx), nx - max(0, dx)
            a = free[y0:y1, x0:x1]
            b = free[y0 + dy : y1 + dy, x0 + dx : x1 + dx]
            ok = a & b
            if dy and dx:  # no corner cutting through a blocked cell
                ok &= free[y0 + dy : y1 + dy, x0:x1] & free[y0:y1, x0 + dx : x1 + dx]
            src = index[y0:y1, x0:x1][ok]
            dst = index[y0 + dy : y1 + dy, x0 + dx : x1 + dx][ok]
            w = hypot(dx, dy)
            rows += [src, dst]
            cols += [dst, src]
            weights += [np.full(src.size, w), np.full(src.size, w)]
        n = ny * nx
        return coo_matrix(
            (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        ).tocsr()

    def cell(self, x_m: float, y_m: float) -> tuple[int, int]:
        g = self._grid
        ix = round((x_m - g.origin_xy[0]) / g.resolution_m)
        iy = round((y_m - g.origin_xy[1]) / g.resolution_m)
        return ix, iy

    def center(self, ix: int, iy: int) -> tuple[float, float]:
        g = self._grid
        return (g.origin_xy[0] + ix * g.resolution_m, g.origin_xy[1] + iy * g.resolution_m)

    def is_free(self, x_m: float, y_m: float) -> bool:
        ix, iy = self.cell(x_m, y_m)
        ny, nx = self._grid.free.shape
        return 0 <= ix < nx and 0 <= iy < ny and self._free_list[iy][ix]

    def _nearest_free(self, x_m: float, y_m: float, what: str) -> tuple[int, int]:
        """The free cell nearest to a point (a start on a kerb snaps to the street)."""
        ny, nx = self._grid.free.shape
        ix, iy = self.cell(x_m, y_m)
        if not (0 <= ix < nx and 0 <= iy < ny) or not self._any_free:
            raise PlanError(f"{what} ({x_m:.2f}, {y_m:.2f}) m is outside the city's walkable area")
        if self._free_list[iy][ix]:
            return ix, iy  # a free cell is its own nearest (distance 0)
        nearest_iy, nearest_ix = self._nearest_cells()
        return int(nearest_ix[iy, ix]), int(nearest_iy[iy, ix])

    def _nearest_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """For every cell, the nearest free cell (a walker pushed against a façade plans
        from the pavement next to it): rows and columns, computed once."""
        if self._nearest is None:
            key = city_cache.digest(self._grid_key, "nearest free cells")
            shape = self._grid.free.shape
            stored = city_cache.read_arrays("route", key)
            if stored is not None:
                rows, cols = stored.get("nearest_iy"), stored.get("nearest_ix")
                if rows is not None and cols is not None and rows.shape == cols.shape == shape:
                    self._nearest = (rows, cols)
                    return self._nearest
            from scipy import ndimage

            _, nearest = ndimage.distance_transform_edt(~self._grid.free, return_indices=True)
            self._nearest = (nearest[0], nearest[1])
            city_cache.write_arrays(
                "route", key, {"nearest_iy": nearest[0], "nearest_ix": nearest[1]}
            )
        return self._nearest

    def in_obstacle(self, x_m: float, y_m: float) -> bool:
        """True inside an obstacle footprint (or outside the grid): a virtual collision."""
        g = self._grid
        ix = round((x_m - g.origin_xy[0]) / g.resolution_m)
        iy = round((y_m - g.origin_xy[1]) / g.resolution_m)
        rows = self._blocked_list
        if 0 <= iy < len(rows) and 0 <= ix < len(rows[0]):
            return bool(rows[iy][ix])
        return True

    def plan(
        self, start_xy: tuple[float, float], goal_xy: tuple[float, float]
    ) -> list[tuple[float, float]]:
        """Waypoints from start to goal (the goal point itself last)."""
        nx = self._grid.free.shape[1]
        sx, sy = self._nearest_free(*start_xy, "start")
        gx, gy = self._nearest_free(*goal_xy, "goal")
        goal_index = gy * nx + gx
        predecessors = self._predecessors(goal_index)
        node = sy * nx + sx
        cells: list[tuple[int, int]] = [(sx, sy)]
        while node != goal_index:
            node = int(predecessors[node])
            if node < 0:
                raise PlanError(
                    f"no walkable route from ({start_xy[0]:.1f}, {start_xy[1]:.1f}) to "
                    f"({goal_xy[0]:.1f}, {goal_xy[1]:.1f}) m in the city"
                )
            cells.append((node % nx, node // nx))
        return [*self._shorten(cells), goal_xy]

    def line_of_sight(self, a_xy: tuple[float, float], b_xy: tuple[float, float]) -> bool:
        """True when the straight walk from ``a_xy`` to ``b_xy`` stays on free cells."""
        a = self.cell(*a_xy)
        b = self.cell(*b_xy)
        return self.is_free(*a_xy) and self.is_free(*b_xy) and self._line_free(a, b)

    def _line_free(self, a: tuple[int, int], b: tuple[int, int]) -> bool:
        ax, ay = a
        dx = b[0] - ax
        dy = b[1] - ay
        steps = max(abs(dx), abs(dy)) * 2
        free = self._free_list
        for i in range(1, steps):
            f = i / steps
            if not free[round(ay + dy * f)][round(ax + dx * f)]:
                return False
        return True

    def _shorten(self, cells: list[tuple[int, int]]) -> list[tuple[float, float]]:
        """String-pull the cell path into its corner points (start excluded)."""
        out: list[tuple[float, float]] = []
        anchor = 0
        i = 1
        while i < len(cells):
            if i + 1 < len(cells) and self._line_free(cells[anchor], cells[i + 1]):
                i += 1
                continue
            out.append(self.center(*cells[i]))
            anchor = i
            i += 1
        return out

    def explore_goal(self, rng: object, from_xy: tuple[float, float]) -> tuple[float, float]:
        """The next goal of an explore walk from ``from_xy``: a random walkable point
        :data:`EXPLORE_MIN_M` to :data:`EXPLORE_MAX_M` away (``rng`` draws it)."""
        return self.random_free_point(rng, from_xy, EXPLORE_MIN_M, EXPLORE_MAX_M)

    def random_free_point(
        self, rng: object, near_xy: tuple[float, float], min_m: float, max_m: float
    ) -> tuple[float, float]:
        """A random walkable point between ``min_m`` and ``max_m`` from ``near_xy``."""
        free = self._grid.free
        for _ in range(2000):
            angle = rng.uniform(-math.pi, math.pi)  # type: ignore[attr-defined]
            r = rng.uniform(min_m, max_m)  # type: ignore[attr-defined]
            x = near_xy[0] + r * math.cos(angle)
            y = near_xy[1] + r * math.sin(angle)
            if self.is_free(x, y):
                return (x, y)
        ys, xs = np.nonzero(free)
        k = rng.randrange(xs.size)  # type: ignore[attr-defined]
        return self.center(int(xs[k]), int(ys[k]))


AHEAD_GOALS: Final = 6
"""Goals :class:`AheadPlanner` keeps searched near a point: enough that one lies
:data:`EXPLORE_MIN_M`-:data:`EXPLORE_MAX_M` from any start within a few metres of it."""

AHEAD_GOALS_MAX: Final = 24
"""At most this many searched goals are kept waiting (each a ~0.5 MB predecessor array
on the shipped city's grid); the oldest unused one is dropped for a new one."""


class AheadPlanner(RoutePlanner):
    """A :class:`RoutePlanner` for a live loop (``ahg demo``'s simulated lab,
    docs/architecture.md, "Loop timing"): explore goals are picked among goals whose
    Dijkstra searches are already done, so a tick only walks a finished search.

    :meth:`start` searches one goal near the walk's start in this process, then starts
    one worker process (niced, normal scheduling) that searches :data:`AHEAD_GOALS`
    minus one more. Each goal :meth:`explore_goal`
    hands out is replaced by two new searches: one near the point it was picked for
    (the next session starts there again) and one near the goal itself (the walker's
    next leg starts there). A pick with no searched goal in range falls back to
    :meth:`RoutePlanner.explore_goal`, searched inline by :meth:`plan`. In-process
    threads would not help: scipy's search holds the GIL while it runs (about 20-40 ms
    on the shipped city on a slow machine), which would hold the loop's thread too.
    Goals are chosen by this planner's own generator, not the session's: the live
    session is not reproducible from its seed anyway (real time).
    """

    def __init__(
        self,
        city: object,
        resolution_m: float = 0.5,
        clearance_m: float = 0.8,
        seed: int = 0,
    ) -> None:
        super().__init__(city, resolution_m, clearance_m)
        import random

        self._rng = random.Random(seed)
        self._ready: list[tuple[tuple[float, float], int]] = []  # (goal, cell index), oldest first
        # _ready and _cache: the executor's thread adds to them, and notifies waiters
        self._lock = threading.Condition()
        self._pool: ProcessPoolExecutor | None = None
        self.inline_searches = 0
        """Picks that found no searched goal in range (each searched inside a tick)."""

    def start(self, near_xy: tuple[float, float]) -> AheadPlanner:
        """Start the worker (from the thread that builds the lab, before the loop runs:
        a process started from the loop's thread would inherit its real-time policy) and
        search :data:`AHEAD_GOALS` goals near ``near_xy``."""
        import multiprocessing

        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=1,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_search_worker_start,
                initargs=(self._grid.free,),
            )
        # One goal searched here, before the loop runs: ``ahg demo`` starts its first
        # session at once, before the new worker has started and searched anything.
        goal, index = self._goal_near(near_xy)
        self._predecessors(index)
        with self._lock:
            self._ready.append((goal, index))
        for _ in range(AHEAD_GOALS - 1):
            self._search_near(near_xy)
        return self

    def close(self) -> None:
        """Stop the worker (searches not started are dropped)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def ready_goals(self) -> int:
        """Goals searched and not yet handed out."""
        return len(self._ready)

    def wait_ready(self, count: int, timeout_s: float) -> bool:
        """Block until at least ``count`` goals are ready (woken by each search that comes
        back); ``False`` if ``timeout_s`` passed first."""
        with self._lock:
            return self._lock.wait_for(lambda: len(self._ready) >= count, timeout_s)

    def explore_goal(self, rng: object, from_xy: tuple[float, float]) -> tuple[float, float]:
        """The oldest searched goal :data:`EXPLORE_MIN_M`-:data:`EXPLORE_MAX_M` from
        ``from_xy``; with none, :meth:`RoutePlanner.explore_goal` (``rng`` draws it)."""
        fx, fy = from_xy
        picked: tuple[float, float] | None = None
        with self._lock:
            for k, (goal, _) in enumerate(self._ready):
                if EXPLORE_MIN_M <= hypot(goal[0] - fx, goal[1] - fy) <= EXPLORE_MAX_M:
                    del self._ready[k]
                    picked = goal
                    break
        if picked is None:
            self.inline_searches += 1
            return super().explore_goal(rng, from_xy)
        self._search_near(from_xy)
        self._search_near(picked)
        return picked

    def _search_near(self, near_xy: tuple[float, float]) -> None:
        pool = self._pool
        if pool is None:
            return
        goal, index = self._goal_near(near_xy)
        future = pool.submit(_search_in_worker, index)
        future.add_done_callback(lambda done: self._searched(goal, index, done))

    def _goal_near(self, near_xy: tuple[float, float]) -> tuple[tuple[float, float], int]:
        """A goal for a search ahead (this planner's generator) and its grid cell index."""
        goal = self.random_free_point(self._rng, near_xy, EXPLORE_MIN_M, EXPLORE_MAX_M)
        gx, gy = self._nearest_free(goal[0], goal[1], "goal")
        return goal, gy * self._grid.free.shape[1] + gx

    def _searched(self, goal: tuple[float, float], index: int, done: Future[np.ndarray]) -> None:
        """The worker's search is back (on the executor's thread): keep it for a pick."""
        if done.cancelled():
            return
        error = done.exception()
        if error is not None:
            log.warning("route search ahead failed: %s", error)
            return
        with self._lock:
            self._cache[index] = done.result()
            self._ready.append((goal, index))
            if len(self._ready) > AHEAD_GOALS_MAX:
                _, dropped = self._ready.pop(0)
                if all(index != dropped for _, index in self._ready):
                    self._cache.pop(dropped, None)
            self._lock.notify_all()


_WORKER_GRAPH: list[Any] = []
"""The search worker's graph, built once by :func:`_search_worker_start`."""


def _search_worker_start(free: np.ndarray) -> None:
    """The worker's start: lowest priority, normal scheduling, Ctrl-C left to the parent
    (which stops the worker: :meth:`AheadPlanner.close`, or its pipe closing), and the
    graph built once."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A SIGKILLed parent never closes this worker's queue (the worker holds both ends of
    # its pipes), so the worker watches for being orphaned and exits.
    parent = os.getppid()
    threading.Thread(target=_exit_when_orphaned, args=(parent,), daemon=True).start()
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    os.nice(19)
    _WORKER_GRAPH[:] = [RoutePlanner._build_graph(free)]


def _exit_when_orphaned(parent: int) -> None:
    """Exit this process once ``parent`` is no longer its parent (checked every 0.5 s)."""
    import time

    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


def _search_in_worker(goal_index: int) -> np.ndarray:
    """Dijkstra's predecessors toward ``goal_index`` (as :meth:`RoutePlanner._predecessors`)."""
    from scipy.sparse.csgraph import dijkstra

    searched = dijkstra(_WORKER_GRAPH[0], indices=goal_index, return_predecessors=True)
    return np.asarray(searched[1])
