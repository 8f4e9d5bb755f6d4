"""`make demo`: the whole pipeline on the embedded default, in a few minutes on 2 CPU cores.

collect (120 scripted PushT episodes) -> encode (keypoint encoder) -> ablate (headline models,
3 seeds) -> audit (repaired vs teacher) -> plan-eval (both protocols, short) -> control
(state-only data, the control preset's teacher and lambda 16, goal25 on held-out episodes)
-> ALOHA (80 state-only bimanual transfers from gym-aloha, the ALOHA preset's headline models x
3 seeds, its own results.json under outputs/demo/aloha/) -> pixels (an encoder pretrained on the
frames of 40 separately collected episodes, frozen; teacher, orbit-mean, pooled and lambda 16 on
its latents of the same 120 episodes, outputs/demo/pixels/results.json with the encoder's probe)
-> pixel control (a pose encoder trained on that collection's camera frames, supervised by its
recorded keypoints; the control section's lambda 16 made to read its keypoints from the camera
through it; goal25 and the fixed goal from pixels, outputs/demo/pixels/control/results.json)
-> outputs/demo/.
Idempotent: an existing dataset and latent cache are reused; results are recomputed.
"""

import argparse
import json
import logging
import shutil
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

from lerobot_orbit.cli import ablate, audit, plan_eval
from lerobot_orbit.cli.common import DatasetArgs, parse, setup_logging
from lerobot_orbit.core.io import atomic_write_json
from lerobot_orbit.envs.pusht.collect import collect, summarize

# Wall time of every stage, in order (written to the report and to timings.json).
STAGE_S: dict[str, float] = {}


def step(name: str, fn):
    start = time.perf_counter()
    print(f"\n== {name}", flush=True)
    out = fn()
    STAGE_S[name] = round(time.perf_counter() - start, 1)
    print(f"== {name}: {STAGE_S[name]:.1f} s", flush=True)
    return out


def timing_table(grids: dict[str, dict]) -> str:
    """Each stage's wall time, then each grid's cells: every cell's training time is in its
    results.json (`cell_s`); the table gives the median, the slowest and their ratio."""
    rows = ["| stage | wall s |", "|---|---|"]
    rows += [f"| {name} | {s:.1f} |" for name, s in STAGE_S.items()]
    rows += ["", "| grid | cells | median s | slowest s | slowest / median |", "|---|---|---|---|---|"]
    for name, cells in grids.items():
        c = cells["cells"]
        figures = (c["median_s"], c["slowest_s"], c["slowest_over_median"])
        rows.append(f"| {name} | {c['cells']} | " + " | ".join(f"{x:.2f}" for x in figures) + " |")
    return "\n".join(rows) + "\n"


def ensure_dataset(root: Path, episodes: int, seed: int) -> dict:
    if (root / "meta" / "info.json").is_file():
        print(f"reusing the dataset at {root}")
        meta = root / "meta" / "orbit_collect.json"
        return json.loads(meta.read_text())["summary"] if meta.is_file() else {}
    with tqdm(total=episodes, desc="collect", unit="ep") as bar:
        stats = collect("local/pusht_orbit_demo", root, episodes, seed, on_episode=lambda s: bar.update(1))
    summary = summarize(stats)
    (root / "meta" / "orbit_collect.json").write_text(json.dumps({"summary": summary}, indent=2))
    print(json.dumps(summary, indent=2))
    return summary


REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
CONTROL_PRESET = CONFIGS / "train_control_pusht.yaml"


def ensure_state_dataset(root: Path, repo_id: str, episodes: int, seed: int, wander: float) -> None:
    """A state-only (frame-free) dataset for the control model, collected once and reused."""
    if (root / "meta" / "info.json").is_file():
        print(f"reusing the dataset at {root}")
        return
    with tqdm(total=episodes, desc=f"collect {repo_id}", unit="ep") as bar:
        collect(
            repo_id,
            root,
            episodes,
            seed,
            frames=False,
            wander_prob=wander,
            on_episode=lambda s: bar.update(1),
        )


def train_control(data_root: Path, out: Path, mode: str, steps: int) -> Path:
    """The control preset trained through lerobot-orbit-train (a subprocess: LeRobot's own loop)."""
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [
        str(Path(sys.executable).parent / "lerobot-orbit-train"),
        f"--config_path={CONTROL_PRESET}",
        "--dataset.repo_id=local/pusht_ctrl_demo",
        f"--dataset.root={data_root}",
        f"--output_dir={out}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        f"--policy.orbit.mode={mode}",
    ]
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f"train_{mode}.log", "w") as log:
        subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=True)
    return ckpt


