"""gym-aloha's cube transfer in closed loop (`lerobot-orbit-plan-eval --protocols=[transfer_cube]`).

An agent sends 14 joint targets a step to gym-aloha's joint-control scene, stepped without
rendering (no agent here reads a frame), for gym-aloha's 400 steps (8 s at 50 fps). The cube of
episode i is gym-aloha's `sample_box_pose(seed * 1000 + i)`, plan-eval's `--seed` as on PushT.
Scored with gym-aloha's staged reward: >= 1 the right gripper touches the cube, >= 2 it is lifted
(the right touches it, the table does not), >= 3 the left gripper touches it, 4 (success) the
left holds it off the table.
"""

import time

import numpy as np

from lerobot_orbit.core.stats import bootstrap_ci
from lerobot_orbit.envs.aloha import sim
from lerobot_orbit.envs.aloha.script import TransferScript

STEPS = 400  # gym-aloha's episode length
STAGES = {"touched": 1, "lifted": 2, "left_touched": 3}


class HoldAgent:
    """The arms hold the pose they start in: the no-op floor."""

    notation = "abs"

    def __init__(self):
        self.decision_ms: list[float] = []

    def reset(self, physics, task, cube: np.ndarray, seed: int) -> None:
        self.start = sim.agent_pos(physics, task)

    def act(self, physics, task, t: int) -> np.ndarray:
        return self.start


class ScriptedAgent:
    """The collector's transfer script (`script.py`), reading the simulator's state: the data's
    own policy, with the privileged state no model is given."""

    notation = "abs"

    def __init__(self, scene):
        self.script = TransferScript(scene[0])
        self.decision_ms: list[float] = []

    def reset(self, physics, task, cube: np.ndarray, seed: int) -> None:
        self.script.reset(physics, cube, STEPS, np.random.default_rng([seed, 0]))

    def act(self, physics, task, t: int) -> np.ndarray:
        start = time.perf_counter()
        action = self.script.action(physics, t)
        self.decision_ms.append(1000 * (time.perf_counter() - start))
        return action


def transfer_episode(agent, scene, seed: int, steps: int = STEPS) -> dict:
    """One episode of `agent` from the cube of `seed`: its max staged reward and the steps run
    (the episode ends at success, as gym-aloha's does)."""
    from gym_aloha.utils import sample_box_pose

    physics, task = scene
    cube = sample_box_pose(seed)
    sim.reset(physics, task, cube)
    agent.reset(physics, task, cube, seed)
    best = 0
    for t in range(steps):
        sim.step(physics, task, agent.act(physics, task, t))
        best = max(best, int(task.get_reward(physics)))
        if best == 4:
            break
    return {"max_reward": best, "steps": t + 1}


def summarise(episodes: list[dict], decision_ms: list[float], seed: int) -> dict:
    """A row: success and each stage's rate over episodes with 95% bootstrap intervals."""
    reward = np.array([e["max_reward"] for e in episodes])
    success = (reward == 4).astype(float)
    out = {
        "success": float(success.mean()),
        "success_ci": list(bootstrap_ci(success, seed=seed)),
        "episodes": len(episodes),
        "env_steps": int(sum(e["steps"] for e in episodes)),
        "decision_ms": float(np.median(decision_ms)) if decision_ms else 0.0,
        "max_reward": reward.tolist(),
    }
    for stage, level in STAGES.items():
        hit = (reward >= level).astype(float)
        out[stage] = float(hit.mean())
        out[f"{stage}_ci"] = list(bootstrap_ci(hit, seed=seed))
    return out
