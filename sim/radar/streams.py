"""Seeding the simulator's random streams cheaply: `generator_for(entropy)` is np.random.default_rng(entropy)
for a list of non-negative ints, the same generator state bit for bit, in a fifth of the time.

A frame seeds a few dozen generators (every radar and model has its own stream, sim.radar.simulate), and
numpy's SeedSequence spends most of its time in per-call overhead around a hash of a few 32-bit words (its
list coercion and `generate_state`). The hash itself is small: numpy's SeedSequence (after M. E. O'Neill's
seed_seq_fe) mixes the entropy words into a pool of four 32-bit words, and PCG64 takes four 64-bit words
drawn from that pool. `seed_words` computes those words in a small compiled kernel; PCG64 is then seeded
from them through numpy's ISeedSequence interface, so numpy's own code does the PCG64 seeding. Anything
other than non-negative ints goes to np.random.default_rng itself (its checks, its errors).
tests/sim/radar/test_radar_streams.py checks words and streams against numpy's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
from numpy.random.bit_generator import ISeedSequence
from numpy.typing import DTypeLike

_MASK = 0xFFFFFFFF
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875  # SeedSequence's constants (numpy/random/bit_generator.pyx)
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_POOL = 4  # SeedSequence's default pool size, 32-bit words
_XSHIFT = 16


def _entropy_words(entropy: Sequence[int]) -> list[int]:
    """The 32-bit words numpy makes of a list of non-negative ints: each int's words, least significant
    first, one word for 0."""
    words: list[int] = []
    for value in entropy:
        words.append(value & _MASK)
        value >>= 32
        while value:
            words.append(value & _MASK)
            value >>= 32
    return words


def seed_words(entropy: Sequence[int]) -> np.ndarray:
    """(4,) uint64: SeedSequence(entropy).generate_state(4, np.uint64) of non-negative ints entropy."""
    return _seed_words_kernel(np.array(_entropy_words(entropy), dtype=np.uint64))


@numba.njit(cache=True, nogil=True)
def _seed_words_kernel(words: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled; checked
    # 32-bit arithmetic in uint64 lanes, masked after every product and difference
    mask = np.uint64(_MASK)
    shift = np.uint64(_XSHIFT)
    hash_const = np.uint64(_INIT_A)
    pool = np.empty(_POOL, dtype=np.uint64)
    for i in range(_POOL):
        value = words[i] if i < len(words) else np.uint64(0)
        value ^= hash_const
        hash_const = (hash_const * np.uint64(_MULT_A)) & mask
        value = (value * hash_const) & mask
        pool[i] = value ^ (value >> shift)
    n_extra = max(len(words) - _POOL, 0)
    for step in range(_POOL * (_POOL - 1) + _POOL * n_extra):
        if step < _POOL * (_POOL - 1):  # every pool word into every other one
            src, k = step // (_POOL - 1), step % (_POOL - 1)
            dst = k + (1 if k >= src else 0)
            value = pool[src]
        else:  # the entropy beyond the pool into every pool word
            extra = step - _POOL * (_POOL - 1)
            value, dst = words[_POOL + extra // _POOL], extra % _POOL
        value ^= hash_const
        hash_const = (hash_const * np.uint64(_MULT_A)) & mask
        value = (value * hash_const) & mask
        value ^= value >> shift
        result = (np.uint64(_MIX_L) * pool[dst] - np.uint64(_MIX_R) * value) & mask
        pool[dst] = result ^ (result >> shift)
    out = np.zeros(4, dtype=np.uint64)
    hash_b = np.uint64(_INIT_B)
    for i in range(8):  # eight 32-bit words cycling through the pool, paired little-endian
        value = pool[i % _POOL] ^ hash_b
        hash_b = (hash_b * np.uint64(_MULT_B)) & mask
        value = (value * hash_b) & mask
        value ^= value >> shift
        out[i // 2] |= value << np.uint64(32 * (i % 2))
    return out


class _Words(ISeedSequence):
    """A seed sequence that hands PCG64 precomputed words (those of SeedSequence(entropy))."""

    def __init__(self, words: np.ndarray) -> None:
        self._words = words

    def generate_state(self, n_words: int, dtype: DTypeLike = np.uint32) -> np.ndarray:
        if n_words != 4 or np.dtype(dtype) != np.uint64:  # only what PCG64 asks for
            raise ValueError("precomputed seed words: PCG64's four uint64 words only")
        return self._words


def generator_for(entropy: Sequence[int]) -> np.random.Generator:
    """np.random.default_rng(list(entropy)), the same stream bit for bit, seeded without SeedSequence's
    overhead where every entry is a non-negative (Python or numpy) int. Such a generator has no
    SeedSequence behind it, so it cannot `spawn` (nothing here does)."""
    values = list(entropy)
    if not values or not all(isinstance(v, int | np.integer) and v >= 0 for v in values):
        return np.random.default_rng(values)
    words = _Words(seed_words([int(v) for v in values]))
    return np.random.Generator(np.random.PCG64(words))  # type: ignore[arg-type]  # an ISeedSequence
