"""Standard normal draws served from blocks, natively when the simulator is compiled.

:class:`~controller.sim.noise.FastRandom` (pure Python: see that module) keeps
its blocks of standard normals in a :class:`Normals`, and its ``gauss`` reads
from it. The per-tick code (participant sway and speed noise, wheel slip,
tracker noise) calls :func:`normals_of`'s ``gauss`` instead of ``rng.gauss``: compiled,
a ``FastRandom.gauss`` call runs as interpreted Python (about 3 k instructions a
draw, seven draws a tick), a ``Normals.gauss`` call is a native one. Both read
the same buffer in the same order, so a seed still fixes every draw.
"""

from __future__ import annotations

import random
from typing import Any, Final

__all__ = ["BLOCK", "Normals", "normals_of"]

BLOCK: Final = 4096
"""Standard normals drawn at a time."""


class Normals:
    """Standard normals drawn ``BLOCK`` at a time from a numpy ``Generator``; or,
    with ``fallback`` (an ``rng`` that is not a ``FastRandom``), its own ``gauss``."""

    def __init__(self, generator: Any, fallback: random.Random | None = None) -> None:
        self._generator = generator
        self._fallback = fallback
        self._normals: list[float] = []
        self._next = 0

    def gauss(self, mu: float = 0.0, sigma: float = 1.0) -> float:
        """A normal variate: ``mu + sigma * z`` for the next standard normal ``z``."""
        fallback = self._fallback
        if fallback is not None:
            return fallback.gauss(mu, sigma)
        i = self._next
        normals = self._normals
        if i >= len(normals):
            normals = self._normals = self._generator.standard_normal(BLOCK).tolist()
            i = 0
        self._next = i + 1
        return mu + sigma * normals[i]


def normals_of(rng: random.Random) -> Normals:
    """``rng``'s normal draws: a ``FastRandom``'s own :class:`Normals`, otherwise one
    that calls ``rng.gauss``."""
    normals = getattr(rng, "normals", None)
    if isinstance(normals, Normals):
        return normals
    return Normals(None, rng)
