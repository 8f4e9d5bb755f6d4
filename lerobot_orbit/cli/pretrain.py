"""`lerobot-orbit-pretrain`: train a visual encoder on a dataset's own camera frames, then freeze it.

    lerobot-orbit-pretrain --dataset.repo_id=local/pusht_orbit --dataset.root=outputs/data/pusht_orbit \\
        --output_dir=outputs/encoders/pusht_jepa --train.steps=1500

Self-supervised by default (an action-conditioned JEPA with SIGReg, `lerobot_orbit.latents.pretrain`):
no simulator state enters the loss. `--train.objective=pose` is the supervised exception: it
regresses the block keypoints the dataset records with each frame. A state-only PushT dataset
(collected with `--frames=false`) has its frames drawn again from its recorded states
(`lerobot_orbit.envs.pusht.render`), so an encoder trains on thousands of episodes without a
collection with frames. A fifth of the episodes (by `--seed`) is held out; the linear
probe of the block keypoints and the agent on them is reported for the trained encoder and for
the same architecture at random initialisation. The folder holds a `transformers` ResNet
(`save_pretrained`) and `orbit_encoder.json` (camera, resize, pooling, settings, split, probe):

    lerobot-orbit-encode --encoder.name=resnet --encoder.name_or_path=outputs/encoders/pusht_jepa ...

reads it through the same code path as a hub encoder, and its fingerprint covers the weights.
`--init_from=<folder>` continues pretraining a saved encoder (same dataset split, new batches).
"""

import json
import logging
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save
from tqdm import tqdm

from lerobot_orbit.cli.common import (
    DatasetArgs,
    WandbArgs,
    parse,
    run_metadata,
    run_or_exit,
    seed_everything,
    setup_logging,
)
from lerobot_orbit.core.io import atomic_write, atomic_write_json, replace_dir
from lerobot_orbit.datasets.reading import dataset_fingerprint, open_dataset
from lerobot_orbit.latents.encoders import ENCODER_SETTINGS, PRETRAIN_HEADS
from lerobot_orbit.latents.pretrain import (
    PixelJEPA,
    PretrainSettings,
    load_frame_data,
    probe_encoder,
    train_encoder,
)

log = logging.getLogger(__name__)
# The objective's projector and predictor (not part of the frozen encoder), kept to continue from.
HEADS_FILE = PRETRAIN_HEADS


@dataclass
class PretrainConfig:
    dataset: DatasetArgs = field(default_factory=DatasetArgs)
    # The camera the encoder reads, and the square it is resized to.
    camera_key: str = "observation.image"
    image_size: int = 96
    output_dir: Path = Path("outputs/encoders/pusht_jepa")
    # Replace an existing output_dir (the new folder is moved in only once it is complete).
    overwrite: bool = False
    # Decoded frames are kept here (keyed by the dataset's fingerprint) for later runs; None: not kept.
    frames_cache_dir: Path | None = Path("outputs/cache")
    # Share of episodes held out from training (the probe's test episodes).
    holdout: float = 0.2
    seed: int = 0
    device: str = "cpu"
    # Continue pretraining from an encoder this command saved (its backbone, and its projector and
    # predictor when the folder has them): the same dataset split, a fresh stream of batches; the
    # folder's `steps_total` adds this run's --train.steps.
    init_from: Path | None = None
    train: PretrainSettings = field(default_factory=PretrainSettings)
    wandb: WandbArgs = field(default_factory=WandbArgs)

    def validate(self) -> None:
        self.train.validate()
        if self.init_from is not None and not (self.init_from / ENCODER_SETTINGS).is_file():
            raise FileNotFoundError(
                f"--init_from={self.init_from} is not a folder lerobot-orbit-pretrain wrote (no "
                f"{ENCODER_SETTINGS}); pass one, or drop the flag to start from random weights."
            )
        if not 0 < self.holdout < 1:
            raise ValueError(f"--holdout must be in (0, 1), got {self.holdout}.")
        if self.output_dir.exists() and not self.overwrite:
            raise FileExistsError(
                f"--output_dir={self.output_dir} exists; pass --overwrite=true to replace it."
            )


def split_episodes(episodes: np.ndarray, holdout: float, seed: int) -> tuple[set[int], set[int]]:
    unique = np.random.default_rng(seed).permutation(np.unique(episodes))
    n_test = max(1, int(round(holdout * len(unique))))
    return {int(e) for e in unique[n_test:]}, {int(e) for e in unique[:n_test]}


def load_start(model: PixelJEPA, cfg: PretrainConfig, train_eps: set[int]) -> dict:
    """Load --init_from's weights into `model`; returns its saved summary. Refuses a folder trained
    on another camera, resize, width or split (its held-out episodes would not be held out)."""
    from safetensors.torch import load_file
    from transformers import ResNetModel

    saved = json.loads((cfg.init_from / ENCODER_SETTINGS).read_text())
    mismatch = {
        "camera_key": (saved["camera_key"], cfg.camera_key),
        "image_size": (saved["image_size"], cfg.image_size),
        "train.hidden_sizes": (list(saved["settings"]["hidden_sizes"]), list(cfg.train.hidden_sizes)),
        "train episodes": (saved["train_episodes"], sorted(train_eps)),
    }
    bad = {k: v for k, v in mismatch.items() if v[0] != v[1]}
    if bad:
        raise ValueError(
            f"--init_from={cfg.init_from} was trained with other settings ({', '.join(bad)}): "
            "pass the same dataset, --seed, --holdout, --camera_key, --image_size and --train.hidden_sizes."
        )
    model.backbone = ResNetModel.from_pretrained(cfg.init_from).to(cfg.device)
    heads = cfg.init_from / HEADS_FILE
    if heads.is_file():
        model.load_state_dict(load_file(str(heads)), strict=False)
    return saved


