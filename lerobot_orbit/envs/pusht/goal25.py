"""goal25 (DINO-WM's protocol): start/goal pairs 25 steps apart from episodes no evaluated model
trained on, and the model's own error at the goal.

`goal25_pairs` draws the pairs from episodes no checkpoint trained on (`datasets/splits.py`);
`prediction_error` feeds each pair's dataset actions to a model and compares its predicted goal
latent with the true one.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lerobot_orbit.datasets.reading import open_dataset, read_columns
from lerobot_orbit.datasets.splits import trained_episodes
from lerobot_orbit.envs.pusht.render import FrameRenderer
from lerobot_orbit.envs.pusht.sim import state_from_frame
from lerobot_orbit.latents.encoders import DRAWN_CAMERA


@dataclass
class Goal25Pair:
    start_state: np.ndarray  # (5,)
    goal_state: np.ndarray  # (5,)
    goal_frames: dict  # {key: (1, ...)} what the encoder reads at the goal
    replay: np.ndarray  # (25, 2) dataset actions from start to goal
    start_frames: dict  # {key: (1, ...)} the dataset frame at the start (for the model's error)


def goal25_pairs(
    repo_id: str, root: str | Path | None, checkpoints: dict[str, str], count: int, offset: int, seed: int
) -> list[Goal25Pair]:
    """`count` start/goal pairs `offset` steps apart (25 for goal25), drawn with `seed` from the
    episodes of the dataset that no evaluated checkpoint trained on (DINO-WM's protocol)."""
    ds = open_dataset(repo_id, root)
    cols = read_columns(ds, ["observation.state", "observation.environment_state", "action", "episode_index"])
    ep = cols["episode_index"].reshape(-1)
    seen = set().union(*(trained_episodes(Path(p), ds) for p in checkpoints.values()))
    test_eps = set(np.unique(ep).tolist()) - seen
    if not test_eps:
        raise ValueError(f"every episode of {ds.root} was trained on by one of the checkpoints.")
    k = offset
    starts = [t for t in range(len(ep) - k) if ep[t] in test_eps and ep[t + k] == ep[t]]
    rng = np.random.default_rng(seed)
    renderer = None if ds.meta.camera_keys else FrameRenderer(96)
    pairs = []
    for t in rng.choice(starts, min(count, len(starts)), replace=False):
        frames = {
            "observation.state": torch.from_numpy(cols["observation.state"][t + k])[None].float(),
            "observation.environment_state": torch.from_numpy(cols["observation.environment_state"][t + k])[
                None
            ].float(),
        }
        start = {
            key: torch.from_numpy(cols[key][t])[None].float()
            for key in ("observation.state", "observation.environment_state")
        }
        for row, out in ((int(t + k), frames), (int(t), start)):
            if ds.meta.camera_keys:
                key = ds.meta.camera_keys[0]
                out[key] = ds[row][key][None]
            else:  # a state-only collection: what the camera showed, drawn from the recorded state
                image = renderer.from_keypoints(
                    cols["observation.state"][row], cols["observation.environment_state"][row]
                )
                out[DRAWN_CAMERA] = torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255.0
        pairs.append(
            Goal25Pair(
                state_from_frame(cols["observation.state"][t], cols["observation.environment_state"][t]),
                state_from_frame(
                    cols["observation.state"][t + k], cols["observation.environment_state"][t + k]
                ),
                frames,
                cols["action"][t : t + k].astype(np.float32),
                start,
            )
        )
    if renderer is not None:
        renderer.close()
    return pairs


@torch.no_grad()
def prediction_error(policy, pairs: list[Goal25Pair], notation: str) -> dict[str, float] | None:
    """The model's held-out error at the goal: predicted vs true goal latent.

    Each pair's start frame and its dataset actions (held after the goal offset to fill the
    window) are fed in `notation`. Keypoint models: block keypoint and agent error in pixels;
    camera models with proprioception: the agent's error in pixels and the camera dims' mean
    squared error in standardised units (the planner's latent term); others return None.
    """
    if not policy.world.reads_agent:
        return None
    steps = (int(policy.window_offsets[-1]) + 1) * policy.config.hops
    keys = policy.encoder.input_keys
    z = torch.cat([policy.encode({k: p.start_frames[k] for k in keys}) for p in pairs])
    goal = torch.cat([policy.encode({k: p.goal_frames[k] for k in keys}) for p in pairs])
    windows = torch.stack([torch.from_numpy(p.replay) for p in pairs])
    if windows.shape[1] < steps:
        windows = torch.cat([windows, windows[:, -1:].expand(-1, steps - windows.shape[1], -1)], 1)
    windows = windows[:, :steps] if policy.config.hops > 1 else windows[:, policy.window_offsets.cpu()]
    state = torch.cat([p.start_frames["observation.state"] for p in pairs])
    pred = policy.world.outcome(policy.world.model_input(z, z), windows, state, notation)[:, : z.shape[1]]
    raw_pred, raw_goal = policy.predictor.unembed(pred), policy.predictor.unembed(goal)
    agent = (policy.encoder.agent_of(raw_pred) - policy.encoder.agent_of(raw_goal)).norm(dim=-1)
    out = {"horizon_steps": steps, "agent_err_px": float(agent.mean())}
    if policy.world.pixel_cost:
        px, true = policy.encoder.to_pixels(raw_pred), policy.encoder.to_pixels(raw_goal)
        block = list(policy.encoder.BLOCK_DIMS)
        kp = (px[:, block] - true[:, block]).reshape(len(px), -1, 2).norm(dim=-1).mean(-1)
        return {**out, "block_keypoint_err_px": float(kp.mean())}
    visual = policy.encoder.visual_dim
    return {**out, "latent_mse": float((pred[:, :visual] - goal[:, :visual]).pow(2).mean())}
