"""``math`` functions the per-tick code calls, bound once as module constants.

mypyc compiles ``math.sqrt``, ``math.sin``, ``math.cos`` and the like to C, but not
``math.hypot``, ``math.atan2`` or ``math.isfinite``. Compiled, each call of one of those
through ``math.`` looks the function up on the ``math`` module by name. A ``Final``
module attribute is read natively, also from the other compiled modules that import it:
about 280 instructions less a call (callgrind, session 7), and the tick makes about 165
such calls (docs/architecture.md, "Compiled core"). They are the very same functions, so
results are unchanged to the bit.
"""

from __future__ import annotations

import math
from typing import Final

__all__ = ["atan2", "hypot", "isfinite"]

hypot: Final = math.hypot
atan2: Final = math.atan2
isfinite: Final = math.isfinite
