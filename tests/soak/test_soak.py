"""A short soak in CI: the whole live path for a minute with every fault once.

Asserts the rules (safety, recovery, recordings), not the timing figures: those
belong to the machine (the report prints them; docs/reliability.md has the long run).
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MINUTES = os.environ.get("AHG_SOAK_MINUTES", "1")


@pytest.mark.slow
@pytest.mark.mqtt
@pytest.mark.browser
def test_short_soak_with_every_fault(tmp_path):
    if shutil.which("mosquitto") is None and not Path("/usr/sbin/mosquitto").exists():
        message = "mosquitto is not installed (.ci/run installs it)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller",
            "soak",
            "--minutes",
            MINUTES,
            "--json",
            "--workdir",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=float(MINUTES) * 60 + 600,  # two controller start-ups on a loaded machine
        check=False,
    )
    assert result.stdout, result.stderr[-4000:]
    report = json.loads(result.stdout)
    summary = report["summary"]
    print(json.dumps(summary, indent=1))
    failed = [f for f in report["faults"] if not f["ok"]]
    assert not failed, failed
    assert set(summary["faults"]) == {
        "broker",
        "serial",
        "tracking",
        "malformed",
        "estop",
        "sigkill",
        "browsers",
    }
    assert summary["crashes"] == 0
    assert summary["drive_frames_while_stale_or_estop"] == 0, summary["drive_frames_by_window"]
    assert summary["watchdog_violations"] == 0, summary["motors_drive_age_max_s"]
    assert summary["recordings"] >= 2 and summary["recordings_unreadable"] == 0
    assert summary["harness_errors"] == []
    assert summary["rules_held"]
    # Each controller's RSS over time, on the faults' clock, for placing a growth.
    for instance in report["instances"]:
        assert instance["rss_mb_at"], instance
        assert all(mb > 0 for _, mb in instance["rss_mb_at"])
