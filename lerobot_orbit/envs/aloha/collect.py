"""Scripted bimanual cube transfers in gym-aloha, written as a LeRobot dataset.

Each episode is the transfer script (`script.py`: reach, grasp, lift, hand over, retreat, closed
loop on the simulator's state) in gym-aloha's joint-control scene (what
`gym_aloha/AlohaTransferCube-v0` steps), its sent joint targets perturbed by smooth per-joint
noise and (with `wander_prob`) random 1 s joint excursions per arm, which the script then
recovers from. Recorded: `observation.state` (the 14 joint positions the arms are at), `action`
(the 14 joint targets sent, perturbation included), `observation.environment_state` (the cube's
xyz + quaternion), the task reward (0-4) and, unless state-only, the top camera rendered at the
stored size.
An episode whose cube leaves the table (a wander can knock it off; it then falls for ever) is
drawn again with the next noise draw, and the summary counts these redraws.
"""

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_orbit.datasets.writer import atomic_dataset
from lerobot_orbit.envs.aloha import sim
from lerobot_orbit.envs.aloha.script import TransferScript

log = logging.getLogger(__name__)

TASK = "Pick up the cube with the right arm and hand it over to the left arm."
JOINT_NAMES = [
    f"{side}_{joint}"
    for side in ("left", "right")
    for joint in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")
]
CAMERA_KEY = "observation.images.top"
TABLE_Z = -0.02  # the cube's centre is below the table top: it fell off


def features(height: int, width: int, frames: bool, use_videos: bool) -> dict:
    out = {
        "observation.state": {"dtype": "float32", "shape": (14,), "names": {"motors": JOINT_NAMES}},
        "observation.environment_state": {
            "dtype": "float32",
            "shape": (7,),
            "names": {"cube": ["x", "y", "z", "qw", "qx", "qy", "qz"]},
        },
        "action": {"dtype": "float32", "shape": (14,), "names": {"motors": JOINT_NAMES}},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    }
    if frames:
        kind = "video" if use_videos else "image"
        out[CAMERA_KEY] = {
            "dtype": kind,
            "shape": (height, width, 3),
            "names": ["height", "width", "channel"],
        }
    return out


@dataclass
class AlohaEpisodeStats:
    frames: int
    cube_displacement: float  # m, start to end
    max_reward: int  # 1 touched, 2 lifted, 3 transfer attempted, 4 transferred
    contact_frames: int  # frames with either gripper touching the cube
    redraws: int = 0  # earlier draws of this episode whose cube fell off the table
    fell: bool = False


def smooth_noise(rng: np.random.Generator, length: int, dims: int, std: float, tau: float) -> np.ndarray:
    """An Ornstein-Uhlenbeck path (length, dims) with stationary std `std` and time constant `tau` steps."""
    a = np.exp(-1.0 / tau)
    out = np.zeros((length, dims))
    x = rng.normal(0, std, dims)
    for t in range(length):
        x = a * x + np.sqrt(1 - a * a) * rng.normal(0, std, dims)
        out[t] = x
    return out


def wander_segments(rng: np.random.Generator, length: int, prob: float) -> np.ndarray:
    """Random smooth joint excursions (length, 14): each 1 s segment of an arm wanders with `prob`."""
    out = np.zeros((length, 14))
    seg = sim.FPS
    for start in range(0, length, seg):
        for arm in (0, 1):
            if rng.random() < prob:
                n = min(seg, length - start)
                amp = rng.uniform(-0.3, 0.3, 6)
                bump = np.sin(np.linspace(0, np.pi, n))[:, None]
                out[start : start + n, arm * 7 : arm * 7 + 6] += bump * amp
    return out