def log_wandb(cfg: PretrainConfig, history: list[dict], summary: dict) -> None:
    if not cfg.wandb.enable:
        return

    import wandb

    os.environ.setdefault("WANDB_SILENT", "true")
    run = wandb.init(
        project=cfg.wandb.project,
        entity=cfg.wandb.entity,
        mode=cfg.wandb.mode,
        dir=str(cfg.output_dir),
        name=f"pretrain-{cfg.output_dir.name}",
        config=asdict(cfg),
        settings=wandb.Settings(console="off", x_disable_stats=not cfg.wandb.system_metrics),
    )
    for step, info in enumerate(history):
        run.log({f"train/{k}": v for k, v in info.items()}, step=step)
    run.summary.update({k: v for k, v in summary.items() if isinstance(v, (int, float))})
    run.finish()


def run(cfg: PretrainConfig) -> dict:
    cfg.validate()
    seed_everything(cfg.seed)
    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root, videos=True)
    start = time.perf_counter()
    drawn = cfg.camera_key not in dataset.meta.camera_keys
    with tqdm(
        total=dataset.num_frames, desc="draw frames" if drawn else "decode frames", unit="frame"
    ) as bar:
        data = load_frame_data(dataset, cfg.camera_key, cfg.frames_cache_dir, progress=bar.update)
    decode_s = time.perf_counter() - start
    train_eps, test_eps = split_episodes(data.episode, cfg.holdout, cfg.seed)
    model = PixelJEPA(cfg.train, data.actions.shape[1], cfg.image_size, data.state.shape[1]).to(cfg.device)
    probe_init = probe_encoder(model, data, train_eps)
    previous = load_start(model, cfg, train_eps) if cfg.init_from is not None else None
    steps_before = previous.get("steps_total", previous["settings"]["steps"]) if previous else 0
    start = time.perf_counter()
    history = []
    if cfg.train.objective != "none":
        with tqdm(total=cfg.train.steps, desc=f"pretrain ({cfg.train.objective})", unit="step") as bar:

            def progress(step, info):
                bar.update(1)
                if step % 20 == 0:
                    bar.set_postfix({k: f"{v:.4f}" for k, v in info.items() if k != "loss"})

            # a continued run draws batches the first one did not
            history = train_encoder(model, data, train_eps, cfg.seed + steps_before, progress)
    train_s = time.perf_counter() - start
    probe_trained = probe_encoder(model, data, train_eps)
    per_sample = 1 if cfg.train.objective == "pose" else 2  # the others encode a second frame a sample
    frames_per_s = per_sample * cfg.train.batch_size * len(history) / train_s if history else None
    summary = {
        "encoder": "resnet (trained here on the dataset's own frames, "
        + (
            "supervised by its recorded block keypoints)"
            if cfg.train.objective == "pose"
            else "self-supervised)"
        ),
        "frames": "drawn from the recorded states" if drawn else "decoded",
        "camera_key": cfg.camera_key,
        "image_size": cfg.image_size,
        "pooling": "spatial_softmax",
        "settings": asdict(cfg.train),
        "steps_total": steps_before + len(history),
        "init_from": None if previous is None else {"path": str(cfg.init_from), "probe": previous["probe"]},
        "seed": cfg.seed,
        "dataset": dataset_fingerprint(dataset),
        "train_episodes": sorted(train_eps),
        "heldout_episodes": sorted(test_eps),
        "probe_random_init": probe_init,
        "probe": probe_trained,
        "final_loss": history[-1] if history else None,
        "decode_s": decode_s,
        "train_s": train_s,
        "train_frames_per_s": frames_per_s,
        **run_metadata(cfg.device),
    }
    tmp = cfg.output_dir.with_name(cfg.output_dir.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    model.backbone.save_pretrained(tmp)
    heads = {k: v for k, v in model.state_dict().items() if not k.startswith("backbone.")}
    atomic_write(tmp / HEADS_FILE, lambda f: f.write(save(heads)))
    atomic_write_json(tmp / ENCODER_SETTINGS, summary, sort_keys=False)
    atomic_write_json(tmp / "history.json", history, sort_keys=False)
    replace_dir(tmp, cfg.output_dir)
    log_wandb(cfg, history, {**{f"probe/{k}": v for k, v in (probe_trained or {}).items()}})
    return summary


def main(argv=None) -> None:
    setup_logging()
    cfg = parse(PretrainConfig, argv)
    torch.set_grad_enabled(True)
    summary = run_or_exit(run, cfg)
    print(
        json.dumps(
            {k: summary[k] for k in ("probe_random_init", "probe", "train_s", "train_frames_per_s")}, indent=2
        )
    )
    name = "pose" if cfg.train.objective == "pose" else "resnet"
    print(
        f"encoder saved to {cfg.output_dir}; use it with --encoder.name={name} "
        f"--encoder.name_or_path={cfg.output_dir}"
    )


if __name__ == "__main__":
    main()
