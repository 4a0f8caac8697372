"""A seeded random source with fast Gaussian draws for the per-tick noise.

The simulator draws about seven normal variates per 90 Hz tick (walker speed
and sway, wheel slip, tracker noise). ``random.Random.gauss`` is pure Python
(~0.8 µs a draw); :class:`FastRandom` keeps everything else of
``random.Random`` and serves ``gauss`` from blocks of 4096 standard normals
drawn by numpy's PCG64 generator, itself seeded from this generator's own
state, so a seed still fixes every draw.

This module stays pure Python when the simulator is compiled (setup.py):
``random.Random`` is a Python class over the C type ``_random.Random``, whose
generator state lives in that C type's object layout. mypyc would make
:class:`FastRandom` a native class with a layout of its own, without that state,
and ``random.Random.__init__`` seeding it writes past the object: the
interpreter crashes (SIGSEGV) at the first ``FastRandom(seed)`` (checked with
mypy 2.4 / mypyc, CPython 3.11).
"""

from __future__ import annotations

import random

import numpy as np

__all__ = ["FastRandom"]

BLOCK = 4096


class FastRandom(random.Random):
    """``random.Random`` whose :meth:`gauss` is a buffered numpy draw."""

    def __init__(self, seed: int | None = None) -> None:
        super().__init__(seed)
        self._normals: list[float] = []
        self._next = 0
        self._numpy = np.random.Generator(np.random.PCG64(self.getrandbits(64)))

    def gauss(self, mu: float = 0.0, sigma: float = 1.0) -> float:
        i = self._next
        normals = self._normals
        if i >= len(normals):
            normals = self._normals = self._numpy.standard_normal(BLOCK).tolist()
            i = 0
        self._next = i + 1
        return mu + sigma * normals[i]
