"""`lerobot-orbit-ablate`: the paper's protocol and ablations on cached latents, one command.

    lerobot-orbit-ablate --dataset.root=outputs/data/pusht_orbit --output_dir=outputs/ablate

Writes `results.json` (every table is generated from it), `report.md`, PNG figures, and one
offline wandb run per grid cell. `--models`, `--budget.seeds` and `--sweeps` choose a subset.
"""

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from lerobot_orbit.audit.experiments import (
    HEADLINE_MODELS,
    ProtocolData,
    export_policy,
    load_protocol_data,
    parse_model,
    run_axes,
    run_certificate,
    run_headline,
    run_n_sweep,
)
from lerobot_orbit.audit.protocol import (
    Budget,
    TrainSettings,
    retrievals,
    sample_split,
)
from lerobot_orbit.cli.common import (
    DatasetArgs,
    WandbArgs,
    config_record,
    dataset_record,
    encode_with_progress,
    parse,
    run_metadata,
    run_or_exit,
    seed_everything,
    setup_logging,
    wandb_cell,
    write_results,
)
from lerobot_orbit.core.views import window_indices
from lerobot_orbit.datasets.reading import open_dataset, state_width
from lerobot_orbit.latents.encoders import EncoderConfig, make_encoder
from lerobot_orbit.report import tables as report

log = logging.getLogger(__name__)
SWEEPS = ("n", "axes")
ENCODER_NOTES = {
    "keypoints": "PushT simulator keypoint state (16) + agent xy (2), standardised; reads simulator state, "
    "not pixels (the CPU default, not the paper's I-JEPA)",
    "aloha_state": "ALOHA simulator state: cube pose (7) + 14 joint positions, standardised; reads "
    "simulator state, not pixels (not the paper's I-JEPA)",
    "ijepa": "frozen I-JEPA ViT, concat(mean, std) of patch tokens of the 4th-from-last block",
    "dinov2": "frozen DINOv2 ViT, pooled patch tokens of the 4th-from-last block",
    "resnet": "frozen ResNet on camera frames, spatial softmax of its last feature map (from "
    "lerobot-orbit-pretrain: trained on the dataset's own frames, self-supervised; or a hub ResNet)",
    "pose": "PushT block keypoints (16) read from camera frames by a ResNet that lerobot-orbit-pretrain "
    "trained to regress the keypoints the dataset records (supervised by simulator state at training "
    "time, camera only afterwards) + agent xy (2) from observation.state, standardised",
}


@dataclass
class AblateConfig:
    dataset: DatasetArgs = field(default_factory=DatasetArgs)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    cache_dir: Path = Path("outputs/cache")
    output_dir: Path = Path("outputs/ablate")
    # Headline models: teacher, orbit_mean, lambda_<x> (lambda_0 is pooled training).
    models: list[str] = field(default_factory=lambda: list(HEADLINE_MODELS))
    # Seeds, pair counts, the window and the long arm of the steps axis (`--budget.n_train=600`).
    budget: Budget = field(default_factory=Budget)
    # The protocol's training settings (`--train.steps=800 --train.predictor.hidden_dim=1024`), the
    # same dataclass lerobot-orbit-axes and the protocol code use.
    train: TrainSettings = field(default_factory=TrainSettings)
    # Hops of the audit's latent rollouts (PushT episodes are short: 2); not the model's own
    # `--policy.hops`, how many windows one training prediction chains.
    rollout_hops: int = 2
    # Action dims that stay absolute in every view (ALOHA's grippers: [6, 13]).
    exclude_dims: list[int] = field(default_factory=list)
    # Sweeps to run: n (n sweep and lambda x n), axes (800 vs budget.long_steps, 1024/2 vs 2048/3).
    sweeps: list[str] = field(default_factory=lambda: list(SWEEPS))
    ns: list[int] = field(default_factory=lambda: [150, 300, 600, 1200])
    lambdas: list[float] = field(default_factory=lambda: [0, 1, 4, 16, 256])
    # Rows of the retrieval montage (0 disables it).
    montage_rows: int = 3
    # Save the first seed's teacher / lambda models as orbit_wm checkpoints under output_dir/checkpoints.
    export_checkpoints: bool = True
    wandb: WandbArgs = field(default_factory=WandbArgs)

    def validate(self) -> None:
        for m in self.models:
            parse_model(m)
        bad = [s for s in self.sweeps if s not in SWEEPS]
        if bad:
            raise ValueError(f"unknown --sweeps {bad}; expected a subset of {list(SWEEPS)}.")
        self.budget.validate()


