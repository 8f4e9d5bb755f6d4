"""Shared command line of the appendix examples: sizes, seeds, output folder, results.json.

Each example script builds its views with `build(n, seed) -> dict` and calls `main(...)`; the
command line is the same for all of them:

    python examples/appendix/kepler.py --n 3000 --seeds 0 1 2 --out outputs/appendix/kepler
"""

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

from lerobot_orbit.audit.symmetry import audit_axis, summarise_seeds
from lerobot_orbit.core.io import atomic_write_json


def parse_args(name: str, n: int, steps: int) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=name, description=sys.modules["__main__"].__doc__)
    parser.add_argument("--n", type=int, default=n, help="samples generated (train + test)")
    parser.add_argument("--n_test", type=int, default=None, help="test samples (default n // 3)")
    parser.add_argument("--steps", type=int, default=steps, help="optimiser steps per model")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path(f"outputs/appendix/{name}"))
    return parser.parse_args()


def main(
    name: str, family: str, build: Callable[[int, int], dict], n: int = 2000, steps: int = 600, **audit
) -> dict:
    """Run the regression-axis protocol for every seed, write `<out>/results.json`, print a line."""
    args = parse_args(name, n, steps)
    torch.set_num_threads(min(2, torch.get_num_threads()))
    start = time.perf_counter()
    rows = []
    for seed in args.seeds:
        data = build(args.n, seed)  # the data itself is seeded too: each seed is a new sample
        rows.append(
            audit_axis(
                data["views"],
                data["target"],
                args.n_test or args.n // 3,
                seed,
                lift=data.get("lift"),
                steps=args.steps,
                **audit,
            )
        )
    result = {
        "system": name,
        "family": family,
        "seeds": args.seeds,
        "n": args.n,
        "wall_s": time.perf_counter() - start,
        "per_seed": rows,
        "summary": summarise_seeds(rows),
    }
    result["verdict"] = rows[0]["verdict"] if len({r["verdict"] for r in rows}) == 1 else "mixed"
    atomic_write_json(args.out / "results.json", result)
    s = result["summary"]
    print(
        json.dumps(
            {
                "system": name,
                "verdict": result["verdict"],
                "dispersion_teacher": s["dispersion_teacher"]["mean"],
                "reduction_repaired": s["reduction_repaired"],
                "wall_s": round(result["wall_s"], 1),
            }
        )
    )
    return result
