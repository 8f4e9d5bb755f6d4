"""`lerobot-orbit-bench HEADLINE --out=DIR [--FIELD=VALUE ...]`: one headline figure, end to end.

    lerobot-orbit-bench fixed_goal --out=outputs/headline/fixed_goal     # docs/control.md
    lerobot-orbit-bench goal25 --out=outputs/headline/goal25              # docs/control.md
    lerobot-orbit-bench goal25_pixels --out=outputs/headline/pixels       # docs/pixels.md
    lerobot-orbit-bench tdmpc --out=outputs/headline/tdmpc                # docs/tdmpc.md

Each stage is a CLI a user would run: skipped when a rerun finds it done, refused when its
settings changed, its wall time printed. `results.json` and `report.md` land in `--out`.
`--help` after a headline lists its budget's flags.
"""

import sys
from collections.abc import Sequence

from lerobot_orbit.bench.pixels import PixelsConfig, run_pixels
from lerobot_orbit.bench.stages import StageFailed, StageSettingsChanged
from lerobot_orbit.bench.state_control import (
    Goal25StateConfig,
    StateControlConfig,
    run_fixed_goal,
    run_goal25,
)
from lerobot_orbit.bench.tdmpc_control import TDMPCControlConfig, run_tdmpc_control
from lerobot_orbit.cli.common import parse, setup_logging

HEADLINES = {
    "fixed_goal": (StateControlConfig, run_fixed_goal),
    "goal25": (Goal25StateConfig, run_goal25),
    "goal25_pixels": (PixelsConfig, run_pixels),
    "tdmpc": (TDMPCControlConfig, run_tdmpc_control),
}


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in HEADLINES:
        raise SystemExit(f"usage: lerobot-orbit-bench {{{','.join(HEADLINES)}}} --out=DIR ...\n\n{__doc__}")
    config_class, run = HEADLINES[args[0]]
    cfg = parse(config_class, args[1:])
    setup_logging()
    try:
        run(cfg)
    except (StageSettingsChanged, StageFailed, ValueError) as e:
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    main()
