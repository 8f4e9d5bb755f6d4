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
    """Model input at t (z_t, and its velocity), embedded z_{t+Delta} and validity (B,); with
    `train_hops` H > 1 the targets of every hop, z_{t+k Delta} (B, H, D'), valid when the last
    is inside the episode."""
    cfg, embed = world.config, world.predictor.embed
    hops = cfg.train_hops
    if cache is not None:
        index = batch["index"].long().cpu()
        ends = [index]
        for k in range(1, hops + 1):
            end, valid = cache.future_index(index, k * cfg.horizon_steps)
            ends.append(end)
        prev = [ends[0] - (cache.frame_index[index] > 0).long()] + [e - 1 for e in ends[1:]]
        frames = list(embed(cache.rows(torch.cat(ends + prev)).to(world.device)).chunk(2 * (hops + 1)))
        valid = valid.to(world.device)
    else:
        # Frames per sample: t, each hop's end t + k Delta, then each one's previous frame
        # (observation_delta_indices).
        keys = world.encoder.input_keys
        frames = [world.encode({k: batch[k][:, i] for k in keys}) for i in range(batch[keys[0]].shape[1])]
        pad = batch.get(f"{keys[0]}_is_pad")
        n = frames[0].shape[0]
        valid = torch.ones(n, dtype=torch.bool, device=frames[0].device) if pad is None else ~pad[:, hops]
    now, ends = frames[0], frames[1 : hops + 1]
    if cfg.velocity:
        now = world.model_input(now, frames[hops + 1])
        ends = [world.model_input(e, p) for e, p in zip(ends, frames[hops + 2 :], strict=True)]
    target = ends[0] if hops == 1 else torch.stack(ends, dim=1)
    return now, target, valid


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
