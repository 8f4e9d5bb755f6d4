"""Closed-loop evaluation in gym-pusht (`lerobot-orbit-plan-eval`).

Two protocols:
- `fixed_goal` (LeRobot's): random start, the env's goal pose, up to 300 steps, success =
  coverage > 0.95 at any step; also the average max coverage;
- `goal25` (DINO-WM's): start from a held-out dataset state, goal = the state reached by
  replaying 25 dataset steps; success = agent and block xy within 20 px and angle within pi/9
  at the end of the step budget.

Agents: the world-model planner (through the policy's `select_action`, the same path
`lerobot-eval` takes), a random policy, and the replay of the dataset actions (the oracle).
What reaches the env is always an absolute target.
"""

import hashlib
import math
import time

import numpy as np
import torch

from lerobot_orbit.core.stats import bootstrap_ci
from lerobot_orbit.envs.pusht.sim import ScriptedPusher, agent_xy, block_pose, keypoints, reset_request

SUCCESS_XY_PX = 20.0
SUCCESS_ANGLE = math.pi / 9


def observe(env, obs, camera_key: str | None) -> dict[str, torch.Tensor]:
    """A batch of one observation in LeRobot's keys."""
    out = {
        "observation.state": torch.from_numpy(agent_xy(env))[None],
        "observation.environment_state": torch.from_numpy(keypoints(env))[None],
    }
    if camera_key is not None:
        out[camera_key] = torch.from_numpy(obs["pixels"]).permute(2, 0, 1).float()[None] / 255.0
    return out


class PlannerAgent:
    """The world-model planner in a given notation; records the time of every decision."""

    plans_to_goal = True  # reset(goal_frames, goal_steps, row) and exploitation(), as TDMPCControlAgent

    def __init__(self, policy, notation: str):
        self.policy, self.notation = policy, notation
        self.camera_key = policy.config.encoder.camera_key if policy.config.encoder.reads_frames else None
        self.decision_ms: list[float] = []

    def reset(self, goal_frames: dict[str, torch.Tensor] | None, goal_steps: int = 0, row: int = 0) -> None:
        """A new episode; `row`: plan it with that vector-env row's random stream."""
        self.policy.config.planner.notation = self.notation
        self.policy.config.planner.control.goal_steps = goal_steps
        self.policy.reset()
        if row:
            self.policy.use_row_stream(row)
        self.policy.set_goal(goal_frames)

    def exploitation(self, env, obs) -> dict[str, float]:
        """Predicted cost of the last executed plan vs the cost of where the episode really ended.

        A planner that exploits its model's errors shows a realised cost far above the predicted.
        """
        plan = self.policy.last_plan
        if "cost" not in plan or not self.policy.goal_latent.numel():
            return {}
        z = self.policy.encode(observe(env, obs, self.camera_key))[0].cpu()
        ctl = self.policy.config.planner.control
        realised = self.policy.world.cost(self.policy.goal_latent.cpu(), ctl, with_agent=True)(z[None])[0]
        return {"predicted_cost": float(plan["cost"]), "realised_cost": float(realised)}

    def act(self, env, obs) -> np.ndarray:
        planning = not self.policy._queue
        start = time.perf_counter()
        action = self.policy.select_action(observe(env, obs, self.camera_key))
        if planning:
            self.decision_ms.append(1000 * (time.perf_counter() - start))
        return action[0].numpy()


class RandomAgent:
    """Uniform random targets in the workspace, each held for `hold` steps (seeded)."""

    camera_key = None

    def __init__(self, seed: int, hold: int = 8):
        self.rng, self.hold, self.decision_ms = np.random.default_rng(seed), hold, []
        self.t, self.target = 0, None

    def reset(self, goal_frames=None) -> None:
        self.t = 0

    def act(self, env, obs) -> np.ndarray:
        if self.t % self.hold == 0:
            self.target = self.rng.uniform(0, 512, size=2).astype(np.float32)
        self.t += 1
        return self.target


class HoldAgent:
    """Holds the agent where the episode starts: the no-op floor a planner has to beat."""

    camera_key = None

    def __init__(self):
        self.target, self.decision_ms = None, []

    def reset(self, goal_frames=None) -> None:
        self.target = None

    def act(self, env, obs) -> np.ndarray:
        if self.target is None:
            self.target = agent_xy(env).astype(np.float32)
        return self.target


class ScriptedAgent:
    """The data's scripted pusher aimed at the fixed goal, with no model: only slow pose pushes
    of the outline point with the most to move towards gym-pusht's goal pose, no wanders, no
    random segments (seeded). The floor a model-based planner has to beat on the fixed goal."""

    camera_key = None

    def __init__(self, seed: int):
        self.seed, self.episode, self.decision_ms = seed, 0, []

    def reset(self, goal_frames=None) -> None:
        rng = np.random.default_rng([self.seed, self.episode])
        self.episode += 1
        self.pusher = ScriptedPusher(
            rng, random_segment_prob=0.0, pose_push_prob=1.0, goal_pose_share=1.0, pose_push_noise=0.0
        )

    def act(self, env, obs) -> np.ndarray:
        return self.pusher(env)


