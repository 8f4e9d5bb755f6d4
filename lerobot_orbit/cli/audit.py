"""`lerobot-orbit-audit`: is this trained world model safe to plan with in either notation?

    lerobot-orbit-audit --policy_path=outputs/train/repaired/checkpoints/last/pretrained_model \\
        --dataset.root=outputs/data/pusht_orbit --output_dir=outputs/audit/repaired

Prints and writes the admissibility certificate, per-view rank and R@10, collapse, agreement
mean/worst, action selection per view, rollout agreement, and (with --reference_path, e.g. a
teacher) the make/break verdict of Definition 1, as results.json plus report.md.

A LeRobot TD-MPC checkpoint (stock, or trained with `--policy.type=tdmpc --orbit.lambda=16`) gets
the TD-MPC audit instead (`lerobot_orbit.audit.tdmpc`): per-hop agreement of its latent rollouts
across abs and rel, retrieval of the true next latent under each view, its consistency loss per
view, its action effect (and with --env=pusht, the simulator's), and make/break against
--reference_path (the stock-trained TD-MPC).
"""

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_orbit.audit.experiments import (
    aggregate,
    heldout_chains,
    load_protocol_data,
    make_break_table,
    run_certificate,
)
from lerobot_orbit.audit.protocol import N_TEST, N_TRAIN, Pairs, evaluate, per_sample, split_episodes
from lerobot_orbit.audit.tdmpc import audit_tdmpc
from lerobot_orbit.cli.common import (
    DatasetArgs,
    config_record,
    dataset_record,
    encode_with_progress,
    parse,
    run_metadata,
    run_or_exit,
    seed_everything,
    setup_logging,
    write_results,
)
from lerobot_orbit.datasets.reading import open_dataset
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint
from lerobot_orbit.report import tables as report

log = logging.getLogger(__name__)


@dataclass
class AuditConfig:
    # Checkpoint folder written by lerobot-orbit-train (…/checkpoints/last/pretrained_model).
    policy_path: Path | None = None
    # Optional second checkpoint (e.g. the teacher) for the make/break verdict against it.
    reference_path: Path | None = None
    dataset: DatasetArgs = field(default_factory=DatasetArgs)
    cache_dir: Path = Path("outputs/cache")
    output_dir: Path = Path("outputs/audit")
    # Pool size of retrieval and action selection, and rollout hops.
    n_test: int = N_TEST
    rollout_hops: int = 2
    # Which episodes form the pool: "test" (the fifth of the episodes held out by --seed's split)
    # or "all".
    episodes: str = "test"
    seed: int = 0
    # TD-MPC checkpoints: an environment adapter with a simulator replay (pusht) to measure the
    # action effect against what the simulator does under the same commands. None: no replay.
    env: str | None = None
    # TD-MPC checkpoints: also its reward and value heads against the returns of the audited
    # episodes (what its own MPPI plans with).
    value: bool = False
    # TD-MPC checkpoints on PushT: also what the rollout knows of the scene, hop by hop (the agent
    # and the block keypoints read off the rolled latents, against predicting no motion).
    scene: bool = False
    scene_steps: int = 3000


def pool_rows(pairs: Pairs, cfg: AuditConfig) -> np.ndarray:
    rows = np.arange(len(pairs))
    if cfg.episodes == "test":
        _, test_eps = split_episodes(pairs.episode, cfg.seed)
        rows = rows[np.isin(pairs.episode, list(test_eps))]
    elif cfg.episodes != "all":
        raise ValueError(f"--episodes must be 'test' or 'all', got {cfg.episodes!r}.")
    if len(rows) < 32:
        raise ValueError(f"only {len(rows)} pairs in the audit pool; need >= 32 (use --episodes=all).")
    rng = np.random.default_rng(cfg.seed)
    return np.sort(rng.choice(rows, min(cfg.n_test, len(rows)), replace=False))


def checkpoint_type(path: Path) -> str | None:
    config = Path(path) / "config.json"
    try:
        return json.loads(config.read_text()).get("type")
    except (OSError, ValueError, AttributeError):
        return None  # load_orbit_checkpoint says what is wrong with the file


