"""Pure guidance logic: no asyncio, serial, MQTT or viser imports.

Compiled or pure (docs/architecture.md, "Compiled core"): a build with a C
compiler leaves mypyc extensions beside most of these modules and a stamp,
``_compiled.json``, with the SHA-256 of each source it compiled. The
extensions run only while every stamped source is unchanged; otherwise
(a source edited since the build, no stamp) or with ``AHG_PURE=1`` in the
environment the ``.py`` files run. :func:`build_info` says which, and why.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

_DIR = Path(__file__).resolve().parent
_STAMP_NAME = "_compiled.json"


def pure_reason(directory: Path = _DIR, pure_env: str | None = None) -> str:
    """Why the pure modules run in ``directory`` (``""``: the compiled ones may).

    ``pure_env`` is ``AHG_PURE`` (read from the environment when ``None``)."""
    if pure_env is None:
        pure_env = os.environ.get("AHG_PURE", "")
    if pure_env not in ("", "0"):
        return "AHG_PURE is set"
    try:
        stamped: dict[str, str] = json.loads((directory / _STAMP_NAME).read_text())
    except (OSError, ValueError):
        return f"not compiled (no {_STAMP_NAME})"
    for name, digest in sorted(stamped.items()):
        try:
            data = (directory / name).read_bytes()
        except OSError:
            return f"{name} is missing"
        if hashlib.sha256(data).hexdigest() != digest:
            return f"{name} changed since it was compiled (pip install -e . recompiles)"
    return ""


class _PureFinder(importlib.abc.MetaPathFinder):
    """Finds ``<package>.<name>`` as its ``.py`` file, past any extension beside it."""

    def __init__(self, package: str, directory: Path) -> None:
        self._prefix = package + "."
        self._dir = directory

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,
        target: ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        prefix = self._prefix
        if not fullname.startswith(prefix) or "." in fullname[len(prefix) :]:
            return None
        source = self._dir / (fullname[len(prefix) :] + ".py")
        if not source.is_file():
            return None
        return importlib.util.spec_from_file_location(fullname, source)


def run_pure_when(reason: str, package: str, directory: Path) -> None:
    """With a ``reason`` (:func:`pure_reason`), import ``package``'s modules (its
    ``directory``) from their ``.py`` files, past the extensions beside them.
    Called from the ``__init__`` of each compiled package (setup.py)."""
    if reason and (any(directory.glob("*.so")) or any(directory.glob("*.pyd"))):
        sys.meta_path.insert(0, _PureFinder(package, directory))


def is_compiled(module: ModuleType) -> bool:
    """Whether ``module`` was loaded from a C extension."""
    loader = getattr(module, "__loader__", None)
    return isinstance(loader, importlib.machinery.ExtensionFileLoader)


def group_pure_reason(
    core_dir: Path = _DIR, sim_dir: Path = _DIR.parent / "sim", pure_env: str | None = None
) -> str:
    """Why the core's ``.py`` files run: its own :func:`pure_reason`, or the
    simulator's. Both packages are one mypyc group (setup.py), and the simulator's
    value classes derive from the core's compiled ``values.Value``: a pure simulator
    beside a compiled core fails at import (an interpreted class cannot inherit from a
    compiled one), so an edited simulator source runs both pure."""
    own = pure_reason(core_dir, pure_env)
    if own:
        return own
    sim = pure_reason(sim_dir, pure_env)
    return f"the simulator runs pure: {sim}" if sim else ""


REASON = group_pure_reason()
"""Why this package's ``.py`` files run (``""``: the compiled modules do)."""
run_pure_when(REASON, __name__, _DIR)


def build_info() -> dict[str, object]:
    """``{"compiled": bool, "pure_reason": str}``: whether the step runs compiled code
    (checked on :mod:`controller.core.step` itself) and, if not, why."""
    from controller.core import step

    compiled = is_compiled(step)
    return {"compiled": compiled, "pure_reason": "" if compiled else REASON or "not compiled"}
