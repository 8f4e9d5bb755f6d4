"""Write a LeRobot dataset of scripted PushT rollouts (`lerobot-orbit-collect`).

The dataset is built in `<root>.partial/` and renamed to `<root>` only once complete, so an
interrupted run never leaves a dataset that claims to be complete.
"""

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_orbit.datasets.writer import atomic_dataset
from lerobot_orbit.envs.pusht.sim import (
    TASK,
    ScriptedPusher,
    agent_xy,
    block_pose,
    keypoints,
    make_env,
    reset_request,
)

log = logging.getLogger(__name__)

FEATURES = {
    "observation.image": {"dtype": "video", "shape": (96, 96, 3), "names": ["height", "width", "channel"]},
    "observation.state": {"dtype": "float32", "shape": (2,), "names": {"motors": ["x", "y"]}},
    "observation.environment_state": {"dtype": "float32", "shape": (16,), "names": None},
    "action": {"dtype": "float32", "shape": (2,), "names": {"motors": ["x", "y"]}},
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
}


@dataclass
class EpisodeStats:
    frames: int
    contact_frames: int
    displacement: float
    rotation: float
    success: bool


def rollout_episode(
    env,
    seed: int,
    rng: np.random.Generator,
    length: int,
    add_frame: Callable[[dict], None],
    frames: bool = True,
    wander_prob: float = 0.0,
    pose_push_prob: float = 0.0,
    near_start_prob: float = 0.0,
    **pusher,
) -> EpisodeStats:
    """Run the scripted pusher for `length` steps (or to success), handing each frame to `add_frame`.

    With chance `near_start_prob` the block starts near a random target pose instead of at
    gym-pusht's reset, and the pusher's pose pushes aim there first (`ScriptedPusher.near_start`);
    `pusher` holds further `ScriptedPusher` fields (`goal_pose_share`, ...).
    """
    obs, _ = env.reset(seed=seed)
    policy = ScriptedPusher(rng, wander_prob=wander_prob, pose_push_prob=pose_push_prob, **pusher)
    if near_start_prob and rng.random() < near_start_prob:  # no draw at 0: older seeds replay
        obs, _ = env.reset(seed=seed, options={"reset_to_state": reset_request(policy.near_start())})
    start = block_pose(env)
    contacts, success, t = 0, False, 0
    for t in range(length):
        state, env_state = agent_xy(env), keypoints(env)
        image = obs["pixels"] if frames else None
        action = policy(env)
        obs, reward, terminated, _, info = env.step(action)
        success = bool(info["is_success"])
        contacts += int(info["n_contacts"] > 0)
        done = terminated or t == length - 1
        frame = {
            "observation.state": state,
            "observation.environment_state": env_state,
            "action": action,
            "next.reward": np.array([reward], np.float32),
            "next.success": np.array([success]),
            "next.done": np.array([done]),
            "task": TASK,
        }
        if frames:
            frame["observation.image"] = image
        add_frame(frame)
        if terminated:
            break
    end = block_pose(env)
    rot = float(np.abs(np.angle(np.exp(1j * (end[2] - start[2])))))
    return EpisodeStats(t + 1, contacts, float(np.linalg.norm(end[:2] - start[:2])), rot, success)


def collect(
    repo_id: str,
    root: Path,
    num_episodes: int,
    seed: int,
    min_steps: int = 100,
    max_steps: int = 160,
    use_videos: bool = True,
    overwrite: bool = False,
    on_episode: Callable[[EpisodeStats], None] | None = None,
    frames: bool = True,
    wander_prob: float = 0.0,
    pose_push_prob: float = 0.0,
    near_start_prob: float = 0.0,
    goal_pose_share: float = 0.0,
) -> list[EpisodeStats]:
    """Collect `num_episodes` scripted episodes into a LeRobot dataset at `root`, atomically.

    `frames=False` is the state-only mode: the simulator never renders and the dataset has no
    camera feature (for state encoders; thousands of episodes in minutes). `wander_prob` mixes in
    smooth random segments around the agent, the kind of window a planner proposes;
    `pose_push_prob` short slow pushes towards random target poses (`ScriptedPusher`), and
    `near_start_prob` starts a share of episodes with the block near such a pose; `goal_pose_share`
    makes a share of those poses gym-pusht's goal pose.
    """
    features = dict(FEATURES)
    if not frames:
        del features["observation.image"]
    elif not use_videos:
        features["observation.image"] = {**FEATURES["observation.image"], "dtype": "image"}
    stats = []
    with atomic_dataset(repo_id, root, 10, features, "pusht", use_videos, overwrite) as ds:
        obs_type = "pixels_agent_pos" if frames else "state"
        env = make_env(obs_type, image_size=96, max_episode_steps=max_steps + 1)
        for ep in range(num_episodes):
            rng = np.random.default_rng([seed, ep])
            length = int(rng.integers(min_steps, max_steps + 1))
            stats.append(
                rollout_episode(
                    env,
                    seed * 100_003 + ep,
                    rng,
                    length,
                    ds.add_frame,
                    frames,
                    wander_prob,
                    pose_push_prob,
                    near_start_prob,
                    goal_pose_share=goal_pose_share,
                )
            )
            ds.save_episode()
            if on_episode:
                on_episode(stats[-1])
        env.close()
    return stats


def summarize(stats: list[EpisodeStats]) -> dict[str, float]:
    """Dataset statistics printed at the end of a collection."""
    frames = sum(s.frames for s in stats)
    return {
        "episodes": len(stats),
        "frames": frames,
        "contact_fraction": sum(s.contact_frames for s in stats) / max(frames, 1),
        "block_displacement_px_mean": float(np.mean([s.displacement for s in stats])),
        "block_displacement_px_median": float(np.median([s.displacement for s in stats])),
        "block_rotation_rad_mean": float(np.mean([s.rotation for s in stats])),
        "episodes_block_moved_gt_20px": int(sum(s.displacement > 20 for s in stats)),
        "successes": int(sum(s.success for s in stats)),
    }
