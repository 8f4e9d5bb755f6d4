"""gym-pusht's fixed goal, close in: how a control decision reads the success test's last pixels.

The success test asks for coverage > 0.95, a few pixels and degrees. Within `reach_px` of the
goal pose (mean keypoint distance) a decision reads its cost `steps` env steps ahead, where the
model is most accurate, adds the test's own coverage term, pulls the agent to where it stands to
push the block's worst-placed outline point on (`sim.push_point`) instead of to the block's
centre, and may score a plan by its best hop, since the test holds at any step.
"""

import numpy as np
import torch

from lerobot_orbit.envs.adapter import Alignment
from lerobot_orbit.envs.pusht.sim import push_point


def block_distance_px(block_kp: np.ndarray, goal_kp: np.ndarray) -> float:
    """Mean keypoint distance (pixels) of the block (K * 2,) from the goal's (K * 2,)."""
    return float(np.linalg.norm((block_kp - goal_kp).reshape(-1, 2), axis=1).mean())


def align(block_kp: np.ndarray, goal_kp: np.ndarray, cfg) -> Alignment | None:
    """The decision's alignment from the block and the goal (keypoints in pixels) and
    `planner.control.align` (`AlignConfig`); None while the block is `reach_px` or more away."""
    if block_distance_px(block_kp, goal_kp) >= cfg.reach_px:
        return None
    push = None
    if cfg.push_weight:
        push = torch.as_tensor(push_point(block_kp, goal_kp), dtype=torch.float32)
    return Alignment(cfg.steps, cfg.coverage, cfg.push_weight, push, cfg.every_hop)
