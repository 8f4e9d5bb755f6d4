"""Environment adapters: what a planner needs to know about an environment, and nothing else.

The generic policy and planner know no environment. An adapter supplies, by name
(`--policy.planner.env=pusht`):
- the action bounds candidates are clipped to;
- the default fixed goal (for PushT the block's pose x, y, theta) and how to turn a goal into
  goal observation frames the frozen encoder reads;
- optionally, a replay in the simulator: what a window's commands do from its first frame
  (the TD-MPC audit scores a model's counterfactual predictions against it);
- optionally, a push point: where the agent stands to push the block towards a goal, from both
  as keypoints in pixels (the fixed goal's alignment can pull the agent there), and push windows:
  the data's own pushes towards the goal from there, for the planner to score; and a first
  reach: the step at which a window's targets first come near the block, before which the agent
  cannot have moved it.
Which latent dimensions the goal is scored on is the encoder's to say (`BLOCK_DIMS`).

`register_env(EnvAdapter(...))` adds one; importing the simulator is deferred to the first goal.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from torch import Tensor

# goal_frames(goal, state (B, S), camera_key) -> the goal's observation frames {key: (B, ...)}
GoalFrames = Callable[[Sequence[float], Tensor, str], dict[str, Tensor]]
# replay(state (N, S), env_state (N, E), actions (N, H, A)) -> the frames reached {key: (N, H, ...)}
Replay = Callable[[np.ndarray, np.ndarray, np.ndarray], dict[str, np.ndarray]]
# push_point(block keypoints (K * 2,), goal keypoints (K * 2,), pixels) -> where the agent stands (2,)
PushPoint = Callable[[np.ndarray, np.ndarray], np.ndarray]
# push_windows(block keypoints, goal keypoints, agent (2,), steps, n, rng) -> absolute windows (n, steps, 2)
PushWindows = Callable[[np.ndarray, np.ndarray, np.ndarray, int, int, np.random.Generator], np.ndarray]
# first_reach(block keypoints (K * 2,), agent (2,), absolute windows (N, T, A), reach px) -> step (N,)
FirstReach = Callable[[np.ndarray, np.ndarray, Tensor, float], Tensor]


@dataclass(frozen=True)
class EnvAdapter:
    name: str
    action_low: float
    action_high: float
    default_goal: tuple[float, ...]
    goal_frames: GoalFrames
    doc: str = ""
    replay: Replay | None = None
    push_point: PushPoint | None = None
    push_windows: PushWindows | None = None
    first_reach: FirstReach | None = None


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


def _pusht_goal_frames(goal: Sequence[float], state: Tensor, camera_key: str) -> dict[str, Tensor]:
    from lerobot_orbit.envs.pusht.sim import goal_frames

    return goal_frames(goal, state, camera_key)


def _pusht_push_point(block_kp: np.ndarray, goal_kp: np.ndarray) -> np.ndarray:
    from lerobot_orbit.envs.pusht.sim import push_point

    return push_point(block_kp, goal_kp)


def _pusht_push_windows(block_kp, goal_kp, agent, steps, n, rng) -> np.ndarray:
    from lerobot_orbit.envs.pusht.sim import push_windows

    return push_windows(block_kp, goal_kp, agent, steps, n, rng)


def _pusht_first_reach(block_kp, agent, windows, reach) -> Tensor:
    from lerobot_orbit.envs.pusht.sim import first_reach

    return first_reach(block_kp, agent, windows, reach)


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
        push_point=_pusht_push_point,
        push_windows=_pusht_push_windows,
        first_reach=_pusht_first_reach,
        doc="gym-pusht: 512 x 512 px workspace; goal = the block's pose (x, y, theta), agent in a corner",
    )
)
