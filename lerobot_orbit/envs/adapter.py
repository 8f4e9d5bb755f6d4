"""The environment adapter's types and registry (re-exported by `lerobot_orbit.envs`, which
registers the adapters the project ships)."""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from torch import Tensor

# goal_frames(goal, state (B, S), camera_key) -> the goal's observation frames {key: (B, ...)}
GoalFrames = Callable[[Sequence[float], Tensor, str], dict[str, Tensor]]
# replay(state (N, S), env_state (N, E), actions (N, H, A)) -> the frames reached {key: (N, H, ...)}
Replay = Callable[[np.ndarray, np.ndarray, np.ndarray], dict[str, np.ndarray]]


@dataclass(frozen=True)
class Alignment:
    """How one control decision near a fixed goal pose reads the success test's last pixels."""

    steps: int  # read the cost this many env steps ahead (0: the whole horizon)
    coverage: float  # weight of 100 x (1 - the predicted block's coverage of the goal)
    push_weight: float  # weight of the agent's distance to `push`
    push: Tensor | None  # (2,) pixels: where the agent stands to push the block on; None: no pull
    every_hop: bool  # score a plan by its best hop


# align(block keypoints (K * 2,), goal keypoints (K * 2,), the agent's position (2,), pixels;
# planner.control.align) -> the decision's alignment, or None where the block is not near the goal
Align = Callable[[np.ndarray, np.ndarray, np.ndarray, object], Alignment | None]


@dataclass(frozen=True)
class EnvAdapter:
    name: str
    action_low: float
    action_high: float
    default_goal: tuple[float, ...]
    goal_frames: GoalFrames
    doc: str = ""
    replay: Replay | None = None
    align: Align | None = None


ENV_ADAPTERS: dict[str, EnvAdapter] = {}


def register_env(adapter: EnvAdapter) -> EnvAdapter:
    ENV_ADAPTERS[adapter.name] = adapter
    return adapter


def env_adapter(name: str) -> EnvAdapter:
    if name not in ENV_ADAPTERS:
        raise ValueError(
            f"no environment adapter {name!r}; known: {sorted(ENV_ADAPTERS)} "
            "(add one with lerobot_orbit.envs.register_env)."
        )
    return ENV_ADAPTERS[name]
