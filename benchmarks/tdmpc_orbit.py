"""LeRobot's TD-MPC, stock vs trained through the orbit adapter (lambda 0, 1 and 16), 3 seeds.

    python benchmarks/tdmpc_orbit.py --out outputs/bench_tdmpc            # ~60 min on 2 CPU cores
    python benchmarks/tdmpc_orbit.py --out outputs/bench_tdmpc --supervised --jobs 2  # +~2.5 h

Steps (each skipped when its output exists, so an interrupted run resumes):
1. a state-only PushT dataset from the project's collector (3,000 episodes, seed 1, wander 0.3);
2. per seed, four TD-MPCs with `configs/train_tdmpc_pusht.yaml` through `lerobot-orbit-train`:
   `stock` (no orbit flag: TD-MPC's own loss), `pooled` (abs + rel, lambda 0), `lambda_1` and
   `repaired` (abs + rel, lambda 1 and 16); with --supervised also the rows trained with
   counterfactual supervision (`--orbit.counterfactual=pusht`): `stock_cf`, `pooled_cf` and
   `repaired_cfw16` (lambda 16, squared error, the supervision weighted 16x); of these only
   `repaired_cfw16` is run closed loop (step 5);
3. the TD-MPC audit of each on the audit split's test episodes (per-hop agreement mean/worst,
   retrieval of the true next latent per view, TD-MPC's consistency loss per view, the action
   effect against the simulator's under the same commands), make/break against `stock`;
   `lerobot-train` trains on every episode, so these windows are not held out from training
   (1,500 steps of 64 windows is a quarter of an epoch, so most were never drawn);
4. with --supervised, the same audit of `stock` and the supervised rows the README reports on a
   separately collected test set (300 episodes, seed 8; no model trained on it);
5. closed loop in gym-pusht (LeRobot's fixed-goal task: coverage reward, success = coverage >
   0.95 within 300 steps): TD-MPC's MPPI with the actions written in abs and in rel, stock vs
   repaired (and the two supervised repairs with --supervised), and `hold`, on the same episode
   seeds (each agent's result kept under runs/closed_loop/, reused when its checkpoint, view,
   planner and episode count match).
Audits run side by side with --jobs as well; each is kept under runs/audit*/ and reused when its
checkpoint, reference, dataset and seed match. Writes results.json and report.md under --out and
prints the tables.
"""

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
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
# training; about half the training speed): stock, pooled, and lambda 16 in squared-error units
# with the supervision weighted 16x, so that ignoring the actions costs as much as the views' residual.
COUNTERFACTUAL = ["--orbit.counterfactual=pusht"]
SUPERVISED = {
    "stock_cf": ["--orbit.mode=teacher", "--orbit.views=[abs]", *COUNTERFACTUAL],
    "pooled_cf": ["--orbit.mode=pooled", "--orbit.lambda=0", *COUNTERFACTUAL],
    # the weight: the best of 4, 16 and 64 on seed 0's validation collection (docs/tdmpc_experiments.md)
    "repaired_cfw16": ["--orbit.lambda=16", *COUNTERFACTUAL, "--orbit.counterfactual_weight=16"],
}
# Audited on the separately collected test set as well (step 4), and run closed loop.
HELDOUT_ROWS = ("stock", "pooled_cf", "repaired_cfw16")
CLOSED_LOOP_SUPERVISED = ("repaired_cfw16",)


