"""A LeRobot dataset reader restricted to the columns a model reads, batched, in memory.

`LeRobotDataset.__getitem__` decodes every video key of every sample and queries the Arrow table
once per key and sample. A world model on a state encoder (PushT keypoints) or on a latent cache
reads no frame at all, so that path spends seconds per batch on work nobody uses.
`ColumnWindowDataset` wraps a `LeRobotDataset`: it loads the non-video columns once into numpy
arrays and answers a whole batch of indices at once (`__getitems__`, which torch's `DataLoader`
calls with the sampler's indices; torch's collate map is extended so the gathered batch is not
split into rows and stacked again), with the same keys, `delta_timestamps` windows, clamping at
the episode edges and `<key>_is_pad` masks as LeRobot's reader. Everything else (`meta`,
`episodes`, `absolute_to_relative_idx`, ...) is the wrapped dataset's, so LeRobot's training
loop, its `EpisodeAwareSampler` and `make_policy` see the dataset they expect.
"""

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from torch.utils.data import default_collate
from torch.utils.data._utils.collate import default_collate_fn_map

from lerobot_orbit.datasets.reading import arrow_column


class ColumnWindowDataset(torch.utils.data.Dataset):
    """The non-video columns of `base`, served in batches without decoding any frame."""

    def __init__(self, base: LeRobotDataset, skip_keys: Sequence[str] = ()):
        self.base = base
        skip = set(base.meta.camera_keys) | set(skip_keys)
        names = [c for c in base.hf_dataset.column_names if c not in skip]
        self.columns = {k: torch.from_numpy(np.array(self.column(base, k))) for k in names}
        self.abs_index = self.columns["index"].long().reshape(-1)
        # Absolute frame index -> row of the (possibly episode-filtered) table.
        self.row_of = torch.full((int(self.abs_index.max()) + 1,), -1, dtype=torch.long)
        self.row_of[self.abs_index] = torch.arange(len(self.abs_index))
        eps = base.meta.episodes
        self.ep_from = torch.as_tensor(np.asarray(eps["dataset_from_index"]), dtype=torch.long)
        self.ep_to = torch.as_tensor(np.asarray(eps["dataset_to_index"]), dtype=torch.long)
        self.deltas = {
            k: torch.as_tensor(v, dtype=torch.long)
            for k, v in (base._ensure_reader().delta_indices or {}).items()
            if k in self.columns
        }
        self.tasks = list(base.meta.tasks.index)

    @staticmethod
    def column(base: LeRobotDataset, key: str) -> np.ndarray:
        """A column shaped as LeRobot's items have it: (N,) scalars, (N, *shape) features."""
        values = arrow_column(base.hf_dataset, key)
        shape = tuple(base.meta.features.get(key, {}).get("shape") or ())
        if values.ndim == 2 and shape and shape != (1,):
            values = values.reshape(len(values), *shape)
        return values

    def __getattr__(self, name: str):
        if name == "base":  # not set yet: avoid recursing during unpickling
            raise AttributeError(name)
        return getattr(self.base, name)

    def __len__(self) -> int:
        return len(self.abs_index)

    def __getitem__(self, idx: int) -> dict:
        return self.__getitems__([idx])[0]

    def __getitems__(self, indices: Sequence[int]) -> list["BatchRow"]:
        batch = self.get_batch(torch.as_tensor(list(indices), dtype=torch.long))
        return [BatchRow(batch, i) for i in range(len(indices))]

    def get_batch(self, rows: torch.Tensor) -> dict:
        """Columns of table rows (B,), with each delta-timestamp key as a (B, len(deltas), ...) window."""
        abs_idx = self.abs_index[rows]
        ep = self.columns["episode_index"].long().reshape(-1)[rows]
        start, end = self.ep_from[ep], self.ep_to[ep]
        out = {k: v[rows] for k, v in self.columns.items() if k not in self.deltas}
        for key, delta in self.deltas.items():
            query = abs_idx[:, None] + delta[None]
            out[f"{key}_is_pad"] = (query < start[:, None]) | (query >= end[:, None])
            clamped = torch.maximum(torch.minimum(query, end[:, None] - 1), start[:, None])
            out[key] = self.columns[key][self.row_of[clamped]]
        if "task_index" in out:
            out["task"] = TaskStrings(self.tasks[t] for t in out["task_index"].reshape(-1).tolist())
        return out


class TaskStrings(list):
    """A batch's task strings: a list, which `.to(device)` returns as it is.

    accelerate's `send_to_device` moves whatever has a `.to` and walks every other list element
    by element; a batch of 256 strings cost it a quarter of a millisecond a step, for strings
    that never leave the CPU.
    """

    def to(self, *args, **kwargs) -> "TaskStrings":
        return self


class BatchRow(Mapping):
    """Row `i` of a batch already gathered by `ColumnWindowDataset.get_batch`.

    It reads like the sample dict LeRobot's reader returns; torch's default collate (extended
    below) hands back the gathered batch instead of stacking B single rows again.
    """

    def __init__(self, batch: dict, i: int):
        self.batch, self.i = batch, i

    def __getitem__(self, key: str):
        return self.batch[key][self.i]

    def __iter__(self):
        return iter(self.batch)

    def __len__(self) -> int:
        return len(self.batch)


def collate_rows(rows: Sequence[BatchRow], *, collate_fn_map=None) -> dict:
    """The gathered batch when `rows` are all its rows in order; else row by row, as usual."""
    batch = rows[0].batch
    n = len(next(iter(batch.values())))
    if len(rows) == n and all(r.batch is batch and r.i == i for i, r in enumerate(rows)):
        return dict(batch)
    return default_collate([{k: r[k] for k in r} for r in rows])


default_collate_fn_map[BatchRow] = collate_rows
