"""gym-pusht's fixed goal, close in: how a control decision reads the success test's last pixels.

The success test asks for coverage > 0.95, a few pixels and degrees. Within `reach_px` of the
goal pose (mean keypoint distance) a decision reads its cost `steps` env steps ahead, where the
model is most accurate, adds the test's own coverage term, pulls the agent to where it stands to
push the block's worst-placed outline point on (`sim.push_point`) instead of to the block's
centre, and may score a plan by its best hop, since the test holds at any step. With `detour`,
a push point the agent cannot walk to in a straight line without running into the block is
reached the way the scripted pusher reaches it: by the waypoints around the block (`sim.around`).
"""

import numpy as np
import torch

from lerobot_orbit.core.adapters import Alignment
from lerobot_orbit.envs.pusht.sim import (
    AGENT_RADIUS,
    STRAIGHT_PX,
    T_BOXES,
    around,
    pose_from_keypoints,
    push_point,
    rotation,
)


def block_distance_px(block_kp: np.ndarray, goal_kp: np.ndarray) -> float:
    """Mean keypoint distance (pixels) of the block (K * 2,) from the goal's (K * 2,)."""
    return float(np.linalg.norm((block_kp - goal_kp).reshape(-1, 2), axis=1).mean())


def clear_path(block: np.ndarray, start: np.ndarray, end: np.ndarray, samples: int = 32) -> bool:
    """Whether the agent walks from `start` to `end` (pixels) without touching the block (x, y, theta)."""
    points = start + np.linspace(0.0, 1.0, samples)[:, None] * (end - start)
    local = (points - block[:2]) @ rotation(block[2])  # in the T's frame
    lo, hi = T_BOXES[None, :, :2], T_BOXES[None, :, 2:]
    gap = np.linalg.norm(np.maximum(np.maximum(lo - local[:, None], local[:, None] - hi), 0.0), axis=2)
    return bool(gap.min() > AGENT_RADIUS)


def pull_point(block_kp: np.ndarray, agent: np.ndarray, push: np.ndarray) -> np.ndarray:
    """Where the agent is pulled on its way to the push point: the point itself when it is near or
    in straight sight, else the first waypoint around the block (`sim.around`) past
    `sim.STRAIGHT_PX`, the scripted pusher's rule."""
    block = pose_from_keypoints(block_kp)
    if np.linalg.norm(push - agent) < STRAIGHT_PX or clear_path(block, agent, push):
        return push
    for _, point in around(block, agent, push):
        if np.linalg.norm(point - agent) >= STRAIGHT_PX:
            return point
    return push


def align(block_kp: np.ndarray, goal_kp: np.ndarray, agent: np.ndarray, cfg) -> Alignment | None:
    """The decision's alignment from the block, the goal (keypoints in pixels), the agent (its
    position in pixels) and `planner.control.align` (`AlignConfig`); None while the block is
    `reach_px` or more away."""
    if block_distance_px(block_kp, goal_kp) >= cfg.reach_px:
        return None
    push = None
    if cfg.push_weight:
        point = push_point(block_kp, goal_kp)
        if cfg.detour:
            point = pull_point(block_kp, np.asarray(agent, dtype=np.float64), point)
        push = torch.as_tensor(point, dtype=torch.float32)
    return Alignment(cfg.steps, cfg.coverage, cfg.push_weight, push, cfg.every_hop)
