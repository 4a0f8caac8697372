"""``ahg bench loop``'s pure helpers (the benchmark itself runs browsers: not a test)."""

from __future__ import annotations

import math

from controller.benches.loop import CLK_TCK, steal_s


def test_steal_is_the_eighth_value_of_the_cpu_line() -> None:
    stat = (
        "cpu  737453 311510 134380 243369 1091 0 2831 229555 0 0\n"
        "cpu0 368000 155000 67000 121000 500 0 1400 114000 0 0\n"
        "intr 123 0 0\n"
    )
    assert steal_s(stat) == 229555 / CLK_TCK


def test_no_steal_column_or_no_cpu_line_is_nan() -> None:
    assert math.isnan(steal_s("cpu  1 2 3 4 5 6 7\n"))  # kernels before 2.6.11
    assert math.isnan(steal_s("intr 1 2 3\n"))
    assert math.isnan(steal_s(""))