def rollout_episode(
    script: TransferScript,
    scene,
    seed: int,
    rng: np.random.Generator,
    length: int,
    add_frame: Callable[[dict], None],
    frames: tuple[int, int] | None,
    wander_prob: float,
    noise_std: float = 0.02,
) -> AlohaEpisodeStats:
    """One scripted transfer, its sent targets perturbed, handed frame by frame."""
    from gym_aloha.utils import sample_box_pose

    physics, task = scene
    cube = sample_box_pose(seed)
    sim.reset(physics, task, cube)
    script.reset(physics, cube, length, rng)
    perturbation = smooth_noise(rng, length, 14, noise_std, tau=10.0) * np.tile([1] * 6 + [0], 2)
    perturbation += wander_segments(rng, length, wander_prob)
    start = sim.cube_pose(physics)
    max_reward, contacts, fell = 0, 0, False
    for t in range(length):
        state, env_state = sim.agent_pos(physics, task), sim.cube_pose(physics)
        image = sim.render_top(physics, *frames) if frames else None
        action = script.action(physics, t) + perturbation[t].astype(np.float32)
        action[[6, 13]] = np.clip(action[[6, 13]], 0.0, 1.0)
        sim.step(physics, task, action)
        reward = int(task.get_reward(physics))
        max_reward, contacts = max(max_reward, reward), contacts + int(reward > 0)
        frame = {
            "observation.state": state,
            "observation.environment_state": env_state,
            "action": action,
            "next.reward": np.array([reward], np.float32),
            "next.success": np.array([reward == 4]),
            "next.done": np.array([t == length - 1]),
            "task": TASK,
        }
        if image is not None:
            frame[CAMERA_KEY] = image
        add_frame(frame)
        if env_state[2] < TABLE_Z:
            fell = True
            break
    moved = float(np.linalg.norm(sim.cube_pose(physics)[:3] - start[:3]))
    return AlohaEpisodeStats(length, moved, max_reward, contacts, fell=fell)


MAX_REDRAWS = 10


def collect_aloha(
    repo_id: str,
    root: Path,
    num_episodes: int,
    seed: int,
    min_steps: int = 400,
    max_steps: int = 400,
    use_videos: bool = True,
    overwrite: bool = False,
    on_episode: Callable[[AlohaEpisodeStats], None] | None = None,
    frames: bool = True,
    wander_prob: float = 0.0,
    image_size: tuple[int, int] = (96, 128),
    noise_std: float = 0.02,
) -> list[AlohaEpisodeStats]:
    """Collect `num_episodes` scripted transfers at 50 fps into a LeRobot dataset at `root`, atomically."""
    scene = sim.load()
    script = TransferScript(scene[0])
    stats = []
    data_features = features(*image_size, frames, use_videos)
    with atomic_dataset(repo_id, root, sim.FPS, data_features, "aloha", use_videos, overwrite) as ds:
        for ep in range(num_episodes):
            rng = np.random.default_rng([seed, ep])
            length = int(rng.integers(min_steps, max_steps + 1))
            for redraws in range(MAX_REDRAWS + 1):  # noqa: B007 (counted below)
                buffer: list[dict] = []
                episode = rollout_episode(
                    script,
                    scene,
                    seed * 100_003 + ep,
                    rng,
                    length,
                    buffer.append,
                    image_size if frames else None,
                    wander_prob,
                    noise_std,
                )
                if not episode.fell:
                    break
            if episode.fell:
                raise RuntimeError(
                    f"episode {ep}: the cube fell off the table in {MAX_REDRAWS + 1} draws; "
                    "lower --wander_prob."
                )
            episode.redraws = redraws
            for frame in buffer:
                ds.add_frame(frame)
            stats.append(episode)
            ds.save_episode()
            if on_episode:
                on_episode(stats[-1])
    return stats


def summarize_aloha(stats: list[AlohaEpisodeStats]) -> dict[str, float]:
    """Dataset statistics printed at the end of a collection."""
    frames = sum(s.frames for s in stats)
    return {
        "episodes": len(stats),
        "frames": frames,
        "contact_fraction": sum(s.contact_frames for s in stats) / max(frames, 1),
        "grasp_fraction": float(np.mean([s.max_reward >= 2 for s in stats])),
        "transfer_fraction": float(np.mean([s.max_reward == 4 for s in stats])),
        "cube_displacement_m_mean": float(np.mean([s.cube_displacement for s in stats])),
        "cube_displacement_m_median": float(np.median([s.cube_displacement for s in stats])),
        "episodes_cube_moved_gt_5cm": int(sum(s.cube_displacement > 0.05 for s in stats)),
        "redraws_cube_off_table": int(sum(s.redraws for s in stats)),
    }
