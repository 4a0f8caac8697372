"""A seeded random source with fast Gaussian draws for the per-tick noise.

The simulator draws about seven normal variates per 90 Hz tick (walker speed
and sway, wheel slip, tracker noise). ``random.Random.gauss`` is pure Python
(~0.8 µs a draw); :class:`FastRandom` keeps everything else of
``random.Random`` and serves ``gauss`` from blocks of 4096 standard normals
drawn by numpy's PCG64 generator, itself seeded from this generator's own
state, so a seed still fixes every draw. The blocks live in its
:attr:`~FastRandom.normals` (:class:`controller.sim.normals.Normals`, compiled),
which the per-tick code draws from directly (:func:`controller.sim.normals.normals_of`).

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

from controller.sim.normals import BLOCK, Normals

__all__ = ["BLOCK", "FastRandom"]


class FastRandom(random.Random):
    """``random.Random`` whose :meth:`gauss` is a buffered numpy draw."""

    def __init__(self, seed: int | None = None) -> None:
        super().__init__(seed)
        self._numpy = np.random.Generator(np.random.PCG64(self.getrandbits(64)))
        self.normals = Normals(self._numpy)
        """The buffered standard normals ``gauss`` draws from."""

    def gauss(self, mu: float = 0.0, sigma: float = 1.0) -> float:
        return self.normals.gauss(mu, sigma)
