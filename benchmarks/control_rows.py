"""The rows of a vector-env batch planned side by side against one after another.

    python benchmarks/control_rows.py --checkpoint outputs/.../pretrained_model --rows 10

Resets `--rows` gym-pusht envs (seeds 0..rows-1, gym-pusht's own fixed goal), then times one
decision for the whole batch with `--policy.planner.control.lockstep` on and off, and reports how
far apart their chosen windows are (the same up to the model's float rounding). Figures only:
nothing here asserts a time.
"""

import argparse
import json
import time

import numpy as np
import torch

from lerobot_orbit.envs.pusht.closed_loop import observe
from lerobot_orbit.envs.pusht.sim import make_env
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint


def batch_of(rows: int) -> dict[str, torch.Tensor]:
    env, frames = make_env("environment_state_agent_pos"), []
    for seed in range(rows):
        obs, _ = env.reset(seed=seed)
        frames.append(observe(env, obs, None))
    env.close()
    return {k: torch.cat([f[k] for f in frames]) for k in frames[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--rows", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    policy = load_orbit_checkpoint(args.checkpoint)
    if policy.config.planner.mode != "control":
        raise SystemExit(
            f"{args.checkpoint}: planner mode {policy.config.planner.mode!r}; this benchmark needs 'control'."
        )
    batch = batch_of(args.rows)
    res = {"rows": args.rows}
    chunks = {}
    for lockstep in (False, True):
        policy.config.planner.control.lockstep = lockstep
        times = []
        for _ in range(args.repeat + 1):  # the first is a warm-up
            policy.reset()
            start = time.perf_counter()
            chunks[lockstep] = policy.predict_action_chunk(batch)
            times.append(time.perf_counter() - start)
        res["lockstep_ms" if lockstep else "one_after_another_ms"] = 1000 * float(np.median(times[1:]))
    res["speedup"] = res["one_after_another_ms"] / res["lockstep_ms"]
    res["ms_per_row_lockstep"] = res["lockstep_ms"] / args.rows
    res["max_window_difference"] = float((chunks[True] - chunks[False]).abs().max())
    res["torch_threads"] = torch.get_num_threads()
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
