"""`make demo`: the project on 2 CPU cores in about 15 minutes, led by the models it ships.

1. shipped models (`pretrained/`): stock `lerobot-eval` on gym-pusht's fixed goal, from state and
   from the camera, in both notations, the teacher's `rel` collapse beside them, hold and the
   scripted pusher as baselines, each card's figures beside the demo's few episodes;
2. the audit from scratch: 120 scripted PushT episodes, the keypoint encoder, the headline models
   x 3 seeds, make/break of λ=16 against the teacher, the paper's one-shot 32-candidate selection
   in closed loop (a plumbing check at this budget);
3. control from scratch: the shipped model's preset on 600 state-only episodes and 1,500 steps
   (the shipped model: 20,000 episodes, 60,000 steps), teacher and λ=1, goal25 on held-out pairs;
4. ALOHA: gym-aloha bimanual transfers, the teacher, λ=0 and λ=16 x 2 seeds at half the
   protocol's steps, and the transfer in closed loop (the data's script and hold);
5. pixels: an encoder pretrained on a separate collection's frames (self-supervised), frozen, the
   same three models on its latents (frames drawn from the recorded states); then a pose
   encoder on those frames and section 3's λ=1 reading the camera through it, goal25 from pixels.
Every training loop's median and slowest step, wandb's share of the CPU and each stage's wall
time close the report (outputs/demo/report.md). Idempotent: datasets and latent caches are reused.
"""

import argparse
import json
import logging
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

from lerobot_orbit.bench import card, stock_eval
from lerobot_orbit.cli import ablate, audit, plan_eval
from lerobot_orbit.cli.common import DatasetArgs, parse, setup_logging
from lerobot_orbit.core.io import atomic_write_json
from lerobot_orbit.core.steps import summaries
from lerobot_orbit.envs.pusht.collect import collect, summarize
from lerobot_orbit.integration import STEP_TIMES
from lerobot_orbit.report import shipped

# Wall time of every stage, in order (written to the report and to timings.json).
STAGE_S: dict[str, float] = {}


def step(name: str, fn):
    start = time.perf_counter()
    print(f"\n== {name}", flush=True)
    out = fn()
    STAGE_S[name] = round(time.perf_counter() - start, 1)
    print(f"== {name}: {STAGE_S[name]:.1f} s", flush=True)
    return out


def ensure_dataset(root: Path, episodes: int, seed: int) -> dict:
    if (root / "meta" / "info.json").is_file():
        print(f"reusing the dataset at {root}")
        meta = root / "meta" / "orbit_collect.json"
        return json.loads(meta.read_text())["summary"] if meta.is_file() else {}
    with tqdm(total=episodes, desc="collect", unit="ep") as bar:
        # state-only: the pixel section draws its frames from the recorded states (envs/pusht/render.py)
        stats = collect(
            "local/pusht_orbit_demo", root, episodes, seed, frames=False, on_episode=lambda s: bar.update(1)
        )
    summary = summarize(stats)
    (root / "meta" / "orbit_collect.json").write_text(json.dumps({"summary": summary}, indent=2))
    print(json.dumps(summary, indent=2))
    return summary


REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
CONTROL_PRESET = CONFIGS / "train_control_pusht.yaml"
BIN = Path(sys.executable).parent
# The control section's models: name -> --policy.orbit.mode (the preset's λ is the shipped model's).
CONTROL_MODELS = {"teacher": "teacher", "lambda_1": "repaired"}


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


def one_thread_env() -> dict:
    """The environment of a subprocess run beside another: one intra-op thread each, so two share
    the two cores without their thread pools fighting."""
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def in_parallel(jobs: dict[str, tuple[list[str], Path]]) -> None:
    """Run {name: (command, log file)} side by side, one thread each; raise if any failed."""
    procs = {}
    for name, (cmd, log) in jobs.items():
        log.parent.mkdir(parents=True, exist_ok=True)
        procs[name] = (
            subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=one_thread_env()),
            log,
        )
    failed = [f"{name} (see {log})" for name, (p, log) in procs.items() if p.wait()]
    if failed:
        raise SystemExit(f"demo: {', '.join(failed)} failed")


