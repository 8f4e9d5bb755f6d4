"""Decision time of control checkpoints on gym-pusht's fixed goal, interleaved so that they compare.

    python benchmarks/decision_time.py --run block=A/pretrained_model --run table=B/pretrained_model \
        [--episodes 4] [--seed 7] [--repeat 2] [--notation abs] [--planner.FIELD=VALUE ...]

On a shared machine the speed of the cores drifts over minutes, so two runs of plan-eval taken
minutes apart can differ by more than the models do. Here every episode (env seed
`seed * 1000 + i`, planned alone as plan-eval plans it) is played `--repeat` times by every
checkpoint, the checkpoints alternating, so drift falls on all of them alike. Where every repeat
played the same decisions (the planner is seeded, but float rounding can vary from run to run
and tip a near tie), each decision counts at its fastest over the repeats, what it costs on a
quiet core; else the episode counts with its fastest repeat. The count of episodes every
repeat played identically is reported beside the times. Decision = `select_action` when it
plans (subgoal search, model and cost included). Figures only: nothing here asserts a time.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from lerobot_orbit.cli.plan_eval import PlanEvalConfig, configure, pop_named_flags
from lerobot_orbit.envs.pusht.closed_loop import PlannerAgent, fixed_goal_episode
from lerobot_orbit.envs.pusht.sim import make_env
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", action="append", required=True, help="NAME=checkpoint dir")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--notation", default="abs", choices=["abs", "rel"])
    parser.add_argument("--output", type=Path, help="also write the figures to this JSON file")
    args, rest = parser.parse_known_args()
    if args.repeat < 1 or args.episodes < 1:
        parser.error(f"--repeat and --episodes must be >= 1, got {args.repeat} and {args.episodes}.")
    runs = dict(r.split("=", 1) for r in args.run if "=" in r)
    if len(runs) != len(args.run):
        parser.error(f"--run reads NAME=checkpoint, got {args.run}.")
    overrides, unknown = pop_named_flags(rest, "planner")
    if unknown:
        parser.error(f"unknown arguments {unknown}; planner overrides read --planner.FIELD=VALUE")
    cfg = PlanEvalConfig(planner=overrides, seed=args.seed)
    agents = {
        name: RecordingAgent(configure(load_orbit_checkpoint(path, f"--run {name}"), cfg), args.notation)
        for name, path in runs.items()
    }
    with torch.no_grad():
        figures = measure(agents, args.episodes, args.seed, args.repeat)
    figures["torch_threads"] = torch.get_num_threads()
    print(json.dumps(figures, indent=2))
    if args.output:
        args.output.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