class ReplayAgent:
    """Replays the dataset's actions (the goal25 oracle)."""

    camera_key = None
    decision_ms: list[float] = []

    def __init__(self):
        self.actions, self.t = None, 0

    def reset(self, goal_frames=None, actions=None) -> None:
        self.actions, self.t = actions, 0

    def act(self, env, obs) -> np.ndarray:
        a = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return a


def obs_type_for(agent) -> str:
    return "pixels_agent_pos" if getattr(agent, "camera_key", None) else "environment_state_agent_pos"


def goal_errors(env, goal_state: np.ndarray) -> dict[str, float]:
    """Agent and block position errors (px) and block angle error (rad) to a goal state."""
    a, b = agent_xy(env), block_pose(env)
    return {
        "agent_err_px": float(np.linalg.norm(a - goal_state[:2])),
        "block_err_px": float(np.linalg.norm(b[:2] - goal_state[2:4])),
        "angle_err_rad": float(abs(math.remainder(b[2] - goal_state[4], 2 * math.pi))),
    }


def reached(errors: dict[str, float]) -> bool:
    """DINO-WM's success: agent and block xy within 20 px, block angle within pi/9."""
    return (
        errors["agent_err_px"] < SUCCESS_XY_PX
        and errors["block_err_px"] < SUCCESS_XY_PX
        and errors["angle_err_rad"] < SUCCESS_ANGLE
    )


def fixed_goal_episode(
    agent, env, seed: int, max_steps: int, frames: list | None = None, row: int = 0
) -> dict:
    obs, _ = env.reset(seed=seed)
    block_start = block_pose(env)[:2]
    if getattr(agent, "plans_to_goal", False):
        agent.reset(None, row=row)  # the baselines draw no planner stream
    else:
        agent.reset(None)
    max_cov, success, t, actions = 0.0, False, 0, hashlib.sha256()
    for t in range(max_steps):  # noqa: B007
        action = agent.act(env, obs)
        actions.update(np.asarray(action, dtype=np.float32).tobytes())
        obs, _, terminated, _, info = env.step(action)
        max_cov = max(max_cov, float(info["coverage"]))
        if frames is not None:
            frames.append(env.render())
        if terminated:
            success = True
            break
    return {
        "success": success,
        "max_coverage": max_cov,
        "steps": t + 1,
        "seed": seed,
        "actions_sha256": actions.hexdigest(),
        # how far the agent moved the block (px): 0 for an agent that never pushes it
        "block_moved_px": float(np.linalg.norm(block_pose(env)[:2] - block_start)),
    }


def goal25_episode(agent, env, start_state, goal_state, goal_frames, replay, budget, frames=None) -> dict:
    obs, _ = env.reset(seed=0, options={"reset_to_state": reset_request(start_state)})
    if isinstance(agent, ReplayAgent):
        agent.reset(actions=replay)
        budget = len(replay)
    else:
        agent.reset(goal_frames, budget) if getattr(agent, "plans_to_goal", False) else agent.reset(None)
    actions = hashlib.sha256()
    for _ in range(budget):
        action = agent.act(env, obs)
        actions.update(np.asarray(action, dtype=np.float32).tobytes())
        obs, *_ = env.step(action)
        if frames is not None:
            frames.append(env.render())
    errors = goal_errors(env, goal_state)
    extra = agent.exploitation(env, obs) if getattr(agent, "plans_to_goal", False) else {}
    return {
        "success": reached(errors),
        "steps": budget,
        **errors,
        **extra,
        "actions_sha256": actions.hexdigest(),
    }


def summarise(episodes: list[dict], decision_ms: list[float], seed: int) -> dict:
    success = np.array([e["success"] for e in episodes], dtype=np.float64)
    out = {
        "success": float(success.mean()),
        "success_ci": list(bootstrap_ci(success, seed=seed)),
        "decision_ms": float(np.mean(decision_ms)) if decision_ms else 0.0,
        "episodes": len(episodes),
        "env_steps": int(sum(e["steps"] for e in episodes)),
    }
    for key in (
        "max_coverage",
        "block_moved_px",
        "agent_err_px",
        "block_err_px",
        "angle_err_rad",
        "predicted_cost",
        "realised_cost",
    ):
        if all(key in e for e in episodes):
            out[f"avg_{key}"] = float(np.mean([e[key] for e in episodes]))
    if all("block_err_px" in e for e in episodes):  # goal25: which test each episode failed
        out["failed_on"] = {
            "block_xy": float(np.mean([e["block_err_px"] >= SUCCESS_XY_PX for e in episodes])),
            "angle": float(np.mean([e["angle_err_rad"] >= SUCCESS_ANGLE for e in episodes])),
            "agent_xy": float(np.mean([e["agent_err_px"] >= SUCCESS_XY_PX for e in episodes])),
        }
        keys = (
            "success",
            "block_err_px",
            "angle_err_rad",
            "agent_err_px",
            "predicted_cost",
            "actions_sha256",
        )
        out["per_episode"] = [{k: e[k] for k in keys if k in e} for e in episodes]
    if all("seed" in e for e in episodes):  # fixed_goal: the env seed, as lerobot-eval reports it
        keys = ("seed", "success", "max_coverage", "actions_sha256")
        out["per_episode"] = [{k: e[k] for k in keys} for e in episodes]
    return out
