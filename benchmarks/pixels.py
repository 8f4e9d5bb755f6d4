"""The pixel benchmark: goal25 from camera frames, end to end, each stage timed.

    python benchmarks/pixels.py --out outputs/bench_pixels [--episodes 500 --steps 4000]
        [--policy balance_proprio=true] [--planner control.latent_weight=100]

Stages (each a CLI run as a user would, skipped when its output is already there, so a rerun
continues where the last one stopped; every stage's wall time is recorded):
1. collect: PushT episodes with frames (96 x 96): the training data (seed 1, the control
   preset's behaviour mix), a validation set (seed 3, for choosing planner weights) and the
   held-out evaluation episodes (seed 2, never trained on, never tuned on);
2. pretrain: the encoder, self-supervised on the training frames (`--objective`);
3. encode: the latent cache (camera latent ++ observation.state, `--encoder.proprio=true`);
4. train: the control preset on those latents, teacher and lambda 16;
5. evaluate: `lerobot-orbit-plan-eval` goal25 on 50 held-out pairs, both notations, the goal
   given as a camera frame (plus the goal's observation.state).

Writes results.json (the wall time of every stage this folder's runs executed, the encoder's
probe, each evaluation's plan-eval rows) and report_<split>_<steps>.md.
"""

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from lerobot_orbit.core.io import atomic_write_json, atomic_write_text

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def stage(name: str, done: Path, cmd: list[str], log_dir: Path, times: dict) -> None:
    """Run `cmd` unless `done` exists; its output goes to log_dir/<name>.log."""
    if done.exists():
        print(f"[{name}] reusing {done}")
        times.setdefault(name, None)
        return
    print(f"[{name}] {' '.join(cmd)}", flush=True)
    start = time.perf_counter()
    log_dir.mkdir(parents=True, exist_ok=True)
    with open(log_dir / f"{name}.log", "w") as log:
        proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT)
    if proc.returncode:
        sys.exit(f"[{name}] failed (exit {proc.returncode}); see {log_dir / f'{name}.log'}")
    times[name] = round(time.perf_counter() - start, 1)
    print(f"[{name}] {times[name]} s", flush=True)