def train_command(data_root: Path, repo_id: str, out: Path, mode: str, steps: int) -> list[str]:
    """The control preset trained through lerobot-orbit-train (LeRobot's own loop)."""
    return [
        str(BIN / "lerobot-orbit-train"),
        f"--config_path={CONTROL_PRESET}",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={data_root}",
        f"--output_dir={out}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        f"--policy.orbit.mode={mode}",
    ]


def control_section(out: Path, episodes: int, steps: int, pairs: int) -> dict:
    """Control from scratch: state-only data, the shipped model's preset as teacher and λ=1 (trained
    side by side), goal25 on held-out pairs."""
    data, held_out = out / "data" / "pusht_ctrl_demo", out / "data" / "pusht_ctrl_eval"
    ensure_state_dataset(data, "local/pusht_ctrl_demo", episodes, seed=1, wander=0.3)
    ensure_state_dataset(held_out, "local/pusht_ctrl_eval", 100, seed=2, wander=0.0)
    runs = {name: out / "control" / name for name in CONTROL_MODELS}
    for run in runs.values():
        shutil.rmtree(run, ignore_errors=True)
    jobs = {
        name: (
            train_command(data, "local/pusht_ctrl_demo", runs[name], mode, steps),
            run.parent / f"train_{name}.log",
        )
        for (name, mode), run in zip(CONTROL_MODELS.items(), runs.values(), strict=True)
    }
    in_parallel(jobs)
    ckpts = {name: str(run / "checkpoints" / "last" / "pretrained_model") for name, run in runs.items()}
    cfg = parse(
        plan_eval.PlanEvalConfig,
        [
            f"--config_path={CONFIGS / 'plan_eval_goal25.yaml'}",
            "--dataset.repo_id=local/pusht_ctrl_eval",
            f"--dataset.root={held_out}",
            f"--output_dir={out / 'control' / 'plan_eval'}",
            f"--episodes={pairs}",
        ],
    )
    cfg.checkpoints = ckpts
    results = plan_eval.run(cfg)
    results["step_times"] = {name: json.loads((run / STEP_TIMES).read_text()) for name, run in runs.items()}
    return results


def baselines(protocol: str, episodes: int, out: Path, *flags: str) -> dict:
    """A plan-eval protocol's rows with no checkpoint (its baselines), `episodes` each."""
    cfg = parse(
        plan_eval.PlanEvalConfig,
        [f"--protocols=[{protocol}]", f"--episodes={episodes}", f"--output_dir={out}", *flags],
    )
    return plan_eval.run(cfg)[protocol]


# The budget of the demo's ALOHA and camera-frame grids: the teacher, pooled λ=0 and λ=16 (the
# collapse and its repair), 2 of the protocol's 3 seeds, 400 of its 800 steps a model.
DEMO_GRID = ["--models=[teacher,lambda_0,lambda_16]", "--budget.seeds=[0,1]", "--train.steps=400"]
DEMO_GRID_NOTE = "teacher, λ=0 and λ=16 x 2 seeds, 400 steps"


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
            *DEMO_GRID,
        ],
    )
    results = ablate.run(acfg)
    loop = out / "aloha" / "transfer_cube"
    results["transfer_cube"] = baselines("transfer_cube", episodes // 4, loop, "--seed=7")
    return results


def pixel_section(out: Path, audit_root: Path, episodes: int, steps: int) -> dict:
    """The audit from camera frames: an encoder pretrained on a separate collection's frames
    (self-supervised, lerobot-orbit-pretrain), frozen, then the headline models on its latents."""
    from lerobot_orbit.cli import pretrain

    root = out / "data" / "pusht_pretrain_demo"
    if (root / "meta" / "info.json").is_file():
        print(f"reusing the dataset at {root}")
    else:
        with tqdm(total=episodes, desc="collect (frames, for the encoder)", unit="ep") as bar:
            collect(
                "local/pusht_pretrain_demo",
                root,
                episodes,
                seed=5,
                frames=False,
                on_episode=lambda s: bar.update(1),
            )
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
            *DEMO_GRID,
            "--montage_rows=0",
            "--export_checkpoints=false",
        ],
    )
    results = ablate.run(acfg)
    keys = ("probe", "probe_random_init", "train_episodes", "heldout_episodes", "settings", "train_s")
    results["encoder"] = {"path": str(encoder_dir), **{k: encoder[k] for k in keys}}
    atomic_write_json(out / "pixels" / "results.json", results)
    return results


