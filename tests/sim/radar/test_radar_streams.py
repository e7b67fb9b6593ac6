"""The cheap seeding of the random streams (sim.radar.streams) against numpy's own SeedSequence and
default_rng: the same seed words and the same draws, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from sim.radar.streams import generator_for, seed_words

ENTROPIES = [
    [0],  # one word: the pool is padded with the hash of zeros
    [7, 3],
    [0, 0, 0],
    [0, 5, 101, 2],  # the Simulator's [seed, frame, sensor, stream]
    [12345, 999, 105, 4],
    [1, 2, 3, 4, 5, 6],  # beyond the pool: the extra words are mixed into every pool word
    [2**32 - 1, 2**32, 2**40 + 17],  # ints of two words
    [2**64 + 3, 0, 1],  # an int of three words
]


@pytest.mark.parametrize("entropy", ENTROPIES)
def test_seed_words_are_numpys(entropy: list[int]) -> None:
    expected = np.random.SeedSequence(entropy).generate_state(4, np.uint64)
    words = seed_words(entropy)
    assert words.dtype == np.uint64
    np.testing.assert_array_equal(words, expected)


def test_seed_words_on_random_entropy() -> None:
    rs = np.random.default_rng(4)
    for trial in range(300):
        n = int(rs.integers(1, 8))
        high = 2**40 if trial % 3 == 0 else 2**31
        entropy = [int(x) for x in rs.integers(0, high, n)]
        expected = np.random.SeedSequence(entropy).generate_state(4, np.uint64)
        np.testing.assert_array_equal(seed_words(entropy), expected, err_msg=str(entropy))


@pytest.mark.parametrize("entropy", ENTROPIES)
def test_generator_draws_as_default_rng(entropy: list[int]) -> None:
    ours, numpys = generator_for(entropy), np.random.default_rng(entropy)
    assert ours.bit_generator.state == numpys.bit_generator.state
    np.testing.assert_array_equal(ours.random(5), numpys.random(5))
    np.testing.assert_array_equal(ours.standard_normal(7), numpys.standard_normal(7))
    np.testing.assert_array_equal(ours.integers(0, 1000, 9), numpys.integers(0, 1000, 9))
    assert ours.poisson(3.5) == numpys.poisson(3.5)


def test_numpy_integers_seed_as_python_ints() -> None:
    entropy: list[int] = [np.int64(3), np.uint32(8), 101, np.int32(2)]  # type: ignore[list-item]
    expected = np.random.default_rng([3, 8, 101, 2]).random(4)
    np.testing.assert_array_equal(generator_for(entropy).random(4), expected)


def test_what_numpy_refuses_is_refused() -> None:
    with pytest.raises(ValueError, match="negative"):
        generator_for([0, -1, 2])
    with pytest.raises(TypeError):
        generator_for([0, 1.5])  # type: ignore[list-item]
