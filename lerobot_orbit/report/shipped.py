"""The shipped models' fixed-goal figures beside the published PushT policies, as a table and a bar chart.

    python -m lerobot_orbit.report.shipped --baselines=<plan-eval results.json> \\
        --out=docs/fixed_goal_shipped.png

Every shipped figure is read off the folder's `eval_info.json` (stock `lerobot-eval`, both
notations); the baselines (hold, the scripted pusher) off a `lerobot-orbit-plan-eval
--protocols=[fixed_goal]` results.json; the published policies are their LeRobot model cards'
figures (500 episodes of `lerobot-eval --seed=0`), quoted.
"""

import argparse
import json
from pathlib import Path

from lerobot_orbit.bench import stock_eval

REPO = Path(__file__).resolve().parents[2]
SHIPPED_DIR = REPO / "pretrained"
# Shipped folder -> its label in tables and charts.
SHIPPED = {
    "orbit_wm_pusht_state": "orbit_wm λ=1, state",
    "orbit_wm_pusht_pixels": "orbit_wm λ=1, camera",
    "orbit_wm_pusht_teacher": "orbit_wm teacher, state",
}
# Published PushT policies on the same task: their LeRobot model cards, 500 episodes (pc_success %).
PUBLISHED = {
    "diffusion_pusht (card)": 65.4,
    "vqbet_pusht (card)": 63.8,
    "diffusion_pusht_keypoints (card)": 71.0,
}


def shipped_figures(folder: Path) -> dict[str, dict]:
    """{notation: stock_eval summary} of a shipped folder's eval_info.json, each notation after the
    first paired with it (`vs_abs`), as its card reports them."""
    path = folder / "eval_info.json"
    infos = json.loads(path.read_text())
    runs = {n: stock_eval.per_episode(info, f"{path}[{n}]") for n, info in infos.items()}
    return stock_eval.report(runs, next(iter(runs)))


def bars(baselines: dict[str, float] | None = None) -> list[tuple[str, float, tuple[float, float] | None]]:
    """(label, success %, 95% interval or None) for every bar, shipped models in both notations."""
    rows = [(name, pct, None) for name, pct in PUBLISHED.items()]
    rows += [(name, 100 * s, None) for name, s in (baselines or {}).items()]
    for folder, label in SHIPPED.items():
        if not (SHIPPED_DIR / folder / "eval_info.json").is_file():
            continue
        for notation, r in shipped_figures(SHIPPED_DIR / folder).items():
            lo, hi = r["success_ci"]
            rows.append(
                (f"{label}, {notation} ({r['episodes']} ep.)", 100 * r["success"], (100 * lo, 100 * hi))
            )
    return rows


def colour(label: str) -> str:
    if "(card)" in label:
        return "#999999"  # published policies
    if "orbit_wm" not in label:
        return "#cc7a00"  # no model
    return "#8a63b8" if "teacher" in label else "#1f5f99"


def chart(rows: list[tuple[str, float, tuple[float, float] | None]], out: Path) -> Path:
    """A horizontal bar chart of fixed-goal success, intervals where measured."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 0.42 * len(rows) + 1.4))
    labels = [r[0] for r in rows]
    ax.barh(labels, [r[1] for r in rows], color=[colour(lab) for lab in labels])
    for i, (_, pct, ci) in enumerate(rows):
        if ci is not None:
            ax.errorbar(pct, i, xerr=[[pct - ci[0]], [ci[1] - pct]], color="black", capsize=3)
        ax.text((pct if ci is None else ci[1]) + 1.5, i, f"{pct:.1f}%", va="center", fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, 112)
    ax.set_xticks(range(0, 101, 20))
    ax.set_xlabel("success %: coverage > 0.95 within 300 steps, stock lerobot-eval (95% intervals)")
    ax.set_title("gym-pusht fixed goal")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def table() -> str:
    """The shipped models' markdown table (the README's): success in each notation with its 95%
    interval, avg_max_reward, the episodes (abs / rel where they differ) and the card."""
    rows = [
        "| model | `abs` success [95% CI] | `rel` success [95% CI] | avg_max_reward abs / rel | episodes "
        "| card |",
        "|---|---|---|---|---|---|",
    ]
    for folder, label in SHIPPED.items():
        if not (SHIPPED_DIR / folder / "eval_info.json").is_file():
            continue
        f = shipped_figures(SHIPPED_DIR / folder)
        cells = [
            "**{:.1f}%** [{:.1f}, {:.1f}]".format(
                100 * f[v]["success"], *(100 * x for x in f[v]["success_ci"])
            )
            for v in ("abs", "rel")
        ]
        reward = f"{f['abs']['max_reward']:.3f} / {f['rel']['max_reward']:.3f}"
        counts = [f[v]["episodes"] for v in ("abs", "rel")]
        episodes = str(counts[0]) if counts[0] == counts[1] else f"{counts[0]} / {counts[1]}"
        link = f"[{folder}](pretrained/{folder}/README.md)"
        rows.append(f"| {label} | {cells[0]} | {cells[1]} | {reward} | {episodes} | {link} |")
    return "\n".join(rows)


def baseline_success(results: Path) -> dict[str, float]:
    """hold and scripted success on the fixed goal from a plan-eval results.json."""
    fixed = json.loads(results.read_text())["fixed_goal"]
    return {
        f"{name} (no model)": fixed[name]["abs"]["success"] for name in ("hold", "scripted") if name in fixed
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--baselines", type=Path, help="a plan-eval --protocols=[fixed_goal] results.json")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "fixed_goal_shipped.png")
    parser.add_argument("--table", action="store_true", help="print the README's table and stop")
    args = parser.parse_args(argv)
    if args.table:
        print(table())
        return
    rows = bars(baseline_success(args.baselines) if args.baselines else None)
    print(chart(rows, args.out))
    for label, pct, ci in rows:
        print(f"{label}: {pct:.1f}%" + ("" if ci is None else f" [{ci[0]:.1f}, {ci[1]:.1f}]"))


if __name__ == "__main__":
    main()
