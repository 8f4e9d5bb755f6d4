"""On-disk latent cache: every frame of one camera encoded once by a frozen encoder.

A cache lives in `<cache_root>/<key>/`, `key` = first 16 hex digits of the sha256 of its
fingerprint (dataset repo id + revision + contents hash, camera, encoder + weights hash, resize,
pooling). Files:

- `latents.npy` (N, D) float32 or float16, streamed to disk chunk by chunk and read back row
  by row (`FileRows`), so a cache larger than memory trains in bounded RSS;
- `frames.npz` (episode_index, frame_index, episode_last); `stats.npz` (mean, std over frames,
  accumulated in float64 while writing);
- `meta.json`: the fingerprint, shape, dtype and the sha256 of the data files. Written last, so
  a folder without it is an unfinished build.

Writes go to a temporary file, are fsynced and renamed into place; a file lock serialises
builders of the same cache. A checksum mismatch means a truncated or corrupted cache, which is
rebuilt. A cache opened with an expected fingerprint that differs is refused, never mixed.
"""

import contextlib
import fcntl
import hashlib
import itertools
import json
import logging
import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from lerobot_orbit.core.errors import OrbitInputError
from lerobot_orbit.core.io import atomic_write, atomic_write_json  # noqa: F401  (re-exported)

log = logging.getLogger(__name__)
META = "meta.json"
STATS = "stats.npz"
STORAGE_DTYPES = ("float32", "float16")


class CacheMismatchError(OrbitInputError):
    """The cache on disk was built from a different dataset, camera or encoder."""


class CacheCorruptError(OrbitInputError):
    """The cache on disk is truncated or fails its checksum."""


