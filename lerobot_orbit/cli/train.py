"""`lerobot-orbit-train`: LeRobot's own training loop with an `orbit` flag group.

    lerobot-orbit-train --dataset.repo_id=local/pusht_orbit --dataset.root=outputs/data/pusht_orbit \\
        --orbit.lambda=16 --steps=2000 --batch_size=256 --output_dir=outputs/train/repaired

Everything `lerobot-train` accepts still works. This entry point only rewrites arguments, then
calls `lerobot.scripts.lerobot_train.train`:

- `--orbit.X=v` becomes `--policy.orbit.X=v`; `--orbit.lambda` becomes `--policy.orbit.lambda_`
  (`lambda` is a Python keyword, and draccus has no field aliases);
- the policy defaults to `--policy.type=orbit_wm`, and `--policy.fps` to the dataset's fps;
- wandb, when enabled, defaults to `--wandb.mode=offline` (pass `--wandb.mode=online` to sync);
- the video decoder defaults to `--dataset.video_backend=pyav`;
- orbit values and the dataset root are checked before any work, naming the flag or path.
"""

import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from lerobot_orbit.core.loss import MODES
from lerobot_orbit.core.views import VIEWS


def flag_value(args: Sequence[str], name: str) -> str | None:
    """Value of `--name=v` or `--name v` in args (last one wins), else None."""
    value = None
    for i, a in enumerate(args):
        if a.startswith(f"--{name}="):
            value = a.split("=", 1)[1]
        elif a == f"--{name}" and i + 1 < len(args):
            value = args[i + 1]
    return value


def has_flag(args: Sequence[str], name: str) -> bool:
    return any(a == f"--{name}" or a.startswith(f"--{name}=") for a in args)


def rewrite_orbit_args(args: Sequence[str]) -> list[str]:
    """`--orbit.lambda=16` -> `--policy.orbit.lambda_=16`; `--orbit.X=v` -> `--policy.orbit.X=v`."""
    out = []
    for a in args:
        if a.startswith("--orbit."):
            name, sep, value = a[len("--orbit.") :].partition("=")
            name = "lambda_" if name == "lambda" else name
            a = f"--policy.orbit.{name}{sep}{value}"
        out.append(a)
    return out


def parse_list(value: str) -> list[str]:
    return [v.strip().strip("'\"") for v in value.strip("[]").split(",") if v.strip()]


def check_orbit_args(args: Sequence[str]) -> None:
    """Fail before any work on invalid orbit values, naming the flag."""
    lam = flag_value(args, "policy.orbit.lambda_")
    if lam is not None:
        try:
            number = float(lam)
        except ValueError:
            raise SystemExit(f"error: --orbit.lambda must be a number >= 0, got {lam!r}.") from None
        if not math.isfinite(number) or number < 0:
            raise SystemExit(f"error: --orbit.lambda must be a finite number >= 0, got {lam!r}.")
    views = flag_value(args, "policy.orbit.views")
    if views is not None:
        unknown = [v for v in parse_list(views) if v not in VIEWS]
        if unknown:
            raise SystemExit(
                f"error: unknown view(s) {unknown} in --orbit.views; known views are {list(VIEWS)}."
            )
    canonical = flag_value(args, "policy.orbit.canonical")
    if canonical is not None and canonical not in VIEWS:
        raise SystemExit(
            f"error: unknown view {canonical!r} in --orbit.canonical; known views are {list(VIEWS)}."
        )
    mode = flag_value(args, "policy.orbit.mode")
    if mode is not None and mode not in MODES:
        raise SystemExit(f"error: unknown --orbit.mode={mode!r}; expected one of {list(MODES)}.")


def check_dataset_args(args: Sequence[str]) -> int | None:
    """Check --dataset.root exists; return the dataset fps when it can be read locally."""
    root = flag_value(args, "dataset.root")
    if root is None:
        return None
    info = Path(root) / "meta" / "info.json"
    if not info.is_file():
        raise SystemExit(f"error: no LeRobot dataset at --dataset.root={root} (missing {info}).")
    import json

    return int(json.loads(info.read_text())["fps"])


def default_args(args: list[str], fps: int | None) -> list[str]:
    """Offline-friendly defaults, each only when the user did not pass the flag."""
    extra = []
    if has_flag(args, "config_path"):  # resuming: the saved train_config.json holds the policy
        return args
    if not has_flag(args, "policy.type") and not has_flag(args, "policy.path"):
        extra.append("--policy.type=orbit_wm")
    if fps is not None and not has_flag(args, "policy.fps") and not has_flag(args, "policy.path"):
        extra.append(f"--policy.fps={fps}")
    if flag_value(args, "wandb.enable") in ("true", "True", "1") and not has_flag(args, "wandb.mode"):
        extra.append("--wandb.mode=offline")
    if not has_flag(args, "dataset.video_backend"):
        extra.append("--dataset.video_backend=pyav")
    return args + extra


def build_argv(argv: Sequence[str]) -> list[str]:
    args = rewrite_orbit_args(argv)
    check_orbit_args(args)
    fps = check_dataset_args(args)
    return default_args(args, fps)


def main(argv: Sequence[str] | None = None) -> None:
    args = build_argv(sys.argv[1:] if argv is None else argv)
    from lerobot.scripts.lerobot_train import train
    from lerobot.utils.import_utils import register_third_party_plugins

    import lerobot_policy_orbit  # noqa: F401  (registers orbit_wm even without plugin discovery)
    from lerobot_orbit.core.errors import OrbitInputError

    register_third_party_plugins()
    logging.getLogger(__name__).info("lerobot-train %s", " ".join(args))
    sys.argv = [sys.argv[0], *args]
    try:
        train()
    except OrbitInputError as e:  # bad input found once LeRobot has read the dataset's features
        raise SystemExit(f"error: {e}") from e


if __name__ == "__main__":
    main()
