"""Encode every frame of a dataset once into the latent cache."""

from collections.abc import Callable, Iterator
from contextlib import ExitStack, closing
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from torch import Tensor

from lerobot_orbit.datasets.reading import dataset_fingerprint, episode_last_index, iter_frames, read_columns
from lerobot_orbit.latents.cache import LatentCache, get_or_build
from lerobot_orbit.latents.encoders import FrozenEncoder
from lerobot_orbit.latents.pretrain import can_draw_frames, dataset_drawing, decoded_frames


def cache_fingerprint(dataset: LeRobotDataset, encoder: FrozenEncoder) -> dict[str, Any]:
    """Everything the latents depend on: dataset provenance and the encoder's own fingerprint."""
    return {"dataset": dataset_fingerprint(dataset), "encoder": encoder.fingerprint()}


# Decoded frames are kept beside the latent cache only up to this size (uint8 bytes).
KEEP_FRAMES_MAX_BYTES = 2 << 30


def frame_batches(
    dataset: LeRobotDataset, keys: tuple[str, ...], batch_size: int, frames_dir: str | Path | None
) -> Iterator[dict[str, Tensor]]:
    """Batches of the encoder's inputs in index order. A single camera is read from the decoded
    frames kept in `frames_dir` (decoded and kept there on first use, up to
    `KEEP_FRAMES_MAX_BYTES`), not decoded again; state keys beside it come from the table."""
    drawn = [k for k in keys if can_draw_frames(dataset, k)]
    if drawn:
        yield from drawn_frame_batches(dataset, keys, drawn[0], batch_size, frames_dir)
        return
    cameras = [k for k in keys if k in dataset.meta.camera_keys]
    size = dataset.num_frames * int(np.prod(dataset.meta.features[cameras[0]]["shape"])) if cameras else 0
    if frames_dir is None or len(cameras) != 1 or size > KEEP_FRAMES_MAX_BYTES:
        yield from iter_frames(dataset, keys, batch_size)
        return

    frames = decoded_frames(dataset, cameras[0], frames_dir)
    rest = [k for k in keys if k not in cameras]  # proprioception beside the camera
    table = read_columns(dataset, rest) if rest else {}
    for start in range(0, len(frames), batch_size):
        stop = start + batch_size
        batch = {cameras[0]: torch.as_tensor(np.asarray(frames[start:stop])).float() / 255.0}
        yield {**batch, **{k: torch.from_numpy(v[start:stop]) for k, v in table.items()}}


def drawn_frame_batches(
    dataset: LeRobotDataset,
    keys: tuple[str, ...],
    camera: str,
    batch_size: int,
    frames_dir: str | Path | None,
) -> Iterator[dict[str, Tensor]]:
    """Batches for a camera a state-only dataset does not store: its frames drawn from the
    recorded states by the environment's adapter (`core.adapters.FrameDrawing`; `decoded_frames`
    keeps them in `frames_dir` up to `KEEP_FRAMES_MAX_BYTES`; a larger dataset is drawn a batch at
    a time)."""
    rest = [k for k in keys if k != camera]
    table = read_columns(dataset, rest) if rest else {}
    with ExitStack() as stack:
        if frames_dir is not None and dataset.num_frames * 3 * 96 * 96 <= KEEP_FRAMES_MAX_BYTES:
            frames = decoded_frames(dataset, camera, frames_dir)
            draw = lambda start, stop: torch.as_tensor(np.asarray(frames[start:stop]))  # noqa: E731
        else:
            drawing = dataset_drawing(dataset, camera)
            cols = read_columns(dataset, list(drawing.columns))
            drawer = stack.enter_context(closing(drawing.open(96)))

            def draw(start, stop):
                rows = {k: v[start:stop] for k, v in cols.items()}
                return torch.from_numpy(drawer(rows)).permute(0, 3, 1, 2)

        for start in range(0, dataset.num_frames, batch_size):
            stop = min(start + batch_size, dataset.num_frames)
            batch = {camera: draw(start, stop).float() / 255.0}
            yield {**batch, **{k: torch.from_numpy(v[start:stop]) for k, v in table.items()}}


@torch.no_grad()
def encode_frames(
    dataset: LeRobotDataset,
    encoder: FrozenEncoder,
    batch_size: int = 64,
    progress: Callable[[int], None] | None = None,
    frames_dir: str | Path | None = None,
) -> Iterator[np.ndarray]:
    """Latents of every frame, one (n, D) float32 chunk per batch; `progress(n)` after each batch."""
    device = next(iter(encoder.buffers()), torch.empty(0)).device
    for batch in frame_batches(dataset, encoder.input_keys, batch_size, frames_dir):
        z = encoder({k: v.to(device) for k, v in batch.items()})
        yield z.float().cpu().numpy()
        if progress:
            progress(len(z))


def frame_table(dataset: LeRobotDataset) -> dict[str, np.ndarray]:
    cols = read_columns(dataset, ["episode_index", "frame_index"])
    ep = cols["episode_index"].astype(np.int64).reshape(-1)
    return {
        "episode_index": ep,
        "frame_index": cols["frame_index"].astype(np.int64).reshape(-1),
        "episode_last": episode_last_index(ep),
    }


def encode_dataset(
    dataset: LeRobotDataset,
    encoder: FrozenEncoder,
    cache_root: str | Path,
    batch_size: int = 64,
    progress: Callable[[int], None] | None = None,
    dtype: str = "float32",
) -> tuple[LatentCache, bool]:
    """The dataset's latent cache under `cache_root`, encoding only when no valid cache exists.

    Latents are streamed to disk batch by batch in `dtype` (float16 halves a ViT-H cache); a
    camera's decoded frames are kept under `cache_root` too, for the next encoder of the dataset."""
    fingerprint = cache_fingerprint(dataset, encoder)

    def build():
        return encode_frames(dataset, encoder, batch_size, progress, cache_root), frame_table(dataset)

    return get_or_build(cache_root, fingerprint, build, dtype)
