"""`make appendix`: every appendix system, one results.json and one table.

    python examples/appendix/run_all.py --out outputs/appendix

Runs each example script as its own process (the same command a user types), then collects
their results into `<out>/results.json` (one entry per system: verdict, dispersion, reduction or
accuracies) and prints the table of docs/appendix.md beside the paper's figures.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

from lerobot_orbit.core.io import atomic_write_json, atomic_write_text

HERE = Path(__file__).resolve().parent
SYSTEMS = ("kepler", "lorenz", "circular_shift", "node_permutation", "lennard_jones")
# The paper's appendix (paper.tex, Tables cross and molecular): teacher dispersion, reduction, verdict.
PAPER = {
    "kepler": ("8.6e-15", "---", "bijective"),
    "lorenz": ("4.2e-12", "---", "bijective"),
    "circular_shift": ("2.6e-02", "100%", "quotient"),
    "node_permutation": ("3.3e+02", "83.4%", "quotient"),
}
PAPER_MD = {
    "rdf_sigma0.01": (0.894, 0.893, "MAKE"),
    "rdf_sigma0.03": (0.894, 0.893, "MAKE"),
    "flatten_sigma0.01": (0.856, 0.456, "BREAK"),
}


def entry(result: dict) -> dict:
    """The one-line summary of a system's results.json."""
    if result["system"] == "lennard_jones":
        return {
            "encoders": {
                k: {
                    "acc_base": v["acc_base"]["mean"],
                    "acc_student": v["acc_student"]["mean"],
                    "tv_base": v["tv_base"]["mean"],
                    "tv_student": v["tv_student"]["mean"],
                    "verdict": v["verdict"],
                }
                for k, v in result["encoders"].items()
            }
        }
    s = result["summary"]
    reduction = s["reduction_repaired"]  # a list of None per seed where there is no departure
    reduction = reduction["mean"] if isinstance(reduction, dict) else None
    return {
        "verdict": result["verdict"],
        "dispersion_teacher": s["dispersion_teacher"]["mean"],
        "dispersion_repaired": s["dispersion_repaired"]["mean"],
        "reduction": reduction,
        "make_break": s["make_break"],
        "task_r2_gap": s["task_r2_gap"]["mean"],
        "r2_joint": s["r2_joint"]["mean"],
    }


def markdown(summary: dict) -> str:
    lines = [
        "| axis | teacher dispersion (paper / here) | reduction (paper / here) "
        "| certificate (paper / here) |",
        "|---|---|---|---|",
    ]
    for name, (disp, red, verdict) in PAPER.items():
        e = summary[name]
        here = "---" if e["reduction"] is None else f"{100 * e['reduction']:.1f}%"
        cells = [name, f"{disp} / {e['dispersion_teacher']:.1e}", f"{red} / {here}"]
        cells.append(f"{verdict} / {e['verdict']}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "| encoder | acc base (paper / here) | acc student (paper / here) | TV base / student (here) "
        "| verdict (paper / here) |",
        "|---|---|---|---|---|",
    ]
    for key, e in summary["lennard_jones"]["encoders"].items():
        pb, ps, pv = PAPER_MD.get(key, ("–", "–", "–"))
        lines.append(
            f"| {key} | {pb} / {e['acc_base']:.3f} | {ps} / {e['acc_student']:.3f} | "
            f"{e['tv_base']:.3f} / {e['tv_student']:.3f} | {pv} / {e['verdict']} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/appendix"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    summary = {}
    for name in SYSTEMS:
        out = args.out / name
        cmd = [sys.executable, str(HERE / f"{name}.py"), "--out", str(out), "--seeds", *map(str, args.seeds)]
        print("$", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
        summary[name] = entry(json.loads((out / "results.json").read_text()))
    atomic_write_json(args.out / "results.json", summary)
    table = markdown(summary)
    atomic_write_text(args.out / "report.md", table)
    print(table)


if __name__ == "__main__":
    main()
