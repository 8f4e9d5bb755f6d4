"""PushT's environment adapter (`lerobot_orbit.core.adapters`), registered as `pusht`: the
512 x 512 px workspace, the block's goal pose, goal frames drawn by the simulator, the simulator's
replay of a window, the fixed goal's alignment, and gym-pusht's camera drawn from a state-only
dataset's rows. The simulator is imported at the first call."""

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from torch import Tensor

from lerobot_orbit.core.adapters import Alignment, EnvAdapter, FrameDrawing, register_env

AGENT, BLOCK = "observation.state", "observation.environment_state"  # (2,) px; (16,) keypoints px


def goal_frames(goal: Sequence[float], state: Tensor, camera_key: str) -> dict[str, Tensor]:
    from lerobot_orbit.envs.pusht.sim import goal_frames as draw

    return draw(goal, state, camera_key)


def align(block_kp: np.ndarray, goal_kp: np.ndarray, agent: np.ndarray, cfg) -> Alignment | None:
    from lerobot_orbit.envs.pusht.align import align as fit

    return fit(block_kp, goal_kp, agent, cfg)


def replay(state: np.ndarray, env_state: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    from lerobot_orbit.envs.pusht.sim import replay_windows

    return replay_windows(state, env_state, actions)


class Drawer:
    """gym-pusht's frames of dataset rows: the agent's position and the block's keypoints."""

    def __init__(self, image_size: int):
        from lerobot_orbit.envs.pusht.render import FrameRenderer

        self.renderer = FrameRenderer(image_size)

    def __call__(
        self, columns: Mapping[str, np.ndarray], on_frame: Callable[[int], None] | None = None
    ) -> np.ndarray:
        return self.renderer.rows(columns[AGENT], columns[BLOCK], on_frame)

    def close(self) -> None:
        self.renderer.close()


register_env(
    EnvAdapter(
        name="pusht",
        action_low=0.0,
        action_high=512.0,
        default_goal=(256.0, 256.0, math.pi / 4),
        goal_frames=goal_frames,
        replay=replay,
        align=align,
        drawing=FrameDrawing(camera="observation.image", columns={AGENT: (2,), BLOCK: (16,)}, open=Drawer),
        doc="gym-pusht: 512 x 512 px workspace; goal = the block's pose (x, y, theta), agent in a corner",
    )
)
