"""Where a training step's time goes: the model's own step against LeRobot's loop around it.

    python benchmarks/train_overhead.py --out outputs/bench/train_overhead

Two policies, each trained for `--steps` steps through LeRobot's own `train()` on the same
state-only PushT collection (written under --out by the project's collector):

- `orbit_wm`, the control preset, through `lerobot-orbit-train` (batch 256, and 1024: a larger
  batch amortises the loop's fixed cost);
- LeRobot's own TD-MPC through stock `lerobot-train` (no `--orbit.*` flag, so none of this
  project's hooks), its batch chosen so that its bare step costs about what orbit_wm's does.

Each runs in its own process with LeRobot's `update_policy` wrapped: the wrapper times every
call and keeps the last call's policy and optimizer and the last full batch. After the run, on it:

- `bare`: the policy's forward, backward and its optimizer's step, nothing else;
- `update`: LeRobot's `update_policy` itself (accelerate's autocast and clipping, the optimizer,
  the scheduler, `.item()` and the metrics);
- `step`: the loop's median wall time from one update's start to the next one's (data loading,
  the preprocessor, the update, the loop's logging).

The ratio `bare / step` is the figure of `make bench`; `bare / update` and `update / step` say
which part of LeRobot's loop the rest is. Prints JSON and writes `train_overhead.json` under --out.
A `--profile` run adds the cProfile of orbit_wm's loops (top 25 functions by own time).
"""

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PRESET = REPO / "configs" / "train_control_pusht.yaml"
sys.path.insert(0, str(REPO))
from benchmarks.run import timeit  # noqa: E402  (a script beside this one)


