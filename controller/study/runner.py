"""Running a simulated between-subjects study: N participants per condition.

Participant ``i`` (0-based) of each condition is simulated with seed ``S + i``,
so both conditions see the same ten walker models (preferred speed, noise,
route choices): the comparison differs only in the condition. Each session is
recorded to ``<out>/recordings/<condition>-<nn>.mcap``; its row is then
computed *from that file* by :func:`~controller.study.sessions.summarize_recording`,
the function ``ahg report`` uses, so the study's table is the report's table.

Where the sessions run:

- locally (default): a process pool of ``workers`` processes (default all
  cores). The room, city and route planner are loaded once per process
  (:func:`world_for`); with the ``fork`` start method the parent loads them
  before the pool starts and the workers inherit them.
- on a Dask cluster (``scheduler="tcp://host:port"``): each task records to a
  temporary file on its worker and returns the file's bytes with its row; the
  client writes the file into ``<out>``. So workers need no shared file
  system, only this package and the same assets.

Longest sessions first: the ``haptics`` condition simulates robot, dog and
leash and takes several times longer per session than ``none``, so its
sessions are submitted first and the pool ends evenly.
"""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from controller.core.city import City, load_city
from controller.core.params import Params
from controller.core.room import Room, load_room
from controller.sim.planner import RoutePlanner
from controller.sim.record import run_recorded_session
from controller.sim.session import SessionConfig
from controller.study.pool import map_local, progress_bar
from controller.study.sessions import SessionRow, summarize_recording

__all__ = [
    "CONDITIONS",
    "SessionSpec",
    "plan_study",
    "run_spec",
    "run_study",
    "world_for",
]

CONDITIONS = ("haptics", "none")
STUDY_VIZ_RATE_HZ = 10.0
"""Rate of the Foxglove channels (``/tf``, ``/state``) in study recordings: enough to
look at a simulated session in Foxglove, a third of the live rate's recording cost.
The 90 Hz ``/ticks`` that the analysis reads are complete either way."""


@dataclass(frozen=True, slots=True)
class SessionSpec:
    """One simulated participant: who, which condition, which seed, where to record."""

    participant_id: str
    condition: str
    seed: int
    path: str
    room: str = "lab-4x4"
    city: str = "city"
    task: str = "navigate"
    params: tuple[tuple[str, Any], ...] = ()
    viz_rate_hz: float = STUDY_VIZ_RATE_HZ

    def config(self) -> SessionConfig:
        params = Params().updated({**dict(self.params), "condition": self.condition})
        return SessionConfig(
            room=self.room, city=self.city, params=params, task=self.task, seed=self.seed
        )


def plan_study(
    participants: int,
    seed: int,
    out: str | os.PathLike[str],
    *,
    room: str = "lab-4x4",
    city: str = "city",
    task: str = "navigate",
    params: dict[str, Any] | None = None,
    viz_rate_hz: float = STUDY_VIZ_RATE_HZ,
) -> list[SessionSpec]:
    """The sessions of a study, haptics first (see the module docstring)."""
    if participants < 1:
        raise ValueError(f"participants must be at least 1, got {participants}")
    folder = Path(out) / "recordings"
    extra = tuple(sorted((params or {}).items()))
    return [
        SessionSpec(
            f"{condition}-{i + 1:02d}",
            condition,
            seed + i,
            str(folder / f"{condition}-{i + 1:02d}.mcap"),
            room,
            city,
            task,
            extra,
            viz_rate_hz,
        )
        for condition in CONDITIONS
        for i in range(participants)
    ]


@functools.lru_cache(maxsize=4)
def world_for(room: str, city: str) -> tuple[Room, City, RoutePlanner]:
    """The loaded room, city and planner, once per process (they are read-only)."""
    loaded_city = load_city(city)
    return load_room(room), loaded_city, RoutePlanner(loaded_city)


def run_spec(spec: SessionSpec) -> SessionRow:
    """Simulate and record one session, then summarise it from its file."""
    room, city, planner = world_for(spec.room, spec.city)
    run_recorded_session(
        spec.config(),
        spec.path,
        participant_id=spec.participant_id,
        viz_rate_hz=spec.viz_rate_hz,
        room=room,
        city=city,
        planner=planner,
    )
    return summarize_recording(spec.path)


def _run_spec_remote(spec: SessionSpec) -> tuple[SessionRow, bytes]:
    """Dask task: record to a temporary file on the worker; return row and bytes."""
    with tempfile.TemporaryDirectory(prefix="ahg-study-") as tmp:
        local = replace(spec, path=str(Path(tmp) / Path(spec.path).name))
        row = run_spec(local)
        data = Path(local.path).read_bytes()
    values = dict(row.values)
    values["file"] = spec.path
    return SessionRow(values, row.path_P, row.resets_P, row.room_outline), data


def _map_dask(
    specs: Sequence[SessionSpec],
    scheduler: str,
    progress: str | None,
    on_started: Callable[[], Any] | None = None,
) -> list[SessionRow]:
    from dask.distributed import Client
    from dask.distributed import as_completed as dask_completed

    bar = progress_bar(len(specs), progress)
    rows: list[Any] = [None] * len(specs)
    try:
        with Client(scheduler, timeout="10s") as client:  # type: ignore[no-untyped-call]
            futures = client.map(_run_spec_remote, list(specs), pure=False)
            if on_started is not None:
                on_started()
            index = {f.key: i for i, f in enumerate(futures)}
            for future in dask_completed(futures):  # type: ignore[no-untyped-call]
                row, data = future.result()
                i = index[future.key]
                path = Path(specs[i].path)
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(path.name + ".part")
                tmp.write_bytes(data)
                os.replace(tmp, path)
                rows[i] = row
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return rows


def run_study(
    specs: Sequence[SessionSpec],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    on_started: Callable[[], Any] | None = None,
) -> list[SessionRow]:
    """Run (and record) every session; rows in the order of ``specs``.

    ``on_started()`` runs in this process once the sessions are submitted to
    workers (see :func:`~controller.study.pool.map_pool`), not when they run here.
    """
    label = "sessions" if progress else None
    for spec in specs:
        Path(spec.path).parent.mkdir(parents=True, exist_ok=True)
    if scheduler is not None:
        return _map_dask(specs, scheduler, label, on_started)
    worlds = tuple(sorted({(s.room, s.city) for s in specs}))
    return map_local(
        run_spec,
        specs,
        workers=workers,
        progress=label,
        initializer=functools.partial(_preload, worlds),
        on_started=on_started,
    )


def _preload(worlds: Sequence[tuple[str, str]]) -> None:
    for room, city in worlds:
        world_for(room, city)


def conditions_of(rows: Iterable[SessionRow]) -> set[str]:
    return {r.condition for r in rows}
