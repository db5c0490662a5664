"""Explicit randomness: seeds of any integer type give the same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmuscle._random import as_generator, base_seed, labelled_seed, seed_of


@pytest.mark.parametrize("seed", [0, 7, 2**62 + 5])
def test_numpy_integer_seeds_are_the_seeds_themselves(seed):
    for same in (np.int64(seed), np.uint64(seed)):
        assert base_seed(same) == base_seed(seed) == seed and type(base_seed(same)) is int
        assert seed_of(same) == seed
        assert as_generator(same).integers(2**62) == as_generator(seed).integers(2**62)
        assert labelled_seed(base_seed(same), "a") == labelled_seed(seed, "a")


def test_a_generator_gives_one_draw_of_its_stream():
    want = int(np.random.default_rng(3).integers(2**62))
    assert base_seed(np.random.default_rng(3)) == want
    assert 0 <= base_seed(None) < 2**62


@pytest.mark.parametrize(
    ("bad", "error"),
    [(-1, ValueError), (np.int64(-2), ValueError), (True, TypeError), (1.5, TypeError)],
)
def test_base_seed_refuses_what_as_generator_refuses(bad, error):
    with pytest.raises(error):
        base_seed(bad)
