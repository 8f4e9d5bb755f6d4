"""Reading LeRobot datasets: opening with clear errors, columns, episodes, frames, fingerprints."""

import hashlib
import json
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from torch import Tensor

from lerobot_orbit.core.errors import DamagedInputError, first_line
from lerobot_orbit.datasets.hub import hub_error

log = logging.getLogger(__name__)
VIDEO_BACKEND = "pyav"  # explicit, so a missing system FFmpeg for torchcodec never hides real errors


def open_dataset(
    repo_id: str, root: str | Path | None = None, videos: bool = False, **kwargs
) -> LeRobotDataset:
    """`LeRobotDataset(repo_id, root=...)` with errors that name the flag or the file to fix.

    A local `root` must exist and pass `check_dataset_files` (its videos too when `videos`, for
    readers that decode frames); without one the dataset comes from the hub, which fails fast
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
        check_dataset_files(root, videos=videos)
        try:
            return LeRobotDataset(repo_id, root=root, **kwargs)
        except Exception as e:  # the files passed their checks; say what LeRobot could not read
            raise DamagedInputError(
                root, f"LeRobot cannot open this dataset ({first_line(e)})", RECOLLECT
            ) from e
    try:
        return LeRobotDataset(repo_id, **kwargs)
    except Exception as e:  # hub errors come in many types; all mean "not reachable here"
        raise hub_error("dataset", repo_id, "--dataset.root=/path/to/local/dataset") from e


RECOLLECT = (
    "The dataset is damaged: collect it again (lerobot-orbit-collect) or restore this file from the "
    "dataset's source."
)


def check_dataset_files(root: Path, videos: bool = False) -> None:
    """Refuse a damaged local dataset before anything is read or written, naming the file.

    Checks that `meta/info.json` (and `meta/stats.json`) are JSON with the fields LeRobot needs,
    that every parquet file has an intact footer (a truncated or garbage file does not), and with
    `videos` that every video file opens and decodes its last frame (a truncated one does not).
    """
    import pyarrow.parquet as pq

    info_path = root / "meta" / "info.json"
    info = read_json_file(info_path)
    if not isinstance(info, dict) or not isinstance(info.get("features"), dict) or not info["features"]:
        raise DamagedInputError(info_path, "has no 'features' mapping", RECOLLECT)
    missing = [k for k in ("fps", "codebase_version") if k not in info]
    if missing:
        raise DamagedInputError(info_path, f"lacks {missing}", RECOLLECT)
    if (root / "meta" / "stats.json").is_file():
        read_json_file(root / "meta" / "stats.json")
    for path in sorted([*(root / "data").rglob("*.parquet"), *(root / "meta").rglob("*.parquet")]):
        try:
            pq.ParquetFile(path)
        except Exception as e:
            raise DamagedInputError(
                path, f"is not a readable parquet file ({first_line(e)})", RECOLLECT
            ) from e
    if videos:
        for path in sorted((root / "videos").rglob("*.mp4")):
            check_video_file(path)


def read_json_file(path: Path):

    try:
        return json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise DamagedInputError(path, f"is not valid JSON ({first_line(e)})", RECOLLECT) from e


def check_video_file(path: Path) -> None:
    """Open a video and decode a frame near its end: a truncated file fails one or the other."""
    import av

    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            duration = float(stream.duration * stream.time_base) if stream.duration else 0.0
            if duration > 0.5:
                container.seek(int((duration - 0.5) / stream.time_base), stream=stream)
            last = None
            for last in container.decode(stream):  # noqa: B007  (decode to the end: truncation shows there)
                pass
            if last is None:
                raise ValueError("no frame decodes")
    except Exception as e:
        raise DamagedInputError(path, f"is not a readable video ({first_line(e)})", RECOLLECT) from e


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
        out = col.flatten().to_numpy(zero_copy_only=False).reshape(n, -1)
    else:
        out = col.to_numpy(zero_copy_only=False)
    return np.require(out, requirements="W")  # Arrow's buffers are read-only; torch wants writable


def state_width(dataset: LeRobotDataset) -> int:
    """Width of the dataset's observation.state (what `--encoder.proprio=true` appends)."""
    feature = dataset.meta.features.get("observation.state")
    return int(feature["shape"][0]) if feature else 0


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


def sample_anchors(last: np.ndarray, reach: int, count: int, seed: int) -> np.ndarray:
    """Up to `count` frames t, in a random order drawn with `seed`, whose frame t + `reach` lies in
    the same episode (`last`: `episode_last_index`). The one window sampler of the project: the
    per-view statistics, the planner's window bank and the TD-MPC adapter's statistics."""
    anchors = np.flatnonzero(np.arange(len(last)) + reach <= last)
    return np.random.default_rng(seed).permutation(anchors)[:count]


def iter_frames(
    dataset: LeRobotDataset, keys: Sequence[str], batch_size: int = 64
) -> Iterator[dict[str, Tensor]]:
    """Batches {key: (b, ...)} of the given keys for every frame in index order.

    State-like keys are read from the table. Video keys are decoded one episode at a time, in one
    forward pass over its part of the video (`episode_video_frames`), not seeked frame by frame
    through `dataset[i]`: on a merged dataset whose episodes share one long video file the
    per-frame path decodes from a distant keyframe for every frame. Image keys (frames stored
    in the table) are read through the dataset.
    """
    n = dataset.num_frames
    video_keys = [k for k in keys if k in dataset.meta.video_keys]
    if dataset.episodes is not None:  # a subset of episodes: keep the dataset's own indexing
        video_keys = []
    image_keys = [k for k in keys if k in dataset.meta.camera_keys and k not in video_keys]
    table_keys = [k for k in keys if k not in dataset.meta.camera_keys]
    columns = read_columns(dataset, table_keys) if table_keys else {}
    streams = {k: episode_video_frames(dataset, k) for k in video_keys}
    pending: dict[str, list[Tensor]] = {k: [] for k in video_keys}
    for start in range(0, n, batch_size):
        stop = min(start + batch_size, n)
        batch = {k: torch.from_numpy(v[start:stop]) for k, v in columns.items()}
        for k in video_keys:
            while sum(len(t) for t in pending[k]) < stop - start:
                pending[k].append(next(streams[k]))
            frames = torch.cat(pending[k])
            batch[k], pending[k] = frames[: stop - start], [frames[stop - start :]]
        if image_keys:
            items = [dataset[i] for i in range(start, stop)]
            batch.update({k: torch.stack([it[k] for it in items]) for k in image_keys})
        yield batch


def episode_video_frames(dataset: LeRobotDataset, key: str) -> Iterator[Tensor]:
    """Every frame of video `key`, an episode (T, C, H, W) at a time in index order, float in [0, 1]
    as `dataset[i]` gives them: each episode's timestamps decoded in one call to LeRobot's
    `decode_video_frames` (one seek, then forward)."""
    from lerobot.datasets.video_utils import decode_video_frames

    cols = read_columns(dataset, ["timestamp", "episode_index"])
    episode = cols["episode_index"].reshape(-1).astype(np.int64)
    stamps = cols["timestamp"].reshape(-1).astype(np.float64)
    bounds = np.flatnonzero(np.diff(episode)) + 1
    for rows in np.split(np.arange(len(episode)), bounds):
        ep = int(episode[rows[0]])
        meta = dataset.meta.episodes[ep]
        path = Path(dataset.root) / dataset.meta.get_video_file_path(ep, key)
        shift = float(meta[f"videos/{key}/from_timestamp"])
        yield decode_video_frames(path, [shift + float(t) for t in stamps[rows]], dataset.tolerance_s, "pyav")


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
