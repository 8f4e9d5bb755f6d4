"""gym-pusht helpers: the scripted data policy, state read-out and goal observations.

The data policy makes the block move: it picks a side of the T, walks around the block to a
pre-push point on that side, pushes through it, and repeats, with Gaussian exploration noise on
every target and occasional random segments. A purely random agent mostly misses the block, and
world models trained on such data see almost no contact dynamics.

Those pushes are long (60-160 px at up to 45 px a step): the data holds few of the small, slow
contacts that place a block within the few pixels a strict success test asks for. With
`pose_push_prob`, a share of segments are short pushes towards a target pose instead (a random
pose near the block, or gym-pusht's goal pose): the pusher picks the point of the T's outline
that has the most to move along its inward normal, walks around the block to just outside it,
and pushes it that far, slowly. Nothing is filtered for success.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
import gymnasium as gym
import numpy as np
import torch

from lerobot_orbit.envs.pusht.coverage import pin_coverage_order

pin_coverage_order()  # the same coverage on every run of an episode (coverage.py)

ENV_ID = "gym_pusht/PushT-v0"
WORKSPACE = 512.0
TASK = "Push the T-shaped block onto the T-shaped target."
GOAL_AGENT_XY = (30.0, 30.0)
GOAL_POSE = (256.0, 256.0, math.pi / 4)  # gym-pusht's fixed goal: block x, y, angle
AGENT_RADIUS = 15.0

# The T's outline in its body frame (gym-pusht add_tee: a 120 x 30 bar over a 30 x 90 stem), as
# edges (start, end, inward normal).
_T_CORNERS = [(-60, 0), (60, 0), (60, 30), (15, 30), (15, 120), (-15, 120), (-15, 30), (-60, 30)]
T_EDGES = [
    (np.array(a, float), np.array(b, float), np.array([a[1] - b[1], b[0] - a[0]], float) / math.dist(a, b))
    for a, b in zip(_T_CORNERS, _T_CORNERS[1:] + _T_CORNERS[:1], strict=True)
]
# The same T as two boxes (x0, y0, x1, y1): the bar, and the stem under it.
T_BOXES = np.array([[*_T_CORNERS[0], *_T_CORNERS[2]], [*_T_CORNERS[6], *_T_CORNERS[4]]], dtype=float)
# Farther than this from where it must stand, the scripted pusher walks there around the block.
STRAIGHT_PX = 25.0


def outline_points(spacing: float = 10.0, margin: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) points along the T's outline in its body frame and their (P, 2) inward normals.

    Points within `margin` of a corner are left out: there the pusher would slide off the edge.
    """
    points, normals = [], []
    for a, b, n in T_EDGES:
        length = float(np.linalg.norm(b - a))
        for s in np.arange(margin, length - margin + 1e-9, spacing):
            points.append(a + (b - a) * s / length)
            normals.append(n)
    return np.array(points), np.array(normals)


