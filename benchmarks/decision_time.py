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
plans (model and cost included). Figures only: nothing here asserts a time.
"""

import argparse
import json
from pathlib import Path

import torch

from lerobot_orbit.bench.decision_time import RecordingAgent, measure
from lerobot_orbit.cli.plan_eval import PlanEvalConfig, configure, pop_named_flags
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint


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
