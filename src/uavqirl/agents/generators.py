"""The run's random generators: seeding one from a seed, and rebuilding one from a saved state.

`run_generator` is ``np.random.default_rng(np.random.SeedSequence(seed))`` with the seed
sequence's hashing remembered per seed; `generator_from_state` rebuilds a generator from its
``bit_generator.state`` (policy files, resumed training).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

__all__ = ["generator_from_state", "run_generator"]


class _SeedWords(np.random.bit_generator.ISeedSequence):
    """The words ``SeedSequence(seed).generate_state(4, uint64)`` gives, remembered.

    That is what `numpy.random.PCG64` asks its seed sequence for (and nothing else).
    """

    def __init__(self, words: NDArray[Any]) -> None:
        self.words = words

    def generate_state(self, n_words: int, dtype: Any = np.uint32) -> NDArray[Any]:
        if n_words != 4 or np.dtype(dtype) != np.uint64:  # not PCG64's request
            raise ValueError("only PCG64's seeding (4 words of uint64) is remembered")
        return self.words.copy()


_SEED_WORDS: dict[int, NDArray[Any]] = {}


def run_generator(seed: int) -> np.random.Generator:
    """The run's generator: ``np.random.default_rng(np.random.SeedSequence(seed))``, bitwise.

    The same state and the same stream, with the seed sequence's hashing done once per seed in
    this process. A sweep starts thousands of runs with the same few seeds, and the hashing
    costs a short run more than the rest of its set-up.
    """
    words: NDArray[Any] | None = _SEED_WORDS.get(seed)
    if words is None:
        words = np.random.SeedSequence(seed).generate_state(4, np.uint64)
        if len(_SEED_WORDS) < 1 << 16:
            _SEED_WORDS[seed] = words
    # PCG64 takes any ISeedSequence (NumPy's stubs name SeedSequence alone)
    return np.random.Generator(np.random.PCG64(cast(Any, _SeedWords(words))))


_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937")


def generator_from_state(state: Mapping[str, Any]) -> np.random.Generator:
    """A new Generator whose bit generator has the given ``bit_generator.state``."""
    name = state.get("bit_generator") if isinstance(state, Mapping) else None
    if name not in _BIT_GENERATORS:
        raise ValueError(f"generator state: bit_generator {name!r} is not one of "
                         + ", ".join(_BIT_GENERATORS))
    bit_gen = getattr(np.random, str(name))()
    bit_gen.state = dict(state)
    return np.random.Generator(bit_gen)
