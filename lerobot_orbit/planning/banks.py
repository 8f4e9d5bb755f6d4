"""What the planner samples from, cut from the training dataset's columns: the window bank,
planning-length action windows written relative to their start state (the data-manifold sampler
re-anchors them at the current state).

A plain function on numpy columns ({key: (N, ...)} as `datasets.reading.read_columns` gives); the
policy keeps the result in a buffer, so a checkpoint carries it.
"""

import numpy as np
import torch
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor

from lerobot_orbit.core.config import OrbitConfig
from lerobot_orbit.core.views import from_view, to_view
from lerobot_orbit.datasets.reading import sample_anchors


@torch.no_grad()
def cut_window_bank(cols: dict, last: np.ndarray, size: int, span: int, orbit: OrbitConfig) -> Tensor:
    """Up to `size` windows (N, span, A) of `span` steps from whole episodes, rel to their start.

    A multi-hop plan spans hops x Delta, longer than any training sample, so the bank is cut
    from the dataset's own action sequences rather than remembered from training batches.
    `orbit` says how the actions are stored and which dims stay absolute.
    """
    anchors = sample_anchors(last, span - 1, size, seed=1)
    actions = torch.from_numpy(cols[ACTION]).float()
    windows = actions[torch.from_numpy(anchors)[:, None] + torch.arange(span)[None]]
    state = torch.from_numpy(cols[OBS_STATE][anchors]).float()
    if orbit.stored == "rel":
        windows = from_view(windows, state, "rel", orbit.exclude_dims, orbit.action_to_state)
    return to_view(windows, state, "rel", orbit.exclude_dims, orbit.action_to_state)
