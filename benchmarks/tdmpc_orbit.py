"""LeRobot's TD-MPC, stock vs trained through the orbit adapter (lambda 0, 1 and 16), 3 seeds.

    python benchmarks/tdmpc_orbit.py --out outputs/bench_tdmpc            # ~60 min on 2 CPU cores
    python benchmarks/tdmpc_orbit.py --out outputs/bench_tdmpc --supervised --jobs 2  # +~60 min

Steps (each skipped when its output exists, so an interrupted run resumes):
1. a state-only PushT dataset from the project's collector (3,000 episodes, seed 1, wander 0.3);
2. per seed, four TD-MPCs with `configs/train_tdmpc_pusht.yaml` through `lerobot-orbit-train`:
   `stock` (no orbit flag: TD-MPC's own loss), `pooled` (abs + rel, lambda 0), `lambda_1` and
   `repaired` (abs + rel, lambda 1 and 16); with --supervised also `stock_cf`, `pooled_cf`,
   `effect_cf` and `effect_cf_l0003` (`--orbit.counterfactual=pusht`; the last two with
   `--orbit.disagreement=effect` at lambda 0.01 and 0.003), audited but not run closed loop;
3. the TD-MPC audit of each on the audit split's test episodes (per-hop agreement mean/worst,
   retrieval of the true next latent per view, TD-MPC's consistency loss per view, the action
   effect against the simulator's under the same commands), make/break against `stock`;
4. closed loop in gym-pusht (LeRobot's fixed-goal task: coverage reward, success = coverage >
   0.95 within 300 steps): TD-MPC's MPPI with the actions written in abs and in rel, stock vs
   repaired, and `hold`, on the same episode seeds (each agent's result kept under
   runs/closed_loop/, reused when its checkpoint, view, planner and episode count match).
Writes results.json and report.md under --out and prints the tables.
"""

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
VARIANTS = {
    "stock": [],
    "pooled": ["--orbit.mode=pooled", "--orbit.lambda=0"],
    "lambda_1": ["--orbit.lambda=1"],
    "repaired": ["--orbit.lambda=16"],
}
# With counterfactual supervision (the simulator replays each batch's swapped commands while
# training; about half the training speed): stock, pooled, and the effect-relative disagreement
# at lambda 0.01 and 0.003 (at 16 it diverges, README).
COUNTERFACTUAL = ["--orbit.counterfactual=pusht"]
SUPERVISED = {
    "stock_cf": ["--orbit.mode=teacher", "--orbit.views=[abs]", *COUNTERFACTUAL],
    "pooled_cf": ["--orbit.mode=pooled", "--orbit.lambda=0", *COUNTERFACTUAL],
    "effect_cf": ["--orbit.lambda=0.01", "--orbit.disagreement=effect", *COUNTERFACTUAL],
    # lambda 0.003: the best of the seed-0 sweep (README), so seeds 1 and 2 confirm a choice
    "effect_cf_l0003": ["--orbit.lambda=0.003", "--orbit.disagreement=effect", *COUNTERFACTUAL],
}


def ensure_dataset(root: Path, episodes: int) -> None:
    if (root / "meta" / "info.json").is_file():
        return
    subprocess.run(
        [
            str(BIN / "lerobot-orbit-collect"),
            f"--root={root}",
            "--repo_id=local/pusht_tdmpc",
            f"--num_episodes={episodes}",
            "--seed=1",
            "--frames=false",
            "--wander_prob=0.3",
        ],
        check=True,
    )


def train(runs: Path, data: Path, variant: str, seed: int, steps: int | None) -> Path:
    out = runs / f"{variant}_s{seed}"
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    if ckpt.is_dir():
        return ckpt
    args = [
        str(BIN / "lerobot-orbit-train"),
        f"--config_path={REPO / 'configs' / 'train_tdmpc_pusht.yaml'}",
        "--dataset.repo_id=local/pusht_tdmpc",
        f"--dataset.root={data}",
        f"--seed={seed}",
        f"--output_dir={out}",
        *{**VARIANTS, **SUPERVISED}[variant],
    ]
    if steps:
        args.append(f"--steps={steps}")
    log = runs / f"{variant}_s{seed}.log"
    with open(log, "w") as f:
        subprocess.run(
            args, check=True, stdout=f, stderr=subprocess.STDOUT, env={**os.environ, "OMP_NUM_THREADS": "1"}
        )
    return ckpt


def closed_loop(ckpt: Path | None, dataset, view: str, episodes: int, planner: dict, bar=None) -> dict:
    from lerobot_orbit.audit.tdmpc import load_tdmpc
    from lerobot_orbit.envs.pusht.closed_loop import HoldAgent, fixed_goal_episode, summarise
    from lerobot_orbit.envs.pusht.sim import make_env
    from lerobot_orbit.planning.tdmpc import TDMPCAgent

    if ckpt is None:
        agent = HoldAgent()
    else:
        policy, pre, post, world = load_tdmpc(ckpt, dataset)
        agent = TDMPCAgent(policy, pre, post, world, view, **planner)
    env = make_env("environment_state_agent_pos", max_episode_steps=301)
    rows = []
    for e in range(episodes):
        torch.manual_seed(e)
        rows.append(fixed_goal_episode(agent, env, 100_000 + e, 300))
        if bar is not None:
            bar.update(1)
    env.close()
    return summarise(rows, agent.decision_ms, seed=0)


