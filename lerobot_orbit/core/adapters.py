"""Environment adapters: what a planner, model or encoder needs to know about an environment,
and the registry that finds one by name. This module imports no environment.

An adapter supplies, by name (`--policy.planner.env=pusht`):
- the action bounds candidates are clipped to;
- the default fixed goal (for PushT the block's pose x, y, theta) and how to turn a goal into
  goal observation frames the frozen encoder reads;
- optionally, a replay in the simulator: what a window's commands do from its first frame
  (the TD-MPC audit scores a model's counterfactual predictions against it);
- optionally, the fixed goal's alignment: near the goal pose, how the control planner's request
  reads the success test's last pixels (`Alignment`: a shorter deadline, the coverage term, the
  push point the agent is pulled to, the best hop), from the block and the goal as keypoints in
  pixels and `planner.control.align`;
- optionally, frames drawn from recorded states (`FrameDrawing`): what the environment's camera
  would have shown at each row of a state-only dataset, for the encoders that read frames.
Which latent dimensions the goal is scored on is the encoder's to say (`BLOCK_DIMS`).

The adapters the project ships are named in `SHIPPED` with the module that registers each
(`envs/<name>/adapter.py`); `env_adapter(name)` imports that module the first time the name is
asked for, so the generic layers reach an environment only by name. `register_env(EnvAdapter(...))`
adds one of your own.
"""

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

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


class Drawer(Protocol):
    """Draws frames from recorded rows, holding its simulator between calls until `close()`."""

    def __call__(
        self, columns: Mapping[str, np.ndarray], on_frame: Callable[[int], None] | None = None
    ) -> np.ndarray:
        """uint8 (n, H, W, 3) frames of n rows of `columns` (each column (n, ...))."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class FrameDrawing:
    """A camera a state-only dataset of the environment does not store, drawn again from what it
    records: `columns` are the recorded features drawn from, with the shapes they must have."""

    camera: str
    columns: dict[str, tuple[int, ...]]
    open: Callable[[int], Drawer]  # open(image_size) -> a drawer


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
    drawing: FrameDrawing | None = None


ENV_ADAPTERS: dict[str, EnvAdapter] = {}
# The shipped adapters: name -> the module whose import registers it.
SHIPPED: dict[str, str] = {"pusht": "lerobot_orbit.envs.pusht.adapter"}


def register_env(adapter: EnvAdapter) -> EnvAdapter:
    ENV_ADAPTERS[adapter.name] = adapter
    return adapter


def env_adapter(name: str) -> EnvAdapter:
    if name not in ENV_ADAPTERS and name in SHIPPED:
        importlib.import_module(SHIPPED[name])
    if name not in ENV_ADAPTERS:
        raise ValueError(
            f"no environment adapter {name!r}; known: {known_adapters()} "
            "(add one with lerobot_orbit.core.adapters.register_env)."
        )
    return ENV_ADAPTERS[name]


def frame_drawing(robot_type: str | None, features: Mapping[str, dict], camera: str) -> FrameDrawing | None:
    """How `camera` is drawn for a dataset of `robot_type` (LeRobot's `meta.robot_type`) with
    `features`, or None: the camera is stored, the environment draws no frames or another camera,
    or the recorded columns are missing or shaped otherwise."""
    if not robot_type or robot_type not in known_adapters() or camera in features:
        return None
    drawing = env_adapter(robot_type).drawing
    if drawing is None or drawing.camera != camera:
        return None
    for key, shape in drawing.columns.items():
        if tuple(features.get(key, {}).get("shape", ())) != shape:
            return None
    return drawing


def known_adapters() -> list[str]:
    """Every adapter's name: the shipped ones and those registered here."""
    return sorted(set(SHIPPED) | set(ENV_ADAPTERS))


def adapters() -> dict[str, EnvAdapter]:
    """Every adapter, the shipped ones loaded."""
    return {name: env_adapter(name) for name in known_adapters()}
