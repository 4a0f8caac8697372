"""The between-subjects comparison of the paper's Table I, and the report's outputs.

Table I (paper section V-B) compares the two conditions, *with* haptic
guidance (``haptics``) and *without* (``none``), on four metrics, one value
per participant:

- BiPs (resets), Time (s) (completion time, or the session's length when the
  goal was not reached), Presence (mean of the 7-point items, only where
  entered: simulated sessions have none and show "n/a"), and Completed (the
  number who reached the goal within the 5 min 30 s limit; tested as 0/1);
- per condition: mean and sample standard deviation (``ddof = 1``);
- per metric: a two-sided Mann-Whitney U test (``scipy.stats.mannwhitneyu``,
  ``method="auto"``: exact without ties for small samples, otherwise the normal
  approximation with tie and continuity correction). ``U_haptics`` is scipy's
  statistic with the haptics sample first (the number of (haptics, none) pairs
  where the haptics value is larger, ties counting 1/2); ``U`` is
  ``min(U_haptics, n1 n2 - U_haptics)``, which is what the paper prints (its
  BiPs U = 0.0 with fewer BiPs under haptics, and Completed U = 5.0 with 10
  vs 1 completions, i.e. 10 x 9 + 0.5 x 10 = 95 the other way).

The paper's presence U = 4010.5 exceeds n1 n2 = 100 for 10 + 10 participants,
so it must have pooled item answers; here the unit is the participant (mean of
their items), which is the test's independence assumption.

Outputs: the per-session table (CSV, Markdown), Table I (Markdown, CSV,
JSON) and PNG figures (matplotlib, Agg, no pyplot state): physical paths of
both conditions over the room, and the BiP and time distributions.
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from controller.study.sessions import REPORT_COLUMNS, SessionRow

__all__ = [
    "METRICS",
    "ConditionSummary",
    "Describe",
    "TableOne",
    "UTest",
    "import_report_modules",
    "mann_whitney",
    "render_report",
    "sessions_csv",
    "sessions_markdown",
    "table_one",
    "table_one_csv",
    "table_one_json",
    "table_one_markdown",
    "write_figures",
    "write_report",
]

CONDITION_LABELS = {"haptics": "With", "none": "Without"}
METRICS: tuple[tuple[str, str], ...] = (
    ("bips", "BiPs"),
    ("time_s", "Time (s)"),
    ("presence", "Presence"),
    ("completed_in_limit", "Completed"),
)
"""(row key, Table I heading) of the compared metrics."""


@dataclass(frozen=True, slots=True)
class Describe:
    """Mean and sample standard deviation of the values present (``n`` of them)."""

    n: int
    mean: float | None
    sd: float | None


def describe(values: Sequence[float]) -> Describe:
    if not values:
        return Describe(0, None, None)
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else None
    return Describe(len(values), mean, sd)


@dataclass(frozen=True, slots=True)
class UTest:
    """A two-sided Mann-Whitney U test of one metric, haptics vs none."""

    metric: str
    n_haptics: int
    n_none: int
    u_haptics: float
    u: float
    p_value: float


def mann_whitney(metric: str, haptics: Sequence[float], none: Sequence[float]) -> UTest | None:
    """The test, or ``None`` when either condition has no values."""
    if not haptics or not none:
        return None
    from scipy.stats import mannwhitneyu

    result = mannwhitneyu(list(haptics), list(none), alternative="two-sided", method="auto")
    u1 = float(result.statistic)
    n1, n2 = len(haptics), len(none)
    return UTest(metric, n1, n2, u1, min(u1, n1 * n2 - u1), float(result.pvalue))


@dataclass(frozen=True, slots=True)
class ConditionSummary:
    condition: str
    n: int
    bips: Describe
    time_s: Describe
    presence: Describe
    completed: int


@dataclass(frozen=True, slots=True)
class TableOne:
    """Both conditions' summaries and one test per metric (``None``: not testable)."""

    conditions: Mapping[str, ConditionSummary]
    tests: Mapping[str, UTest | None]


def import_report_modules(*, figures: bool = True) -> None:
    """Import what :func:`write_report` imports on first use: ``scipy.stats`` (Table I's
    U test) and, with ``figures``, matplotlib's Agg ``Figure``. On the 2-core
    machine that is about 0.8 + 0.4 CPU-s, more than the report's own work, so
    ``ahg study`` runs this on a thread while its workers simulate (an
    ImportError is left for the report itself to raise)."""
    try:
        import scipy.stats  # noqa: F401

        if figures:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.figure
    except ImportError:
        pass


def _values(rows: Sequence[SessionRow], key: str) -> list[float]:
    return [float(r[key]) for r in rows if r[key] is not None]