def control_section(out: Path, episodes: int, steps: int, pairs: int, fixed_goal_episodes: int) -> dict:
    """Closed-loop control on the embedded default: state-only data, teacher and lambda 16, on
    goal25 and on gym-pusht's own fixed goal."""
    data, held_out = out / "data" / "pusht_ctrl_demo", out / "data" / "pusht_ctrl_eval"
    ensure_state_dataset(data, "local/pusht_ctrl_demo", episodes, seed=1, wander=0.3)
    ensure_state_dataset(held_out, "local/pusht_ctrl_eval", 100, seed=2, wander=0.0)
    ckpts = {}
    for name, mode in (("teacher", "teacher"), ("lambda_16", "repaired")):
        ckpts[name] = str(train_control(data, out / "control" / name, mode, steps))
    cfg = parse(
        plan_eval.PlanEvalConfig,
        [
            f"--config_path={CONFIGS / 'plan_eval_goal25.yaml'}",
            "--dataset.repo_id=local/pusht_ctrl_eval",
            f"--dataset.root={held_out}",
            f"--output_dir={out / 'control' / 'plan_eval'}",
            f"--episodes={pairs}",
            "--protocols=[goal25,fixed_goal]",  # gym-pusht's own task after goal25 (its digits unchanged)
            f"--fixed_goal_episodes={fixed_goal_episodes}",
        ],
    )
    cfg.checkpoints = ckpts
    return plan_eval.run(cfg)


def aloha_section(out: Path, episodes: int) -> dict:
    """The second morphology: gym-aloha's bimanual transfer through lerobot-orbit-ablate."""
    from lerobot_orbit.cli import collect as collect_cli

    root = out / "data" / "aloha_orbit_demo"
    if (root / "meta" / "info.json").is_file():
        print(f"reusing the dataset at {root}")
    else:
        ccfg = collect_cli.resolve(
            parse(
                collect_cli.CollectConfig,
                [
                    "--env.type=aloha",
                    "--repo_id=local/aloha_orbit_demo",
                    f"--root={root}",
                    f"--num_episodes={episodes}",
                    "--min_steps=500",
                    "--frames=false",
                    "--wander_prob=0.2",
                ],
            )
        )
        with tqdm(total=episodes, desc="collect aloha", unit="ep") as bar:
            _, summary = collect_cli.run_collect(ccfg, on_episode=lambda s: bar.update(1))
        (root / "meta" / "orbit_collect.json").write_text(json.dumps({"summary": summary}, indent=2))
        print(json.dumps(summary, indent=2))
    acfg = parse(
        ablate.AblateConfig,
        [
            f"--config_path={CONFIGS / 'ablate_aloha.yaml'}",
            "--dataset.repo_id=local/aloha_orbit_demo",
            f"--dataset.root={root}",
            f"--cache_dir={out / 'cache'}",
            f"--output_dir={out / 'aloha'}",
        ],
    )
    return ablate.run(acfg)


def pixel_section(out: Path, audit_root: Path, episodes: int, steps: int) -> dict:
    """The audit from camera frames: an encoder pretrained on a separate collection's frames
    (self-supervised, lerobot-orbit-pretrain), frozen, then the headline models on its latents."""
    from lerobot_orbit.cli import pretrain

    root = out / "data" / "pusht_pretrain_demo"
    if (root / "meta" / "info.json").is_file():
        print(f"reusing the dataset at {root}")
    else:
        with tqdm(total=episodes, desc="collect (frames, for the encoder)", unit="ep") as bar:
            collect("local/pusht_pretrain_demo", root, episodes, seed=5, on_episode=lambda s: bar.update(1))
    encoder_dir = out / "pixels" / "encoder"
    pcfg = parse(
        pretrain.PretrainConfig,
        [
            f"--config_path={CONFIGS / 'pretrain_pusht.yaml'}",
            "--dataset.repo_id=local/pusht_pretrain_demo",
            f"--dataset.root={root}",
            f"--output_dir={encoder_dir}",
            f"--frames_cache_dir={out / 'cache'}",
            f"--train.steps={steps}",
            "--overwrite=true",
            "--wandb.enable=false",
        ],
    )
    encoder = pretrain.run(pcfg)
    acfg = parse(
        ablate.AblateConfig,
        [
            f"--config_path={CONFIGS / 'ablate_demo.yaml'}",
            "--dataset.repo_id=local/pusht_orbit_demo",
            f"--dataset.root={audit_root}",
            "--encoder.name=resnet",
            f"--encoder.name_or_path={encoder_dir}",
            f"--cache_dir={out / 'cache'}",
            f"--output_dir={out / 'pixels'}",
            "--models=[teacher,orbit_mean,lambda_0,lambda_16]",
            "--montage_rows=0",
            "--export_checkpoints=false",
        ],
    )
    results = ablate.run(acfg)
    keys = ("probe", "probe_random_init", "train_episodes", "heldout_episodes", "settings", "train_s")
    results["encoder"] = {"path": str(encoder_dir), **{k: encoder[k] for k in keys}}
    atomic_write_json(out / "pixels" / "results.json", results)
    return results


