"""Environment adapters: what a planner needs to know about an environment, and nothing else.

The generic policy and planner know no environment. An adapter supplies, by name
(`--policy.planner.env=pusht`):
- the action bounds candidates are clipped to;
- the default fixed goal (for PushT the block's pose x, y, theta) and how to turn a goal into
  goal observation frames the frozen encoder reads;
- optionally, a replay in the simulator: what a window's commands do from its first frame
  (the TD-MPC audit scores a model's counterfactual predictions against it);
- optionally, the fixed goal's alignment: near the goal pose, how the control planner's request
  reads the success test's last pixels (`Alignment`: a shorter deadline, the coverage term, the
  push point the agent is pulled to, the best hop), from the block and the goal as keypoints in
  pixels and `planner.control.align`.
Which latent dimensions the goal is scored on is the encoder's to say (`BLOCK_DIMS`).

`register_env(EnvAdapter(...))` adds one; importing the simulator is deferred to the first goal.
"""

import math
from collections.abc import Sequence

import numpy as np
from torch import Tensor

from lerobot_orbit.envs.adapter import (
    ENV_ADAPTERS,
    Align,
    Alignment,
    EnvAdapter,
    GoalFrames,
    Replay,
    env_adapter,
    register_env,
)

__all__ = [
    "ENV_ADAPTERS",
    "Align",
    "Alignment",
    "EnvAdapter",
    "GoalFrames",
    "Replay",
    "env_adapter",
    "register_env",
]


def _pusht_goal_frames(goal: Sequence[float], state: Tensor, camera_key: str) -> dict[str, Tensor]:
    from lerobot_orbit.envs.pusht.sim import goal_frames

    return goal_frames(goal, state, camera_key)


def _pusht_align(block_kp: np.ndarray, goal_kp: np.ndarray, agent: np.ndarray, cfg) -> Alignment | None:
    from lerobot_orbit.envs.pusht.align import align

    return align(block_kp, goal_kp, agent, cfg)


def _pusht_replay(state: np.ndarray, env_state: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    from lerobot_orbit.envs.pusht.sim import replay_windows

    return replay_windows(state, env_state, actions)


register_env(
    EnvAdapter(
        name="pusht",
        action_low=0.0,
        action_high=512.0,
        default_goal=(256.0, 256.0, math.pi / 4),
        goal_frames=_pusht_goal_frames,
        replay=_pusht_replay,
        align=_pusht_align,
        doc="gym-pusht: 512 x 512 px workspace; goal = the block's pose (x, y, theta), agent in a corner",
    )
)
