"""``ahg study``: a simulated between-subjects study, recorded and analysed like a real one."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

from controller.commands.arguments import positive_int, seed


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "study",
        help="simulate N participants per condition, record them, write Table I",
        description="Simulate N participants in each condition (haptics, none; between "
        "subjects as in the paper). Participant i of each condition gets seed "
        "S+i, so the conditions are compared on the same walker models. Every "
        "session is recorded to DIR/recordings/, then DIR is analysed exactly as "
        "`ahg report DIR/recordings --out DIR` would.",
    )
    parser.add_argument(
        "--participants",
        type=positive_int,
        default=10,
        help="participants per condition (default 10, as in the paper)",
    )
    parser.add_argument("--seed", type=seed, default=1, help="seed of participant 1 (default 1)")
    parser.add_argument("--out", metavar="DIR", required=True)
    parser.add_argument("--room", default="lab-4x4")
    parser.add_argument("--city", default="city")
    parser.add_argument(
        "--workers", type=positive_int, default=None, help="local processes (default: all cores)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="tcp://host:port",
        default=None,
        help="run the sessions on this Dask scheduler instead of locally",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument(
        "--json", action="store_true", help="print the Table I JSON instead of Markdown"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = run_and_report(args)
    if args.json:
        print(json.dumps(result["table1"]))
    else:
        print(result["markdown"])
        print(
            f"{result['sessions']} sessions, {result['sim_seconds']:.0f} s simulated in "
            f"{result['wall_seconds']:.1f} s; outputs in {args.out}",
            file=sys.stderr,
        )
    return 0


def run_and_report(args: argparse.Namespace) -> dict[str, Any]:
    """Run the study and its report; returns figures for ``ahg bench study``."""
    from controller.core.errors import InputError
    from controller.study.analysis import (
        import_report_modules,
        render_report,
        table_one,
        table_one_json,
        write_report,
    )
    from controller.study.runner import plan_study, run_study

    if args.participants < 1:
        raise InputError(f"--participants must be at least 1, got {args.participants}")
    start = time.perf_counter()
    out = Path(args.out)
    specs = plan_study(args.participants, args.seed, out, room=args.room, city=args.city)
    # The report's imports (~1.2 CPU-s) run here while the workers simulate, not after.
    imports = threading.Thread(
        target=import_report_modules,
        kwargs={"figures": not args.no_figures},
        name="report imports",
        daemon=True,
    )
    rows = run_study(
        specs,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        on_started=imports.start,
    )
    if imports.ident is not None:
        imports.join()
    sessions_done = time.perf_counter()
    write_report(rows, out, figures=not args.no_figures)
    wall = time.perf_counter() - start
    return {
        "sessions": len(rows),
        "sim_seconds": sum(r["sim_time_s"] for r in rows),
        "wall_seconds": wall,
        "sessions_wall_seconds": sessions_done - start,
        "report_wall_seconds": wall - (sessions_done - start),
        "markdown": render_report(rows),
        "table1": table_one_json(table_one(rows)),
        "rows": rows,
    }
