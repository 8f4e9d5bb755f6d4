"""On-disk latent cache: every frame of one camera encoded once by a frozen encoder.

A cache lives in `<cache_root>/<key>/`, `key` = first 16 hex digits of the sha256 of its
fingerprint (dataset repo id + revision + contents hash, camera, encoder + weights hash, resize,
pooling). Files:

- `latents.npy` (N, D) float32, `frames.npz` (episode_index, frame_index, episode_last),
- `meta.json`: the fingerprint, shapes and the sha256 of both data files. Written last, so a
  folder without it is an unfinished build.

Writes go to a temporary file, are fsynced and renamed into place; a file lock serialises
builders of the same cache. A checksum mismatch means a truncated or corrupted cache, which is
rebuilt. A cache opened with an expected fingerprint that differs is refused, never mixed.
"""

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

log = logging.getLogger(__name__)
META = "meta.json"


class CacheMismatchError(ValueError):
    """The cache on disk was built from a different dataset, camera or encoder."""


class CacheCorruptError(ValueError):
    """The cache on disk is truncated or fails its checksum."""


def fingerprint_key(fingerprint: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(fingerprint, sort_keys=True).encode()).hexdigest()[:16]


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def atomic_write(path: Path, write: Callable[[Any], None], mode: str = "wb") -> None:
    """Write through `write(fileobj)` to a temporary file in the same folder, fsync, rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write(path, lambda f: json.dump(obj, f, indent=2, sort_keys=True), mode="w")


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


@dataclass
class LatentCache:
    """Latents (N, D) of every frame, with per-frame episode bookkeeping."""

    path: Path
    fingerprint: dict[str, Any]
    latents: Tensor
    episode_index: Tensor
    frame_index: Tensor
    episode_last: Tensor

    @property
    def mean(self) -> Tensor:
        return self.latents.mean(0)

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
    meta = json.loads(meta_path.read_text())
    if expected is not None and meta["fingerprint"] != expected:
        raise CacheMismatchError(
            f"latent cache {path} was built for a different input: "
            f"{describe_mismatch(expected, meta['fingerprint'])}. Run lerobot-orbit-encode for this "
            "dataset/encoder instead of reusing it."
        )
    for name in ("latents.npy", "frames.npz"):
        f = path / name
        if not f.is_file() or file_sha256(f) != meta["sha256"][name]:
            raise CacheCorruptError(f"latent cache file {f} is missing, truncated or corrupted (checksum).")
    frames = np.load(path / "frames.npz")
    return LatentCache(
        path=path,
        fingerprint=meta["fingerprint"],
        latents=torch.from_numpy(np.load(path / "latents.npy")),
        episode_index=torch.from_numpy(frames["episode_index"]),
        frame_index=torch.from_numpy(frames["frame_index"]),
        episode_last=torch.from_numpy(frames["episode_last"]),
    )


def write_cache(
    path: Path, fingerprint: dict[str, Any], latents: np.ndarray, frames: dict[str, np.ndarray]
) -> None:
    """Write a cache folder atomically, `meta.json` last as the commit marker."""
    with contextlib.suppress(FileNotFoundError):
        (path / META).unlink()  # from here on the folder reads as unfinished
    atomic_write(path / "latents.npy", lambda f: np.save(f, latents.astype(np.float32)))
    atomic_write(path / "frames.npz", lambda f: np.savez(f, **frames))
    sha = {name: file_sha256(path / name) for name in ("latents.npy", "frames.npz")}
    atomic_write_json(path / META, {"fingerprint": fingerprint, "sha256": sha, "shape": list(latents.shape)})


def get_or_build(
    cache_root: str | Path,
    fingerprint: dict[str, Any],
    build: Callable[[], tuple[np.ndarray, dict[str, np.ndarray]]],
) -> tuple[LatentCache, bool]:
    """The cache for `fingerprint`, built with `build()` when absent, unfinished or corrupted.

    Returns (cache, hit) where `hit` says no encoding happened.
    """
    path = Path(cache_root) / fingerprint_key(fingerprint)
    with file_lock(path.parent / f".{path.name}.lock"):
        if (path / META).is_file():
            try:
                return load_cache(path, fingerprint), True
            except CacheCorruptError as e:
                log.warning("%s; rebuilding.", e)
        latents, frames = build()
        write_cache(path, fingerprint, latents, frames)
        return load_cache(path, fingerprint), False
