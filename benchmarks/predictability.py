"""How far what a keypoint model reads fixes a fast push's outcome in gym-pusht.

A control model reads the block's keypoints and the agent now, their one-step differences (the
velocity) and the hop's 5 actions. The simulator's state also holds the true velocities. This
runs scripted-pusher episodes (the training collections' behaviour, `--wander_prob`) and, at every
step where the block moves more than `--fast` px in the next hop, replays the episode to that
step, changes one thing, plays the recorded hop and prints how far the block's keypoints end from
where they truly end (mean keypoint distance, px):
- `exact`: nothing changed (the replay's own error: 0 when the simulator is deterministic);
- `velocities as read`: the agent's and the block's velocities replaced by their one-step
  differences, which is all a model with `--policy.velocity` knows of them;
- each of the two alone, and two small perturbations for scale (agent velocity 1% off, the block
  0.1 px off).
Episodes are replayed from their seeded reset, so a branch starts from the exact state (pymunk
spaces do not copy). Figures only; 6 episodes take about half a minute on one core.

    .venv/bin/python benchmarks/predictability.py [--episodes 6] [--seed 1000]
"""

import argparse

import numpy as np

from lerobot_orbit.envs.pusht.sim import ScriptedPusher, make_env
from lerobot_orbit.envs.pusht.sim import keypoints as flat_keypoints

HOP = 5  # the control preset's hop: 5 env steps


def keypoints(env) -> np.ndarray:
    """The block's 8 keypoints (8, 2), pixels."""
    return flat_keypoints(env).reshape(-1, 2)


def perturbations(agent_v: tuple, block_v: tuple, block_w: float, offset: tuple) -> dict:
    """What each branch changes in the simulator before the hop (the module docstring's rows)."""

    def read_agent(x) -> None:
        x.agent.velocity = agent_v

    def read_block(x) -> None:
        x.block.velocity, x.block.angular_velocity = block_v, block_w

    return {
        "exact": None,
        "velocities as read": lambda x: (read_agent(x), read_block(x)),
        "agent velocity as read": read_agent,
        "block velocity as read": read_block,
        "agent velocity 1% off": lambda x: setattr(x.agent, "velocity", x.agent.velocity * 1.01),
        "block 0.1 px off": lambda x: setattr(x.block, "position", x.block.position + offset),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--seed", type=int, default=1000, help="first episode's reset seed")
    parser.add_argument("--steps", type=int, default=120, help="steps an episode")
    parser.add_argument("--fast", type=float, default=10.0, help="px the block moves in a hop")
    parser.add_argument("--wander_prob", type=float, default=0.3)
    args = parser.parse_args()
    env, rng = make_env("state"), np.random.default_rng(7)

    def branch(seed: int, prefix: list, hop: list, change=None) -> np.ndarray:
        env.reset(seed=seed)
        u = env.unwrapped
        for a in prefix:
            u.step(a)
        if change is not None:
            change(u)
        for a in hop:
            u.step(a)
        return keypoints(env)

    rows: dict[str, list[float]] = {}
    moves = []
    for e in range(args.episodes):
        seed = args.seed + e
        env.reset(seed=seed)
        pusher = ScriptedPusher(rng, wander_prob=args.wander_prob)
        u = env.unwrapped
        kps, actions, agent, block = [], [], [], []
        for _ in range(args.steps):
            kps.append(keypoints(env))
            agent.append(np.array(u.agent.position))
            block.append((np.array(u.block.position), u.block.angle))
            actions.append(pusher(env))
            env.step(actions[-1])
        for t in range(1, args.steps - HOP):
            move = np.linalg.norm(kps[t + HOP] - kps[t], axis=-1).mean()
            if move < args.fast:
                continue
            moves.append(move)
            agent_v = tuple((agent[t] - agent[t - 1]) * u.control_hz)
            block_v = tuple((block[t][0] - block[t - 1][0]) * u.control_hz)
            block_w = (block[t][1] - block[t - 1][1]) * u.control_hz
            offset = tuple(rng.normal(size=2) * 0.1)

            changes = perturbations(agent_v, block_v, block_w, offset)
            for name, change in changes.items():
                end = branch(seed, actions[:t], actions[t : t + HOP], change)
                rows.setdefault(name, []).append(float(np.linalg.norm(end - kps[t + HOP], axis=-1).mean()))
    print(
        f"{len(moves)} hops of {args.episodes} episodes where the block moves more than {args.fast:g} px "
        f"in {HOP} steps (mean {np.mean(moves):.1f} px); the block's end error, px:"
    )
    for name, errs in rows.items():
        v = np.array(errs)
        print(f"  {name:24s} mean {v.mean():.2f}  median {np.median(v):.2f}  p90 {np.quantile(v, 0.9):.2f}")


if __name__ == "__main__":
    main()
