"""PushT's environment adapter (`lerobot_orbit.core.adapters`), registered as `pusht`: the
512 x 512 px workspace, the block's goal pose, goal frames drawn by the simulator, the simulator's
replay of a window, the fixed goal's alignment. The simulator is imported at the first call."""

import math
from collections.abc import Sequence

import numpy as np
from torch import Tensor

from lerobot_orbit.core.adapters import Alignment, EnvAdapter, register_env


def goal_frames(goal: Sequence[float], state: Tensor, camera_key: str) -> dict[str, Tensor]:
    from lerobot_orbit.envs.pusht.sim import goal_frames as draw

    return draw(goal, state, camera_key)


def align(block_kp: np.ndarray, goal_kp: np.ndarray, agent: np.ndarray, cfg) -> Alignment | None:
    from lerobot_orbit.envs.pusht.align import align as fit

    return fit(block_kp, goal_kp, agent, cfg)


def replay(state: np.ndarray, env_state: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    from lerobot_orbit.envs.pusht.sim import replay_windows

    return replay_windows(state, env_state, actions)


register_env(
    EnvAdapter(
        name="pusht",
        action_low=0.0,
        action_high=512.0,
        default_goal=(256.0, 256.0, math.pi / 4),
        goal_frames=goal_frames,
        replay=replay,
        align=align,
        doc="gym-pusht: 512 x 512 px workspace; goal = the block's pose (x, y, theta), agent in a corner",
    )
)
