"""``ahg bench study``: the wall time of ``ahg study --participants 10`` (20 sessions).

Runs the whole study (simulate, record, read back, Table I, figures) into a
temporary folder and prints:

- ``participants`` (per condition) and ``sessions``;
- ``sim_seconds``: simulated session time summed over all sessions;
- ``wall_seconds``: from planning the study to the last figure written (the
  interpreter's start-up and imports before it are excluded; they add ~1 s);
- ``participant_seconds_per_wall_second``: ``sim_seconds / wall_seconds``;
- ``sessions_wall_seconds`` (simulate, record, read back: in the pool) and
  ``report_wall_seconds`` (tables and figures, in this process; their imports,
  scipy.stats and matplotlib, run on a thread during the sessions);
- ``cpu_seconds``: CPU time of this process and its workers since start-up, to
  tell a slow study from a busy machine (wall ~ cpu / cores when idle);
- ``workers``: local processes used. The goal (issue 14) is 20 sessions in 8 s on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

from controller.commands.arguments import positive_int, seed


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("study", help="wall time of a 10-participant study (JSON)")
    parser.add_argument("--participants", type=positive_int, default=10)
    parser.add_argument("--seed", type=seed, default=1)
    parser.add_argument("--workers", type=positive_int, default=None)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument(
        "--keep",
        metavar="DIR",
        default=None,
        help="write the study here instead of a temporary folder",
    )
    parser.add_argument("--json", action="store_true", help="accepted; output is always JSON")
    parser.set_defaults(func=run)


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (the pool's workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def run(args: argparse.Namespace) -> int:
    from controller.commands.study import run_and_report

    with tempfile.TemporaryDirectory(prefix="ahg-bench-study-") as tmp:
        study_args = argparse.Namespace(
            participants=args.participants,
            seed=args.seed,
            out=args.keep or tmp,
            room="lab-4x4",
            city="city",
            workers=args.workers,
            scheduler=args.scheduler,
            no_progress=True,
            no_figures=False,
        )
        result = run_and_report(study_args)
    wall = result["wall_seconds"]
    print(
        json.dumps(
            {
                "participants": args.participants,
                "sessions": result["sessions"],
                "sim_seconds": round(result["sim_seconds"], 1),
                "wall_seconds": round(wall, 2),
                "participant_seconds_per_wall_second": round(result["sim_seconds"] / wall, 1),
                "sessions_wall_seconds": round(result["sessions_wall_seconds"], 2),
                "report_wall_seconds": round(result["report_wall_seconds"], 2),
                "cpu_seconds": round(_cpu_seconds(), 2),
                "workers": args.workers or os.cpu_count(),
            }
        )
    )
    return 0
