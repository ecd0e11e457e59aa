"""Per-episode assignment of pool members to slots (Rotating Policy Training).

At the start of every episode in every env copy, each slot draws one member of its pool, uniformly, from the
scheduler's own generator. Draws happen in a fixed order (copies in increasing index, slots in agent order), so
the whole assignment sequence is a function of the seed and of which copies start episodes when.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt


class RotationScheduler:
    """Draws member indices for the slots of the copies that start an episode."""

    def __init__(self, pool_sizes: Sequence[int], seed: int) -> None:
        if not pool_sizes or any(int(p) < 1 for p in pool_sizes):
            raise ValueError(f"every slot needs a pool of at least one member, got sizes {list(pool_sizes)}")
        self.pool_sizes = np.array(pool_sizes, dtype=np.int64)
        self.rng = np.random.default_rng(seed)

    def draw(self, n_copies: int) -> npt.NDArray[np.int64]:
        """(n_copies, n_slots) member indices for ``n_copies`` new episodes, row = copy in increasing order."""
        if np.all(self.pool_sizes == 1):
            # Single-member pools need no randomness; drawing nothing keeps the generator's stream untouched.
            return np.zeros((n_copies, len(self.pool_sizes)), np.int64)
        return self.rng.integers(0, self.pool_sizes, size=(n_copies, len(self.pool_sizes)))

    def get_state(self) -> dict[str, object]:
        return {"pool_sizes": self.pool_sizes.tolist(), "bit_generator": self.rng.bit_generator.state}

    def set_state(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["bit_generator"]
