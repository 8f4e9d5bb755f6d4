"""Decision time of control checkpoints on gym-pusht's fixed goal, interleaved so that they compare.

On a shared machine the speed of the cores drifts over minutes, so two runs of plan-eval taken
minutes apart can differ by more than the models do. `measure` plays every episode (env seed
`seed * 1000 + i`, planned alone as plan-eval plans it) `repeat` times with every agent, the
agents alternating, so drift falls on all of them alike. Where every repeat played the same
decisions, each decision counts at its fastest over the repeats, what it costs on a quiet core;
else the episode counts with its fastest repeat. The count of episodes every repeat played
identically is reported beside the times. Figures only: nothing here asserts a time
(`benchmarks/decision_time.py` is its command line).
"""

import numpy as np

from lerobot_orbit.envs.pusht.closed_loop import PlannerAgent, fixed_goal_episode
from lerobot_orbit.envs.pusht.sim import make_env


class RecordingAgent(PlannerAgent):
    """A `PlannerAgent` that also keeps the actions of its episode, so repeats can be compared."""

    def reset(self, goal_frames=None, goal_steps: int = 0, row: int = 0) -> None:
        self.actions: list[np.ndarray] = []
        super().reset(goal_frames, goal_steps, row)

    def act(self, env, obs) -> np.ndarray:
        self.actions.append(super().act(env, obs))
        return self.actions[-1]


def play(agent: RecordingAgent, env, seed: int) -> tuple[dict, list[float], np.ndarray]:
    """One fixed-goal episode; its outcome, the time of each of its decisions (ms), its actions."""
    agent.decision_ms = []
    episode = fixed_goal_episode(agent, env, seed, max_steps=300)
    return episode, agent.decision_ms, np.array(agent.actions)


def measure(agents: dict[str, RecordingAgent], episodes: int, seed: int, repeat: int) -> dict:
    env = make_env("environment_state_agent_pos", max_episode_steps=301)
    best = {name: [] for name in agents}  # per episode: its fastest repeat's outcome and decision times
    identical = dict.fromkeys(agents, 0)
    for i in range(episodes):
        seen: dict[str, list] = {name: [] for name in agents}
        for r in range(repeat):
            order = list(agents) if r % 2 == 0 else list(agents)[::-1]
            for name in order:
                seen[name].append(play(agents[name], env, seed * 1000 + i))
        for name, plays in seen.items():
            first, _, actions = plays[0]
            if all(p[0] == first and np.array_equal(p[2], actions) for p in plays[1:]):
                identical[name] += 1  # the same decisions: each at its fastest over the repeats
                best[name].append((first, np.array([p[1] for p in plays]).min(0)))
            else:  # a near tie tipped: the repeat that was fastest over its episode
                best[name].append(min(plays, key=lambda p: np.mean(p[1]) if p[1] else 0.0)[:2])
    env.close()
    out = {}
    for name, plays in best.items():
        t = np.concatenate([p[1] for p in plays])
        out[name] = {
            "decisions": len(t),
            "decision_ms": float(t.mean()),
            "decision_ms_p95": float(np.percentile(t, 95)),
            "success": float(np.mean([p[0]["success"] for p in plays])),
            "max_coverage": float(np.mean([p[0]["max_coverage"] for p in plays])),
            "episodes_identical_on_every_repeat": identical[name],
        }
    base = next(iter(out.values()))["decision_ms"]
    for fig in out.values():
        fig["ratio_to_first"] = fig["decision_ms"] / base
    out["episodes"], out["repeat"] = episodes, repeat
    return out