def table_one(rows: Sequence[SessionRow]) -> TableOne:
    """Table I over session rows (conditions ``haptics`` and ``none``)."""
    by: dict[str, list[SessionRow]] = {
        c: [r for r in rows if r.condition == c] for c in CONDITION_LABELS
    }
    conditions = {
        c: ConditionSummary(
            c,
            len(rs),
            describe(_values(rs, "bips")),
            describe(_values(rs, "time_s")),
            describe(_values(rs, "presence")),
            sum(1 for r in rs if r["completed_in_limit"]),
        )
        for c, rs in by.items()
    }
    tests = {
        key: mann_whitney(key, _values(by["haptics"], key), _values(by["none"], key))
        for key, _ in METRICS
    }
    return TableOne(conditions, tests)


# --- formatting --------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "n/a"
        return f"{value:.{digits}f}"
    return str(value)


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "n/a"
    return "p<.0001" if p < 1e-4 else f"p={p:.4f}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def table_one_markdown(t: TableOne) -> str:
    """Table I in the paper's layout: mean/sd per condition, then p and U per metric."""
    header = [
        "Haptics",
        "n",
        "BiPs μ",
        "BiPs σ",
        "Time (s) μ",
        "Time (s) σ",
        "Presence μ",
        "Presence σ",
        "Completed (total #)",
    ]
    body = []
    for c, label in CONDITION_LABELS.items():
        s = t.conditions[c]
        body.append(
            [
                label,
                str(s.n),
                _fmt(s.bips.mean),
                _fmt(s.bips.sd),
                _fmt(s.time_s.mean),
                _fmt(s.time_s.sd),
                _fmt(s.presence.mean),
                _fmt(s.presence.sd),
                str(s.completed),
            ]
        )
    p_row = ["p-value", ""]
    u_row = ["Statistic", ""]
    for key, _ in METRICS:
        test = t.tests[key]
        cells = 1 if key == "completed_in_limit" else 2
        p_row += [_p(test.p_value) if test else "n/a"] + [""] * (cells - 1)
        u_row += [f"U={test.u:.1f}" if test else "n/a"] + [""] * (cells - 1)
    body += [p_row, u_row]
    note = (
        "Mann-Whitney U, two-sided; U = min(U_haptics, n1·n2 − U_haptics) as in the "
        "paper; σ is the sample standard deviation; Completed = reached the goal "
        "within the time limit; presence n/a where no scores were entered."
    )
    return _md_table(header, body) + "\n\n" + note + "\n"


def table_one_json(t: TableOne) -> dict[str, Any]:
    """JSON-ready Table I (non-finite numbers as ``null``)."""
    cleaned: dict[str, Any] = _finite(
        {
            "conditions": {c: asdict(s) for c, s in t.conditions.items()},
            "tests": {k: (asdict(v) if v is not None else None) for k, v in t.tests.items()},
            "test": "scipy.stats.mannwhitneyu, alternative='two-sided', method='auto'",
        }
    )
    return cleaned


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def table_one_csv(t: TableOne) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["metric", "condition", "n", "mean", "sd", "total", "u_haptics", "u", "p_value"])
    for key, _ in METRICS:
        test = t.tests[key]
        for c in CONDITION_LABELS:
            s = t.conditions[c]
            if key == "completed_in_limit":
                d = (
                    describe([1.0] * s.completed + [0.0] * (s.n - s.completed))
                    if s.n
                    else Describe(0, None, None)
                )
                total: Any = s.completed
            else:
                d = getattr(s, key)
                total = ""
            w.writerow(
                [
                    key,
                    c,
                    d.n,
                    _csv(d.mean),
                    _csv(d.sd),
                    total,
                    _csv(test.u_haptics if test else None),
                    _csv(test.u if test else None),
                    _csv(test.p_value if test else None),
                ]
            )
    return out.getvalue()


def _csv(value: Any) -> Any:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return value


def sessions_markdown(rows: Sequence[SessionRow]) -> str:
    header = [h for _, h in REPORT_COLUMNS]
    body = [[_fmt(r.values.get(k)) for k, _ in REPORT_COLUMNS] for r in rows]
    return _md_table(header, body) + "\n"


def sessions_csv(rows: Sequence[SessionRow]) -> str:
    keys = [k for k, _ in REPORT_COLUMNS]
    extra = sorted({k for r in rows for k in r.values} - set(keys))
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(keys + extra)
    for r in rows:
        w.writerow([_csv_cell(r.values.get(k)) for k in keys + extra])
    return out.getvalue()


