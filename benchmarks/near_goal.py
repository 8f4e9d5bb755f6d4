"""How well a control model predicts the small pushes that place a block, near the goal and away.

    python benchmarks/near_goal.py --checkpoint A/pretrained_model [--checkpoint B/...] [--pairs 200]

For each test start the block is put near a pose (gym-pusht's fixed goal pose, or a random pose
in the middle of the table) with the agent just outside it, and the scripted pusher's pose push
towards that pose runs for two hops (10 steps) in the simulator. The model predicts the block's
keypoints after those 10 steps from the same start and the same commands (`abs` and `rel`
notation); the figures are the mean keypoint error in pixels, beside how far the block really
moved (a model that predicts no motion is off by that much). The starts come from their own seed
(`--seed`, never an evaluation seed). Figures only: nothing here asserts a threshold.
"""

import argparse
import json

import numpy as np
import torch

from lerobot_orbit.envs.pusht.closed_loop import observe
from lerobot_orbit.envs.pusht.sim import (
    GOAL_POSE,
    ScriptedPusher,
    block_pose,
    keypoints,
    make_env,
    reset_request,
)
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint

STEPS = 10


def pushes(pairs: int, seed: int, near_goal: bool) -> dict[str, np.ndarray]:
    """Starts (frames) and 10 steps of pose-push commands with the keypoints they reach."""
    env = make_env("environment_state_agent_pos", max_episode_steps=200)
    rng = np.random.default_rng(seed)
    frames, windows, reached, moved = [], [], [], []
    while len(windows) < pairs:
        pusher = ScriptedPusher(rng, pose_push_prob=1.0, goal_pose_share=1.0 if near_goal else 0.0)
        state = pusher.near_start()
        env.reset(seed=0, options={"reset_to_state": reset_request(state)})
        pusher.new_pose_push(block_pose(env), state[:2])
        pre = pusher._plan[-2][1]  # just outside the contact point
        obs, _ = env.reset(
            seed=0, options={"reset_to_state": reset_request(np.concatenate([pre, block_pose(env)]))}
        )
        pusher.new_pose_push(block_pose(env), pre)
        start_kp = keypoints(env)
        frame = observe(env, obs, None)
        actions = []
        for _ in range(STEPS):
            actions.append(pusher(env))
            env.step(actions[-1])
        if not np.isfinite(actions).all():
            continue
        frames.append(frame)
        windows.append(np.stack(actions))
        reached.append(keypoints(env))
        moved.append(float(np.linalg.norm((keypoints(env) - start_kp).reshape(8, 2), axis=1).mean()))
    env.close()
    batch = {k: torch.cat([f[k] for f in frames]) for k in frames[0]}
    return {
        "batch": batch,
        "windows": np.stack(windows),
        "reached": np.stack(reached),
        "moved": np.array(moved),
    }


def errors(policy, data: dict, notation: str) -> np.ndarray:
    """Per start: mean block-keypoint error (px) of the model's 2-hop prediction."""
    z = policy.encode({k: data["batch"][k] for k in policy.encoder.input_keys})
    z_in = policy.world.model_input(z, z)  # from rest, as the starts are
    windows = torch.from_numpy(data["windows"]).float()
    state = data["batch"]["observation.state"].float()
    with torch.no_grad():
        pred = policy.world.outcome(z_in, windows, state, notation, hops=STEPS // policy.config.window_points)
    d = policy.encoder.latent_dim
    pixels = policy.encoder.to_pixels(policy.predictor.unembed(pred[..., :d]))[:, :16].numpy()
    return np.linalg.norm((pixels - data["reached"]).reshape(-1, 8, 2), axis=2).mean(1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", action="append", required=True)
    parser.add_argument("--pairs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args()
    sets = {
        "near_goal": pushes(args.pairs, args.seed, True),
        "elsewhere": pushes(args.pairs, args.seed + 1, False),
    }
    out = {
        "goal_pose": [round(v, 4) for v in GOAL_POSE],
        "steps": STEPS,
        "pairs": args.pairs,
        "seed": args.seed,
    }
    out["block_moved_px"] = {k: round(float(v["moved"].mean()), 2) for k, v in sets.items()}
    for path in args.checkpoint:
        policy = load_orbit_checkpoint(path)
        if policy.config.window_points * (STEPS // policy.config.window_points) != STEPS:
            raise SystemExit(
                f"{path}: window of {policy.config.window_points} steps; this needs 10 = k x window."
            )
        policy.eval()
        out[path] = {
            f"{name}_{notation}_px": round(float(errors(policy, data, notation).mean()), 2)
            for name, data in sets.items()
            for notation in ("abs", "rel")
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    main()
