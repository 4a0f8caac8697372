"""One row per recorded session: the figures ``ahg report`` and ``ahg study`` print.

Everything comes from the recording. The RDW and haptics figures are those of
:class:`~controller.core.metrics.SessionMetrics`, obtained by replaying the
recorded per-tick values and events through it (the same code the simulator
and the live loop accumulate with), so a report of a simulated session
matches its ``ahg sim --json`` figures exactly.

The paper's metrics (section V-B): BiPs (each reset is one); ``time_s``, the
Table I "Time": the completion time, or the session's length when the goal
was not reached (the paper's "without" mean of 309 s with one completion
means timed-out sessions count at their end, about the 330 s limit);
``completed_in_limit``: reached the goal within the task's time limit (5 min
30 s); presence and SSQ where entered.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.core.errors import InputError
from controller.core.metrics import SessionMetrics
from controller.io.recorder import DOG_MODES, Recording, iter_rows, read_recording
from controller.study.pool import map_local
from controller.study.questionnaire import scores_from_payloads

__all__ = [
    "REPORT_COLUMNS",
    "TIME_LIMIT_S",
    "SessionRow",
    "metrics_from_recording",
    "summarize_many",
    "summarize_recording",
]

TIME_LIMIT_S = 330.0
"""The paper's task time limit (appendix), used when a recording does not state one."""
PATH_RATE_HZ = 10.0
"""Sampling of the physical path kept for figures."""

_METRIC_COLUMNS = (
    "dt_s",
    "dog_mode",
    "rc_error_m",
    "leash_tension_n",
    "user_P_x_m",
    "user_P_y_m",
    "user_V_x_m",
    "user_V_y_m",
    "inject_kind",
    "injected_rad",
    "distance_to_boundary_m",
    "user_P_yaw_rad",
    "robot_x_m",
    "robot_y_m",
)


def metrics_from_recording(recording: Recording) -> SessionMetrics:
    """Replay a recording's ticks and events through :class:`SessionMetrics`.

    Events after the last complete tick (a crash can leave some) are left out.
    """
    metrics = SessionMetrics()
    t = recording.ticks["t_s"]
    last_t = float(t[-1]) if len(t) else -math.inf
    if len(t):
        metrics.start_t_s = float(t[0]) - float(recording.ticks["dt_s"][0])
    for event in recording.events:
        if event["t_s"] <= last_t:
            metrics.add_event(str(event["kind"]), event["data"], float(event["t_s"]))
    modes = {float(i): name for i, name in enumerate(DOG_MODES)}
    add = metrics.add_tick
    for dt, mode, rc, tension, px, py, vx, vy, kind, injected, dist, yaw, rx, ry in iter_rows(
        recording, _METRIC_COLUMNS
    ):
        add(
            dt,
            modes.get(mode),
            rc,
            tension,
            px,
            py,
            vx,
            vy,
            int(kind),
            injected,
            dist,
            user_P_yaw_rad=yaw,
            robot_x_m=rx,
            robot_y_m=ry,
        )
    return metrics


