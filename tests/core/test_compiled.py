"""The compiled core and simulator and the pure ones (docs/architecture.md, "Compiled core").

The two must give the same outputs, bit for bit: the same session is run in
this process and in a child with ``AHG_PURE=1``, and every tick's outputs are
hashed by their ``repr`` (a float's repr round-trips exactly).
"""

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import pytest

import controller.core
import controller.sim
from controller.core import group_pure_reason, pure_reason

SESSION = textwrap.dedent(
    """
    import hashlib, json
    import controller.core, controller.sim
    from controller.core.params import Params
    from controller.core.presets import apply_guidance
    from controller.sim.session import SessionConfig, SimSession

    digests = {}
    for guidance in ("paper", "predictive"):
        params = apply_guidance(Params(), guidance)
        session = SimSession(SessionConfig(params=params, seed=2, duration_s=20.0, users=2))
        h = hashlib.sha256()
        while not session.done:
            session.tick()
            for out in session.all_outputs:
                h.update(repr(out).encode())
        digests[guidance] = h.hexdigest()
    build = {"core": controller.core.build_info(), "sim": controller.sim.build_info()}
    print(json.dumps({"build": build, "digests": digests}))
    """
)


def _run(env_pure: bool) -> dict[str, object]:
    env = {k: v for k, v in os.environ.items() if k != "AHG_PURE"}
    if env_pure:
        env["AHG_PURE"] = "1"
    done = subprocess.run(
        [sys.executable, "-c", SESSION], env=env, capture_output=True, text=True, check=True
    )
    result: dict[str, object] = json.loads(done.stdout.splitlines()[-1])
    return result


@pytest.fixture(scope="module")
def pure() -> dict[str, object]:
    return _run(env_pure=True)


@pytest.mark.slow
def test_ahg_pure_forces_the_pure_modules(pure: dict[str, object]) -> None:
    forced = {"compiled": False, "pure_reason": "AHG_PURE is set"}
    assert pure["build"] == {"core": forced, "sim": forced}


@pytest.mark.slow
def test_compiled_and_pure_give_identical_outputs(pure: dict[str, object]) -> None:
    default = _run(env_pure=False)
    assert default["digests"] == pure["digests"], (default["build"], pure["build"])


def test_ci_runs_the_compiled_core() -> None:
    """.ci/run builds with a C compiler and sets ``AHG_EXPECT_COMPILED=1``: a pure core
    or simulator there is a broken build, not a fallback."""
    for info in (controller.core.build_info(), controller.sim.build_info()):
        if os.environ.get("AHG_PURE", "") not in ("", "0"):
            assert info == {"compiled": False, "pure_reason": "AHG_PURE is set"}
        elif os.environ.get("AHG_EXPECT_COMPILED"):
            assert info == {"compiled": True, "pure_reason": ""}
        else:
            assert info["compiled"] != bool(info["pure_reason"])


def test_the_simulator_runs_compiled_only_with_the_core() -> None:
    """Both are one mypyc group (setup.py): a compiled simulator calls the compiled core
    directly, so it must not run beside a pure core."""
    if controller.sim.build_info()["compiled"]:
        assert controller.core.build_info()["compiled"]


def test_an_edited_or_missing_source_runs_pure(tmp_path: Path) -> None:
    """The stamp's digests decide: a source changed since the build runs pure."""
    source = tmp_path / "step.py"
    source.write_text("x = 1\n")
    assert pure_reason(tmp_path, "") == "not compiled (no _compiled.json)"
    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    (tmp_path / "_compiled.json").write_text(json.dumps({"step.py": digest}))
    assert pure_reason(tmp_path, "") == ""
    assert pure_reason(tmp_path, "1") == "AHG_PURE is set"
    assert pure_reason(tmp_path, "0") == ""
    source.write_text("x = 2\n")
    assert pure_reason(tmp_path, "").startswith("step.py changed since it was compiled")
    source.unlink()
    assert pure_reason(tmp_path, "") == "step.py is missing"


def test_an_edited_simulator_source_runs_the_core_pure_too(tmp_path: Path) -> None:
    """The simulator's value classes derive from the core's compiled Value: a pure
    simulator beside a compiled core would fail at import, so its stale stamp runs
    both pure."""
    for name in ("core", "sim"):
        folder = tmp_path / name
        folder.mkdir()
        source = folder / "m.py"
        source.write_text("x = 1\n")
        digest = hashlib.sha256(source.read_bytes()).hexdigest()
        (folder / "_compiled.json").write_text(json.dumps({"m.py": digest}))
    core, sim = tmp_path / "core", tmp_path / "sim"
    assert group_pure_reason(core, sim, "") == ""
    (sim / "m.py").write_text("x = 2\n")
    assert group_pure_reason(core, sim, "").startswith(
        "the simulator runs pure: m.py changed since it was compiled"
    )
    (core / "m.py").write_text("x = 2\n")
    assert group_pure_reason(core, sim, "").startswith("m.py changed since it was compiled")
    assert group_pure_reason(core, sim, "1") == "AHG_PURE is set"


@pytest.mark.slow
@pytest.mark.parametrize("package", [controller.core, controller.sim], ids=["core", "sim"])
def test_every_module_imports_alone(package: ModuleType) -> None:
    """Each module on its own in a fresh interpreter: a compiled class that names a type from a
    module not yet imported crashes at import (the reason stages.py imports WheelMapping), and
    so does a compiled ``runtime_checkable`` protocol (why controller/sim/body.py is pure)."""
    directory = Path(package.__file__ or "").parent
    for source in sorted(directory.glob("*.py")):
        name = package.__name__ + ("" if source.stem == "__init__" else "." + source.stem)
        command = [sys.executable, "-c", f"import {name}"]
        done = subprocess.run(command, check=False, capture_output=True)
        assert done.returncode == 0, (name, done.returncode, done.stderr[-500:])