def montage_rows(
    dataset, data: ProtocolData, run: dict, rows: int, seed: int, camera: str = "observation.image"
) -> tuple[list, dict]:
    """Teacher retrievals on real frames: abs-correct, rel-wrong rows whose miss is another episode."""
    test, teacher = run["tests"][seed], run["trained"][seed]["teacher"]
    got = retrievals(teacher, test)
    n = len(test)
    abs_ok, rel_ok = got["abs"] == np.arange(n), got["rel"] == np.arange(n)
    flip = np.flatnonzero(abs_ok & ~rel_ok)
    other = flip[test.episode[got["rel"][flip]] != test.episode[flip]]
    counts = {
        "test_instances": n,
        "abs_correct_rel_wrong": int(len(flip)),
        "of_which_other_episode": int(len(other)),
    }
    cams = dataset.meta.camera_keys
    key = camera if camera in cams else (cams[0] if cams else None)
    if key is None or rows == 0:
        return [], counts

    def frame(i):
        return dataset[int(i)][key].permute(1, 2, 0).numpy()

    h = data.horizon
    out = []
    for i in other[:rows]:
        out.append(
            {
                "obs": frame(test.index[i]),
                "true": frame(test.index[i] + h),
                "abs": frame(test.index[got["abs"][i]] + h),
                "rel": frame(test.index[got["rel"][i]] + h),
                "abs_correct": True,
                "rel_correct": False,
            }
        )
    return out, counts


def export_checkpoints(
    cfg: AblateConfig, dataset, data: ProtocolData, run_: dict, settings
) -> dict[str, str]:
    """The first seed's non-orbit-mean models as orbit_wm checkpoints: {model: folder}."""
    seed = cfg.budget.seeds[0]
    tr, _ = sample_split(data.pairs, seed, cfg.budget.n_train, cfg.budget.n_test)
    train = data.pairs.take(tr)
    out = {}
    for name, predictor in run_["trained"][seed].items():
        if name == "orbit_mean":
            continue  # its training needs the teacher; it is an offline control, not a planner
        mode, lam = parse_model(name)
        path = Path(cfg.output_dir) / "checkpoints" / name
        export_policy(
            predictor, dataset.meta, train, path, mode, lam, settings, cfg.encoder, cfg.exclude_dims
        )
        out[name] = str(path)
    return out


def write_outputs(cfg: AblateConfig, results: dict, montage: list) -> list[Path]:
    out = Path(cfg.output_dir)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figs = [report.figure_main(results["models"], fig_dir / "ranks_agreement.png")]
    if any("rollout" in r for r in results["models"].values()):
        figs.append(report.figure_rollout(results["models"], fig_dir / "rollout_agreement.png"))
    if "n" in results["sweeps"]:
        figs.append(report.figure_n_sweep(results["sweeps"]["n"], fig_dir / "n_sweep.png"))
        figs.append(report.figure_lambda(results["sweeps"]["n"], fig_dir / "lambda_cost.png"))
    if montage:
        figs.append(report.figure_montage(montage, fig_dir / "retrieval_montage.png"))
    results["figures"] = [str(f.relative_to(out)) for f in figs]
    write_results(out, results, report.markdown_report(results))
    return figs


def run_sweeps(cfg: AblateConfig, data: ProtocolData) -> dict:
    """The sweeps `--sweeps` names: n (n sweep and lambda x n), axes (steps and capacity)."""
    sweeps = {}
    if "n" in cfg.sweeps:
        with tqdm(total=len(cfg.budget.seeds) * len(cfg.ns), desc="n x lambda sweep", unit="n") as bar:
            sweeps["n"] = run_n_sweep(
                data,
                cfg.ns,
                cfg.lambdas,
                cfg.budget.seeds,
                cfg.budget.n_test,
                cfg.train,
                progress=lambda s: bar.update(1),
            )
    if "axes" in cfg.sweeps:
        with tqdm(total=3 * len(cfg.budget.seeds), desc="steps/capacity axes", unit="model") as bar:
            sweeps["axes"] = run_axes(
                data,
                cfg.budget.seeds,
                cfg.budget.n_train,
                cfg.budget.n_test,
                cfg.train,
                cfg.budget.long_steps,
                progress=lambda s: bar.update(1),
            )
    return sweeps


