"""controller/core/mathfns.py binds the math functions themselves, not look-alikes."""

import math

from controller.core import mathfns


def test_the_bound_functions_are_maths_own():
    assert mathfns.hypot is math.hypot
    assert mathfns.atan2 is math.atan2
    assert mathfns.isfinite is math.isfinite
