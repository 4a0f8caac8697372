"""FastRandom's buffered normals and the per-tick code's direct draws (sim/normals.py)."""

import random

import numpy as np

from controller.sim.noise import BLOCK, FastRandom
from controller.sim.normals import Normals, normals_of


def test_gauss_and_direct_draws_share_one_stream_fixed_by_the_seed():
    a, b = FastRandom(7), FastRandom(7)
    # the draws numpy's PCG64 gives, seeded from the generator's own state
    seed = random.Random(7).getrandbits(64)
    expected = np.random.Generator(np.random.PCG64(seed)).standard_normal(2 * BLOCK).tolist()
    n = normals_of(b)
    assert n is b.normals
    got_a = [a.gauss(0.0, 1.0) for _ in range(BLOCK + 10)]  # across a block boundary
    got_b = [n.gauss(0.0, 1.0) if k % 2 else b.gauss(0.0, 1.0) for k in range(BLOCK + 10)]
    assert got_a == got_b == expected[: BLOCK + 10]
    assert a.gauss(1.5, 0.5) == 1.5 + 0.5 * expected[BLOCK + 10]


def test_any_other_random_draws_through_its_own_gauss():
    n = normals_of(random.Random(3))
    assert isinstance(n, Normals)
    reference = random.Random(3)
    assert [n.gauss(0.2, 2.0) for _ in range(5)] == [reference.gauss(0.2, 2.0) for _ in range(5)]
