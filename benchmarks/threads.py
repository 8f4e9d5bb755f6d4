"""What two jobs sharing the cores cost each other, by OpenMP thread policy.

    python benchmarks/threads.py [--steps 300] [--output figures.json]

The workload is the control preset's training step at its size (an MLP 512 x 3 on 36 + 25 x 2
inputs, batch 512, Adam), run in a child process so that each setting starts its own OpenMP pool.
Settings: alone and two side by side, each with every core, under libgomp's default (idle threads
spin 300,000 times before they sleep) and under the project's policy (`GOMP_SPINCOUNT=1000`, what
the `lerobot-orbit-*` scripts and the Makefile set); two side by side with
`OMP_WAIT_POLICY=PASSIVE` (idle threads sleep at once); two side by side with half the cores
each. Each figure is steps per second and its ratio to running alone, measured in this one run.
Figures only: nothing here asserts a speed.

`--workload loop` runs LeRobot's own training loop instead of the bare step: each job is
`benchmarks/train_overhead.py --one orbit_wm 1024` (`lerobot-orbit-train`'s loop on a state-only
collection, batch 1024), its rate one over the loop's median step. The loop's serial work between
updates (data, logging) is where idle OpenMP threads either spin or sleep, which the bare step
never shows.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

WORKLOAD = """
import sys, time, torch
torch.manual_seed(0)
net = torch.nn.Sequential(torch.nn.Linear(86, 512), torch.nn.GELU(), torch.nn.Linear(512, 512),
                          torch.nn.GELU(), torch.nn.Linear(512, 36))
opt = torch.optim.Adam(net.parameters(), 1e-3)
x, y = torch.randn(512, 86), torch.randn(512, 36)
for _ in range(20):
    opt.zero_grad(); torch.nn.functional.mse_loss(net(x), y).backward(); opt.step()
start = time.perf_counter()
for _ in range(int(sys.argv[1])):
    opt.zero_grad(); torch.nn.functional.mse_loss(net(x), y).backward(); opt.step()
print(int(sys.argv[1]) / (time.perf_counter() - start))
"""


HERE = Path(__file__).resolve().parent


def command(workload: str, steps: int, out: Path) -> list[str]:
    """A job's command. The loop's child imports torch before this project, so the project's
    `GOMP_SPINCOUNT` default never applies there: each setting's own environment decides."""
    if workload == "step":
        return [sys.executable, "-c", WORKLOAD, str(steps)]
    overhead = HERE / "train_overhead.py"
    return [sys.executable, str(overhead), f"--out={out}", f"--steps={steps}", "--one", "orbit_wm", "1024"]


def steps_per_s(workload: str, stdout: str) -> float:
    if workload == "step":
        return float(stdout)
    return 1000.0 / json.loads(stdout.strip().splitlines()[-1])["step_ms"]


def run_side_by_side(jobs: int, steps: int, env: dict, workload: str, out: Path) -> list[float]:
    """`jobs` copies of the workload started together; each one's steps per second."""
    procs = [
        subprocess.Popen(
            command(workload, steps, out / f"job{k}"),
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=env,
        )
        for k in range(jobs)
    ]
    return [steps_per_s(workload, p.communicate()[0]) for p in procs]


def loop_data(out: Path, jobs: int) -> None:
    """One state-only collection for the loop workload, linked into each job's folder."""
    from lerobot_orbit.envs.pusht.collect import collect

    data = out / "data"
    if not (data / "meta" / "info.json").exists():
        collect("local/bench_overhead", data, num_episodes=60, seed=0, frames=False, overwrite=True)
    for k in range(jobs):
        (out / f"job{k}").mkdir(parents=True, exist_ok=True)
        link = out / f"job{k}" / "data"
        if not link.exists():
            link.symlink_to(data.resolve(), target_is_directory=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--output", type=Path)
    parser.add_argument("--workload", choices=["step", "loop"], default="step")
    parser.add_argument("--out", type=Path, default=Path("outputs/bench/threads"), help="the loop's data")
    args = parser.parse_args()
    if args.workload == "loop":
        loop_data(args.out, 2)
    cores = os.cpu_count() or 1
    drop = ("OMP_NUM_THREADS", "OMP_WAIT_POLICY", "GOMP_SPINCOUNT")
    base = {k: v for k, v in os.environ.items() if k not in drop}
    policy = {**base, "GOMP_SPINCOUNT": "1000"}
    settings = {
        "alone": (1, base),
        "alone_project_policy": (1, policy),
        "two_jobs_libgomp_default": (2, base),
        "two_jobs_project_policy": (2, policy),
        "two_jobs_passive": (2, {**base, "OMP_WAIT_POLICY": "PASSIVE"}),
        "two_jobs_half_the_cores_each": (2, {**base, "OMP_NUM_THREADS": str(max(1, cores // 2))}),
    }
    figures: dict[str, object] = {"cores": cores, "steps": args.steps, "workload": args.workload}
    for name, (jobs, env) in settings.items():
        start = time.perf_counter()
        rates = run_side_by_side(jobs, args.steps, env, args.workload, args.out)
        figures[name] = {
            "steps_per_s": [round(r, 1) for r in rates],
            "wall_s": round(time.perf_counter() - start, 1),
        }
        print(name, figures[name], flush=True)
    alone = figures["alone"]["steps_per_s"][0]
    for name in settings:
        figures[name]["each_vs_alone"] = round(min(figures[name]["steps_per_s"]) / alone, 3)
    print(json.dumps(figures, indent=2))
    if args.output:
        args.output.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