def rotation(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


def push_contact(
    block: np.ndarray,
    target: np.ndarray,
    noise: Callable[[int], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The outline point with the most to move towards the pose `target`, pushed along its normal.

    Each outline point's needed move is where `target` (x, y, theta) puts it minus where `block`
    puts it; a push moves it along its inward normal, so each point scores its needed move's
    component along that normal (plus `noise(P)`, when given, in the pick). Returns the point
    (2,), its inward normal (2,) and its score (pixels), all on the table.
    """
    points, normals = outline_points()
    now = block[:2] + points @ rotation(block[2]).T
    needed = (target[:2] + points @ rotation(target[2]).T) - now
    inward = normals @ rotation(block[2]).T
    along = (needed * inward).sum(1)
    k = int(np.argmax(along if noise is None else along + noise(len(along))))
    return now[k], inward[k], float(along[k])


def stand_point(contact: np.ndarray, normal: np.ndarray, clearance: float = 8.0) -> np.ndarray:
    """Where the agent's centre stands to push `contact` along its inward `normal`: `clearance`
    pixels between the agent and the block."""
    return contact - normal * (AGENT_RADIUS + clearance)


def push_point(block_kp: np.ndarray, target_kp: np.ndarray) -> np.ndarray:
    """Where the agent stands to push the block (16 keypoint coordinates) towards the pose of
    `target_kp` (the same): behind the outline point `push_contact` picks."""
    block, target = pose_from_keypoints(block_kp), pose_from_keypoints(target_kp)
    return stand_point(*push_contact(block, target)[:2])


def around(block: np.ndarray, agent: np.ndarray, point: np.ndarray, radius: float = 130.0) -> list:
    """ "go" waypoints from the agent to `point` that keep clear of the block.

    They lie on a circle of `radius` around the block's centre (the T reaches 77 px from it), at
    most 60 degrees apart, the short way round.
    """
    centre = block[:2] + rotation(block[2]) @ BLOCK_COG
    start = math.atan2(*(agent - centre)[::-1])
    turn = math.remainder(math.atan2(*(point - centre)[::-1]) - start, 2 * math.pi)
    legs = max(1, math.ceil(abs(turn) / (math.pi / 3)))
    return [
        ("go", centre + radius * np.array([math.cos(a), math.sin(a)]))
        for a in start + turn * np.arange(0, legs + 1) / legs
    ]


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


def copy_state(src, dst) -> None:
    """Put gym-pusht env `dst` where `src` is, velocities included (pymunk spaces do not deepcopy)."""
    dst.reset(options={"reset_to_state": reset_request(sim_state(src))})
    u, v = src.unwrapped, dst.unwrapped
    v.agent.velocity = u.agent.velocity
    v.block.velocity, v.block.angular_velocity = u.block.velocity, u.block.angular_velocity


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
    # Chance, at each new segment, of a short slow push towards a target pose (module docstring).
    pose_push_prob: float = 0.0
    # Target poses: half lie near the block (offsets of `pose_offset_px` and `pose_offset_rad`,
    # standard deviations), half anywhere in the middle of the table at any angle, so the goal's
    # pose is among them as any other is. `goal_pose_share` makes a share of them gym-pusht's goal
    # pose itself (0: no scripted pushes towards the fixed goal's pose). A target is kept for
    # `pose_chain` segments on average, so the data holds the last small corrections too.
    goal_pose_share: float = 0.0
    pose_offset_px: float = 25.0
    pose_offset_rad: float = 0.35
    pose_chain: float = 3.0
    # The pose push's speed limit and exploration noise, in pixels per step.
    pose_push_step: float = 8.0
    pose_push_noise: float = 1.5
    _plan: list = field(default_factory=list)
    _target: np.ndarray | None = None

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

    def draw_target(self, block: np.ndarray | None) -> np.ndarray:
        """A new target pose: gym-pusht's goal pose (`goal_pose_share`), else with even odds one
        near `block` or one anywhere in the middle of the table at any angle (always the latter
        without a block)."""
        u = self.rng.random()
        if u < self.goal_pose_share:
            return np.array(GOAL_POSE)
        if block is not None and u < self.goal_pose_share + (1 - self.goal_pose_share) / 2:
            offset = self.rng.normal(0, [self.pose_offset_px, self.pose_offset_px, self.pose_offset_rad])
            return np.clip(block + offset, [60, 60, -np.inf], [WORKSPACE - 60, WORKSPACE - 60, np.inf])
        return np.array([*self.rng.uniform(128, WORKSPACE - 128, size=2), self.rng.uniform(-np.pi, np.pi)])

    def target_pose(self, block: np.ndarray) -> np.ndarray:
        """A pose push's target: the current one, kept with chance 1 - 1 / `pose_chain`, or a new one."""
        if self._target is None or self.rng.random() < 1.0 / self.pose_chain:
            self._target = self.draw_target(block)
        return self._target

    def near_start(self) -> np.ndarray:
        """A `reset_to_state` state whose block lies near a new target pose, which becomes the target.

        The offset is half a `pose_offset_px` / `pose_offset_rad` (standard deviations), so the
        data holds the last corrections of a placement, where a success test is strict; the agent
        starts anywhere at least 100 px from the block's centre, clear of it.
        """
        self._target = anchor = self.draw_target(None)
        block = (
            anchor + self.rng.normal(0, [self.pose_offset_px, self.pose_offset_px, self.pose_offset_rad]) / 2
        )
        block[:2] = np.clip(block[:2], 80, WORKSPACE - 80)
        centre = block[:2] + rotation(block[2]) @ BLOCK_COG
        agent = self.rng.uniform(40, WORKSPACE - 40, size=2)
        while np.linalg.norm(agent - centre) < 100:
            agent = self.rng.uniform(40, WORKSPACE - 40, size=2)
        return np.concatenate([agent, block])

    def new_pose_push(self, block: np.ndarray, agent: np.ndarray) -> None:
        """Plan a short slow push of the outline point with the most to move towards a target pose.

        Each outline point's needed move is where the target pose puts it minus where it is; the
        push goes along the inward normal, so the point scored is that move's component along it
        (with a little noise in the pick). The agent walks out around the block, stops just outside
        the point and pushes it that far (at least 2 px, at most 40 px).
        """
        target = self.target_pose(block)
        contact, n, along = push_contact(block, target, lambda m: self.rng.normal(0, 2.0, size=m))
        pre = stand_point(contact, n)
        depth = float(np.clip(along, 2.0, 40.0))
        end = contact + n * (depth - AGENT_RADIUS + self.rng.normal(0, 1.0))
        plan = [] if np.linalg.norm(agent - pre) < STRAIGHT_PX else around(block, agent, pre)
        self._plan = plan + [("go", pre), ("nudge", end)]
        self._push_steps = int(np.ceil(depth / self.pose_push_step)) + int(self.rng.integers(2, 6))

    def __call__(self, env) -> np.ndarray:
        agent = agent_xy(env).astype(np.float64)
        if self.rng.random() < self.random_segment_prob / 10 or not self._plan:
            u = self.rng.random()
            if u < self.random_segment_prob:
                self._plan = [("go", self.rng.uniform(40, 470, size=2))]
            elif u < self.random_segment_prob + self.wander_prob:
                self.new_wander(agent)
            elif u < self.random_segment_prob + self.wander_prob + self.pose_push_prob:
                self.new_pose_push(block_pose(env), agent)
            else:
                self.new_push(block_pose(env))
        kind, target = self._plan[0]
        # The leg to just outside the contact point is slowed, so the agent stops there instead of
        # running into the block.
        pre_leg = kind == "go" and len(self._plan) == 2 and self._plan[1][0] == "nudge"
        if kind == "go" and np.linalg.norm(target - agent) < (6 if pre_leg else 15):
            self._plan.pop(0)
        elif kind in ("push", "nudge"):
            self._push_steps -= 1
            if self._push_steps <= 0:
                self._plan.pop(0)
        if kind == "nudge" or pre_leg:
            limit, noise = self.pose_push_step * (2 if pre_leg else 1), self.pose_push_noise
        else:
            limit, noise = self.max_step, self.noise_std
        step = target - agent
        norm = np.linalg.norm(step)
        if norm > limit:
            step = step / norm * limit
        action = agent + step + self.rng.normal(0, noise, size=2)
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
    rot = rotation(theta)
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
    rot = rotation(theta)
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
