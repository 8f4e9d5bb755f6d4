"""Reading LeRobot datasets: opening with clear errors, columns, episodes, frames, fingerprints."""

import hashlib
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from torch import Tensor

from lerobot_orbit.datasets.hub import hub_error

log = logging.getLogger(__name__)
VIDEO_BACKEND = "pyav"  # explicit, so a missing system FFmpeg for torchcodec never hides real errors


def open_dataset(repo_id: str, root: str | Path | None = None, **kwargs) -> LeRobotDataset:
    """`LeRobotDataset(repo_id, root=...)` with errors that name the flag to fix.

    A local `root` must exist; without one the dataset comes from the hub, which fails fast
    offline with a message that names `--dataset.root`.
    """
    kwargs.setdefault("video_backend", VIDEO_BACKEND)
    if root is not None:
        root = Path(root)
        if not (root / "meta" / "info.json").is_file():
            raise FileNotFoundError(
                f"No LeRobot dataset at --dataset.root={root} (missing {root / 'meta' / 'info.json'}). "
                "Create one with lerobot-orbit-collect or point --dataset.root at an existing dataset."
            )
        return LeRobotDataset(repo_id, root=root, **kwargs)
    try:
        return LeRobotDataset(repo_id, **kwargs)
    except Exception as e:  # hub errors come in many types; all mean "not reachable here"
        raise hub_error("dataset", repo_id, "--dataset.root=/path/to/local/dataset") from e


def read_columns(dataset: LeRobotDataset, keys: Sequence[str]) -> dict[str, np.ndarray]:
    """Non-video columns as arrays (N, ...), without decoding any frame."""
    missing = [k for k in keys if k not in dataset.hf_dataset.column_names]
    if missing:
        raise KeyError(
            f"dataset {dataset.repo_id} has no column(s) {missing}; it has {dataset.hf_dataset.column_names}."
        )
    return {k: arrow_column(dataset.hf_dataset, k) for k in keys}


def arrow_column(hf_dataset, key: str) -> np.ndarray:
    """One column (N, ...) straight from the Arrow table (row by row, `datasets` takes minutes)."""
    import pyarrow as pa

    col = hf_dataset.data.column(key).combine_chunks()
    if isinstance(col, pa.ExtensionArray):
        col = col.storage
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        n = len(col)
        return col.flatten().to_numpy(zero_copy_only=False).reshape(n, -1)
    return col.to_numpy(zero_copy_only=False)


def episode_last_index(episode_index: np.ndarray) -> np.ndarray:
    """For each frame (N,), the global index of the last frame of its episode (frames sorted by index)."""
    n = len(episode_index)
    change = np.flatnonzero(np.diff(episode_index)) + 1
    ends = np.append(change, n) - 1
    starts = np.insert(change, 0, 0)
    last = np.empty(n, dtype=np.int64)
    for s, e in zip(starts, ends, strict=True):
        last[s : e + 1] = e
    return last


def iter_frames(
    dataset: LeRobotDataset, keys: Sequence[str], batch_size: int = 64
) -> Iterator[dict[str, Tensor]]:
    """Batches {key: (b, ...)} of the given keys for every frame in index order.

    State-like keys are read from the table; camera keys are decoded through the dataset.
    """
    video_keys = [k for k in keys if k in dataset.meta.camera_keys]
    table_keys = [k for k in keys if k not in video_keys]
    columns = read_columns(dataset, table_keys) if table_keys else {}
    n = dataset.num_frames
    for start in range(0, n, batch_size):
        stop = min(start + batch_size, n)
        batch = {k: torch.from_numpy(v[start:stop]) for k, v in columns.items()}
        if video_keys:
            items = [dataset[i] for i in range(start, stop)]
            batch.update({k: torch.stack([it[k] for it in items]) for k in video_keys})
        yield batch


def dataset_fingerprint(dataset: LeRobotDataset) -> dict[str, str]:
    """Provenance of a dataset: repo id, revision and a hash of its files on disk.

    The hash covers meta/ and data/ file contents and the names and sizes of video files, so a
    regenerated or edited dataset gets a new fingerprint.
    """
    root = Path(dataset.root)
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        h.update(rel.encode())
        if rel.startswith(("meta/", "data/")):
            h.update(path.read_bytes())
        else:
            h.update(str(path.stat().st_size).encode())
    revision = getattr(dataset, "revision", None)
    return {"repo_id": dataset.repo_id, "revision": str(revision), "contents_sha256": h.hexdigest()}