def pixel_control_section(out: Path, steps: int, pairs: int) -> dict:
    """Control from the camera: a pose encoder pretrained on the pixel section's frames (supervised
    by their recorded keypoints), the control section's λ=1 reading its keypoints through it
    (`policies/orbit_wm/camera.py`), goal25 from pixels."""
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
    state_ckpt = out / "control" / "lambda_1" / "checkpoints" / "last" / "pretrained_model"
    camera_ckpt = out / "pixels" / "control" / "lambda_1" / "checkpoints" / "last" / "pretrained_model"
    read_camera(state_ckpt, encoder_dir, camera_ckpt, overwrite=True)
    cfg = parse(
        plan_eval.PlanEvalConfig,
        [
            f"--config_path={CONFIGS / 'plan_eval_goal25.yaml'}",
            "--dataset.repo_id=local/pusht_ctrl_eval",
            f"--dataset.root={out / 'data' / 'pusht_ctrl_eval'}",
            f"--output_dir={out / 'pixels' / 'control'}",
            f"--episodes={pairs}",
        ],
    )
    cfg.checkpoints = {"lambda_1": str(camera_ckpt)}
    results = plan_eval.run(cfg)
    results["encoder"] = {"path": str(encoder_dir), **{k: encoder[k] for k in ("probe", "train_s")}}
    atomic_write_json(out / "pixels" / "control" / "results.json", results)
    return results


# The shipped models the demo runs in stock lerobot-eval: folder -> gym-pusht's observation flags.
SHIPPED_ENV = {
    "orbit_wm_pusht_state": card.STATE_ENV,
    "orbit_wm_pusht_teacher": card.STATE_ENV,
    "orbit_wm_pusht_pixels": card.PIXEL_ENV,
}


def lerobot_eval(folder: Path, env_flags: str, notation: str, episodes: int, out: Path) -> list[str]:
    """Stock lerobot-eval on gym-pusht's fixed goal, `episodes` episodes of --seed=0 in one batch."""
    shutil.rmtree(out, ignore_errors=True)
    return [
        str(BIN / "lerobot-eval"),
        f"--policy.path={folder}",
        *env_flags.split(),
        f"--eval.n_episodes={episodes}",
        f"--eval.batch_size={episodes}",
        "--eval.use_async_envs=false",
        "--seed=0",
        f"--policy.planner.notation={notation}",
        f"--output_dir={out}",
    ]


def shipped_section(out: Path, episodes: dict[str, int]) -> dict:
    """The shipped models in stock lerobot-eval (both notations side by side, one thread each),
    each beside its card's figures; hold and the scripted pusher on the same episodes."""
    results: dict = {}
    for name, env_flags in SHIPPED_ENV.items():
        folder = shipped.SHIPPED_DIR / name
        if not (folder / "eval_info.json").is_file():
            print(f"{folder}: not shipped in this checkout, skipped")
            continue
        n = episodes[name]
        runs = {v: out / "shipped" / f"{name}_{v}" for v in ("abs", "rel")}
        in_parallel(
            {
                f"lerobot-eval {name} {v}": (
                    lerobot_eval(folder, env_flags, v, n, run),
                    run.with_suffix(".log"),
                )
                for v, run in runs.items()
            }
        )
        cards = shipped.shipped_figures(folder)
        infos = json.loads((folder / "eval_info.json").read_text())
        results[name] = {}
        for v, run in runs.items():
            demo = stock_eval.load_run(run)
            card_run = stock_eval.per_episode(infos[v], str(folder / "eval_info.json"))
            # The card's first episodes are the demo's (env seeds 0.., rows 0.. of a batch): the same
            # max reward to the last digit where the planner's arithmetic is the same.
            same = int((demo["max_reward"] == card_run["max_reward"][: len(demo["max_reward"])]).sum())
            results[name][v] = {"demo": stock_eval.summarise(demo), "card": cards[v], "same_as_card": same}
    results["baselines"] = baselines(
        "fixed_goal", max(episodes.values()), out / "shipped" / "baselines", "--notations=[abs]"
    )
    return results