def check_flags(run: Path, flags: list[str]) -> None:
    """A run folder is named by its --policy flags' names, not their values: refuse to reuse one
    trained with other values (it would be skipped as done)."""
    record = run / "benchmark_policy_flags.json"
    if record.exists() and json.loads(record.read_text()) != flags:
        sys.exit(
            f"{run} was trained with --policy {' '.join(json.loads(record.read_text()))}, not "
            f"{' '.join(flags)}: give this setting its own --out (or remove that folder)."
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/bench_pixels"))
    parser.add_argument("--episodes", type=int, default=500, help="training episodes (with frames)")
    parser.add_argument("--eval_episodes", type=int, default=100)
    parser.add_argument("--val_episodes", type=int, default=50)
    parser.add_argument("--objective", default="contrast", help="lerobot-orbit-pretrain --train.objective")
    parser.add_argument("--pretrain_steps", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=4000, help="world-model training steps")
    parser.add_argument("--pairs", type=int, default=50, help="goal25 pairs")
    parser.add_argument("--split", choices=("val", "eval"), default="eval", help="pairs from which set")
    parser.add_argument("--planner", nargs="*", default=[], help="extra --planner.FIELD=VALUE flags")
    parser.add_argument(
        "--pretrain", nargs="*", default=[], help="extra --train.FIELD=VALUE flags (another encoder)"
    )
    parser.add_argument(
        "--policy", nargs="*", default=[], help="extra --policy.FIELD=VALUE training flags (both models)"
    )
    args = parser.parse_args()
    out, logs, times = args.out, args.out / "logs", {}
    data = out / "data"
    sets = {"pusht_pix": (args.episodes, 1, 0.3), "pusht_pix_val": (args.val_episodes, 3, 0.0)}
    sets["pusht_pix_eval"] = (args.eval_episodes, 2, 0.0)
    for name, (n, seed, wander) in sets.items():
        root = data / name
        cmd = [str(BIN / "lerobot-orbit-collect"), f"--root={root}", f"--repo_id=local/{name}"]
        cmd += [f"--num_episodes={n}", f"--seed={seed}", f"--wander_prob={wander}"]
        stage(f"collect_{name}", root / "meta" / "info.json", cmd, logs, times)
    train = data / "pusht_pix"
    dataset = ["--dataset.repo_id=local/pusht_pix", f"--dataset.root={train}"]
    # Another encoder (--pretrain flags) gets its own folder, cache and world models.
    enc_tag = "_".join(p.removeprefix("--train.").replace("=", "") for p in args.pretrain)
    encoder_dir = out / "_".join(filter(None, ["encoder", enc_tag]))
    cache_json = out / ("cache.json" if not enc_tag else f"cache_{enc_tag}.json")
    stage(
        "_".join(filter(None, ["pretrain", enc_tag])),
        encoder_dir / "orbit_encoder.json",
        [
            str(BIN / "lerobot-orbit-pretrain"),
            f"--config_path={REPO / 'configs' / 'pretrain_pusht.yaml'}",
            *dataset,
            f"--output_dir={encoder_dir}",
            f"--frames_cache_dir={out / 'cache'}",
            f"--train.objective={args.objective}",
            f"--train.steps={args.pretrain_steps}",
            *[f"--train.{p.removeprefix('--train.')}" for p in args.pretrain],
            "--overwrite=true",
        ],
        logs,
        times,
    )
    encoder = ["--encoder.name=resnet", f"--encoder.name_or_path={encoder_dir}", "--encoder.proprio=true"]
    encode = "_".join(filter(None, ["encode", enc_tag]))
    stage(
        encode,
        cache_json,
        [str(BIN / "lerobot-orbit-encode"), *dataset, *encoder, f"--cache_dir={out / 'cache'}"],
        logs,
        times,
    )
    if not cache_json.exists():
        log = (logs / f"{encode}.log").read_text()
        cache = json.loads(log[log.rindex("\n{") + 1 : log.rindex("}") + 1])["cache"]  # the CLI's summary
        cache_json.write_text(json.dumps({"cache": cache}))
    cache = json.loads(cache_json.read_text())["cache"]
    ckpts = {}
    policy_flags = [p.split("=")[0].split(".")[-1] for p in args.policy]
    for name, mode in (("teacher", "teacher"), ("lambda_16", "repaired")):
        tag = "_".join(filter(None, [name, str(args.steps), *policy_flags, enc_tag]))
        run = out / "control" / tag
        ckpts[name] = run / "checkpoints" / "last" / "pretrained_model"
        check_flags(run, args.policy)
        stage(
            f"train_{tag}",
            ckpts[name] / "model.safetensors",
            [
                str(BIN / "lerobot-orbit-train"),
                f"--config_path={REPO / 'configs' / 'train_control_pusht.yaml'}",
                *dataset,
                f"--output_dir={run}",
                f"--steps={args.steps}",
                f"--save_freq={args.steps}",
                f"--policy.orbit.mode={mode}",
                *[f"--policy.{e.removeprefix('--')}" for e in encoder],
                f"--policy.latent_cache={cache}",
                "--policy.predictor.frame=world",  # the preset's block frame reads keypoints
                *[f"--policy.{p.removeprefix('--policy.')}" for p in args.policy],
            ],
            logs,
            times,
        )
        if not (run / "benchmark_policy_flags.json").exists():  # recorded once the run exists
            atomic_write_json(run / "benchmark_policy_flags.json", args.policy)
    held_out = "pusht_pix_eval" if args.split == "eval" else "pusht_pix_val"
    flags = policy_flags + [p.split(".")[-1] for p in args.planner]
    tag = "_".join(filter(None, [args.split, str(args.steps), *flags, enc_tag]))
    plan_dir = out / f"plan_eval_{tag}"
    stage(
        f"plan_eval_{tag}",
        plan_dir / "results.json",
        [
            str(BIN / "lerobot-orbit-plan-eval"),
            f"--config_path={REPO / 'configs' / 'plan_eval_goal25.yaml'}",
            f"--dataset.repo_id=local/{held_out}",
            f"--dataset.root={data / held_out}",
            f"--output_dir={plan_dir}",
            f"--episodes={args.pairs}",
            *[f"--checkpoints.{n}={p}" for n, p in ckpts.items()],
            *[f"--planner.{p.removeprefix('--planner.')}" for p in args.planner],
        ],
        logs,
        times,
    )
    previous = json.loads((out / "results.json").read_text()) if (out / "results.json").exists() else {}
    stage_times = {**previous.get("stage_seconds", {}), **{k: v for k, v in times.items() if v is not None}}
    probe = json.loads((encoder_dir / "orbit_encoder.json").read_text())
    results = {
        "stage_seconds": stage_times,
        "encoders": {
            **previous.get("encoders", {}),
            encoder_dir.name: {k: probe[k] for k in ("settings", "probe_random_init", "probe", "train_s")},
        },
        "plan_eval": {
            **previous.get("plan_eval", {}),
            tag: json.loads((plan_dir / "results.json").read_text())["goal25"],
        },
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    atomic_write_json(out / "results.json", results, sort_keys=False)
    report = (plan_dir / "report.md").read_text()
    atomic_write_text(
        out / f"report_{tag}.md",
        f"# Pixel benchmark ({tag})\n\nStage wall times (s): {json.dumps(stage_times)}\n\n"
        f"Encoder probe (held-out episodes): random init {probe['probe_random_init']}, "
        f"trained {probe['probe']}\n\n{report}\n",
    )
    print(report)


if __name__ == "__main__":
    main()
