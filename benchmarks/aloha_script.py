"""How often the scripted ALOHA transfer succeeds, clean and as the collector perturbs it.

    python benchmarks/aloha_script.py [--episodes 100] [--seed 7] [--output figures.json]

Each setting runs the collector's own episode (`envs/aloha/collect.py`: the closed-loop script in
gym-aloha's joint-control scene, 400 steps, the cube drawn by gym-aloha's `sample_box_pose`) on
episodes of `--seed` without writing a dataset: clean (no perturbation), with the collector's
per-joint noise, and with the noise and the 1 s wanders of `--wander_prob 0.2` (the demo's and
docs/aloha.md's collection). Each row gives gym-aloha's staged rates over episodes (reward >= 1:
the right gripper touches the cube, >= 2: lifted, >= 3: the left touches it, 4: handed over, the
cube off the table), with 95% bootstrap intervals, and the seconds an episode. The script's
waypoints were set on episodes of seed 0; report on another seed.
"""

import argparse
import json
import time

import numpy as np
from tqdm import tqdm

from lerobot_orbit.envs.aloha import sim
from lerobot_orbit.envs.aloha.closed_loop import summarise
from lerobot_orbit.envs.aloha.collect import rollout_episode
from lerobot_orbit.envs.aloha.script import TransferScript

SETTINGS = {"clean": (0.0, 0.0), "noise": (0.02, 0.0), "noise + wander 0.2": (0.02, 0.2)}


def run(episodes: int, seed: int, length: int = 400) -> dict:
    scene = sim.load()
    script = TransferScript(scene[0])
    out = {}
    for name, (noise, wander) in SETTINGS.items():
        rows, start = [], time.perf_counter()
        for ep in tqdm(range(episodes), desc=name, unit="ep"):
            rng = np.random.default_rng([seed, ep])
            stats = rollout_episode(
                script, scene, seed * 100_003 + ep, rng, length, lambda f: None, None, wander, noise
            )
            rows.append({"max_reward": stats.max_reward, "steps": stats.frames})
        row = summarise(rows, [], seed=0)  # the closed-loop protocol's row: success and each stage
        row["s_per_episode"] = round((time.perf_counter() - start) / episodes, 3)
        out[name] = row
    return {"episodes": episodes, "seed": seed, "steps": length, "settings": out}


def markdown(result: dict) -> str:
    rows = [
        f"{result['episodes']} episodes of seed {result['seed']}, {result['steps']} steps each",
        "",
        "| setting | touched | lifted | left touched | handed over (success) | s / episode |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in result["settings"].items():
        cells = [
            f"{100 * r[k]:.0f}% [{100 * r[f'{k}_ci'][0]:.0f}, {100 * r[f'{k}_ci'][1]:.0f}]"
            for k in ("touched", "lifted", "left_touched", "success")
        ]
        rows.append(f"| {name} | " + " | ".join(cells) + f" | {r['s_per_episode']:.2f} |")
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--output", type=str, default=None)
    args = parser.parse_args()
    result = run(args.episodes, args.seed)
    print(markdown(result))
    if args.output:
        with open(args.output, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
