"""gym-pusht helpers: the scripted data policy, state read-out and goal observations.

The data policy makes the block move: it picks a side of the T, walks around the block to a
pre-push point on that side, pushes through it, and repeats, with Gaussian exploration noise on
every target and occasional random segments. A purely random agent mostly misses the block, and
world models trained on such data see almost no contact dynamics.
"""

import math
from dataclasses import dataclass, field

import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
import gymnasium as gym
import numpy as np
import torch

ENV_ID = "gym_pusht/PushT-v0"
WORKSPACE = 512.0
TASK = "Push the T-shaped block onto the T-shaped target."
GOAL_AGENT_XY = (30.0, 30.0)


def make_env(obs_type: str = "pixels_agent_pos", image_size: int = 96, max_episode_steps: int = 300):
    return gym.make(
        ENV_ID,
        obs_type=obs_type,
        observation_width=image_size,
        observation_height=image_size,
        max_episode_steps=max_episode_steps,
    )


def keypoints(env) -> np.ndarray:
    """(16,) keypoints of the block, [x0, y0, x1, y1, ...] in pixels."""
    u = env.unwrapped
    return u.get_keypoints(u._block_shapes).flatten().astype(np.float32)


def block_pose(env) -> np.ndarray:
    """(3,) block x, y, angle."""
    b = env.unwrapped.block
    return np.array([b.position[0], b.position[1], b.angle], dtype=np.float64)


def agent_xy(env) -> np.ndarray:
    return np.array(env.unwrapped.agent.position, dtype=np.float32)


def sim_state(env) -> np.ndarray:
    """(5,) state accepted by `reset(options={"reset_to_state": ...})`: agent xy, block xy, angle."""
    return np.concatenate([agent_xy(env), block_pose(env)]).astype(np.float64)


@dataclass
class ScriptedPusher:
    """Approach-and-push data policy with exploration noise and random segments."""

    rng: np.random.Generator
    noise_std: float = 8.0
    random_segment_prob: float = 0.08
    max_step: float = 45.0
    # Chance, at each new segment, of a smooth random wander around the agent instead of a push:
    # the windows a planner proposes, so a world model trained on the data knows them too.
    wander_prob: float = 0.0
    _plan: list = field(default_factory=list)

    def new_wander(self, agent: np.ndarray) -> None:
        """A few waypoints of a random walk around the agent (up to 120 px per waypoint)."""
        points, p = [], agent.copy()
        for _ in range(int(self.rng.integers(1, 4))):
            p = np.clip(p + self.rng.uniform(-120, 120, size=2), 20, WORKSPACE - 20)
            points.append(("go", p.copy()))
        self._plan = points

    def new_push(self, block: np.ndarray) -> None:
        """Plan waypoints: around the block to a side, then through it."""
        goal = np.array([256.0, 256.0])
        to_goal = goal - block[:2]
        base = (
            math.atan2(to_goal[1], to_goal[0])
            if np.linalg.norm(to_goal) > 30
            else self.rng.uniform(-np.pi, np.pi)
        )
        angle = base + self.rng.normal(0, 0.6)
        d = np.array([math.cos(angle), math.sin(angle)])
        lateral = np.array([-d[1], d[0]]) * self.rng.uniform(-35, 35)
        pre = block[:2] - d * 95 + lateral
        side = block[:2] + np.array([-d[1], d[0]]) * 110 * self.rng.choice([-1, 1])
        push_len = self.rng.uniform(60, 160)
        self._plan = [("go", side), ("go", pre)] + [("push", block[:2] + lateral * 0.5 + d * push_len)]
        self._push_steps = int(self.rng.integers(8, 20))

    def __call__(self, env) -> np.ndarray:
        agent = agent_xy(env).astype(np.float64)
        if self.rng.random() < self.random_segment_prob / 10 or not self._plan:
            u = self.rng.random()
            if u < self.random_segment_prob:
                self._plan = [("go", self.rng.uniform(40, 470, size=2))]
            elif u < self.random_segment_prob + self.wander_prob:
                self.new_wander(agent)
            else:
                self.new_push(block_pose(env))
        kind, target = self._plan[0]
        if kind == "go" and np.linalg.norm(target - agent) < 15:
            self._plan.pop(0)
        elif kind == "push":
            self._push_steps -= 1
            if self._push_steps <= 0:
                self._plan.pop(0)
        step = target - agent
        norm = np.linalg.norm(step)
        if norm > self.max_step:
            step = step / norm * self.max_step
        action = agent + step + self.rng.normal(0, self.noise_std, size=2)
        return np.clip(action, 10, WORKSPACE - 10).astype(np.float32)


