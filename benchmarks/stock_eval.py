"""Success and max coverage of stock `lerobot-eval` runs, with bootstrap intervals and paired deltas.

    python benchmarks/stock_eval.py --run abs=outputs/eval/abs/eval_info.json \
        --run rel=outputs/eval/rel/eval_info.json [--baseline abs]

Each `--run NAME=PATH` is the `eval_info.json` that `lerobot-eval` writes into its output
directory (`lerobot_orbit/bench/stock_eval.py` says what is computed). Figures only.
"""

import argparse
import json
from pathlib import Path

from lerobot_orbit.bench.stock_eval import load_run, report, table
from lerobot_orbit.core.errors import OrbitInputError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="append", required=True, metavar="NAME=PATH")
    parser.add_argument("--baseline", default=None, help="the run NAME the others are paired with")
    args = parser.parse_args()
    runs = {}
    try:
        for spec in args.run:
            name, sep, path = spec.partition("=")
            if not sep:
                raise OrbitInputError(f"--run {spec!r}: write it as NAME=PATH/eval_info.json")
            runs[name] = load_run(Path(path))
        figures = report(runs, args.baseline or next(iter(runs)))
    except OrbitInputError as e:
        raise SystemExit(f"error: {e}") from None
    print(json.dumps(figures, indent=2))
    print()
    print(table(figures))


if __name__ == "__main__":
    main()