def pixel_control_section(out: Path, steps: int, pairs: int, fixed_goal_episodes: int) -> dict:
    """Control from the camera: a pose encoder pretrained on the pixel section's frames (supervised
    by their recorded keypoints), the control section's lambda 16 reading its keypoints through it
    (`policies/orbit_wm/camera.py`), goal25 and the fixed goal from pixels."""
    from lerobot_orbit.cli import pretrain
    from lerobot_orbit.policies.orbit_wm.camera import read_camera

    encoder_dir = out / "pixels" / "pose_encoder"
    pcfg = parse(
        pretrain.PretrainConfig,
        [
            "--dataset.repo_id=local/pusht_pretrain_demo",
            f"--dataset.root={out / 'data' / 'pusht_pretrain_demo'}",
            f"--output_dir={encoder_dir}",
            f"--frames_cache_dir={out / 'cache'}",
            "--train.objective=pose",
            f"--train.steps={steps}",
            "--overwrite=true",
            "--wandb.enable=false",
        ],
    )
    encoder = pretrain.run(pcfg)
    state_ckpt = out / "control" / "lambda_16" / "checkpoints" / "last" / "pretrained_model"
    camera_ckpt = out / "pixels" / "control" / "lambda_16" / "checkpoints" / "last" / "pretrained_model"
    read_camera(state_ckpt, encoder_dir, camera_ckpt, overwrite=True)
    held_out = out / "data" / "pusht_ctrl_eval"
    cfg = parse(
        plan_eval.PlanEvalConfig,
        [
            f"--config_path={CONFIGS / 'plan_eval_goal25.yaml'}",
            "--dataset.repo_id=local/pusht_ctrl_eval",
            f"--dataset.root={held_out}",
            f"--output_dir={out / 'pixels' / 'control'}",
            f"--episodes={pairs}",
            "--protocols=[goal25,fixed_goal]",
            f"--fixed_goal_episodes={fixed_goal_episodes}",
        ],
    )
    cfg.checkpoints = {"lambda_16": str(camera_ckpt)}
    results = plan_eval.run(cfg)
    results["encoder"] = {"path": str(encoder_dir), **{k: encoder[k] for k in ("probe", "train_s")}}
    atomic_write_json(out / "pixels" / "control" / "results.json", results)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--episodes", type=int, default=120)
    parser.add_argument("--plan_episodes", type=int, default=10)
    parser.add_argument("--control_episodes", type=int, default=1000)
    parser.add_argument("--control_steps", type=int, default=3000)
    parser.add_argument("--control_pairs", type=int, default=30)
    parser.add_argument("--control_fixed_goal", type=int, default=10, help="fixed_goal episodes per row")
    parser.add_argument("--aloha_episodes", type=int, default=80, help="0 skips the ALOHA section")
    parser.add_argument("--pixel_episodes", type=int, default=40, help="0 skips the pixel section")
    parser.add_argument("--pixel_steps", type=int, default=400, help="pretraining steps of the encoder")
    parser.add_argument("--pose_steps", type=int, default=600, help="pretraining steps of the pose encoder")
    args = parser.parse_args()
    setup_logging(logging.WARNING)
    out, data_root = args.out, args.out / "data" / "pusht_orbit_demo"
    dataset = DatasetArgs(repo_id="local/pusht_orbit_demo", root=str(data_root))
    summary = step("collect", lambda: ensure_dataset(data_root, args.episodes, seed=0))
    dataset_flags = [f"--dataset.repo_id={dataset.repo_id}", f"--dataset.root={dataset.root}"]
    acfg = parse(
        ablate.AblateConfig,
        [
            f"--config_path={CONFIGS / 'ablate_demo.yaml'}",
            *dataset_flags,
            f"--cache_dir={out / 'cache'}",
            f"--output_dir={out}",
        ],
    )
    results = step("encode + ablate (headline models x 3 seeds)", lambda: ablate.run(acfg))
    ck = results["checkpoints"]
    audit_cfg = audit.AuditConfig(
        policy_path=Path(ck["lambda_16"]),
        reference_path=Path(ck["teacher"]),
        dataset=dataset,
        cache_dir=out / "cache",
        output_dir=out / "audit",
    )
    audited = step("audit lambda_16 against the teacher", lambda: audit.run(audit_cfg))
    pcfg = parse(
        plan_eval.PlanEvalConfig,
        [
            f"--config_path={CONFIGS / 'plan_eval_demo.yaml'}",
            *dataset_flags,
            f"--output_dir={out / 'plan_eval'}",
            f"--episodes={args.plan_episodes}",
        ],
    )
    pcfg.checkpoints = {name: str(ck[name]) for name in ("teacher", "lambda_0", "lambda_16")}
    planned = step("closed-loop plan-eval", lambda: plan_eval.run(pcfg))
    control = step(
        "closed-loop control (state-only data, control preset, goal25 and fixed_goal)",
        lambda: control_section(
            out, args.control_episodes, args.control_steps, args.control_pairs, args.control_fixed_goal
        ),
    )
    aloha = None
    if args.aloha_episodes:
        aloha = step(
            "ALOHA: gym-aloha bimanual transfers, headline models x 3 seeds",
            lambda: aloha_section(out, args.aloha_episodes),
        )
    pixels = None
    if args.pixel_episodes:
        pixels = step(
            "pixels: encoder pretrained on frames, headline models x 3 seeds on its latents",
            lambda: pixel_section(out, data_root, args.pixel_episodes, args.pixel_steps),
        )
    pixel_control = None
    if args.pixel_episodes:
        pixel_control = step(
            "pixel control: pose encoder, lambda 16 from the camera, goal25 and fixed_goal",
            lambda: pixel_control_section(out, args.pose_steps, args.control_pairs, args.control_fixed_goal),
        )
    with open(out / "report.md", "a") as f:
        f.write("\n## Audit of the λ=16 checkpoint against the teacher\n")
        f.write(ablate.report.make_break_table(audited["make_break"]) + "\n")
        f.write(f"\n## Closed loop in gym-pusht ({args.plan_episodes} episodes per row)\n")
        f.write(plan_eval.markdown({k: v for k, v in planned.items() if k != "meta"}))
        f.write(
            f"\n## Closed-loop control: control preset, {args.control_episodes} state-only episodes, "
            f"{args.control_steps} steps, {args.control_pairs} held-out goal25 pairs, "
            f"{args.control_fixed_goal} fixed_goal episodes per row\n"
        )
        f.write(plan_eval.markdown({k: v for k, v in control.items() if k != "meta"}))
        f.write(f"\n## Dataset\n```\n{json.dumps(summary, indent=2)}\n```\n")
        if aloha is not None:
            f.write(f"\n## ALOHA ({args.aloha_episodes} episodes; full report in aloha/report.md)\n")
            f.write(ablate.report.gap_table(aloha["models"]) + "\n\n")
            f.write(ablate.report.repair_table(aloha["models"]) + "\n")
        if pixels is not None:
            f.write("\n## From camera frames (pretrained ResNet encoder; full report in pixels/report.md)\n")
            f.write(ablate.report.gap_table(pixels["models"]) + "\n\n")
            f.write(ablate.report.repair_table(pixels["models"]) + "\n")
            f.write(f"\nEncoder probe on held-out episodes: {json.dumps(pixels['encoder']['probe'])}\n")
        if pixel_control is not None:
            f.write(
                "\n## Closed-loop control from camera frames (the control section's λ=16 reading its "
                "keypoints through the pose encoder; pixels/control/results.json)\n"
            )
            f.write(
                plan_eval.markdown({k: v for k, v in pixel_control.items() if k not in ("meta", "encoder")})
            )
            probe = json.dumps(pixel_control["encoder"]["probe"])
            f.write(f"\nPose encoder probe on held-out episodes: {probe}\n")
    grids = {"headline (keypoints)": results}
    grids.update({"ALOHA": aloha} if aloha is not None else {})
    grids.update({"pixels": pixels} if pixels is not None else {})
    timings = timing_table(grids)
    with open(out / "report.md", "a") as f:
        f.write("\n## Wall time of each stage and of each grid's cells\n" + timings)
    atomic_write_json(
        out / "timings.json",
        {
            "stages_s": STAGE_S,
            "grids": {k: {"cells": v["cells"], "cell_s": v["cell_s"]} for k, v in grids.items()},
        },
    )
    print(ablate.report.repair_table(results["models"]))
    print(plan_eval.markdown({k: v for k, v in planned.items() if k != "meta"}))
    print(plan_eval.markdown({k: v for k, v in control.items() if k != "meta"}))
    if aloha is not None:
        print("\nALOHA\n" + ablate.report.repair_table(aloha["models"]))
    if pixels is not None:
        print("\nPixels\n" + ablate.report.repair_table(pixels["models"]))
    if pixel_control is not None:
        print(
            "\nControl from pixels\n"
            + plan_eval.markdown({k: v for k, v in pixel_control.items() if k not in ("meta", "encoder")})
        )
    print("\n" + timings)
    print(f"\nreport: {out / 'report.md'}")


if __name__ == "__main__":
    main()
