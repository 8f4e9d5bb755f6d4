"""The statistics an orbit_wm predictor is normalised by: latent mean and std, and the mean and
std of every action view's windows.

With the dataset at hand (training), the view statistics come from its windows through
`view_statistics`, the function the offline protocol uses; without it, from LeRobot's
per-feature statistics (the rel mean is exact by linearity, its scale the action std).
"""

import logging

import numpy as np
import torch
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor

from lerobot_orbit.core.views import VIEWS, anchor_state, from_view
from lerobot_orbit.datasets.reading import episode_last_index, open_dataset, read_columns, sample_anchors
from lerobot_orbit.models.predictor import view_statistics

log = logging.getLogger(__name__)


def model_views(config) -> list[str]:
    """The notations the predictor has statistics (and a token) for: abs and rel, the trained
    views (`--orbit.views`, K >= 2 allowed) and the planner's notation, in that order."""
    return list(dict.fromkeys([*VIEWS, *config.orbit.views, config.planner.notation]))


def training_columns(dataset_meta) -> tuple[dict, np.ndarray]:
    """The action, state and episode columns of the dataset, and each row's episode's last index."""
    ds = open_dataset(dataset_meta.repo_id, dataset_meta.root)
    cols = read_columns(ds, [ACTION, OBS_STATE, "episode_index"])
    return cols, episode_last_index(cols["episode_index"].reshape(-1))


def view_stats_from_windows(
    cols: dict, last: np.ndarray, config, window_offsets: Tensor, max_windows: int = 50_000
) -> tuple[dict, dict]:
    """Per-view window mean and std from up to `max_windows` training windows of the columns."""
    orbit = config.orbit
    anchors = sample_anchors(last, config.horizon_steps, max_windows, seed=0)
    actions = torch.from_numpy(cols[ACTION]).float()
    windows = actions[torch.from_numpy(anchors)[:, None] + window_offsets[None]]
    state = torch.from_numpy(cols[OBS_STATE][anchors]).float()
    if orbit.stored != "abs":
        windows = from_view(windows, state, orbit.stored, orbit.exclude_dims, orbit.action_to_state)
    return view_statistics(
        windows,
        state,
        model_views(config),
        exclude_dims=orbit.exclude_dims,
        action_to_state=orbit.action_to_state,
    )


def view_stats_from_feature_stats(stats: dict, config, action_dim: int) -> tuple[dict, dict]:
    """abs and rel window mean and std from LeRobot's per-feature statistics alone."""
    orbit = config.orbit
    if set(model_views(config)) - {"abs", "rel"} or orbit.stored not in ("abs", "rel"):
        raise ValueError(
            f"views {model_views(config)} need statistics from the dataset's windows; pass a "
            "dataset with a local root (LeRobot's per-feature statistics cover abs and rel only)."
        )
    a_mean = torch.as_tensor(stats[ACTION]["mean"]).float()
    a_std = torch.as_tensor(stats[ACTION]["std"]).float()
    s_mean = anchor_state(
        torch.as_tensor(stats[OBS_STATE]["mean"]).float()[None], action_dim, orbit.action_to_state
    )[0]
    mask = torch.tensor([d not in orbit.exclude_dims for d in range(action_dim)]).float()
    abs_mean = a_mean if orbit.stored == "abs" else a_mean + mask * s_mean
    return {"abs": abs_mean, "rel": abs_mean - mask * s_mean}, {"abs": a_std, "rel": a_std}


def latent_stats(stats: dict, encoder, config, cache) -> tuple[Tensor, Tensor]:
    """Mean and std (D,) of the raw latents over the training data."""
    if cache is not None:
        return cache.mean, cache.std
    if not config.encoder.reads_frames:  # affine encoder: mean and std map through exactly
        frames = {k: torch.as_tensor(stats[k]["mean"]).float()[None] for k in encoder.input_keys}
        std = torch.cat([torch.as_tensor(stats[k]["std"]).float() for k in encoder.input_keys])
        return encoder(frames)[0], std / encoder.SCALE
    log.warning("No latent cache: latents are not centred (pass --policy.latent_cache for centring).")
    return torch.zeros(encoder.latent_dim), torch.ones(encoder.latent_dim)
