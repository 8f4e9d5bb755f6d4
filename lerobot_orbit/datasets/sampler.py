"""LeRobot's `EpisodeAwareSampler` with its epoch's frame indices computed as one array.

LeRobot's sampler maps each shuffled position to a frame index one element at a time in Python
(`int(order[k])`, a `searchsorted` per index): about 1.3 ms per batch of 256, a tenth of a
lerobot-orbit-train step. `ArrayEpisodeAwareSampler` draws the same permutation (same seed, same
epoch, same resume offset) and maps the whole epoch in one vectorised pass, so every batch holds
the same indices in the same order (tests/test_sampler.py compares it with LeRobot's).
"""

from collections.abc import Iterator

import numpy as np
import torch
from lerobot.datasets import EpisodeAwareSampler


def frame_indices(positions: np.ndarray, starts: np.ndarray, cum_lengths: np.ndarray) -> np.ndarray:
    """Frame index of each logical position (positions (N,), per-episode starts and cumulative
    lengths (E,)): what `EpisodeAwareSampler._frame_index` gives, for all positions at once."""
    episode = np.searchsorted(cum_lengths, positions, side="right")
    before = np.concatenate([[0], cum_lengths])[episode]
    return starts[episode] + (positions - before)


# Positions mapped a pass: the epoch's mapping spread over its first batches' steps. Mapped whole,
# a 2.6M-frame epoch's first batch waited 0.7-1.0 s (20x the step) at every epoch boundary.
CHUNK = 16384


class ArrayEpisodeAwareSampler(EpisodeAwareSampler):
    def _iter_epoch(self, epoch: int, start: int) -> Iterator[int]:
        if self.shuffle:
            order = torch.randperm(self._num_frames, generator=self._epoch_generator(epoch))
            positions = order.numpy()[start:]
        else:
            positions = np.arange(start, self._num_frames)
        for i in range(0, len(positions), CHUNK):
            indices = frame_indices(positions[i : i + CHUNK], self._starts, self._cum_lengths).tolist()
            if self._absolute_to_relative is not None:
                indices = [self._absolute_to_relative[k] for k in indices]
            yield from indices