def shipped_table(results: dict) -> str:
    rows = [
        "| model | notation | demo: success (episodes of `--seed=0`) | episodes as on the card "
        "| card: success [95% CI] (episodes) | card: avg_max_reward |",
        "|---|---|---|---|---|---|",
    ]
    for name, label in shipped.SHIPPED.items():
        for v, r in results.get(name, {}).items():
            d, c = r["demo"], r["card"]
            lo, hi = c["success_ci"]
            rows.append(
                f"| {label} | `{v}` | {100 * d['success']:.0f}% ({d['episodes']}) | {r['same_as_card']} "
                f"| **{100 * c['success']:.1f}%** [{100 * lo:.1f}, {100 * hi:.1f}] ({c['episodes']}) "
                f"| {c['max_reward']:.3f} |"
            )
    for name, r in results["baselines"].items():
        r = r["abs"]
        rows.append(f"| {name} (no model) | | {100 * r['success']:.0f}% ({r['episodes']}) | | | |")
    return "\n".join(rows) + "\n"


def step_table(loops: dict[str, dict]) -> str:
    """Every training loop's steps, median and slowest step, and their ratio."""
    rows = ["| training loop | steps | median s | slowest s | slowest / median |", "|---|---|---|---|---|"]
    for name, t in loops.items():
        rows.append(
            f"| {name} | {t['steps']} | {t['median_s']:.4f} | {t['slowest_s']:.4f} "
            f"| {t['slowest_over_median']:.1f} |"
        )
    return "\n".join(rows) + "\n"


