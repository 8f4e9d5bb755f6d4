"""What the planner does close to gym-pusht's fixed goal: coverage and block motion, decision by decision.

    python benchmarks/endgame.py --checkpoint CK [--notation abs] [--seed 7000] [--episodes 20] \
        [--set control.align.detour=false] [--plot out.png]

Each episode is gym-pusht's fixed goal from state (env seed `--seed` + i, 300 steps, replanning
every `--n_action_steps`). Printed per episode: success, steps, the best coverage, and the longest
stretch of env steps spent within `--reach_px` of the goal pose with the block not moving (below
0.1 px a step): a planner stuck near the goal shows a stretch near the episode's end. `--set
FIELD=VALUE` sets a `planner` field before the run (dotted, as on the command line);
`--plot` draws each episode's coverage over its steps. Use validation seeds, never evaluation
ones. Figures only: nothing here asserts a threshold.
"""

import argparse
import json

import numpy as np
import torch

from lerobot_orbit.envs.pusht.align import block_distance_px
from lerobot_orbit.envs.pusht.closed_loop import PlannerAgent
from lerobot_orbit.envs.pusht.refine import keypoints_of
from lerobot_orbit.envs.pusht.sim import GOAL_POSE, block_pose, keypoints, make_env
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint

STILL_PX = 0.1  # block motion in one env step under which the block counts as still


def set_field(cfg, dotted: str) -> None:
    """`control.align.detour=true` on the planner config: the same spelling as the CLI flag."""
    path, _, value = dotted.partition("=")
    *parents, name = path.split(".")
    for part in parents:
        cfg = getattr(cfg, part)
    old = getattr(cfg, name)
    setattr(cfg, name, value.lower() == "true" if isinstance(old, bool) else type(old)(value))


def episode(agent, env, seed: int, goal_kp: np.ndarray, reach_px: float) -> dict:
    obs, _ = env.reset(seed=seed)
    agent.reset(None)
    coverage, trace, still, longest, success = 0.0, [], 0, 0, False
    for t in range(300):  # noqa: B007
        before = block_pose(env)[:2]
        near = block_distance_px(keypoints(env), goal_kp) < reach_px
        obs, _, terminated, _, info = env.step(agent.act(env, obs))
        coverage = float(info["coverage"])
        trace.append(coverage)
        moved = float(np.linalg.norm(block_pose(env)[:2] - before))
        still = still + 1 if near and moved < STILL_PX else 0
        longest = max(longest, still)
        success = bool(terminated)
        if terminated:
            break
    return {
        "seed": seed,
        "success": success,
        "steps": t + 1,
        "max_coverage": round(max(trace), 4),
        "longest_still_near_goal": longest,
        "coverage": [round(c, 4) for c in trace],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--notation", default="abs")
    parser.add_argument("--seed", type=int, default=7000)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--n_action_steps", type=int, default=3)
    parser.add_argument("--reach_px", type=float, default=40.0)
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--plot", default=None)
    args = parser.parse_args()
    policy = load_orbit_checkpoint(args.checkpoint)
    policy.eval()
    policy.config.planner.n_action_steps = args.n_action_steps
    for flag in args.set:
        set_field(policy.config.planner, flag)
    agent = PlannerAgent(policy, args.notation)
    env = make_env("environment_state_agent_pos", max_episode_steps=300)
    goal_kp = keypoints_of(GOAL_POSE)
    runs = []
    for seed in range(args.seed, args.seed + args.episodes):
        runs.append(episode(agent, env, seed, goal_kp, args.reach_px))
        print(json.dumps({k: v for k, v in runs[-1].items() if k != "coverage"}), flush=True)
    env.close()
    failed = [r for r in runs if not r["success"]]
    print(
        json.dumps(
            {
                "episodes": len(runs),
                "success": sum(r["success"] for r in runs) / len(runs),
                "failed": len(failed),
                "failed_still_near_goal_ge_100_steps": sum(
                    r["longest_still_near_goal"] >= 100 for r in failed
                ),
            }
        )
    )
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.6))
        for r in runs:
            ax.plot(r["coverage"], lw=0.8, color="C0" if r["success"] else "C3")
        ax.axhline(0.95, color="grey", lw=0.8)
        ax.set_xlabel("env step")
        ax.set_ylabel("coverage (success > 0.95)")
        ax.set_title(f"{args.notation}, env seeds {args.seed}-{args.seed + args.episodes - 1}; red: failed")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=90)


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    main()