def run_tdmpc(cfg: AuditConfig) -> dict:

    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root)
    results = audit_tdmpc(
        cfg.policy_path,
        dataset,
        cfg.n_test,
        cfg.seed,
        cfg.reference_path,
        cfg.episodes,
        cfg.env,
        cfg.value,
        cfg.scene,
        cfg.scene_steps,
    )
    results.update(
        {
            **run_metadata("cpu"),
            "seeds": [cfg.seed],
            "provenance": {
                **dataset_record(cfg.dataset, dataset),
                "model": f"tdmpc checkpoint {cfg.policy_path}",
            },
            "config": config_record(cfg),
        }
    )
    models = {
        "model": results["model"],
        **({"reference": results["reference"]} if "reference" in results else {}),
    }
    text = "# TD-MPC audit\n\n" + report.tdmpc_audit_table(models, reference="reference") + "\n"
    if "value" in results:
        heads = {
            "model": results["value"],
            **({"reference": results["reference_value"]} if "reference_value" in results else {}),
        }
        text += "\n" + report.tdmpc_value_table(heads) + "\n"
    if "scene" in results:
        scenes = {
            "model": results["scene"],
            **({"reference": results["reference_scene"]} if "reference_scene" in results else {}),
        }
        text += "\n" + report.tdmpc_scene_table(scenes) + "\n"
    if results.get("make_break"):
        text += "\n" + report.make_break_table(results["make_break"]) + "\n"
    write_results(cfg.output_dir, results, text)
    results["report"] = text
    return results


def run(cfg: AuditConfig) -> dict:
    if cfg.policy_path is None:
        raise ValueError("pass --policy_path=<checkpoint folder>.")
    seed_everything(cfg.seed)
    if checkpoint_type(cfg.policy_path) == "tdmpc":
        return run_tdmpc(cfg)
    policy = load_orbit_checkpoint(cfg.policy_path)
    dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root, videos=policy.config.encoder.reads_frames)
    if dataset.fps != policy.config.fps:
        raise ValueError(
            f"dataset fps {dataset.fps} != policy fps {policy.config.fps}: audit on data at the "
            "frame rate the model was trained on."
        )
    cache = encode_with_progress(dataset, policy.encoder, cfg.cache_dir)
    data = load_protocol_data(
        dataset,
        cache,
        policy.config.horizon_steps,
        policy.config.window_offsets,
        cfg.rollout_hops,
        policy.config.orbit.exclude_dims,
    )
    test = data.pairs.take(pool_rows(data.pairs, cfg))
    chains = heldout_chains(data, cfg.seed, cfg.n_test)
    metrics = evaluate(
        policy.predictor,
        test,
        chains,
        cfg.seed,
        canonical=policy.config.orbit.canonical,
        heldout="rel" if policy.config.orbit.canonical == "abs" else "abs",
    )
    samples = {"model": [per_sample(policy.predictor, test)]}
    if cfg.reference_path is not None:
        reference = load_orbit_checkpoint(cfg.reference_path, "--reference_path")
        samples["teacher"] = [per_sample(reference.predictor, test)]
    results = {
        "models": {"model": aggregate([metrics])},  # one seed, in the grid's mean/std shape
        "make_break": make_break_table(samples) if "teacher" in samples else {},
        "certificate": run_certificate(data, cfg.seed, N_TRAIN, cfg.n_test),
        **run_metadata(str(policy.config.device)),
        "seeds": [cfg.seed],
        "provenance": {
            **dataset_record(cfg.dataset, dataset),
            "encoder": policy.config.encoder.name,
            "encoder_note": f"checkpoint {cfg.policy_path}",
            "n_train": "n/a (trained checkpoint)",
            "n_test": len(test),
            "steps": "n/a",
            "mode": policy.config.orbit.mode,
            "lambda": policy.config.orbit.lambda_,
        },
        "config": config_record(cfg),
    }
    write_results(cfg.output_dir, results, report.markdown_report(results))
    return results


def main(argv=None) -> None:
    setup_logging()
    cfg = parse(AuditConfig, argv)
    results = run_or_exit(run, cfg)
    if "report" in results:  # a TD-MPC checkpoint
        print(results["report"])
        print(f"wrote {Path(cfg.output_dir) / 'results.json'}")
        return
    print(report.certificate_table(results["certificate"]))
    print(report.repair_table(results["models"]))
    if results["make_break"]:
        print(report.make_break_table(results["make_break"]))
    print(f"\nwrote {Path(cfg.output_dir) / 'results.json'}")


if __name__ == "__main__":
    main()
