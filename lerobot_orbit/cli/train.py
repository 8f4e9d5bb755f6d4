"""`lerobot-orbit-train`: LeRobot's own training loop with an `orbit` flag group.

    lerobot-orbit-train --dataset.repo_id=local/pusht_orbit --dataset.root=outputs/data/pusht_orbit \\
        --orbit.lambda=16 --steps=2000 --batch_size=256 --output_dir=outputs/train/repaired

Everything `lerobot-train` accepts still works. This entry point only rewrites arguments, then
calls `lerobot.scripts.lerobot_train.train`:

- `--orbit.X=v` becomes `--policy.orbit.X=v`; `--orbit.lambda` becomes `--policy.orbit.lambda_`
  (`lambda` is a Python keyword, and draccus has no field aliases);
- the policy defaults to `--policy.type=orbit_wm`, and `--policy.fps` to the dataset's fps;
- wandb, when enabled, defaults to `--wandb.mode=offline` (pass `--wandb.mode=online` to sync);
- the video decoder defaults to `--dataset.video_backend=pyav`, and data-loader workers to
  `--num_workers=0` (the batch is read from memory; workers would only compete for the cores);
- when the model reads no camera frame (a state encoder, or a latent cache), the dataset is
  served by `ColumnWindowDataset`: its non-video columns in memory, a batch at a time, no video
  decoded;
- orbit values and the dataset root are checked before any work, naming the flag or path.
"""

import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from lerobot_orbit.core.loss import MODES
from lerobot_orbit.core.views import NOTATIONS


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
        unknown = [v for v in parse_list(views) if v not in NOTATIONS]
        if unknown:
            raise SystemExit(
                f"error: unknown view(s) {unknown} in --orbit.views; known views are {list(NOTATIONS)}."
            )
    canonical = flag_value(args, "policy.orbit.canonical")
    if canonical is not None and canonical not in NOTATIONS:
        raise SystemExit(
            f"error: unknown view {canonical!r} in --orbit.canonical; known views are {list(NOTATIONS)}."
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
    if flag_value(args, "resume") in ("true", "True", "1"):  # the saved train_config.json holds it all
        return args
    preset = has_flag(args, "config_path")  # a preset from configs/ names its policy type
    if not preset and not has_flag(args, "policy.type") and not has_flag(args, "policy.path"):
        extra.append("--policy.type=orbit_wm")
    if fps is not None and not has_flag(args, "policy.fps") and not has_flag(args, "policy.path"):
        extra.append(f"--policy.fps={fps}")
    if flag_value(args, "wandb.enable") in ("true", "True", "1") and not has_flag(args, "wandb.mode"):
        extra.append("--wandb.mode=offline")
    if not has_flag(args, "dataset.video_backend"):
        extra.append("--dataset.video_backend=pyav")
    if not has_flag(args, "num_workers"):
        extra.append("--num_workers=0")
    return args + extra


def build_argv(argv: Sequence[str]) -> list[str]:
    args = rewrite_orbit_args(argv)
    check_orbit_args(args)
    fps = check_dataset_args(args)
    return default_args(args, fps)


def reads_no_frames(policy_cfg) -> bool:
    """True for an orbit_wm config whose encoder reads no camera frame during training."""
    from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig

    return isinstance(policy_cfg, OrbitWMConfig) and not policy_cfg.reads_frames


def install_column_reader() -> None:
    """Make `lerobot-train` serve frame-free models from `ColumnWindowDataset` (idempotent).

    LeRobot's training loop builds its datasets with `make_train_eval_datasets`; the wrapper
    calls it unchanged and, only when the policy reads no frame, wraps what it returns.
    """
    import lerobot.scripts.lerobot_train as lerobot_train

    original = lerobot_train.make_train_eval_datasets
    if getattr(original, "orbit_column_reader", False):
        return

    def make_train_eval_datasets(cfg):
        from lerobot_orbit.datasets.reading import check_dataset_files
        from lerobot_orbit.datasets.windows import ColumnWindowDataset

        if cfg.dataset.root is not None and (Path(cfg.dataset.root) / "meta" / "info.json").is_file():
            check_dataset_files(Path(cfg.dataset.root), videos=not reads_no_frames(cfg.policy))
        dataset, eval_dataset = original(cfg)
        if not reads_no_frames(cfg.policy):
            return dataset, eval_dataset
        logging.getLogger(__name__).info("orbit_wm reads no frame: serving the dataset from its columns")
        wrap = ColumnWindowDataset
        return wrap(dataset), None if eval_dataset is None else wrap(eval_dataset)

    make_train_eval_datasets.orbit_column_reader = True
    lerobot_train.make_train_eval_datasets = make_train_eval_datasets


def is_stock_lerobot_train(argv0: str) -> bool:
    name = Path(argv0).name
    return name in ("lerobot-train", "lerobot_train.py") or argv0.endswith("lerobot.scripts.lerobot_train")


def hook_stock_lerobot_train() -> None:
    """Let stock `lerobot-train` take `--orbit.*` flags (called when LeRobot imports the plugin).

    `lerobot-train`'s `main()` imports plugins before draccus reads `sys.argv`, so the arguments
    can still be rewritten here. Only `lerobot-train` is touched, and only when `--orbit.*` flags
    or `--policy.type=orbit_wm` are on its command line; every other LeRobot CLI is left alone.
    """
    if not sys.argv or not is_stock_lerobot_train(sys.argv[0]):
        return
    args = sys.argv[1:]
    if any(a.startswith("--orbit.") for a in args):
        args = build_argv(args)
        sys.argv[1:] = args
    if flag_value(args, "policy.type") == "orbit_wm":
        install_column_reader()


def main(argv: Sequence[str] | None = None) -> None:
    args = build_argv(sys.argv[1:] if argv is None else argv)
    from lerobot.scripts.lerobot_train import train
    from lerobot.utils.import_utils import register_third_party_plugins

    import lerobot_policy_orbit  # noqa: F401  (registers orbit_wm even without plugin discovery)
    from lerobot_orbit.core.console import quiet_cli_noise
    from lerobot_orbit.core.errors import OrbitInputError, debug_enabled

    quiet_cli_noise()
    register_third_party_plugins()
    install_column_reader()
    logging.getLogger(__name__).info("lerobot-train %s", " ".join(args))
    sys.argv = [sys.argv[0], *args]
    try:
        train()
    except (OrbitInputError, FileExistsError) as e:  # bad or damaged input, an existing output_dir
        if debug_enabled():
            raise
        logging.getLogger(__name__).debug("traceback of the error below", exc_info=True)
        raise SystemExit(f"error: {e}") from e


if __name__ == "__main__":
    main()
