"""Simulated participant, robot and tracking.

Compiled or pure as :mod:`controller.core` is (docs/architecture.md, "Compiled
core"; setup.py lists the modules left pure): the extensions beside these
modules run while every source in this package's ``_compiled.json`` is
unchanged, ``AHG_PURE`` is unset, and the core runs compiled too. The last
because both packages are one mypyc group: a compiled simulator calls the
compiled core's functions directly, not through the modules the core's own
check picked; and the other way round, a stale source here runs the core pure
as well (its value classes derive from the core's compiled ``values.Value``).
:func:`build_info` says which runs, and why.
"""

from __future__ import annotations

from pathlib import Path

from controller.core import REASON as CORE_REASON
from controller.core import is_compiled, pure_reason, run_pure_when

_DIR = Path(__file__).resolve().parent

REASON = pure_reason(_DIR) or (f"the core runs pure: {CORE_REASON}" if CORE_REASON else "")
# (An edited source here runs the core pure too: controller.core.group_pure_reason.)
"""Why this package's ``.py`` files run (``""``: the compiled modules do)."""
run_pure_when(REASON, __name__, _DIR)


def build_info() -> dict[str, object]:
    """``{"compiled": bool, "pure_reason": str}`` for the simulator, checked on
    :mod:`controller.sim.session` itself (as :func:`controller.core.build_info`)."""
    from controller.sim import session

    compiled = is_compiled(session)
    return {"compiled": compiled, "pure_reason": "" if compiled else REASON or "not compiled"}
