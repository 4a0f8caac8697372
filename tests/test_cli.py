"""The command line fails loudly and early: one-line errors for bad numbers, hosts and ports.

Numeric options are checked by the parser (in process). Bind and resolve
failures of the console commands run ``ahg`` as a subprocess, as a user
would, and check the exit status, the one line on stderr and that nothing
started (no console URL, no thread traceback).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import COMMANDS, build_parser, main
from controller.io.listen import ListenError, check_listen

ROOT = Path(__file__).resolve().parents[1]


# --- numeric options -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["demo", "--render-hz", "0"], "argument --render-hz: must be in (0, 30], got 0"),
        (["demo", "--render-hz", "31"], "argument --render-hz: must be in (0, 30], got 31"),
        (["replay", "x.mcap", "--render-hz", "-1"], "argument --render-hz: must be in (0, 30]"),
        (["console", "--local", "s", "--render-hz", "40"], "argument --render-hz: must be in"),
        (["console", "--local", "s", "--port", "65536"], "argument --port: must be a port"),
        (["console", "--local", "s", "--wait-s", "0"], "argument --wait-s: must be > 0, got 0"),
        (["robot-emulator", "--seconds", "0"], "argument --seconds: must be > 0, got 0"),
        (["sim", "--duration-s", "-5"], "argument --duration-s: must be > 0, got -5"),
        (["sim", "--duration-s", "nan"], "argument --duration-s: must be a finite number"),
        (["sim", "--seed", "-1"], "argument --seed: must be an integer >= 0, got -1"),
        (["sim", "--seed", "1.5"], "argument --seed: must be an integer, got '1.5'"),
        (["demo", "--seconds", "-1"], "argument --seconds: must be > 0, got -1"),
        (["demo", "--port", "70000"], "argument --port: must be a port in 0..65535, got 70000"),
        (["replay", "x.mcap", "--port", "-1"], "argument --port: must be a port in 0..65535"),
        (["demo", "--xr-port", "70000"], "argument --xr-port: must be a port in 0..65535"),
        (["run", "--config", "l.toml", "--console-port", "65536"], "argument --console-port"),
        (["run", "--config", "l.toml", "--rate-hz", "0"], "argument --rate-hz: must be > 0"),
        (["track-sim", "--rate-hz", "inf"], "argument --rate-hz: must be a finite number"),
        (["robot-emulator", "--baud", "0"], "argument --baud: must be an integer > 0, got 0"),
        (["robot-emulator", "--listen", "99999"], "argument --listen: must be a port"),
        (["robot-emulator", "--pose-hz", "-2"], "argument --pose-hz: must be >= 0, got -2"),
        (["study", "--out", "o", "--participants", "0"], "argument --participants: must be an"),
        (["report", "d", "--workers", "0"], "argument --workers: must be an integer > 0"),
        (["soak", "--minutes", "0"], "argument --minutes: must be > 0, got 0"),
        (["soak", "--faults-each", "-1"], "argument --faults-each: must be an integer >= 0"),
        (["bench", "core", "--timed-s", "0"], "argument --timed-s: must be > 0"),
        (["bench", "serial", "--rate-hz", "-90"], "argument --rate-hz: must be > 0"),
        (["bench", "study", "--participants", "-3"], "argument --participants"),
        (["bench", "loop", "--render-hz", "0"], "argument --render-hz: must be in (0, 30]"),
        (["bench", "openrdw", "--paths", "0"], "argument --paths: must be an integer > 0"),
        (["bench", "xr", "--seconds", "-1"], "argument --seconds: must be > 0, got -1"),
    ],
)
def test_bad_numbers_are_one_line_errors_from_the_parser(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert expected in err
    assert err.startswith(f"ahg {argv[0]}")


def test_unknown_command_and_no_command_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["bogus"], []):
        with pytest.raises(SystemExit) as stopped:
            main(argv)
        assert stopped.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("ahg: error:"), err


def test_the_help_listing_matches_each_command_module() -> None:
    """``ahg --help`` lists :data:`COMMANDS` without importing the modules; each
    module registers the same help line, so both parsers print the same help."""
    listed = build_parser(listing=True).format_help()
    assert build_parser().format_help() == listed
    assert all(name in listed for name in COMMANDS)


@pytest.mark.parametrize(
    "command",
    [[c] for c in COMMANDS]
    + [["bench", b] for b in ("core", "serial", "mqtt", "recorder", "study", "loop")],
)
def test_helps_are_plain_text(command: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main([*command, "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert "``" not in text
    if command[0] in ("sim", "demo"):
        flat = " ".join(text.split())
        from controller.sim.session import MAX_USERS

        for option, words in (
            ("--seed SEED", "fixes the simulated participant"),
            ("--redirector REDIRECTOR", "a registered redirector"),
            ("--resetter RESETTER", "a registered resetter"),
            ("--users USERS", f"users sharing the room, 1 to {MAX_USERS} "),
        ):
            assert f"{option} {words}" in flat, option


def _imported_by(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
        timeout=120,
    ).stdout.splitlines()[-1]
    return {m.split(".")[0] for m in json.loads(out)}


HEAVY = {"numpy", "scipy", "trimesh", "viser", "matplotlib", "dask", "mcap", "playwright"}


def test_help_and_parsing_import_no_heavy_module() -> None:
    """Start-up: ``ahg --help`` and parsing ``ahg sim``/``ahg demo`` arguments import none of
    the heavy packages (they come with the work, not with the parser)."""
    loaded = _imported_by(
        "from controller.cli import build_parser\n"
        "build_parser(listing=True)\n"
        "build_parser(only='sim').parse_args(['sim', '--duration-s', '1'])\n"
        "build_parser(only='demo').parse_args(['demo'])\n"
        "build_parser(only='replay').parse_args(['replay', 'x.mcap'])\n"
    )
    assert not (loaded & HEAVY), loaded & HEAVY


def test_a_sim_imports_no_console_recorder_or_cluster() -> None:
    loaded = _imported_by("from controller.cli import main\nmain(['sim', '--duration-s', '0.2'])")
    assert not (loaded & {"viser", "matplotlib", "dask", "mcap", "playwright", "aiomqtt"}), loaded


def test_a_sim_on_a_cached_city_imports_neither_trimesh_nor_scipy(tmp_path: Path) -> None:
    """Start-up (docs/architecture.md): the first load of the city fills the cache; the next
    session reads it, and plans its task route from the kept search, without trimesh
    (and the scipy it pulls in) or scipy's own graph and image modules."""
    code = (
        f"import os; os.environ['AHG_CACHE_DIR'] = {str(tmp_path)!r}\n"
        "from controller.cli import main\nmain(['sim', '--duration-s', '0.2'])"
    )
    first = _imported_by(code)
    assert "trimesh" in first  # a cold cache parses the mesh
    assert {p.name.split("-")[0] for p in tmp_path.iterdir()} == {"city", "route"}
    again = _imported_by(code)
    assert not (again & {"trimesh", "scipy"}), again & {"trimesh", "scipy"}