def collect(root: Path, repo_id: str, episodes: int, seed: int) -> None:
    if (root / "meta" / "info.json").is_file():
        return
    subprocess.run(
        [
            str(BIN / "lerobot-orbit-collect"),
            f"--root={root}",
            f"--repo_id={repo_id}",
            f"--num_episodes={episodes}",
            f"--seed={seed}",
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


def closed_loop(ckpt: Path | None, root: Path, view: str, episodes: int, planner: dict) -> dict:
    """One agent on the fixed-goal task (`hold` when ckpt is None), in a worker process."""
    from lerobot_orbit.audit.tdmpc import load_tdmpc
    from lerobot_orbit.datasets.reading import open_dataset
    from lerobot_orbit.envs.pusht.closed_loop import HoldAgent, fixed_goal_episode, summarise
    from lerobot_orbit.envs.pusht.sim import make_env
    from lerobot_orbit.envs.pusht.tdmpc_agent import TDMPCAgent

    torch.set_num_threads(1)
    if ckpt is None:
        agent = HoldAgent()
    else:
        policy, pre, post, world = load_tdmpc(ckpt, open_dataset("local/pusht_tdmpc", Path(root)))
        agent = TDMPCAgent(policy, pre, post, world, view, **planner)
    env = make_env("environment_state_agent_pos", max_episode_steps=301)
    rows = []
    for e in range(episodes):
        torch.manual_seed(e)
        rows.append(fixed_goal_episode(agent, env, 100_000 + e, 300))
    env.close()
    return summarise(rows, agent.decision_ms, seed=0)


def audit(ckpt: Path, ref: Path | None, seed: int, root: Path, repo_id: str, episodes: str) -> dict:
    """One TD-MPC audit against `ref` (stock), in a worker process."""
    from lerobot_orbit.audit.tdmpc import audit_tdmpc
    from lerobot_orbit.datasets.reading import open_dataset

    torch.set_num_threads(1)
    dataset = open_dataset(repo_id, Path(root))
    return audit_tdmpc(ckpt, dataset, 384, seed, ref, episodes=episodes, env="pusht")


def cached(folder: Path, fn, jobs: dict[str, tuple[dict, tuple]], workers: int, desc: str) -> dict[str, dict]:
    """fn(*args) for each {name: (settings, args)}, side by side in worker processes.

    Each result is kept as folder/<name>.json beside its settings (written atomically) and reused
    while the settings match, so an interrupted run resumes.
    """
    from lerobot_orbit.core.io import atomic_write_json

    done, todo = {}, {}
    for name, (settings, args) in jobs.items():
        path = folder / f"{name}.json"
        saved = json.loads(path.read_text()) if path.is_file() else {}
        if saved.get("settings") == settings:
            done[name] = saved["result"]
        else:
            todo[name] = (path, settings, args)
    if not todo:
        return done
    spawn = multiprocessing.get_context("spawn")
    with (
        ProcessPoolExecutor(max(1, workers), mp_context=spawn) as pool,
        tqdm(total=len(todo), desc=desc) as bar,
    ):
        futures = {pool.submit(fn, *args): name for name, (_, _, args) in todo.items()}
        for future in as_completed(futures):
            name = futures[future]
            path, settings, _ = todo[name]
            done[name] = future.result()
            atomic_write_json(path, {"settings": settings, "result": done[name]})
            bar.update(1)
    return done


def summarise_audits(results: dict[str, dict], variants: list, seeds: list) -> tuple[dict, dict, dict]:
    """Per-variant means over seeds, the per-seed audits, and make/break against stock per seed."""
    per_seed = {v: [results[f"{v}_s{s}"]["model"] for s in seeds] for v in variants}
    make_break = {
        v: [results[f"{v}_s{s}"]["make_break"]["model"]["verdict"] for s in seeds]
        for v in variants
        if v != "stock"
    }
    keys = [k for k in per_seed["stock"][0] if k not in ("views", "hops", "n")]
    means = {v: {k: mean_std([r[k] for r in rs]) for k in keys} for v, rs in per_seed.items()}
    return means, per_seed, make_break


def mean_std(values: list) -> dict:
    a = np.asarray(values, dtype=np.float64)
    return {"mean": a.mean(0).tolist(), "std": a.std(0).tolist()}


def report(res: dict) -> str:
    from lerobot_orbit.report.tables import tdmpc_audit_table

    title = "## TD-MPC audit (windows of the audit split's test episodes, mean over seeds; hop 1 / hop 5)"
    lines = [title, ""]
    lines.append(tdmpc_audit_table(res["audit"], reference="stock"))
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
    if res.get("heldout"):
        lines += [
            "",
            "## TD-MPC audit on the separately collected test set (no model trained on it; hop 1 / hop 5)",
            "",
            tdmpc_audit_table(res["heldout"], reference="stock"),
            "",
            "make/break against stock (per seed): "
            + ", ".join(f"{name}: {'/'.join(v)}" for name, v in res["make_break_heldout"].items()),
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
        help="also train and audit the counterfactual-supervised rows (stock_cf, pooled_cf, "
        "repaired_cfw16) and audit some on a separately collected test set",
    )
    parser.add_argument(
        "--heldout_root", type=Path, default=None, help="default: <out>/data/pusht_heldout (step 4)"
    )
    parser.add_argument(
        "--jobs", type=int, default=1, help="trainings and audits run side by side (one thread each)"
    )
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    data = args.dataset_root or args.out / "data" / "pusht_tdmpc"
    runs = args.out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    collect(data, "local/pusht_tdmpc", args.episodes, seed=1)
    variants = [*VARIANTS, *(SUPERVISED if args.supervised else ())]
    todo = [(v, s) for s in args.seeds for v in variants]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        done = pool.map(lambda vs: train(runs, data, vs[0], vs[1], args.steps), todo)
        ckpts = dict(zip(todo, done, strict=True))

    def audits_of(variants, root, repo_id, episodes) -> dict:
        jobs = {}
        for s in args.seeds:
            for v in variants:
                job = (
                    ckpts[(v, s)],
                    None if v == "stock" else ckpts[("stock", s)],
                    s,
                    root,
                    repo_id,
                    episodes,
                )
                jobs[f"{v}_s{s}"] = ({"job": [str(x) for x in job]}, job)
        return jobs

    split = cached(
        runs / "audit", audit, audits_of(variants, data, "local/pusht_tdmpc", "test"), args.jobs, "audit"
    )
    summary, audits, make_break = summarise_audits(split, variants, args.seeds)
    heldout = {}
    if args.supervised:
        heldout_root = args.heldout_root or args.out / "data" / "pusht_heldout"
        collect(heldout_root, "local/pusht_heldout", 300, seed=8)
        rows = [v for v in HELDOUT_ROWS if v in variants]
        jobs = audits_of(rows, heldout_root, "local/pusht_heldout", "all")
        found = cached(runs / "audit_heldout", audit, jobs, args.jobs, "held-out audit")
        names = ("heldout", "heldout_per_seed", "make_break_heldout")
        heldout = dict(zip(names, summarise_audits(found, rows, args.seeds), strict=True))
    planner = {"samples": args.samples, "iterations": args.iterations, "elites": 8}
    n = args.eval_episodes

    def loop(ckpt, view) -> tuple[dict, tuple]:
        settings = {"episodes": n, "planner": planner, "view": view, "checkpoint": str(ckpt)}
        return settings, (ckpt, data, view, n, planner)

    jobs = {"hold": loop(None, "abs")}
    loop_rows = ("stock", "repaired", *(CLOSED_LOOP_SUPERVISED if args.supervised else ()))
    for v in loop_rows:
        for view in ("abs", "rel"):
            jobs.update({f"{v}_{view}_s{s}": loop(ckpts[(v, s)], view) for s in args.seeds})
    found = cached(runs / "closed_loop", closed_loop, jobs, args.jobs, "closed loop (agents)")
    loops = {"hold": [found["hold"]] * len(args.seeds)}
    for v in loop_rows:
        for view in ("abs", "rel"):
            loops[f"{v} ({view})"] = [found[f"{v}_{view}_s{s}"] for s in args.seeds]
    metrics = ("success", "avg_max_coverage", "decision_ms")
    res = {
        "dataset": str(data),
        "seeds": args.seeds,
        "planner": planner,
        "audit": summary,
        "audit_per_seed": audits,
        "make_break": make_break,
        **heldout,
        "closed_loop": {n: {k: mean_std([r[k] for r in rs]) for k in metrics} for n, rs in loops.items()},
        "closed_loop_per_seed": loops,
    }
    (args.out / "results.json").write_text(json.dumps(res, indent=2))
    text = report(res)
    (args.out / "report.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