def goal_frames(
    goal_pose, state: torch.Tensor, camera_key: str = "observation.image"
) -> dict[str, torch.Tensor]:
    """Goal observation frames for a batch: the block at `goal_pose`, the agent in a corner.

    Built by setting the simulator to that state and reading what the encoder reads: keypoints
    and agent xy, and the rendered camera frame for vision encoders.
    """
    env = make_env("pixels_agent_pos", image_size=96)
    out: dict[str, list] = {
        "observation.environment_state": [],
        "observation.state": [],
        camera_key: [],
    }
    request = reset_request([*GOAL_AGENT_XY, *goal_pose])  # agent in a corner, clear of the block
    for _ in range(state.reshape(-1, state.shape[-1]).shape[0]):
        obs, _ = env.reset(seed=0, options={"reset_to_state": request})
        out["observation.environment_state"].append(torch.from_numpy(keypoints(env)))
        out["observation.state"].append(torch.from_numpy(agent_xy(env)))
        out[camera_key].append(torch.from_numpy(obs["pixels"]).permute(2, 0, 1).float() / 255.0)
    env.close()
    return {k: torch.stack(v) for k, v in out.items()}


_LOCAL_KEYPOINTS: np.ndarray | None = None


def local_keypoints() -> np.ndarray:
    """(8, 2) keypoints of the block in its body frame (pose 0, 0, 0)."""
    global _LOCAL_KEYPOINTS
    if _LOCAL_KEYPOINTS is None:
        env = make_env("state")
        env.reset(seed=0, options={"reset_to_state": [30.0, 30.0, 256.0, 300.0, 0.0]})
        _LOCAL_KEYPOINTS = keypoints(env).reshape(8, 2) - block_pose(env)[:2]
        env.close()
    return _LOCAL_KEYPOINTS


def pose_from_keypoints(kp: np.ndarray) -> np.ndarray:
    """Block pose (x, y, theta) from its 16 keypoint coordinates (2-D rigid Procrustes fit).

    Datasets store keypoints, not the pose the simulator needs for `reset_to_state`.
    """
    local, world = local_keypoints(), np.asarray(kp, dtype=np.float64).reshape(8, 2)
    cl, cw = local.mean(0), world.mean(0)
    h = (local - cl).T @ (world - cw)
    theta = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    xy = cw - rot @ cl
    return np.array([xy[0], xy[1], theta])


def state_from_frame(agent: np.ndarray, kp: np.ndarray) -> np.ndarray:
    """(5,) simulator state from a dataset frame's agent xy and keypoints."""
    return np.concatenate([np.asarray(agent, dtype=np.float64), pose_from_keypoints(kp)])


BLOCK_COG = np.array([0.0, 45.0])  # the T's centre of gravity in its body frame (gym-pusht add_tee)


def reset_request(state: np.ndarray) -> list[float]:
    """The `reset_to_state` request that lands the block at `state`'s pose.

    gym-pusht sets the block position, then the angle, and pymunk rotates about the centre of
    gravity, which moves the body origin; the request is shifted so the rotation lands it on the
    wanted pose. `state` is (agent x, agent y, block x, block y, angle).
    """
    theta = float(state[4])
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    xy = np.asarray(state[2:4], dtype=np.float64) - BLOCK_COG + rot @ BLOCK_COG
    return [float(state[0]), float(state[1]), float(xy[0]), float(xy[1]), theta]


def replay_windows(state: np.ndarray, env_state: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    """What each window's commands do from its first frame, in the simulator.

    Args:
        state: (N, 2) agent xy of each window's first frame; env_state: (N, 16) its block keypoints.
        actions: (N, H, 2) absolute targets to execute from there.
    Returns:
        {"observation.state": (N, H, 2), "observation.environment_state": (N, H, 16)}: the frames
        reached after each action. The simulator starts each window at rest (the dataset's agent
        may have been moving), so compare replays with replays, not with the dataset's frames.
    """
    env = make_env("environment_state_agent_pos", max_episode_steps=actions.shape[1] + 1)
    n, h = actions.shape[:2]
    agent, kps = np.zeros((n, h, 2), np.float32), np.zeros((n, h, 16), np.float32)
    try:
        for i in range(n):
            start = reset_request(state_from_frame(state[i], env_state[i]))
            env.reset(seed=0, options={"reset_to_state": start})
            for t in range(h):
                env.step(actions[i, t])
                agent[i, t], kps[i, t] = agent_xy(env), keypoints(env)
    finally:
        env.close()
    return {"observation.state": agent, "observation.environment_state": kps}