@dataclass(frozen=True, slots=True)
class SessionRow:
    """One session's figures (:data:`REPORT_COLUMNS`) and what the figures draw.

    ``path_P``: the user's physical path sampled at :data:`PATH_RATE_HZ`, as
    (xs, ys) in P; ``resets_P``: where each reset started (P);
    ``room_outline``: the recording's room walls.
    """

    values: Mapping[str, Any]
    path_P: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
    resets_P: tuple[tuple[float, float], ...] = ()
    room_outline: Mapping[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    @property
    def condition(self) -> str:
        return str(self.values["condition"])


REPORT_COLUMNS: tuple[tuple[str, str], ...] = (
    ("participant_id", "participant"),
    ("condition", "condition"),
    ("source", "source"),
    ("seed", "seed"),
    ("bips", "BiPs"),
    ("time_s", "time (s)"),
    ("completed", "completed"),
    ("completed_in_limit", "in 5:30"),
    ("presence", "presence (1-7)"),
    ("ssq_pre_total", "SSQ pre"),
    ("ssq_post_total", "SSQ post"),
    ("reset_count", "resets"),
    ("user_reset_count", "user-user resets"),
    ("virtual_distance_between_resets_m", "dist. between resets (m)"),
    ("time_between_resets_s", "time between resets (s)"),
    ("g_r_deg", "g_r (deg)"),
    ("g_c_deg", "g_c (deg)"),
    ("reset_rotation_deg", "reset rot. (deg)"),
    ("boundary_avg_m", "boundary avg (m)"),
    ("boundary_min_m", "boundary min (m)"),
    ("rc_error_p50_m", "RC err p50 (m)"),
    ("rc_error_p95_m", "RC err p95 (m)"),
    ("leash_tension_p95_n", "tension p95 (N)"),
    ("guidance_count", "guidance"),
    ("bips_per_100m", "BiPs/100 m"),
    ("time_to_first_bip_s", "1st BiP (s)"),
    ("guidance_reset_within_3s_share", "guid.→reset<3 s"),
    ("follow_robot_behind_share", "robot behind"),
    ("follow_leash_taut_share", "leash taut"),
    ("detectable_walking_share_steinicke", "walk > Steinicke"),
    ("detectable_walking_share_grechkin", "walk > Grechkin"),
    ("detectable_rotation_share_steinicke", "rot. > Steinicke"),
    ("detectable_rotation_distract_share_steinicke", "of it distracting"),
    ("virtual_distance_m", "virtual dist. (m)"),
    ("physical_distance_m", "physical dist. (m)"),
    ("duration_s", "duration (s)"),
    ("truncated", "truncated"),
    ("file", "file"),
)
"""(key, heading) of each report column, in order."""


def summarize_recording(path: str | os.PathLike[str]) -> SessionRow:
    """Read one recording and compute its row. Raises ``RecordingError`` naming the file."""
    recording = read_recording(path)
    session = recording.session
    metrics = metrics_from_recording(recording)
    summary = metrics.summary()
    haptics = metrics.haptics_summary()
    scores = scores_from_payloads(recording.questionnaires)
    ticks = recording.ticks
    t0 = float(session.get("t0_s") or 0.0)
    duration = float(ticks["t_s"][-1]) - t0 if recording.n_ticks else 0.0
    end = recording.end or {}
    completed = bool(end.get("completed", False))
    completion = end.get("completion_time_s")
    limit = session.get("time_limit_s") or TIME_LIMIT_S
    values: dict[str, Any] = {
        "participant_id": session.get("participant_id"),
        "condition": session.get("condition"),
        "source": session.get("source"),
        "seed": session.get("seed"),
        "room": session.get("room"),
        "city": session.get("city"),
        "task": session.get("task"),
        "bips": summary["bips"],
        "time_s": float(completion) if completed and completion is not None else duration,
        "completed": completed,
        "completion_time_s": completion if completed else None,
        "completed_in_limit": bool(
            completed and completion is not None and completion <= limit + 1e-9
        ),
        "presence": scores.presence,
        "presence_items": list(scores.presence_items),
        "ssq_pre_total": scores.ssq_pre_total,
        "ssq_post_total": scores.ssq_post_total,
        "reset_count": summary["reset_count"],
        "user_reset_count": metrics.user_reset_count,
        "virtual_distance_between_resets_m": summary["virtual_distance_between_resets_average"],
        "time_between_resets_s": summary["time_elapsed_between_resets_average"],
        "g_r_deg": summary["sum_injected_rotation_g_r_deg"],
        "g_c_deg": summary["sum_injected_rotation_g_c_deg"],
        "reset_rotation_deg": summary["sum_injected_rotation_reset_deg"],
        "boundary_avg_m": summary["distance_to_boundary_average"],
        "boundary_min_m": summary["min_distance_to_boundary_m"],
        "rc_error_p50_m": haptics["rc_error_m_p50"],
        "rc_error_p95_m": haptics["rc_error_m_p95"],
        "leash_tension_p95_n": haptics["leash_tension_n_p95"],
        "guidance_count": haptics["guidance_count"],
        "distract_count": haptics["distract_count"],
        "bips_per_100m": summary["bips_per_100m"],
        "time_to_first_bip_s": summary["time_to_first_bip_s"],
        "guidance_reset_within_3s_share": haptics["guidance_reset_within_3s_share"],
        "follow_robot_behind_share": haptics["follow_robot_behind_share"],
        "follow_leash_taut_share": haptics["follow_leash_taut_share"],
        **{k: v for k, v in summary.items() if k.startswith("detectable_")},
        "virtual_distance_m": summary["virtual_distance_m"],
        "physical_distance_m": summary["physical_distance_m"],
        "sim_time_s": summary["sim_time_s"],
        "duration_s": duration,
        "time_limit_s": limit,
        "truncated": recording.truncated or recording.end is None,
        "software_version": session.get("software_version"),
        "file": str(path),
    }
    dt = float(ticks["dt_s"][0]) if recording.n_ticks else 1.0 / 90.0
    step = max(1, round(1.0 / (PATH_RATE_HZ * dt))) if dt > 0 else 1
    xs = ticks["user_P_x_m"][::step].tolist()
    ys = ticks["user_P_y_m"][::step].tolist()
    resets = tuple(
        (float(e["data"]["x_m"]), float(e["data"]["y_m"]))
        for e in recording.events
        if e["kind"] == "reset_start" and "x_m" in e["data"]
    )
    return SessionRow(
        values, (tuple(xs), tuple(ys)), resets, dict(session.get("room_outline") or {})
    )


def summarize_or_problem(path: str | os.PathLike[str]) -> SessionRow | str:
    """:func:`summarize_recording`, or the one-line problem (starting with the file's
    path) when the file cannot be read as a session: a report goes on past it."""
    try:
        return summarize_recording(path)
    except InputError as exc:
        return str(exc) if str(exc).startswith(str(path)) else f"{path}: {exc}"
    except Exception as exc:  # a corrupt file can fail anywhere in the MCAP or JSON readers
        return f"{path}: cannot read it as a recording ({type(exc).__name__}: {exc})"


def summarize_many(
    paths: Sequence[str | os.PathLike[str]], *, workers: int | None = None, progress: bool = False
) -> list[SessionRow]:
    """Rows of many recordings, in the order given, on ``workers`` processes
    (default: all cores; 1: in this process)."""
    return map_local(
        summarize_recording,
        [Path(p) for p in paths],
        workers=workers,
        progress="reading recordings" if progress else None,
    )


def summarize_each(
    paths: Sequence[str | os.PathLike[str]],
    *,
    workers: int | None = None,
    progress: bool = False,
    on_started: Callable[[], Any] | None = None,
) -> tuple[list[SessionRow], list[str]]:
    """Like :func:`summarize_many`, going on past bad files: (the rows of the good ones,
    in the order given; one problem line per bad one). ``on_started``: see
    :func:`~controller.study.pool.map_pool`."""
    results = map_local(
        summarize_or_problem,
        [Path(p) for p in paths],
        workers=workers,
        progress="reading recordings" if progress else None,
        on_started=on_started,
    )
    rows = [r for r in results if not isinstance(r, str)]
    return rows, [r for r in results if isinstance(r, str)]