def fingerprint_key(fingerprint: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(fingerprint, sort_keys=True).encode()).hexdigest()[:16]


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """Exclusive advisory lock on `path` (created if needed) for the duration of the block."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class FileRows:
    """Rows of an `.npy` file (N, D), read on demand with `pread`: the cache is never in memory.

    A memory map would be the obvious choice, but pages read through a file mapping count in
    the process's RSS until unmapped (and the kernel maps whole neighbourhoods per fault), so
    random batches over a large cache grow RSS towards the file size. Reading each row with
    `os.preadv` maps nothing: RSS stays at the batch, and the kernel's page cache (reclaimable,
    not counted in RSS) serves repeated reads.
    """

    def __init__(self, path: Path):
        self.path = path
        with open(path, "rb") as f:
            major, _ = np.lib.format.read_magic(f)
            read_header = (
                np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
            )
            shape, fortran, dtype = read_header(f)
            self.offset = f.tell()
            size = os.fstat(f.fileno()).st_size
        if fortran or len(shape) != 2:
            raise CacheCorruptError(f"{path} is not a C-ordered (N, D) array (shape {shape}).")
        expected = self.offset + int(np.prod(shape)) * dtype.itemsize
        if size != expected:
            raise CacheCorruptError(
                f"latent cache file {path} holds {size} bytes, its header says {expected}: truncated."
            )
        self.shape, self.dtype = tuple(shape), dtype
        self.row_bytes = shape[1] * dtype.itemsize
        self._fd = os.open(path, os.O_RDONLY)

    def __del__(self):
        with contextlib.suppress(AttributeError, OSError):
            os.close(self._fd)

    def __getitem__(self, index: np.ndarray) -> np.ndarray:
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        if index.size and (index.min() < 0 or index.max() >= self.shape[0]):
            raise IndexError(f"latent cache row out of range [0, {self.shape[0]}).")
        out = np.empty((len(index), self.shape[1]), dtype=self.dtype)
        for row, i in zip(out, index.tolist(), strict=True):
            if os.preadv(self._fd, [row], self.offset + i * self.row_bytes) != self.row_bytes:
                raise CacheCorruptError(f"latent cache file {self.path} ended early: truncated.")
        return out.astype(np.float32, copy=False)

    def read_all(self) -> np.ndarray:
        return np.load(self.path).astype(np.float32, copy=False)


@dataclass
class LatentCache:
    """Latents (N, D) of every frame, with per-frame episode bookkeeping and their statistics.

    `rows(index)` reads a batch (float32) from the file (`FileRows`); `latents` loads all of it
    (for the offline protocol's small datasets, not for training).
    """

    path: Path
    fingerprint: dict[str, Any]
    store: FileRows | np.ndarray
    episode_index: Tensor
    frame_index: Tensor
    episode_last: Tensor
    mean: Tensor
    std: Tensor

    @classmethod
    def in_memory(cls, latents: Tensor, episode_index: Tensor, frame_index: Tensor, episode_last: Tensor):
        x = latents.float()
        return cls(Path("."), {}, x.numpy(), episode_index, frame_index, episode_last, x.mean(0), x.std(0))

    def __len__(self) -> int:
        return self.store.shape[0]

    @property
    def latent_dim(self) -> int:
        return self.store.shape[1]

    def rows(self, index: Tensor) -> Tensor:
        """Latents (B, D) float32 of the global frame indices `index` (B,)."""
        return torch.from_numpy(np.asarray(self.store[index.cpu().numpy()], dtype=np.float32))

    @property
    def latents(self) -> Tensor:
        if isinstance(self.store, FileRows):
            return torch.from_numpy(self.store.read_all())
        return torch.from_numpy(np.asarray(self.store, dtype=np.float32))

    def future_index(self, index: Tensor, steps: int) -> tuple[Tensor, Tensor]:
        """Global index `steps` frames ahead (clamped) and whether it is inside the same episode."""
        target = index + steps
        valid = target <= self.episode_last[index]
        return torch.minimum(target, self.episode_last[index]), valid


def describe_mismatch(expected: dict[str, Any], found: dict[str, Any]) -> str:
    fields = sorted(set(expected) | set(found))
    diffs = [
        f"{k}: cache has {found.get(k)!r}, requested {expected.get(k)!r}"
        for k in fields
        if expected.get(k) != found.get(k)
    ]
    return "; ".join(diffs)


def load_cache(path: str | Path, expected: dict[str, Any] | None = None) -> LatentCache:
    """Open a finished cache folder, verifying checksums and (if given) the fingerprint."""
    path = Path(path)
    meta_path = path / META
    if not meta_path.is_file():
        raise CacheCorruptError(
            f"{path} is not a finished latent cache (no {META}); rebuild it with lerobot-orbit-encode."
        )
    try:
        meta = json.loads(meta_path.read_text())
        meta["fingerprint"], meta["sha256"]
    except (ValueError, KeyError, TypeError) as e:
        raise CacheCorruptError(
            f"{meta_path} is damaged ({e}); rebuild the cache with lerobot-orbit-encode."
        ) from e
    if expected is not None and meta["fingerprint"] != expected:
        raise CacheMismatchError(
            f"latent cache {path} was built for a different input: "
            f"{describe_mismatch(expected, meta['fingerprint'])}. Run lerobot-orbit-encode for this "
            "dataset/encoder instead of reusing it."
        )
    names = meta["sha256"]
    for name in names:
        f = path / name
        if not f.is_file() or file_sha256(f) != names[name]:
            raise CacheCorruptError(
                f"latent cache file {f} is missing, truncated or corrupted (checksum). Rebuild the cache "
                "with lerobot-orbit-encode (a corrupt cache is never used)."
            )
    if STATS not in names:
        raise CacheCorruptError(f"{path} predates stored statistics; rebuild it with lerobot-orbit-encode.")
    frames, stats = np.load(path / "frames.npz"), np.load(path / STATS)
    return LatentCache(
        path=path,
        fingerprint=meta["fingerprint"],
        store=FileRows(path / "latents.npy"),
        episode_index=torch.from_numpy(frames["episode_index"]),
        frame_index=torch.from_numpy(frames["frame_index"]),
        episode_last=torch.from_numpy(frames["episode_last"]),
        mean=torch.from_numpy(stats["mean"]),
        std=torch.from_numpy(stats["std"]),
    )


def write_npy_chunks(f, chunks: Iterable[np.ndarray], rows: int, dtype: str) -> tuple[np.ndarray, np.ndarray]:
    """Stream (n_i, D) chunks into an `.npy` file of `rows` rows; returns the float64 mean and std."""
    chunks = iter(chunks)
    first = np.asarray(next(chunks))
    dim = first.shape[1]
    header = {
        "descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
        "fortran_order": False,
        "shape": (rows, dim),
    }
    np.lib.format.write_array_header_2_0(f, header)
    total, sq, n = np.zeros(dim), np.zeros(dim), 0
    for chunk in itertools.chain([first], chunks):
        c = np.ascontiguousarray(chunk, dtype=dtype)
        x = c.astype(np.float64)
        total, sq, n = total + x.sum(0), sq + (x * x).sum(0), n + len(c)
        f.write(c.tobytes())
    if n != rows:
        raise ValueError(f"the encoder produced {n} latents for {rows} frames.")
    mean = total / max(n, 1)
    var = (sq - n * mean * mean) / max(n - 1, 1)  # unbiased, as torch.std
    return mean, np.sqrt(np.maximum(var, 0.0))


def write_cache(
    path: Path,
    fingerprint: dict[str, Any],
    latents: np.ndarray | Iterable[np.ndarray],
    frames: dict[str, np.ndarray],
    dtype: str = "float32",
) -> None:
    """Write a cache folder atomically, `meta.json` last as the commit marker.

    `latents` is one (N, D) array or an iterable of (n_i, D) chunks (an encoder's batches), so a
    cache larger than memory is streamed to disk; `dtype` is the stored type (float16 halves it).
    """
    if dtype not in STORAGE_DTYPES:
        raise ValueError(f"cache dtype must be one of {STORAGE_DTYPES}, got {dtype!r}.")
    chunks = [latents] if isinstance(latents, np.ndarray) else latents
    rows = len(frames["episode_index"])
    with contextlib.suppress(FileNotFoundError):
        (path / META).unlink()  # from here on the folder reads as unfinished
    moments = {}
    atomic_write(
        path / "latents.npy",
        lambda f: moments.update(zip(("mean", "std"), write_npy_chunks(f, chunks, rows, dtype), strict=True)),
    )
    atomic_write(path / "frames.npz", lambda f: np.savez(f, **frames))
    stats = {k: v.astype(np.float32) for k, v in moments.items()}
    atomic_write(path / STATS, lambda f: np.savez(f, **stats))
    sha = {name: file_sha256(path / name) for name in ("latents.npy", "frames.npz", STATS)}
    shape = [rows, int(stats["mean"].shape[0])]
    atomic_write_json(
        path / META, {"fingerprint": fingerprint, "sha256": sha, "shape": shape, "dtype": dtype}
    )


def get_or_build(
    cache_root: str | Path,
    fingerprint: dict[str, Any],
    build: Callable[[], tuple[np.ndarray | Iterable[np.ndarray], dict[str, np.ndarray]]],
    dtype: str = "float32",
) -> tuple[LatentCache, bool]:
    """The cache for `fingerprint`, built with `build()` when absent, unfinished or corrupted.

    `build()` returns the latents (an array or its chunks) and the frame table.

    Returns (cache, hit) where `hit` says no encoding happened.
    """
    keyed = fingerprint if dtype == "float32" else {**fingerprint, "dtype": dtype}  # one folder per dtype
    path = Path(cache_root) / fingerprint_key(keyed)
    root_existed, lock = path.parent.exists(), path.parent / f".{path.name}.lock"
    new = not path.exists()
    with file_lock(lock):
        if (path / META).is_file():
            try:
                return load_cache(path, fingerprint), True
            except CacheCorruptError as e:
                log.warning("%s; rebuilding.", e)
        try:
            latents, frames = build()
            write_cache(path, fingerprint, latents, frames, dtype)
        except BaseException:
            if new:  # a failed first build leaves nothing behind (a lock of a live builder is kept)
                shutil.rmtree(path, ignore_errors=True)
                if not root_existed:
                    shutil.rmtree(path.parent, ignore_errors=True)
            raise
        return load_cache(path, fingerprint), False
