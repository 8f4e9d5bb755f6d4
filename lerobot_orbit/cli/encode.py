"""`lerobot-orbit-encode`: encode every frame of a camera once into the latent cache.

    lerobot-orbit-encode --dataset.repo_id=local/pusht_orbit --dataset.root=outputs/data/pusht_orbit \\
        --encoder.name=keypoints --cache_dir=outputs/cache

A second call with the same dataset and encoder reuses the cache; a truncated or corrupted cache
is detected by its checksum and rebuilt.
"""

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tqdm import tqdm

from lerobot_orbit.cli.common import DatasetArgs, parse, run_or_exit, setup_logging
from lerobot_orbit.datasets.reading import open_dataset, state_width
from lerobot_orbit.latents.encode import encode_dataset
from lerobot_orbit.latents.encoders import EncoderConfig, make_encoder


@dataclass
class EncodeConfig:
    dataset: DatasetArgs = field(default_factory=DatasetArgs)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    cache_dir: Path = Path("outputs/cache")
    batch_size: int = 64
    device: str = "cpu"
    # Stored type of the cache: float32, or float16 (half the disk and page cache; the paper's
    # ViT-H cache of 2 x 1280 floats per frame is about 5 GB per million frames in float16).
    cache_dtype: str = "float32"


def run(cfg: EncodeConfig) -> dict:
    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root, videos=cfg.encoder.reads_frames)
    encoder = make_encoder(cfg.encoder, cfg.device, state_width(dataset))
    start = time.perf_counter()
    with tqdm(total=dataset.num_frames, desc=f"encode ({cfg.encoder.name})", unit="frame") as bar:
        cache, hit = encode_dataset(
            dataset, encoder, cfg.cache_dir, cfg.batch_size, progress=bar.update, dtype=cfg.cache_dtype
        )
    seconds = time.perf_counter() - start
    return {
        "cache": str(cache.path),
        "hit": hit,
        "frames": len(cache),
        "latent_dim": cache.latent_dim,
        "cache_dtype": cfg.cache_dtype,
        "seconds": round(seconds, 3),
        "frames_per_s": None if hit else round(len(cache) / max(seconds, 1e-9), 1),
        "encoder": cfg.encoder.name,
    }


def main(argv=None) -> None:
    setup_logging()
    cfg = parse(EncodeConfig, argv)
    with torch.no_grad():  # not the process-wide switch: a caller's own training keeps its grads
        out = run_or_exit(run, cfg)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