def cell_summary(cell_s: dict[str, list[float]]) -> dict[str, float]:
    """Median and slowest training time of the headline grid's cells, and their ratio (a stall
    shows as a slowest cell far above the median)."""
    times = sorted(t for per_seed in cell_s.values() for t in per_seed)
    median = float(np.median(times))
    return {
        "cells": len(times),
        "median_s": round(median, 3),
        "slowest_s": times[-1],
        "slowest_over_median": round(times[-1] / median, 2) if median > 0 else None,
    }


def run(cfg: AblateConfig) -> dict:
    cfg.validate()
    seed_everything(cfg.budget.seeds[0])
    torch.set_grad_enabled(True)
    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root, videos=cfg.encoder.reads_frames)
    encoder = make_encoder(cfg.encoder, state_dim=state_width(dataset))
    cache = encode_with_progress(dataset, encoder, cfg.cache_dir)
    horizon = int(round(cfg.budget.horizon_s * dataset.fps))
    offsets = window_indices(horizon, cfg.budget.window_points)
    data = load_protocol_data(dataset, cache, horizon, offsets, cfg.rollout_hops, cfg.exclude_dims)
    settings = cfg.train
    start = time.perf_counter()
    total = len(cfg.models) * len(cfg.budget.seeds)
    with tqdm(total=total, desc="headline grid", unit="model") as bar:
        run_ = run_headline(
            data,
            cfg.models,
            cfg.budget.seeds,
            cfg.budget.n_train,
            cfg.budget.n_test,
            settings,
            progress=lambda s: (bar.set_postfix_str(s), bar.update(1)),
        )
    sweeps = run_sweeps(cfg, data)
    checkpoints = export_checkpoints(cfg, dataset, data, run_, settings) if cfg.export_checkpoints else {}
    montage, counts = ([], {})
    if "teacher" in cfg.models:
        montage, counts = montage_rows(
            dataset, data, run_, cfg.montage_rows, cfg.budget.seeds[0], cfg.encoder.camera_key
        )
    results = {
        "models": run_["models"],
        "make_break": run_["make_break"],
        "certificate": run_certificate(data, cfg.budget.seeds[0], cfg.budget.n_train, cfg.budget.n_test),
        "sweeps": sweeps,
        "montage": counts,
        **run_metadata("cpu"),
        "seeds": list(cfg.budget.seeds),
        "per_seed": run_["per_seed"],
        "cell_s": run_["cell_s"],
        "cells": cell_summary(run_["cell_s"]),
        "checkpoints": checkpoints,
        "wall_s": round(time.perf_counter() - start, 2),
        "provenance": {
            **dataset_record(cfg.dataset, dataset),
            "encoder": cfg.encoder.name,
            "encoder_note": ENCODER_NOTES[cfg.encoder.name],
            "encoder_weights": cfg.encoder.name_or_path,
            "cache": str(cache.path),
            "n_train": cfg.budget.n_train,
            "n_test": cfg.budget.n_test,
            "steps": cfg.train.steps,
            "horizon_steps": horizon,
            "pairs": len(data.pairs),
        },
        "config": config_record(cfg),
    }
    figs = write_outputs(cfg, results, montage)
    log_wandb(cfg, results, figs)
    return results


def log_wandb(cfg: AblateConfig, results: dict, figs: list[Path]) -> None:
    """One wandb run per (model, seed) cell of the headline grid, the figures on a summary run."""
    base = {
        "dataset": results["provenance"]["dataset"],
        "encoder": cfg.encoder.name,
        "n_train": cfg.budget.n_train,
        "steps": cfg.train.steps,
    }
    for model, per_seed in results["per_seed"].items():
        for seed, metrics in zip(cfg.budget.seeds, per_seed, strict=True):
            wandb_cell(
                cfg.wandb,
                cfg.output_dir,
                "headline",
                f"{model}-seed{seed}",
                {**base, "model": model, "seed": seed},
                metrics,
            )
    wandb_cell(
        cfg.wandb,
        cfg.output_dir,
        "summary",
        "summary",
        base,
        {"models": results["models"]},
        {f.stem: f for f in figs},
    )


def main(argv=None) -> None:
    setup_logging()
    cfg = parse(AblateConfig, argv)
    results = run_or_exit(run, cfg)
    print(report.repair_table(results["models"]))
    print(f"\nwrote {Path(cfg.output_dir) / 'results.json'} and report.md ({results['wall_s']} s)")


if __name__ == "__main__":
    main()
