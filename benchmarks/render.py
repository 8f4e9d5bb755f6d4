"""Frames re-rendered from recorded states against gym-pusht's own render, on one core.

Plays scripted episodes in gym-pusht's state mode, records (agent, keypoints) as a state-only
collection does, then times (1) gym-pusht drawing each state through its `_render` (what a
collection with frames pays per frame, video encoding aside) and (2) `FrameRenderer` drawing the
same states from the recorded keypoints. Prints frames/s, episodes/s at the episodes' length, the
ratio, and how many re-rendered frames are byte-identical to gym-pusht's (`make bench` runs it).

    .venv/bin/python benchmarks/render.py [--episodes 20]
"""

import argparse
import json
import time

import cv2
import numpy as np
import torch

from lerobot_orbit.envs.pusht.render import FrameRenderer, place
from lerobot_orbit.envs.pusht.sim import ScriptedPusher, agent_xy, block_pose, keypoints, make_env


def record(episodes: int, length: int = 130) -> tuple[list, int]:
    """(agent, keypoints, exact agent, exact pose) of every step of scripted episodes."""
    env = make_env("state", 96)
    rows = []
    for ep in range(episodes):
        env.reset(seed=ep)
        pusher = ScriptedPusher(np.random.default_rng(ep))
        for _ in range(length):
            exact = np.array(env.unwrapped.agent.position)
            rows.append((agent_xy(env), keypoints(env), exact, block_pose(env)))
            env.step(pusher(env))
    env.close()
    return rows, length


def timed(rows: list, length: int) -> dict:
    env = make_env("pixels_agent_pos", 96).unwrapped
    env.reset(seed=0)
    start = time.perf_counter()
    reference = []
    for _, _, agent, pose in rows:  # gym-pusht's render of each exact state
        place(env, agent, pose)
        reference.append(env._render())
    gym_s = (time.perf_counter() - start) / len(rows)
    env.close()

    renderer = FrameRenderer(96)
    start = time.perf_counter()
    frames = [renderer.from_keypoints(a, kp) for a, kp, _, _ in rows]  # from what a dataset keeps
    ours_s = (time.perf_counter() - start) / len(rows)
    renderer.close()
    pairs = list(zip(frames, reference, strict=True))
    differing = [int((np.abs(f.astype(int) - r).max(-1) > 0).sum()) for f, r in pairs]
    return {
        "frames": len(rows),
        "episode_length": length,
        "gym_pusht_render_ms": round(gym_s * 1e3, 3),
        "frame_renderer_ms": round(ours_s * 1e3, 3),
        "speedup": round(gym_s / ours_s, 2),
        "gym_pusht_episodes_per_s": round(1 / (gym_s * length), 2),
        "frame_renderer_episodes_per_s": round(1 / (ours_s * length), 2),
        "byte_identical_frames": f"{sum(d == 0 for d in differing)}/{len(rows)}",
        "max_differing_pixels_per_frame": max(differing),
    }


def bench_render(episodes: int = 20) -> dict:
    """Frames/s and episodes/s of gym-pusht's render and of FrameRenderer on the same states."""
    threads = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)  # one core: cv2.resize would otherwise spread over every core
    try:
        return timed(*record(episodes))
    finally:
        torch.set_num_threads(threads[0])
        cv2.setNumThreads(threads[1])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=20)
    print(json.dumps(bench_render(parser.parse_args().episodes), indent=2))


if __name__ == "__main__":
    main()