def cached_closed_loop(
    runs: Path, name: str, ckpt: Path | None, dataset, view: str, episodes: int, planner: dict, bar
) -> dict:
    """`closed_loop`, kept as runs/closed_loop/<name>.json (written atomically) for a resumed run."""
    path = runs / "closed_loop" / f"{name}.json"
    settings = {"episodes": episodes, "planner": planner, "view": view, "checkpoint": str(ckpt)}
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved.get("settings") == settings:
            bar.update(episodes)
            return saved["result"]
    from lerobot_orbit.latents.cache import atomic_write_json

    result = closed_loop(ckpt, dataset, view, episodes, planner, bar)
    atomic_write_json(path, {"settings": settings, "result": result})
    return result


def mean_std(values: list) -> dict:
    a = np.asarray(values, dtype=np.float64)
    return {"mean": a.mean(0).tolist(), "std": a.std(0).tolist()}


def report(res: dict) -> str:
    from lerobot_orbit.report.tables import tdmpc_audit_table

    title = "## TD-MPC audit (windows of the audit split's test episodes, mean over seeds; hop 1 / hop 5)"
    lines = [title, ""]
    lines.append(tdmpc_audit_table(res["audit"]))
    lines += [
        "",
        "Action effect: how far the abs rollout moves (mean squared distance) when each window's "
        "commanded displacements are swapped for another window's, from the same start. Agreement "
        "bought by ignoring the actions shows as an action effect far below stock's. Effect "
        "calibration: that effect over the simulator's, both commands replayed in gym-pusht from "
        "the window's first frame (1: the model moves as much as the world). Counterfactual error: "
        "the squared error of the rollout under the swapped commands against their replay.",
        "",
        "make/break against stock (per seed): "
        + ", ".join(f"{name}: {'/'.join(v)}" for name, v in res["make_break"].items()),
    ]
    lines += ["", "## Closed loop (gym-pusht fixed goal, 300 steps; mean over seeds)", ""]
    lines.append("| agent | success | avg max coverage | ms / decision |")
    lines.append("|---|---|---|---|")
    for name, m in res["closed_loop"].items():
        lines.append(
            f"| {name} | {m['success']['mean']:.2f} | {m['avg_max_coverage']['mean']:.3f} "
            f"+- {m['avg_max_coverage']['std']:.3f} | {m['decision_ms']['mean']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/bench_tdmpc"))
    parser.add_argument("--dataset_root", type=Path, default=None, help="default: <out>/data/pusht_tdmpc")
    parser.add_argument("--episodes", type=int, default=3000, help="episodes to collect")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=None, help="default: the preset's")
    parser.add_argument("--eval_episodes", type=int, default=10)
    parser.add_argument("--samples", type=int, default=64, help="MPPI samples per iteration")
    parser.add_argument("--iterations", type=int, default=3, help="MPPI iterations")
    parser.add_argument(
        "--supervised",
        action="store_true",
        help="also train and audit the counterfactual-supervised rows (stock_cf, pooled_cf, effect_cf*)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="trainings run side by side (one thread each)")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from lerobot_orbit.audit.tdmpc import audit_tdmpc
    from lerobot_orbit.datasets.reading import open_dataset

    data = args.dataset_root or args.out / "data" / "pusht_tdmpc"
    runs = args.out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    ensure_dataset(data, args.episodes)
    dataset = open_dataset("local/pusht_tdmpc", data)
    variants = [*VARIANTS, *(SUPERVISED if args.supervised else ())]
    todo = [(v, s) for s in args.seeds for v in variants]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        done = pool.map(lambda vs: train(runs, data, vs[0], vs[1], args.steps), todo)
        ckpts = dict(zip(todo, done, strict=True))
    audits, make_break = {v: [] for v in variants}, {v: [] for v in variants if v != "stock"}
    for s in args.seeds:
        for v in variants:
            ref = None if v == "stock" else ckpts[("stock", s)]
            r = audit_tdmpc(ckpts[(v, s)], dataset, 384, s, ref, env="pusht")
            audits[v].append(r["model"])
            if ref is not None:
                make_break[v].append(r["make_break"]["model"]["verdict"])
    keys = [k for k in audits["stock"][0] if k not in ("views", "hops", "n")]
    planner = {"samples": args.samples, "iterations": args.iterations, "elites": 8}
    total = args.eval_episodes * (1 + 4 * len(args.seeds))
    with tqdm(total=total, desc="closed loop", unit="ep") as bar:
        n = args.eval_episodes
        hold = cached_closed_loop(runs, "hold", None, dataset, "abs", n, planner, bar)
        loops = {"hold": [hold] * len(args.seeds)}
        for v in ("stock", "repaired"):
            for view in ("abs", "rel"):
                loops[f"{v} ({view})"] = [
                    cached_closed_loop(
                        runs, f"{v}_{view}_s{s}", ckpts[(v, s)], dataset, view, n, planner, bar
                    )
                    for s in args.seeds
                ]
    metrics = ("success", "avg_max_coverage", "decision_ms")
    res = {
        "dataset": str(data),
        "seeds": args.seeds,
        "planner": planner,
        "audit": {v: {k: mean_std([r[k] for r in rs]) for k in keys} for v, rs in audits.items()},
        "audit_per_seed": audits,
        "make_break": make_break,
        "closed_loop": {n: {k: mean_std([r[k] for r in rs]) for k in metrics} for n, rs in loops.items()},
        "closed_loop_per_seed": loops,
    }
    (args.out / "results.json").write_text(json.dumps(res, indent=2))
    text = report(res)
    (args.out / "report.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
