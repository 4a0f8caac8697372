"""The wheel is what a lab installs: it carries the assets and runs from any directory.

Builds the wheel from this checkout, installs it (no dependencies: they are
this environment's) into a fresh target folder, and runs its ``ahg`` script
from an empty directory, so neither the checkout nor the working directory
can supply a file the wheel lacks.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the wheel file, the folder it is installed in)."""
    base = tmp_path_factory.mktemp("wheel")
    # A copy of the checkout, so the build neither writes into it (build/, *.egg-info)
    # nor picks up a stale build/ left there.
    source = base / "source"
    shutil.copytree(
        ROOT,
        source,
        ignore=shutil.ignore_patterns(
            ".git",
            ".venv",
            "build",
            "dist",
            "*.egg-info",
            "__pycache__",
            ".*_cache",
            "artifacts",
            ".hypothesis",
            ".fuzz",
            "out",
        ),
    )
    dist = base / "dist"
    # A pure build (AHG_PURE=1): this checks what the wheel carries and that it runs from
    # anywhere. Compiling it again took 208 s of a loaded CI run; the compiled core is
    # built by the same setup.py for the editable install the suite runs on, and
    # tests/core/test_compiled.py checks it there.
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(source), "-w", str(dist)],
        check=True,
        timeout=600,
        env=dict(os.environ, AHG_PURE="1"),
    )
    (wheel,) = dist.glob("*.whl")
    target = base / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), wheel],
        check=True,
        timeout=600,
    )
    return wheel, target


def _run_installed(target: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(target))
    return subprocess.run(
        [str(target / "bin" / "ahg"), *args],
        check=False,
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_wheel_holds_the_assets_and_type_markers(installed: tuple[Path, Path]) -> None:
    wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for tracked in subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "assets"], capture_output=True, text=True, check=True
    ).stdout.split():
        assert "controller/" + tracked in names, tracked
    for tracked in subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "participant/web"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split():
        assert tracked in names, tracked
    assert {"controller/py.typed", "console/py.typed", "participant/py.typed"} <= names
    # Firmware build output is not package data.
    assert not [n for n in names if "/build-uno" in n or n.endswith("harness/ahg_simavr")]


def test_installed_ahg_runs_from_an_empty_directory(
    installed: tuple[Path, Path], tmp_path: Path
) -> None:
    _, target = installed
    helped = _run_installed(target, tmp_path, "--help")
    assert helped.returncode == 0, helped.stderr
    assert "sim" in helped.stdout

    done = _run_installed(target, tmp_path, "sim", "--duration-s", "1", "--json")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["room"] == "lab-4x4"
    assert result["sim_time_s"] == pytest.approx(1.0, abs=0.05)

    # The modules that ran are the installed ones, not this checkout's.
    where = subprocess.run(
        [
            sys.executable,
            "-c",
            "import controller, controller.core.assets as a; print(controller.__file__); "
            "print(a.ASSETS_DIR)",
        ],
        cwd=tmp_path,
        env=dict(os.environ, PYTHONPATH=str(target)),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert all(Path(p).is_relative_to(target) for p in where), where
    assert list(tmp_path.iterdir()) == []
