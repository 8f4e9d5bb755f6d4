"""What the orbit_wm policy reads from its training data: the latent cache (opened, checked
against the dataset, read per batch), the statistics its predictor is normalised by, and the
planner's window bank cut from the dataset's own columns (`planning.banks`)."""

import logging
from pathlib import Path

import torch
from torch import Tensor

from lerobot_orbit.datasets.reading import dataset_fingerprint
from lerobot_orbit.latents.cache import CacheMismatchError, LatentCache, describe_mismatch, load_cache
from lerobot_orbit.models.world_model import OrbitWorldModel
from lerobot_orbit.planning import banks
from lerobot_orbit.policies.orbit_wm import statistics

log = logging.getLogger(__name__)


def open_cache(path: str | None) -> LatentCache | None:
    """The latent cache for training; at inference (another machine, no cache) the encoder is used."""
    if not path:
        return None
    if not (Path(path) / "meta.json").is_file():
        log.warning("latent cache %s not found: latents will be computed by the encoder.", path)
        return None
    return load_cache(path)


def check_cache(cache: LatentCache, dataset_meta, encoder) -> None:
    """Refuse a cache built from another dataset or encoder: its indices would mean other frames."""
    expected = {"dataset": dataset_fingerprint(dataset_meta), "encoder": encoder.fingerprint()}
    if cache.fingerprint != expected:
        raise CacheMismatchError(
            f"--policy.latent_cache={cache.path} was built for a different input: "
            f"{describe_mismatch(expected, cache.fingerprint)}. Build one for this dataset with "
            "lerobot-orbit-encode."
        )


def training_latents(
    world: OrbitWorldModel, cache: LatentCache | None, batch: dict[str, Tensor]
) -> tuple[Tensor, Tensor, Tensor]:
    """Model input at t (z_t, and its velocity), embedded z_{t+Delta}, validity mask (B,)."""
    cfg, embed = world.config, world.predictor.embed
    if cache is not None:
        index = batch["index"].long().cpu()
        target, valid = cache.future_index(index, cfg.horizon_steps)
        prev = index - (cache.frame_index[index] > 0).long()
        rows = cache.rows(torch.cat([index, prev, target, target - 1])).to(world.device)  # one read
        z, z_prev, nxt, nxt_prev = embed(rows).chunk(4)
        return world.model_input(z, z_prev), world.model_input(nxt, nxt_prev), valid.to(world.device)
    # Frames per sample are t, t + Delta[, t - 1, t + Delta - 1] (observation_delta_indices).
    keys = world.encoder.input_keys
    frames = [world.encode({k: batch[k][:, i] for k in keys}) for i in range(batch[keys[0]].shape[1])]
    pad = batch.get(f"{keys[0]}_is_pad")
    now = frames[0]
    valid = torch.ones(now.shape[0], dtype=torch.bool, device=now.device) if pad is None else ~pad[:, 1]
    if cfg.velocity:
        return world.model_input(now, frames[2]), world.model_input(frames[1], frames[3]), valid
    return now, frames[1], valid


def statistics_and_bank(
    world: OrbitWorldModel, cache: LatentCache | None, stats: dict, dataset_meta, bank_shape: tuple
) -> tuple[tuple, Tensor | None]:
    """The predictor's statistics (latent mean, per-view window means and stds, latent std) and,
    for a multi-hop model with the dataset at hand, its window bank (N, span, A), cut from the same
    columns (`statistics.py`, `banks.cut_window_bank`); without the dataset's root the view
    statistics come from LeRobot's per-feature statistics."""
    cfg, action_dim = world.config, bank_shape[-1]
    latent_mean, latent_std = statistics.latent_stats(stats, world.encoder, cfg, cache)
    if dataset_meta is None or getattr(dataset_meta, "root", None) is None:
        views = statistics.view_stats_from_feature_stats(stats, cfg, action_dim)
        return (latent_mean, *views, latent_std), None
    cols, last = statistics.training_columns(dataset_meta)
    offsets = torch.tensor(cfg.window_offsets)
    means, stds = statistics.view_stats_from_windows(cols, last, cfg, offsets)
    bank = None
    if cfg.hops > 1:
        bank = banks.cut_window_bank(cols, last, bank_shape[0], bank_shape[1], cfg.orbit)
    return (latent_mean, means, stds, latent_std), bank
