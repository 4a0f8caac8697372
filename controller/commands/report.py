"""``ahg report FILE_OR_DIR...``: figures of recorded sessions, one row each, and Table I."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from controller.commands.arguments import positive_int


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "report",
        help="per-session figures and the Table I comparison from recordings",
        description="Read MCAP recordings (files, or folders searched for *.mcap) and compute "
        "each session's figures from the recorded ticks: BiPs, time, completion, "
        "presence where entered, resets, injected rotation, distance to boundary, "
        "RC error, leash tension. With both conditions present, add the paper's "
        "Table I (mean, sd, Mann-Whitney U).",
    )
    parser.add_argument("paths", nargs="+", metavar="FILE_OR_DIR")
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="write sessions.csv/.md, table1.md/.csv/.json and PNG figures "
        "here (default: print Markdown)",
    )
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="processes reading recordings (default: all cores)",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Bad files and paths are named one line each on stderr and skipped; the exit
    status is 2 at the end if there was any (or if no session could be read)."""
    from controller.io.recorder import RecordingError, find_recordings
    from controller.study.analysis import import_report_modules, render_report, write_report
    from controller.study.sessions import summarize_each

    problems: list[str] = []
    paths: list[Path] = []
    for given in args.paths:
        try:
            paths += find_recordings([given])
        except RecordingError as exc:
            problems.append(str(exc))
    # The report's imports (scipy.stats, matplotlib: ~1.2 CPU-s) while the workers read.
    imports = threading.Thread(
        target=import_report_modules,
        kwargs={"figures": args.out is not None and not args.no_figures},
        name="report imports",
        daemon=True,
    )
    rows, bad = summarize_each(
        paths, workers=args.workers, progress=len(paths) > 4, on_started=imports.start
    )
    if imports.ident is not None:
        imports.join()
    problems += bad
    for problem in problems:
        print(f"ahg report: error: {problem}", file=sys.stderr)
    if not rows:
        print("ahg report: error: no session could be read", file=sys.stderr)
        return 2
    status = 2 if problems else 0
    if problems:
        print(
            f"ahg report: {len(problems)} bad file(s) or path(s) skipped; "
            f"reporting the {len(rows)} session(s) read",
            file=sys.stderr,
        )
    for row in rows:
        if row["truncated"]:
            print(
                f"ahg report: warning: {row['file']}: the session did not end cleanly (crash "
                f"or still recording); figures cover its first {row['duration_s']:.1f} s",
                file=sys.stderr,
            )
    if args.out is None:
        print(render_report(rows))
        return status
    written = write_report(rows, Path(args.out), figures=not args.no_figures)
    print(render_report(rows))
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    return status
