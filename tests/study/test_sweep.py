"""``ahg sweep``: grid parsing and its errors, the bootstrap ratio, and a tiny sweep end to end."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from controller.cli import main
from controller.study.sweep import (
    SweepError,
    bootstrap_ratio,
    load_grid,
    parse_seeds,
    summarize_cells,
    tasks_of,
)


def grid_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "grid.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_seed_ranges() -> None:
    assert parse_seeds("1-3,5,3") == (1, 2, 3, 5)
    assert parse_seeds("7") == (7,)
    for bad in ("", "a", "5-2", "1-"):
        with pytest.raises(SweepError, match="seeds"):
            parse_seeds(bad)


def test_a_grid_is_the_union_of_products(tmp_path: Path) -> None:
    path = grid_file(
        tmp_path,
        """
seeds = "1-4"
[fixed]
task = "navigate"
[[grid]]
room = ["lab-4x4", "lab-6x6"]
"participant.dog_attraction" = [0.0, 0.5]
[[grid]]
room = ["lab-4x4"]
reset_buffer_m = [0.6]
""",
    )
    grid = load_grid(path)
    assert len(grid.cells) == 5
    assert grid.seeds == (1, 2, 3, 4)
    assert grid.axes == ("room", "participant.dog_attraction", "reset_buffer_m")
    tasks = tasks_of(grid, (1, 2))
    assert len(tasks) == 5 * 2 * 2
    assert [t[1] for t in tasks[:10]] == ["haptics"] * 10  # the long ones first


def test_a_fixed_condition_runs_only_that_condition(tmp_path: Path) -> None:
    grid = load_grid(
        grid_file(tmp_path, '[fixed]\ncondition = "none"\n[grid]\nroom = ["lab-4x4"]\n')
    )
    assert {t[1] for t in tasks_of(grid, (1, 2, 3))} == {"none"}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[grid]\nwalking_speed = [1.0]\n", "'walking_speed' names no parameter"),
        ('[grid]\n"participant.speed" = [1.0]\n', "'participant.speed' names no participant"),
        ("[grid]\nreset_buffer_m = [-4.0]\n", "reset_buffer_m"),
        ('[grid]\ncondition = ["sometimes"]\n', "condition 'sometimes'"),
        ('[grid]\nroom = "lab-4x4"\n', "room must be a non-empty list"),
        ('[grids]\nroom = ["lab-4x4"]\n', "unknown top-level key"),
        ("[grid\n", "cannot read the grid"),
    ],
)
def test_grid_errors_are_one_line_and_name_the_key(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(SweepError, match=message) as info:
        load_grid(grid_file(tmp_path, text))
    assert "\n" not in str(info.value)
    assert str(tmp_path) in str(info.value)


def test_the_cli_reports_a_bad_key_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = grid_file(tmp_path, '[grid]\n"participant.nope" = [1]\n')
    assert main(["sweep", "--grid", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "participant.nope" in err


def test_the_shipped_grid_loads_and_spans_the_assumptions() -> None:
    grid = load_grid("participant")
    varied = {k for c in grid.cells for k, _ in c.values if k.startswith("participant.")}
    assert {
        "participant.hmd_speed_factor",
        "participant.behind_steer_fraction",
        "participant.tug_lag_steps",
        "participant.leader_speed_weight",
        "participant.dog_attraction",
        "participant.dog_body_radius_m",
    } <= varied
    assert {c.get("room") for c in grid.cells} == {"lab-4x4", "lab-6x6"}


def test_the_perception_grid_loads_and_spans_the_thresholds() -> None:
    grid = load_grid("perception")
    rates = {c.get("distract_baseline_deg_s") for c in grid.cells}
    assert {0.0, 3.0, 6.0, 20.0, 45.0} <= rates
    assert {c.get("curvature_radius_m") for c in grid.cells} == {None, 22.0, 11.6}
    assert {c.get("room") for c in grid.cells} == {"lab-4x4", "lab-6x6"}


def test_bootstrap_ratio() -> None:
    assert bootstrap_ratio([2, 2, 2], [4, 4, 4]) == (0.5, 0.5, 0.5)
    point, lo, hi = bootstrap_ratio([1, 2, 3, 4, 5, 6], [6, 6, 7, 7, 8, 8])
    assert point == pytest.approx(3.5 / 7.0)
    assert lo < point < hi
    assert bootstrap_ratio([1, 2], [0, 0])[0] == math.inf


def test_cells_summarise_their_sessions(tmp_path: Path) -> None:
    grid = load_grid(grid_file(tmp_path, '[grid]\nroom = ["lab-4x4"]\n'))
    base = {
        "completed": True,
        "completion_time_s": 100.0,
        "sim_time_s": 100.0,
        "min_distance_to_boundary_m": 0.2,
        "guidance_reset_within_3s_share": None,
        "follow_robot_behind_share": None,
        "robot_inside_room": None,
    }
    rows = [
        {**base, "cell": 0, "condition": "haptics", "seed": 1, "bips": 1},
        {**base, "cell": 0, "condition": "haptics", "seed": 2, "bips": 3},
        {**base, "cell": 0, "condition": "none", "seed": 1, "bips": 10},
        {**base, "cell": 0, "condition": "none", "seed": 2, "bips": 10},
    ]
    (cell,) = summarize_cells(grid, rows)
    assert cell["bips_ratio"] == pytest.approx(0.2)
    assert cell["bips_haptics_mean"] == 2 and cell["completed_none"] == 2


@pytest.mark.slow
def test_a_tiny_sweep_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = grid_file(
        tmp_path, '[grid]\nroom = ["lab-6x6"]\n"participant.dog_attraction" = [0.0, 0.5]\n'
    )
    out = tmp_path / "out"
    argv = ["sweep", "--grid", str(path), "--seeds", "1", "--out", str(out), "--workers", "2"]
    assert main([*argv, "--json", "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["cells"] == 2 and summary["seeds"] == [1]
    for name in ("sessions.csv", "cells.csv", "sweep.md", "heatmap.png", "summary.json"):
        assert (out / name).stat().st_size > 0
    with open(out / "sessions.csv", encoding="utf-8") as f:
        sessions = list(csv.DictReader(f))
    assert sorted((s["cell"], s["condition"]) for s in sessions) == [
        ("0", "haptics"),
        ("0", "none"),
        ("1", "haptics"),
        ("1", "none"),
    ]
    # The same seed in the none condition does not depend on the dog parameter.
    none = [s for s in sessions if s["condition"] == "none"]
    assert none[0]["bips"] == none[1]["bips"]
    assert (out / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_leash_and_dog_parameters_do_not_change_a_none_session() -> None:
    from controller.study.sweep import NONE_IRRELEVANT, PARTICIPANT_PREFIX, run_one

    base = run_one((0, "none", 2, (("room", "lab-6x6"),)))
    odd = tuple((PARTICIPANT_PREFIX + name, 0.123) for name in sorted(NONE_IRRELEVANT))
    other = run_one((1, "none", 2, (("room", "lab-6x6"), *odd)))
    for key in ("bips", "sim_time_s", "min_distance_to_boundary_m"):
        assert other[key] == base[key]


def test_guidance_and_robot_profile_keys_choose_presets_and_limits(tmp_path: Path) -> None:
    from controller.core.robots import GENERIC_DD_ROBOT
    from controller.study.sweep import cell_params

    grid = load_grid(
        grid_file(
            tmp_path,
            '[grid]\nguidance = ["paper", "predictive"]\nrobot_profile = ["generic-dd"]\n',
        )
    )
    assert len(grid.cells) == 2
    paper = cell_params(dict(grid.cells[0].values))
    assert paper.guidance_trigger == "distance" and paper.robot == "generic-dd"
    limits = dict(GENERIC_DD_ROBOT.defaults)
    assert paper.robot_max_speed_mps == limits["robot_max_speed_mps"] != 0.5
    # `robot = NAME` applies the profile's limits too; an explicit limit wins over both.
    assert cell_params({"robot": "generic-dd"}).robot_max_speed_mps == limits["robot_max_speed_mps"]
    explicit = cell_params({"robot_profile": "generic-dd", "robot_max_speed_mps": 0.9})
    assert explicit.robot_max_speed_mps == 0.9
    assert cell_params({}).robot_max_speed_mps == 0.5


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[grid]\nguidance = ["clever"]\n', "guidance 'clever': expected one of"),
        ('[grid]\nrobot_profile = ["roomba"]\n', "robot_profile 'roomba': expected one of"),
    ],
)
def test_an_unknown_preset_or_profile_is_named(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(SweepError, match=message) as info:
        load_grid(grid_file(tmp_path, text))
    assert "\n" not in str(info.value)


def test_cells_differing_in_guidance_share_their_none_sessions(tmp_path: Path) -> None:
    from controller.study.sweep import _run_key

    grid = load_grid(
        grid_file(
            tmp_path,
            '[grid]\nguidance = ["paper", "predictive"]\n'
            'robot_profile = ["elegoo-v4", "generic-dd"]\n',
        )
    )
    tasks = tasks_of(grid, (1,))
    none = {_run_key(t) for t in tasks if t[1] == "none"}
    haptics = {_run_key(t) for t in tasks if t[1] == "haptics"}
    assert len(none) == 1 and len(haptics) == 4