def measure(
    kind: str, root: Path, out: Path, steps: int, batch: int, profile: bool, tdmpc_flags: list[str]
) -> dict:
    """One training run in this process, `update_policy` wrapped; the figures of its last batch."""
    import torch
    from lerobot.scripts import lerobot_train

    original = lerobot_train.update_policy
    starts: list[float] = []
    updates: list[float] = []
    kept: dict = {}

    profiler = None
    if profile:
        import cProfile

        profiler = cProfile.Profile()

    def wrapped(train_metrics, policy, batch_, optimizer, grad_clip_norm, accelerator, *args, **kwargs):
        if profiler is not None and not starts:  # the loop only, from its first update on
            profiler.enable()
        starts.append(time.perf_counter())
        result = original(
            train_metrics, policy, batch_, optimizer, grad_clip_norm, accelerator, *args, **kwargs
        )
        updates.append(time.perf_counter() - starts[-1])
        # The bare step is timed on the last full batch: an epoch's last batch is short
        # (LeRobot's loader keeps it), and timing on it would flatter the bare step.
        if len(batch_["index"]) == batch:
            kept.update(batch=batch_)
        kept.update(policy=policy, optimizer=optimizer, clip=grad_clip_norm)
        kept.update(accelerator=accelerator, metrics=train_metrics, args=args, kwargs=kwargs)
        return result

    lerobot_train.update_policy = wrapped
    run = out / f"run_{kind}_{batch}"
    common = [
        f"--dataset.root={root}",
        "--dataset.repo_id=local/bench_overhead",
        f"--output_dir={run}",
        f"--steps={steps}",
        f"--batch_size={batch}",
        f"--save_freq={10 * steps}",
        f"--log_freq={steps}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--wandb.enable=false",
    ]
    import shutil

    shutil.rmtree(run, ignore_errors=True)
    if kind == "orbit_wm":
        from lerobot_orbit.cli.train import main

        main([f"--config_path={PRESET}", *common])
    else:  # stock lerobot-train, as its console script runs it
        sys.argv = ["lerobot-train", "--policy.type=tdmpc", "--num_workers=0", *common, *tdmpc_flags]
        from lerobot.utils.import_utils import register_third_party_plugins

        register_third_party_plugins()
        lerobot_train.train()
    if profiler is not None:
        profiler.disable()
    if "batch" not in kept:
        raise SystemExit(
            f"no batch of {batch} rows in {steps} steps: train on more episodes or a smaller batch"
        )
    policy, batch_, optimizer = kept["policy"], kept["batch"], kept["optimizer"]

    def bare() -> None:
        loss, _ = policy.forward(batch_)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()

    def update() -> None:
        original(
            kept["metrics"],
            policy,
            batch_,
            optimizer,
            kept["clip"],
            kept["accelerator"],
            *kept["args"],
            **kept["kwargs"],
        )

    torch.set_grad_enabled(True)
    policy.train()
    bare_before = timeit(bare, repeat=50, warmup=5)
    update_s = timeit(update, repeat=50, warmup=5)
    bare_after = timeit(bare, repeat=50, warmup=5)
    bare_s = (bare_before + bare_after) / 2
    # One step of the loop: one update's start to the next's; the first 10% are warm-up.
    gaps = [b - a for a, b in zip(starts[:-1], starts[1:], strict=True)][len(starts) // 10 :]
    step_s = statistics.median(gaps)
    res = {
        "policy": kind,
        "trainer": "lerobot-orbit-train" if kind == "orbit_wm" else "stock lerobot-train",
        "batch_size": batch,
        "steps": steps,
        "bare_step_ms": 1000 * bare_s,
        "bare_step_before_after_ms": [1000 * bare_before, 1000 * bare_after],
        "update_ms": 1000 * update_s,
        "loop_update_ms": 1000 * statistics.median(updates[len(updates) // 10 :]),
        "step_ms": 1000 * step_s,
        "bare_over_step": bare_s / step_s,
        "bare_over_update": bare_s / update_s,
        "update_over_step": update_s / step_s,
    }
    if profiler is not None:
        import io
        import pstats

        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(25)
        path = out / f"profile_orbit_wm_{batch}.txt"
        path.write_text(text.getvalue())
        res["profile"] = str(path)
    return res


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/bench/train_overhead"))
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument(
        "--tdmpc_batch", type=int, default=16, help="TD-MPC's batch (its step near orbit_wm's)"
    )
    parser.add_argument(
        "--tdmpc_flags",
        default="--policy.latent_dim=32 --policy.mlp_dim=64",
        help="TD-MPC's size, so that its bare step costs about what orbit_wm's does",
    )
    parser.add_argument("--data", type=Path, help="a PushT collection to train on (default: --out/data)")
    parser.add_argument("--profile", action="store_true", help="cProfile orbit_wm's loops")
    parser.add_argument("--only", choices=["orbit_wm", "tdmpc"], help="run one policy's rows")
    parser.add_argument("--one", nargs=2, metavar=("POLICY", "BATCH"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    root = args.data or args.out / "data"
    if args.one:  # a child: one run, its figures as the last line of stdout
        kind, batch = args.one[0], int(args.one[1])
        profile = args.profile and kind == "orbit_wm"
        print(json.dumps(measure(kind, root, args.out, args.steps, batch, profile, args.tdmpc_flags.split())))
        return
    if not (root / "meta" / "info.json").exists():
        from lerobot_orbit.envs.pusht.collect import collect

        collect(
            "local/bench_overhead", root, num_episodes=args.episodes, seed=0, frames=False, overwrite=True
        )
    rows = []
    for kind, batch in (("orbit_wm", 256), ("tdmpc", args.tdmpc_batch), ("orbit_wm", 1024)):
        if args.only and kind != args.only:
            continue
        cmd = [
            sys.executable,
            __file__,
            f"--out={args.out}",
            f"--steps={args.steps}",
            "--one",
            kind,
            str(batch),
        ]
        cmd.append(f"--tdmpc_flags={args.tdmpc_flags}")
        if args.profile:
            cmd.append("--profile")
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"{kind} at batch {batch} failed:\n{proc.stderr[-4000:]}")
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(
            f"{r['policy']:>8} batch {batch:>4} ({r['trainer']}): bare {r['bare_step_ms']:.2f} ms, "
            f"update {r['update_ms']:.2f} ms, step {r['step_ms']:.2f} ms; "
            f"bare/step {r['bare_over_step']:.2f}x, "
            f"bare/update {r['bare_over_update']:.2f}x, update/step {r['update_over_step']:.2f}x",
            flush=True,
        )
    (args.out / "train_overhead.json").write_text(json.dumps(rows, indent=2))
    print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
