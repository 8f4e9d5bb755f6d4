"""The array sampler yields exactly LeRobot's indices, in LeRobot's order."""

import numpy as np
import pytest
from lerobot.datasets import EpisodeAwareSampler

from lerobot_orbit.datasets.sampler import ArrayEpisodeAwareSampler


def pair(**kwargs):
    lengths = np.array([7, 1, 30, 12, 3, 25])
    to = np.cumsum(lengths)
    args = (list(to - lengths), list(to))
    return EpisodeAwareSampler(*args, **kwargs), ArrayEpisodeAwareSampler(*args, **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"shuffle": True, "seed": 3},
        {"shuffle": False},
        {"shuffle": True, "seed": 0, "drop_n_first_frames": 1, "drop_n_last_frames": 2},
        {"shuffle": True, "seed": 5, "episode_indices_to_use": [0, 2, 5]},
    ],
)
def test_same_indices_over_epochs(kwargs):
    stock, array = pair(**kwargs)
    for _ in range(3):  # each iteration is the next epoch
        expected = list(stock)
        assert list(array) == expected
        assert len(expected) == len(stock)


def test_same_indices_on_resume_and_relative_map():
    relative = {i: 1000 + i for i in range(78)}
    stock, array = pair(shuffle=True, seed=9, absolute_to_relative_idx=relative)
    for s in (stock, array):
        s.load_state_dict({"epoch": 4, "start_index": 17})
    expected = list(stock)
    assert len(expected) == len(stock) - 17 and min(expected) >= 1000
    assert list(array) == expected
    assert all(type(i) is int for i in list(array)[:5])


def test_training_loop_uses_it():
    import lerobot.scripts.lerobot_train as lerobot_train

    from lerobot_orbit.integration import install_array_sampler

    original = lerobot_train.EpisodeAwareSampler
    try:
        install_array_sampler()
        assert lerobot_train.EpisodeAwareSampler is ArrayEpisodeAwareSampler
    finally:
        lerobot_train.EpisodeAwareSampler = original
