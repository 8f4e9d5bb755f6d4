"""Success and max coverage of stock `lerobot-eval` runs, with bootstrap intervals and paired deltas.

A run is the `eval_info.json` that `lerobot-eval` writes into its output directory. For every run
the figures are pc_success and avg_max_reward with their 95% percentile bootstrap intervals over
episodes, and the share of episodes whose max reward reaches 0.9. Runs on the same `--seed` and
episode count are the same episodes, so one is compared with another episode by episode (mean
paired delta and its interval). Figures only: nothing here asserts a threshold.
"""

import json
from pathlib import Path

import numpy as np

from lerobot_orbit.core.errors import OrbitInputError
from lerobot_orbit.core.stats import bootstrap_ci


def load_run(path: Path) -> dict[str, np.ndarray]:
    """Per-episode successes and max rewards of one `lerobot-eval` run, its tasks in order.

    `path` is the run's eval_info.json or the `--output_dir` holding it."""
    if path.is_dir():
        path = path / "eval_info.json"
    if not path.is_file():
        raise OrbitInputError(f"{path}: no such file; pass the eval_info.json of a finished lerobot-eval run")
    return per_episode(json.loads(path.read_text()), str(path))


def per_episode(info: dict, where: str) -> dict[str, np.ndarray]:
    """Per-episode successes and max rewards of one run's eval_info (read from `where`)."""
    try:
        tasks = [task["metrics"] for task in info["per_task"]]
        successes = [s for m in tasks for s in m["successes"]]
        max_rewards = [r for m in tasks for r in m["max_rewards"]]
    except (KeyError, TypeError) as err:
        raise OrbitInputError(
            f"{where}: no per-episode metrics ({err!r}); pass the eval_info.json that "
            "lerobot-eval writes in its --output_dir"
        ) from None
    if not successes:
        raise OrbitInputError(f"{where}: the run holds no episodes")
    return {
        "success": np.asarray(successes, dtype=np.float64),
        "max_reward": np.asarray(max_rewards, dtype=np.float64),
    }


def summarise(run: dict[str, np.ndarray]) -> dict[str, object]:
    out: dict[str, object] = {"episodes": len(run["success"])}
    for key in ("success", "max_reward"):
        out[key] = float(run[key].mean())
        out[f"{key}_ci"] = list(bootstrap_ci(run[key]))
    out["share_max_reward_0.9"] = float((run["max_reward"] >= 0.9).mean())
    return out


def paired(run: dict[str, np.ndarray], base: dict[str, np.ndarray]) -> dict[str, object]:
    """`run` − `base` episode by episode over the episodes both have: two stock lerobot-eval runs of
    one --seed and batch size play the same episodes first, so a shorter run pairs with the
    longer one's first episodes."""
    n = min(len(run["success"]), len(base["success"]))
    run, base = {k: v[:n] for k, v in run.items()}, {k: v[:n] for k, v in base.items()}
    out: dict[str, object] = {"episodes": n}
    for key in ("success", "max_reward"):
        delta = run[key] - base[key]
        out[f"delta_{key}"] = float(delta.mean())
        out[f"delta_{key}_ci"] = list(bootstrap_ci(delta))
    out["success_both"] = int(((run["success"] > 0) & (base["success"] > 0)).sum())
    out["success_only_this"] = int(((run["success"] > 0) & (base["success"] == 0)).sum())
    out["success_only_baseline"] = int(((run["success"] == 0) & (base["success"] > 0)).sum())
    return out


def report(runs: dict[str, dict[str, np.ndarray]], baseline: str) -> dict[str, dict]:
    """Every run's summary, and each other run paired with `baseline` (`vs_<baseline>`)."""
    if baseline not in runs:
        raise OrbitInputError(f"baseline {baseline!r} is not one of the runs {list(runs)}")
    out = {}
    for name, run in runs.items():
        out[name] = summarise(run)
        if name != baseline:
            out[name][f"vs_{baseline}"] = paired(run, runs[baseline])
    return out


def table(report: dict[str, dict]) -> str:
    """The summaries as a markdown table."""
    rows = [
        "| run | pc_success | 95% CI | avg_max_reward | 95% CI | max reward >= 0.9 |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in report.items():
        s, m = r["success_ci"], r["max_reward_ci"]
        rows.append(
            f"| {name} | {100 * r['success']:.1f}% | [{100 * s[0]:.1f}, {100 * s[1]:.1f}] "
            f"| {r['max_reward']:.3f} | [{m[0]:.3f}, {m[1]:.3f}] "
            f"| {100 * r['share_max_reward_0.9']:.0f}% |"
        )
    return "\n".join(rows)
