"""The control model's error close to the fixed goal, in closed loop, on the plans it picks.

    python benchmarks/close_in.py --checkpoint A/pretrained_model [--episodes 3] [--seed 7] \
        [--candidates 16] [--output figures.json] [--planner.control.align.every_hop=true ...]

`benchmarks/near_goal.py` scores the model on the scripted pusher's pushes; this one runs the
planner on gym-pusht's fixed goal (env seeds `seed * 1000 + i`, use validation seeds, never the
evaluation ones) and, at every decision it takes aligning the block (within `reach_px` of the
goal), replays in a copy of the simulator the plan it chose and `--candidates` windows drawn as
its first round draws them. For each it compares the model's predicted block keypoints after one
and two hops (5 and 10 env steps) with where the copy puts them, beside how far the block really
moved. A chosen plan whose error is far above the block's true motion is chosen for a move the
model imagines; random candidates with the same error say the model, not the pick, is the
limit. Figures only: nothing here asserts a threshold.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from lerobot_orbit.cli.plan_eval import PlanEvalConfig, configure, pop_named_flags
from lerobot_orbit.envs.pusht.closed_loop import PlannerAgent, observe
from lerobot_orbit.envs.pusht.sim import copy_state, make_env
from lerobot_orbit.planning.control import finish, propose
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint


def block_px(policy, env, obs) -> np.ndarray:
    """The block's keypoints (K, 2), pixels, as the policy's encoder reads them."""
    z = policy.encode(observe(env, obs, None))[0].cpu()
    return policy.world.block_pixels(z, policy._fixed_goal[0].cpu())[0].reshape(-1, 2)


def predicted_px(policy, pred: torch.Tensor) -> np.ndarray:
    """Predictions (N, D) -> predicted block keypoints (N, K, 2), pixels."""
    enc, dev = policy.encoder, policy.predictor.latent_mean.device
    px = enc.to_pixels(policy.predictor.unembed(pred[..., : enc.latent_dim].to(dev))).cpu()
    return px[:, list(enc.BLOCK_DIMS)].reshape(len(px), -1, 2).double().numpy()


def measure(policy, episodes: int, seed: int, candidates: int) -> dict:
    requests = {}
    row_request = policy.row_request

    def keep(*args, **kwargs):
        requests["last"] = row_request(*args, **kwargs)
        return requests["last"]

    policy.row_request = keep
    agent = PlannerAgent(policy, "abs")
    env = make_env("environment_state_agent_pos", max_episode_steps=301)
    sim = make_env("environment_state_agent_pos", max_episode_steps=10**6)
    draws = torch.Generator().manual_seed(seed)
    rows = {"chosen": [], "random": []}  # (hop, error px, true move px)
    successes = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed * 1000 + i)
        agent.reset(None)
        terminated = False
        for _ in range(300):
            planning = not policy._queue
            action = agent.act(env, obs)
            r = requests.get("last")
            if planning and r is not None and r.every_hop:
                now = block_px(policy, env, obs)
                cfg = policy.config.planner
                drawn = finish(
                    propose(cfg, r.state, r.steps, r.bank_rel, draws), cfg, r.remaining, r.goal_agent
                )
                windows = torch.cat([policy._plan[0][None], drawn[:candidates]])
                pred = r.outcome(r.z.expand(len(windows), -1), windows)  # (N, hops, D)
                steps = min(10, 5 * pred.shape[1])
                for j, window in enumerate(windows):
                    copy_state(env, sim)
                    for t in range(steps):
                        o, *_ = sim.step(window[t].numpy().astype(np.float64))
                        if t % 5 == 4:
                            true, hop = block_px(policy, sim, o), t // 5
                            err = np.linalg.norm(
                                predicted_px(policy, pred[j, hop][None])[0] - true, axis=1
                            ).mean()
                            move = np.linalg.norm(true - now, axis=1).mean()
                            rows["chosen" if j == 0 else "random"].append((hop, float(err), float(move)))
            obs, _, terminated, _, _ = env.step(action)
            if terminated:
                break
        successes.append(bool(terminated))
    out = {"episodes": episodes, "success": float(np.mean(successes))}
    for kind, got in rows.items():
        a = np.array(got).reshape(-1, 3)
        for hop in (0, 1):
            sel = a[a[:, 0] == hop]
            if len(sel):
                out[f"{kind}_hop{hop + 1}"] = {
                    "n": len(sel),
                    "error_px_mean": float(sel[:, 1].mean()),
                    "error_px_median": float(np.median(sel[:, 1])),
                    "true_move_px_mean": float(sel[:, 2].mean()),
                    "true_move_px_median": float(np.median(sel[:, 2])),
                    # the rows whose block did not move at all (no contact): all their error is a
                    # move the model imagines
                    "static_share": float((sel[:, 2] < 0.1).mean()),
                    "static_error_px_mean": float(sel[sel[:, 2] < 0.1, 1].mean())
                    if (sel[:, 2] < 0.1).any()
                    else None,
                }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True, type=Path)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--candidates", type=int, default=16)
    parser.add_argument("--output", type=Path, help="also write the figures to this JSON file")
    args, rest = parser.parse_known_args()
    overrides, unknown = pop_named_flags(rest, "planner")
    if unknown:
        parser.error(f"unknown arguments {unknown}; planner overrides read --planner.FIELD=VALUE")
    cfg = PlanEvalConfig(planner=overrides, seed=args.seed)
    policy = configure(load_orbit_checkpoint(args.checkpoint, "--checkpoint"), cfg)
    with torch.no_grad():
        figures = json.dumps(measure(policy, args.episodes, args.seed, args.candidates), indent=2)
    print(figures)
    if args.output:
        args.output.write_text(figures + "\n")


if __name__ == "__main__":
    main()