def wandb_cpu() -> dict:
    """CPU seconds of wandb's service processes still running under this one (wandb-core)."""
    import psutil

    procs = [p for p in psutil.Process().children(recursive=True) if "wandb" in " ".join(p.cmdline())]
    seconds = sum(sum(p.cpu_times()[:2]) for p in procs)
    return {"processes": len(procs), "cpu_s": round(seconds, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--shipped_episodes", type=int, default=10, help="stock lerobot-eval episodes a row")
    parser.add_argument("--teacher_shipped_episodes", type=int, default=5, help="the same, the teacher")
    parser.add_argument("--pixel_shipped_episodes", type=int, default=4, help="the same, the camera model")
    parser.add_argument("--episodes", type=int, default=120)
    parser.add_argument("--plan_episodes", type=int, default=5)
    parser.add_argument("--control_episodes", type=int, default=600)
    parser.add_argument("--control_steps", type=int, default=1500)
    parser.add_argument("--control_pairs", type=int, default=20)
    parser.add_argument("--aloha_episodes", type=int, default=40, help="0 skips the ALOHA section")
    parser.add_argument("--pixel_episodes", type=int, default=40, help="0 skips the pixel sections")
    parser.add_argument("--pixel_steps", type=int, default=200, help="pretraining steps of the encoder")
    parser.add_argument("--pose_steps", type=int, default=400, help="pretraining steps of the pose encoder")
    parser.add_argument("--pixel_pairs", type=int, default=10, help="goal25 pairs from the camera")
    args = parser.parse_args()
    setup_logging(logging.WARNING)
    out, data_root = args.out, args.out / "data" / "pusht_orbit_demo"
    start = time.perf_counter()
    n_shipped = {name: args.shipped_episodes for name in SHIPPED_ENV}
    n_shipped["orbit_wm_pusht_pixels"] = args.pixel_shipped_episodes
    n_shipped["orbit_wm_pusht_teacher"] = args.teacher_shipped_episodes
    lead = step("1. shipped models in stock lerobot-eval", lambda: shipped_section(out, n_shipped))
    dataset = DatasetArgs(repo_id="local/pusht_orbit_demo", root=str(data_root))
    summary = step("2a. collect", lambda: ensure_dataset(data_root, args.episodes, seed=0))
    dataset_flags = [f"--dataset.repo_id={dataset.repo_id}", f"--dataset.root={dataset.root}"]
    acfg = parse(
        ablate.AblateConfig,
        [
            f"--config_path={CONFIGS / 'ablate_demo.yaml'}",
            *dataset_flags,
            f"--cache_dir={out / 'cache'}",
            f"--output_dir={out / 'ablate'}",
        ],
    )
    results = step("2b. encode + ablate (headline models x 3 seeds)", lambda: ablate.run(acfg))
    ck = results["checkpoints"]
    audit_cfg = audit.AuditConfig(
        policy_path=Path(ck["lambda_16"]),
        reference_path=Path(ck["teacher"]),
        dataset=dataset,
        cache_dir=out / "cache",
        output_dir=out / "audit",
    )
    audited = step("2c. audit lambda_16 against the teacher", lambda: audit.run(audit_cfg))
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
    planned = step("2d. one-shot 32-candidate selection in closed loop", lambda: plan_eval.run(pcfg))
    control = step(
        "3. control from scratch (state-only data, the shipped preset, goal25)",
        lambda: control_section(out, args.control_episodes, args.control_steps, args.control_pairs),
    )
    aloha = None
    if args.aloha_episodes:
        aloha = step(
            f"4. ALOHA: bimanual transfers, {DEMO_GRID_NOTE}",
            lambda: aloha_section(out, args.aloha_episodes),
        )
    pixels = pixel_control = None
    if args.pixel_episodes:
        pixels = step(
            f"5a. pixels: encoder pretrained on frames, {DEMO_GRID_NOTE} on its latents",
            lambda: pixel_section(out, data_root, args.pixel_episodes, args.pixel_steps),
        )
        pixel_control = step(
            "5b. pixel control: pose encoder, section 3's λ=1 from the camera, goal25",
            lambda: pixel_control_section(out, args.pose_steps, args.pixel_pairs),
        )
    wall = time.perf_counter() - start
    loops = {**summaries(), **{f"lerobot-train ({n})": t for n, t in control["step_times"].items()}}
    wandb = {**wandb_cpu(), "wall_s": round(wall, 1)}
    sections = {
        "lead": lead,
        "grid": results,
        "summary": summary,
        "audited": audited,
        "planned": planned,
        "control": control,
        "aloha": aloha,
        "pixels": pixels,
        "pixel_control": pixel_control,
        "loops": loops,
        "wandb": wandb,
    }
    report = write_report(out, args, sections)
    atomic_write_json(
        out / "timings.json",
        {"stages_s": STAGE_S, "wall_s": round(wall, 1), "step_times": loops, "wandb": wandb},
    )
    print(report)
    print(f"\nreport: {out / 'report.md'} ({wall / 60:.1f} min)")


def grid_tables(grid: dict) -> list[str]:
    """An ablate grid's collapse table and repair table, as report lines."""
    return [ablate.report.gap_table(grid["models"]), "", ablate.report.repair_table(grid["models"]), ""]


def write_report(out: Path, args, r: dict) -> str:
    """report.md: the shipped models first, then each from-scratch section under its budget."""
    no_meta = lambda res: {k: v for k, v in res.items() if k not in ("meta", "encoder", "step_times")}  # noqa: E731
    parts = [
        "# make demo",
        "",
        "## 1. Shipped models, stock `lerobot-eval` on gym-pusht's fixed goal",
        "",
        "The demo's few episodes beside each model card's (`pretrained/<model>/README.md`), and how many",
        "of them ended with the card's own max reward. The teacher was trained on `abs` alone: the same",
        "planner writing its candidates in `rel` collapses.",
        "",
        shipped_table(r["lead"]),
        f"## 2. The audit from scratch ({args.episodes} scripted episodes, keypoint encoder, 3 seeds)",
        "",
        "The paper's offline protocol at the demo's budget. At the paper's (docs/results.md): the "
        "teacher's `rel` rank 2.49x its `abs` rank, worst agreement −0.56; λ=16 worst 0.85. "
        "Make/break of λ=16 against the teacher below; every table and figure: ablate/report.md.",
        "",
        *grid_tables(r["grid"]),
        ablate.report.make_break_table(r["audited"]["make_break"]),
        "",
        f"### The paper's one-shot 32-candidate selection in closed loop ({args.plan_episodes} episodes "
        "a row)",
        "",
        "A plumbing check: one-shot selection with the audit's 4-s models does not control gym-pusht; "
        "the controller is section 1's.",
        "",
        plan_eval.markdown(no_meta(r["planned"])),
        f"## 3. Control from scratch: the shipped preset on {args.control_episodes:,} state-only episodes, "
        f"{args.control_steps:,} steps",
        "",
        "The shipped state model is this preset on 20,000 episodes and 60,000 steps (section 1). goal25, "
        f"{args.control_pairs} held-out pairs:",
        "",
        plan_eval.markdown(no_meta(r["control"])),
    ]
    if r["aloha"] is not None:
        parts += [f"## 4. ALOHA ({args.aloha_episodes} transfers, {DEMO_GRID_NOTE}; aloha/report.md)", ""]
        parts += [
            "At the full budget (80 transfers, 3 seeds, 800 steps; docs/aloha.md): teacher collapse "
            "7.53x; λ=16 worst 0.787.",
            "",
        ]
        parts += grid_tables(r["aloha"])
        parts += [
            "gym-aloha's transfer in closed loop (`--protocols=[transfer_cube]`, plan-eval seed 7): the",
            "data's script and hold; no ALOHA world model is planned yet (100 episodes in docs/aloha.md).",
            "",
            plan_eval.markdown({"transfer_cube": r["aloha"]["transfer_cube"]}),
        ]
    if r["pixels"] is not None:
        parts += [
            f"## 5. From camera frames ({args.pixel_episodes} episodes of frames, {args.pixel_steps} "
            f"pretraining steps; {DEMO_GRID_NOTE})",
            "",
            *grid_tables(r["pixels"]),
            f"Encoder probe on held-out episodes: {json.dumps(r['pixels']['encoder']['probe'])}",
            "",
            "At the full budget (docs/pixels.md; 3 seeds, 800 steps): teacher collapse 5.48x, λ=16 "
            "worst agreement 0.94; the camera model of section 1 reads the block through a pose "
            "encoder of 1,000 episodes.",
            "",
            f"### goal25 from the camera ({args.pose_steps} pose-encoder steps, {args.pixel_pairs} pairs)",
            "",
            plan_eval.markdown(no_meta(r["pixel_control"])),
            f"Pose encoder probe: {json.dumps(r['pixel_control']['encoder']['probe'])}",
            "",
        ]
    wandb = r["wandb"]
    share = wandb["cpu_s"] / wandb["wall_s"]
    parts += [
        f"## Dataset\n```\n{json.dumps(r['summary'], indent=2)}\n```",
        "",
        "## Training loops: median and slowest step",
        "",
        step_table(r["loops"]),
        f"wandb (offline, system metrics off): {wandb['cpu_s']} CPU s in {wandb['processes']} service "
        f"process(es) over {wandb['wall_s']} s, {100 * share:.1f}% of a core.",
        "",
        "## Wall time of each stage",
        "",
        "| stage | wall s |",
        "|---|---|",
        *[f"| {name} | {sec:.1f} |" for name, sec in STAGE_S.items()],
        f"| total | {wandb['wall_s']:.1f} |",
        "",
    ]
    text = "\n".join(parts)
    (out / "report.md").write_text(text)
    return text


if __name__ == "__main__":
    main()