def _csv_cell(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return " ".join(str(v) for v in value)
    return _csv(value)


def both_conditions(rows: Sequence[SessionRow]) -> bool:
    present = {r.condition for r in rows}
    return {"haptics", "none"} <= present


def render_report(rows: Sequence[SessionRow]) -> str:
    """The Markdown ``ahg report`` prints: sessions, then Table I when both conditions are
    present."""
    parts = [f"## Sessions ({len(rows)})\n", sessions_markdown(rows)]
    if both_conditions(rows):
        parts += [
            "\n## Table I: with vs without haptic guidance\n",
            table_one_markdown(table_one(rows)),
        ]
    return "\n".join(parts)


# --- figures -----------------------------------------------------------------------------

_COLORS = {"haptics": "#1b7837", "none": "#b2182b"}


def _draw_room(ax: Any, outline: Mapping[str, Any]) -> None:
    boundary = outline.get("boundary") or []
    if boundary:
        xs = [p[0] for p in boundary] + [boundary[0][0]]
        ys = [p[1] for p in boundary] + [boundary[0][1]]
        ax.plot(xs, ys, color="black", linewidth=1.5)
    for obstacle in outline.get("obstacles") or []:
        ax.fill([p[0] for p in obstacle], [p[1] for p in obstacle], color="0.6")


def write_figures(rows: Sequence[SessionRow], out: Path) -> list[Path]:
    """``trajectories.png`` (physical paths per condition over the room, resets marked)
    and ``distributions.png`` (BiPs and time per condition)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    out.mkdir(parents=True, exist_ok=True)
    conditions = [c for c in CONDITION_LABELS if any(r.condition == c for r in rows)]
    written = []

    fig = Figure(figsize=(5.0 * max(1, len(conditions)), 5.2), layout="constrained")
    axes = fig.subplots(1, max(1, len(conditions)), squeeze=False)[0]
    for ax, c in zip(axes, conditions, strict=False):
        rs = [r for r in rows if r.condition == c]
        outline = next((r.room_outline for r in rs if r.room_outline), {})
        _draw_room(ax, outline)
        for r in rs:
            ax.plot(r.path_P[0], r.path_P[1], color=_COLORS[c], linewidth=0.6, alpha=0.5)
            if r.resets_P:
                ax.scatter(
                    [p[0] for p in r.resets_P],
                    [p[1] for p in r.resets_P],
                    marker="x",
                    s=10,
                    color="black",
                    linewidths=0.6,
                    alpha=0.6,
                )
        bips = sum(int(r["bips"]) for r in rs)
        ax.set_title(
            f"{CONDITION_LABELS[c]} haptic guidance ({c}): {len(rs)} sessions, {bips} resets (x)",
            fontsize=9,
        )
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, frame P)")
        ax.set_ylabel("y (m, frame P)")
    fig.suptitle("Physical paths over the room")
    path = out / "trajectories.png"
    fig.savefig(path, dpi=110)
    written.append(path)

    fig = Figure(figsize=(9.0, 4.0), layout="constrained")
    ax_bips, ax_time = fig.subplots(1, 2)
    for ax, key, label in ((ax_bips, "bips", "BiPs per session"), (ax_time, "time_s", "Time (s)")):
        data = [_values([r for r in rows if r.condition == c], key) for c in conditions]
        if any(data):
            ax.boxplot(
                data,
                tick_labels=[CONDITION_LABELS[c] for c in conditions],
                widths=0.5,
                showfliers=False,
            )
        for k, (c, values) in enumerate(zip(conditions, data, strict=True), start=1):
            jitter = [k + 0.12 * math.sin(7.3 * i) for i in range(len(values))]
            ax.scatter(jitter, values, color=_COLORS[c], s=14, alpha=0.8, zorder=3)
        ax.set_ylabel(label)
        ax.set_title(label)
    limits = {r["time_limit_s"] for r in rows if r.values.get("time_limit_s")}
    for limit in sorted(limits):
        ax_time.axhline(
            limit, color="0.4", linestyle="--", linewidth=0.8, label=f"time limit {limit:.0f} s"
        )
    if limits:
        ax_time.legend(loc="lower right", fontsize=8)
    path = out / "distributions.png"
    fig.savefig(path, dpi=110)
    written.append(path)
    return written


def write_report(rows: Sequence[SessionRow], out: Path, *, figures: bool = True) -> list[Path]:
    """Write ``sessions.csv``/``.md`` and, with both conditions, ``table1.md``/``.csv``/
    ``.json`` and the figures. Returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"sessions.csv": sessions_csv(rows), "sessions.md": sessions_markdown(rows)}
    if both_conditions(rows):
        t = table_one(rows)
        files["table1.md"] = table_one_markdown(t)
        files["table1.csv"] = table_one_csv(t)
        files["table1.json"] = json.dumps(table_one_json(t), indent=2) + "\n"
    written = []
    for name, text in files.items():
        path = out / name
        path.write_text(text)
        written.append(path)
    if figures and rows:
        written += write_figures(rows, out)
    return written