FAIL_FAST_HEAVY = {"scipy", "trimesh", "viser", "matplotlib", "dask", "mcap", "playwright"}


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "--host", "10.9.9.9"], r"console 10\.9\.9\.9:8080: cannot listen"),
        (
            ["run", "--config", "lab.toml", "--console-host", "10.9.9.9"],
            r"console 10\.9\.9\.9:8080: cannot listen",
        ),
        (["run", "--config", "lab-tiny.toml"], r"tiny\.toml: room 'tiny' is too small"),
        (["sim", "--room", "tiny.toml"], r"tiny\.toml: room 'tiny' is too small"),
        (["demo", "--room", "bow-tie.toml"], r"bow-tie\.toml: boundary: .*self-intersecting"),
        (["sim", "--users", "9"], r"--users: expected 1 to 4, got 9"),
        (["demo", "--users", "9"], r"--users: expected 1 to 4, got 9"),
    ],
)
def test_bad_input_fails_with_one_line_before_the_heavy_imports(
    tmp_path: Path, argv: list[str], message: str
) -> None:
    """Fail fast (``ahg bench startup`` times these): exit 2, one line naming what is
    wrong, and neither the console, the recorder, scipy nor trimesh imported yet."""
    from controller.benches.startup import _FILES, _LAB

    for name, text in _FILES.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "lab.toml").write_text(_LAB.format(room="lab-4x4"))
    (tmp_path / "lab-tiny.toml").write_text(_LAB.format(room="tiny.toml"))
    code = (
        "import sys, json\n"
        "from controller.cli import main\n"
        f"code = main({argv!r})\n"
        "print(json.dumps([code, sorted(sys.modules)]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
        check=False,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    exit_code, modules = json.loads(done.stdout.splitlines()[-1])
    assert exit_code == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert re.search(rf"^ahg {argv[0]}: error: .*{message}", lines[0]), lines[0]
    loaded = {m.split(".")[0] for m in modules}
    assert not (loaded & FAIL_FAST_HEAVY), loaded & FAIL_FAST_HEAVY


# --- listening: check_listen -----------------------------------------------------------------


def test_check_listen_moves_past_a_busy_port_or_refuses_it() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        assert check_listen("127.0.0.1", taken) > taken
        with pytest.raises(ListenError, match=rf"console 127\.0\.0\.1:{taken}: .*in use"):
            check_listen("127.0.0.1", taken, next_free=False)
    assert check_listen("127.0.0.1", 0) == 0


@pytest.mark.parametrize(
    ("host", "port", "message"),
    [
        ("127.0.0.1", 70000, r"console 127\.0\.0\.1:70000: the port must be an integer in"),
        ("10.9.9.9", 8080, r"console 10\.9\.9\.9:8080: cannot listen: this machine has no such"),
        ("no.such.host.invalid", 8080, r"console no\.such\.host\.invalid:8080: cannot resolve"),
    ],
)
def test_check_listen_names_host_and_port(host: str, port: int, message: str) -> None:
    with pytest.raises(ListenError, match=message):
        check_listen(host, port)


# --- listening: the commands -----------------------------------------------------------------


def _ahg(*args: str, cwd: Path, user: list[str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*(user or []), sys.executable, "-m", "controller", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        timeout=120,  # a hang is a failure, not a stuck suite
        check=False,
    )


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "s.mcap"
    assert main(["sim", "--duration-s", "1", "--record", str(path)]) == 0
    return path


def _bad_listen_cases(recording: Path, lab: Path) -> list[tuple[list[str], str]]:
    cases: list[tuple[list[str], str]] = []
    for host, where in (
        ("10.9.9.9", "console 10.9.9.9:0: cannot listen"),
        ("no.such.host.invalid", "console no.such.host.invalid:0: cannot resolve host"),
    ):
        cases += [
            (["demo", "--host", host, "--port", "0", "--seconds", "30"], where),
            (["replay", str(recording), "--host", host, "--port", "0", "--seconds", "30"], where),
            (["run", "--config", str(lab), "--console-host", host, "--console-port", "0"], where),
        ]
    cases.append(
        (
            ["demo", "--port", "0", "--xr-host", "10.9.9.9", "--seconds", "30"],
            "participant page 10.9.9.9:8090: cannot listen",
        )
    )
    return cases


@pytest.mark.slow
def test_bind_and_resolve_failures_exit_at_once_with_one_line(
    recording: Path, tmp_path: Path
) -> None:
    # The lab's broker does not exist: `ahg run` must fail on the console before connecting.
    lab = tmp_path / "lab.toml"
    lab.write_text('room = "lab-4x4"\n[mqtt]\nurl = "mqtt://127.0.0.1:1"\nroom = "t"\n')
    for argv, where in _bad_listen_cases(recording, lab):
        done = _ahg(*argv, cwd=tmp_path)
        assert done.returncode == 2, (argv, done.stderr)
        assert done.stderr.count("\n") == 1 and where in done.stderr, (argv, done.stderr)
        assert done.stderr.startswith(f"ahg {argv[0]}: error: ")
        assert "Console:" not in done.stdout and "Traceback" not in done.stderr


@pytest.mark.slow
@pytest.mark.skipif(
    os.geteuid() == 0 and shutil.which("setpriv") is None, reason="root, and no setpriv"
)
def test_a_privileged_port_as_a_normal_user_is_one_line(recording: Path) -> None:
    user = (
        ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"] if os.geteuid() == 0 else []
    )
    for argv in (
        ["demo", "--port", "1", "--seconds", "30"],
        ["replay", str(recording), "--port", "1", "--seconds", "30"],
    ):
        done = _ahg(*argv, cwd=Path("/"), user=user)
        assert done.returncode == 2, (argv, done.stderr)
        assert done.stderr == (
            f"ahg {argv[0]}: error: console 127.0.0.1:1: cannot listen: "
            "permission denied (ports below 1024 need privileges)\n"
        )
