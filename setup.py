"""What pyproject.toml cannot say: the repository's ``assets/`` folder ships in the wheel.

The participant page's files (``participant/web/``) are package data of
``participant``. Development keeps ``assets/`` at the repository root (the firmware's Makefile,
the docs and the tests use it there); a wheel carries the same tree as
``controller/assets/``, where :mod:`controller.core.assets` finds it with
``importlib.resources``. Every file under ``assets/`` is included (a glob,
not a list), except build output of the firmware.

It also compiles the pure core (``controller/core``) and the simulator's per-tick
modules (``controller/sim``) with mypyc when it can (docs/architecture.md, "Compiled
core"): a build with a C compiler gets C extensions beside the ``.py`` files; without a
compiler, without mypyc, or with ``AHG_PURE=1`` set at build time the package is pure
Python, with a one-line notice. ``controller/core/__init__.py`` and
``controller/sim/__init__.py`` decide at import time which of the two runs.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

from setuptools import find_packages, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
COMPILED_PACKAGES: dict[str, frozenset[str]] = {
    "controller/core": frozenset(
        {"__init__.py", "registry.py", "assets.py", "city.py", "city_cache.py"}
    ),
    "controller/sim": frozenset(
        {
            "__init__.py",
            "body.py",
            "noise.py",
            "emulated_robot.py",
            "robot_emulator.py",
            "track_sim.py",
            "record.py",
            "openrdw_paths.py",
            "pathfile.py",
        }
    ),
}
"""Each compiled package and the modules left pure in it. Core: ``registry`` (entry
points), ``assets``, ``city`` and ``city_cache`` (file and trimesh I/O at start-up).
``params`` is compiled: the tick reads about 200 ``Params`` fields, each a generic
attribute lookup from compiled code while the class was pure (its dataclasses have no
``slots=True``: a compiled class has no ``__dict__`` anyway, and a slots dataclass
rebuilt from a compiled class crashed the interpreter in a garbage collection).
Simulator: ``body`` (``runtime_checkable`` protocols: compiled, they are classes
``typing.runtime_checkable`` rejects at import), ``noise`` (``FastRandom`` subclasses
``random.Random``, a Python class over a C base, which a compiled class cannot extend;
see that module), the robot emulator and
its serial side (threads, ptys, the serial driver), ``track_sim`` (the bus), ``record``
(the recorder), ``openrdw_paths`` and ``pathfile`` (file parsing at start-up). Both are
built as one group (one shared library, ``controller_core__mypyc``), so the simulator's
calls into the core are native calls."""
STAMP_NAME = "_compiled.json"
BUILD_COMMANDS = {"build", "build_ext", "bdist_wheel", "editable_wheel", "install", "develop"}


def _notice(why: str) -> None:
    print(f"active-haptic-guidance: building the pure-Python core ({why})", file=sys.stderr)


def _compiled_sources() -> dict[str, list[Path]]:
    """Each compiled package's sources to compile, by package directory."""
    return {
        package: sorted(p for p in (HERE / package).glob("*.py") if p.name not in pure)
        for package, pure in COMPILED_PACKAGES.items()
    }


def _digests(sources: list[Path]) -> dict[str, str]:
    """Each source's SHA-256, taken when mypyc reads it: a source edited during the
    (minutes-long) build then fails the check and runs pure, as it should."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sources}


def _stamp(directory: Path, digests: dict[str, str]) -> None:
    """Write ``_compiled.json`` (each compiled source's SHA-256) into ``directory``."""
    (directory / STAMP_NAME).write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n")


COMPILED: dict[str, dict[str, str]] = {}
"""Each compiled package's source digests (:func:`_digests`), by package directory."""


def _ext_modules() -> list[Any]:
    if not BUILD_COMMANDS.intersection(sys.argv[1:]):
        return []  # metadata, egg_info, sdist: nothing to compile
    # An in-place stamp is left alone here: a build copies its extensions into the tree
    # only when all of them were built, and then writes the stamp anew (run() below).
    if os.environ.get("AHG_PURE", "") not in ("", "0"):
        _notice("AHG_PURE is set")
        return []
    try:
        from mypyc.build import mypycify
    except ImportError:
        _notice("mypyc is not installed")
        return []
    sources = _compiled_sources()
    digests = {package: _digests(paths) for package, paths in sources.items()}
    try:
        modules = mypycify(
            # The build's isolated environment has no numpy, trimesh or scipy, so a
            # ``type: ignore`` that the developer's mypy needs is unused here.
            ["--no-warn-unused-ignores"]
            + [str(p.relative_to(HERE)) for paths in sources.values() for p in paths],
            opt_level=os.environ.get("MYPYC_OPT_LEVEL", "3"),
            group_name="controller_core",
        )
    except (Exception, SystemExit) as error:  # mypyc could not translate (or type-check,
        # which exits): build pure
        _notice(f"mypyc failed: {type(error).__name__}")
        return []
    COMPILED.update(digests)
    return list(modules)


class OptionalBuildExt(build_ext):
    """``build_ext`` that falls back to the pure core when the C build fails (no compiler),
    and stamps the compiled sources only when every extension was built."""

    built = False

    def build_extensions(self) -> None:
        try:
            super().build_extensions()
        except Exception as error:
            first = (str(error).splitlines() or [""])[0]
            _notice(f"no working C compiler: {type(error).__name__}: {first[:60]}")
            for output in self.get_outputs():
                Path(output).unlink(missing_ok=True)
            return
        self.built = True

    def run(self) -> None:
        super().run()  # builds in build_lib, then copies into the source tree when in place
        if not self.built:
            return
        for package, digests in COMPILED.items():
            _stamp(Path(self.build_lib) / package, digests)
            if self.inplace:
                _stamp(HERE / package, digests)


setup(
    ext_modules=_ext_modules(),
    cmdclass={"build_ext": OptionalBuildExt},
    packages=[
        *find_packages(include=["controller*", "console*", "participant*"]),
        "controller.assets",
    ],
    package_dir={"controller.assets": "assets"},
    package_data={
        "controller": ["py.typed"],
        "console": ["py.typed"],
        "controller.assets": ["**/*"],
        # The participant page and its vendored three.js / IWER (participant/web/vendor/VENDOR.md).
        "participant": ["py.typed", "web/**/*"],
    },
    exclude_package_data={
        "controller.assets": [
            "**/__pycache__/*",
            "**/*.pyc",
            "firmware/**/build*/**",
            "firmware/harness/ahg_simavr",
        ]
    },
)
