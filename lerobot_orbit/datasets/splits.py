"""Which episodes of which dataset a checkpoint trained on, recorded in the checkpoint and read
back from it, so that an evaluation can hold them out."""

import json
from pathlib import Path

from lerobot_orbit.core.io import atomic_write_json

SPLIT_FILE = "orbit_split.json"


def write_training_split(path, ds_meta, train_episodes) -> None:
    """Record which episodes of which dataset a checkpoint trained on (plan-eval holds them out)."""
    info = {
        "repo_id": ds_meta.repo_id,
        "root": str(Path(ds_meta.root).resolve()),
        "train_episodes": [int(e) for e in train_episodes],
    }
    atomic_write_json(Path(path) / SPLIT_FILE, info, sort_keys=False)


def trained_episodes(checkpoint: Path, ds) -> set[int]:
    """Episodes of dataset `ds` that `checkpoint` trained on, read from the checkpoint itself.

    `orbit_split.json` (written by lerobot-orbit-ablate) or LeRobot's `train_config.json`
    (lerobot-orbit-train / lerobot-train) say which dataset and episodes; another dataset counts
    as unseen. A checkpoint that says nothing, or trained on every episode of this dataset, is
    refused: its goal25 pairs could not be held out.
    """
    root = str(Path(ds.root).resolve())
    split = Path(checkpoint) / SPLIT_FILE
    if split.is_file():
        info = json.loads(split.read_text())
        return set(info["train_episodes"]) if info["root"] == root else set()
    train_cfg = Path(checkpoint) / "train_config.json"
    if not train_cfg.is_file():
        raise ValueError(
            f"{checkpoint} records no training split ({SPLIT_FILE} or train_config.json): goal25 pairs "
            "cannot be held out from it. Export it with lerobot-orbit-ablate or train it with "
            "lerobot-orbit-train."
        )
    data = json.loads(train_cfg.read_text())["dataset"]
    if data.get("root") is None or str(Path(data["root"]).resolve()) != root:
        return set()
    if data.get("episodes") is None:
        raise ValueError(
            f"{checkpoint} trained on every episode of {root}: pass a dataset it never saw with "
            "--dataset.root (e.g. one collected with another --seed), or train with --dataset.episodes."
        )
    return set(data["episodes"])
