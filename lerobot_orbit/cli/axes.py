"""`lerobot-orbit-axes`: find the notations a model breaks on, certify them, repair on all of them.

    lerobot-orbit-axes --dataset.root=outputs/data/pusht_orbit \\
        --policy_path=outputs/ablate/checkpoints/teacher --output_dir=outputs/axes

Every registered notation (`lerobot_orbit.core.views.NOTATIONS`: abs, rel, step deltas,
chunk-relative, other units, a flipped sign, rotated and translated planar frames, and two
lossy summaries) gets the admissibility certificate against `abs`. With `--policy_path`, the
checkpoint is measured on every certified notation (collapse, agreement, selection) and ranked:
"this model breaks most on ...". With `--transfer=true`, protocol models (teacher, repaired on
{abs, rel}, repaired on every certified notation but `--heldout`) are trained per seed and
measured on every certified notation. Writes results.json, report.md and axes.png.
"""

import logging
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from lerobot_orbit.audit.axes import (
    axes_figure,
    candidate_notations,
    certify_notations,
    measure_notations,
    ranked,
    run_transfer,
)
from lerobot_orbit.audit.experiments import load_protocol_data
from lerobot_orbit.audit.protocol import (
    Budget,
    TrainSettings,
    sample_split,
)
from lerobot_orbit.cli.common import (
    DatasetArgs,
    config_record,
    encode_with_progress,
    parse,
    run_metadata,
    run_or_exit,
    seed_everything,
    setup_logging,
    write_results,
)
from lerobot_orbit.core.io import atomic_write
from lerobot_orbit.core.loss import PAPER_LAMBDA
from lerobot_orbit.core.views import window_indices
from lerobot_orbit.datasets.reading import open_dataset
from lerobot_orbit.latents.encoders import EncoderConfig, make_encoder, reads_frames
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint
from lerobot_orbit.report.tables import table

log = logging.getLogger(__name__)


@dataclass
class AxesConfig:
    dataset: DatasetArgs = field(default_factory=DatasetArgs)
    # A checkpoint to measure on every certified notation (optional).
    policy_path: Path | None = None
    # Without a checkpoint: the encoder of the protocol data.
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    cache_dir: Path = Path("outputs/cache")
    output_dir: Path = Path("outputs/axes")
    # Notations to examine (default: every registered one but abs).
    notations: list[str] | None = None
    # Seeds, pair counts and (without a checkpoint) the window, as in lerobot-orbit-ablate.
    budget: Budget = field(default_factory=Budget)
    # Train and compare protocol models on the certified notations (see the module docstring).
    transfer: bool = False
    heldout: str = "rot90"
    lambda_: float = PAPER_LAMBDA
    # The protocol's training settings, as in lerobot-orbit-ablate (`--train.steps=800 ...`).
    train: TrainSettings = field(default_factory=TrainSettings)

    def validate(self) -> None:
        candidate_notations(self.notations)
        self.budget.validate()
        if self.policy_path is None and not self.transfer:
            log.info("no --policy_path and --transfer=false: only the certificates are computed.")


def markdown(results: dict) -> str:
    """The report: certificates, the checkpoint per notation, and the transfer experiment."""
    certs = [
        [n, c["verdict"], f"{c['task_r2_gap']:.4f}", f"{c['r2_joint']:.4f}", f"{c['r2_action_only']:.4f}"]
        + [str(c["declared_lossy"])]
        for n, c in results["certificates"].items()
    ]
    header = ["notation", "verdict", "task R2 gap", "R2 joint", "R2 action only", "declared lossy"]
    parts = ["## Certificates (each notation against abs)", "", table(header, certs)]
    if "model" in results:
        parts += ["", "## The checkpoint on every certified notation", ""]
        if results["ranked"]:
            worst, factor = results["ranked"][0]
            parts += [f"This model breaks most on **{worst}** (collapse x{factor:.1f}).", ""]
        keys = [("rank", 1), ("collapse", 2), ("cos_mean", 3), ("cos_worst", 3), ("select", 3)]
        rows = [[v, *(f"{m[k]:.{d}f}" for k, d in keys)] for v, m in results["model"].items()]
        parts.append(table(["notation", "rank", "collapse", "cos mean", "cos worst", "select"], rows))
    if "transfer" in results:
        t = results["transfer"]
        parts += ["", f"## Transfer (held out of every training set: {t['heldout']}; seeds {t['seeds']})", ""]
        axes = list(next(iter(t["models"].values()))["axes"])
        rows = [
            [name, ", ".join(m["trained_views"])]
            + [
                f"{m['axes'][a]['collapse']['mean']:.2f} / {m['axes'][a]['cos_worst']['mean']:.3f}"
                for a in axes
            ]
            for name, m in t["models"].items()
        ]
        parts.append(table(["model", "trained views", *(f"{a} collapse / cos worst" for a in axes)], rows))
    return "\n".join(parts) + "\n"


def run(cfg: AxesConfig) -> dict:
    cfg.validate()
    budget = cfg.budget
    seed = budget.seeds[0]
    seed_everything(seed)
    names = candidate_notations(cfg.notations)
    policy = None
    if cfg.policy_path is not None:
        policy = load_orbit_checkpoint(cfg.policy_path)
    encoder = policy.encoder if policy is not None else make_encoder(cfg.encoder)
    encoder_name = policy.config.encoder.name if policy is not None else cfg.encoder.name
    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root, videos=reads_frames(encoder_name))
    cache = encode_with_progress(dataset, encoder, cfg.cache_dir)
    if policy is not None:
        horizon, offsets = policy.config.horizon_steps, policy.config.window_offsets
    else:
        horizon = int(round(budget.horizon_s * dataset.fps))
        offsets = window_indices(horizon, budget.window_points)
    data = load_protocol_data(dataset, cache, horizon, offsets, 1)
    certificates = certify_notations(data.pairs, names, seed, budget.n_train, budget.n_test)
    certified = [n for n, c in certificates.items() if c["certified"]]
    results: dict = {"certificates": certificates, "certified": certified}
    if policy is not None:
        tr, te = sample_split(data.pairs, seed, budget.n_train, budget.n_test, clip=True)
        measured = measure_notations(
            policy.predictor, data.pairs.take(tr), data.pairs.take(te), certified, seed
        )
        results["model"], results["ranked"] = measured, ranked(measured)
    if cfg.transfer:
        settings = cfg.train
        with tqdm(total=3 * len(budget.seeds), desc="transfer", unit="model") as bar:
            results["transfer"] = run_transfer(
                data.pairs,
                certified,
                cfg.heldout,
                budget.seeds,
                budget.n_train,
                budget.n_test,
                settings,
                cfg.lambda_,
                progress=lambda _: bar.update(),
            )
    results.update(run_metadata("cpu"))
    results["provenance"] = {
        "dataset": str(cfg.dataset.root or cfg.dataset.repo_id),
        "encoder": encoder_name,
        "checkpoint": str(cfg.policy_path) if cfg.policy_path else None,
        "horizon_steps": horizon,
        "pairs": len(data.pairs),
    }
    results["config"] = config_record(cfg)
    out = Path(cfg.output_dir)
    write_results(out, results, markdown(results))
    if "model" in results or "transfer" in results:
        atomic_write(out / "axes.png", lambda f: axes_figure(results, f))
    return results


def main(argv=None) -> None:
    setup_logging()
    cfg = parse(AxesConfig, argv)
    results = run_or_exit(run, cfg)
    print(markdown(results))
    print(f"wrote {Path(cfg.output_dir) / 'results.json'}")


if __name__ == "__main__":
    main()
