"""How lerobot-orbit plugs into LeRobot's own training loop, for `lerobot-orbit-train` and for
stock `lerobot-train` alike.

- `build_argv`: `--orbit.X=v` becomes `--policy.orbit.X=v` (`--orbit.lambda` becomes
  `--policy.orbit.lambda_`: `lambda` is a Python keyword and draccus has no field aliases), the
  orbit settings are validated by `OrbitConfig.validate` before any work, and offline defaults are
  added (policy type `orbit_wm`, the dataset's fps, wandb offline, the pyav decoder, no workers);
- `install_tdmpc_orbit`: LeRobot's `make_policy` wrapped so that a TD-MPC run with `--orbit.*`
  flags trains with Eq. (repair) (`lerobot_orbit.models.tdmpc`);
- `install_column_reader`: LeRobot's `make_train_eval_datasets` wrapped so that a model reading
  no camera frame is served by `ColumnWindowDataset`;
- `install_array_sampler`: LeRobot's `EpisodeAwareSampler` replaced in its training loop by one
  that yields the same indices, mapped as one array (`lerobot_orbit.datasets.sampler`);
- `install_step_timer`: each step of LeRobot's loop timed (`core.steps`), the median and the
  slowest written to `<output_dir>/step_times.json` when the run ends;
- `install_atomic_last_link`: `checkpoints/last` moved to a new checkpoint in one rename, so a run
  killed at any moment still has it pointing at a finished checkpoint;
- `hook_stock_lerobot_train`: all of these on stock `lerobot-train`'s command line, called when
  LeRobot imports the plugin (`lerobot_policy_orbit`).
"""

import atexit
import json
import logging
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import draccus
import yaml

from lerobot_orbit.core.config import OrbitConfig
from lerobot_orbit.core.io import atomic_write_json
from lerobot_orbit.core.steps import LOOPS, step_timer, summary
from lerobot_orbit.datasets.reading import check_dataset_files
from lerobot_orbit.datasets.sampler import ArrayEpisodeAwareSampler
from lerobot_orbit.datasets.windows import ColumnWindowDataset
from lerobot_orbit.models.tdmpc import (
    VIEW_BAND,
    TDMPCOrbitConfig,
    attach,
    read_sidecar,
    window_view_statistics,
)
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig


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


ORBIT_PREFIX = "--policy.orbit."
# The fields TD-MPC's orbit group adds to the shared one.
TDMPC_ONLY = sorted(set(TDMPCOrbitConfig.__dataclass_fields__) - set(OrbitConfig.__dataclass_fields__))


def orbit_defaults(args: Sequence[str]) -> dict:
    """The orbit settings a command line starts from: its preset's `policy.orbit`, or the orbit
    group of the checkpoint `--policy.path` names; empty for a plain command line."""
    preset, path = flag_value(args, "config_path"), flag_value(args, "policy.path")
    if preset is not None and Path(preset).is_file():
        return ((yaml.safe_load(Path(preset).read_text()) or {}).get("policy") or {}).get("orbit") or {}
    if path is not None and (Path(path) / "config.json").is_file():
        return json.loads((Path(path) / "config.json").read_text()).get("orbit") or {}
    return {}


def orbit_config_from_args(args: Sequence[str], kind: type[OrbitConfig] = OrbitConfig) -> OrbitConfig:
    """The orbit config a command line spells (its `--policy.orbit.*` flags over its preset's or
    checkpoint's orbit group), validated by its `validate`: the one place orbit settings are
    checked. `kind` is `OrbitConfig`, or `TDMPCOrbitConfig` for a TD-MPC run. Bad values exit
    before any work, naming the flag."""
    flags = ["--" + a[len(ORBIT_PREFIX) :] for a in args if a.startswith(ORBIT_PREFIX)]
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "orbit.yaml"
        base.write_text(yaml.safe_dump(orbit_defaults(args)))
        shown = " ".join(f"--orbit.{f[2:]}".replace("orbit.lambda_", "orbit.lambda") for f in flags)
        tdmpc_only = [f for f in flags if f[2:].split("=")[0] in TDMPC_ONLY and kind is OrbitConfig]
        if tdmpc_only:
            named = ", ".join("--orbit." + f[2:].split("=")[0] for f in tdmpc_only)
            raise SystemExit(
                f"error: {named}: TD-MPC's orbit settings ({', '.join(TDMPC_ONLY)}); "
                f"they need --policy.type=tdmpc (orbit flags: {shown})"
            )
        try:
            orbit = draccus.parse(kind, config_path=base, args=flags, exit_on_error=False)
            orbit.validate()
        except (ValueError, TypeError, draccus.utils.DraccusException) as e:
            message = str(e).replace("`lambda_`", "--orbit.lambda")
            raise SystemExit(f"error: {message} (orbit flags: {shown})") from None
    return orbit


def check_dataset_args(args: Sequence[str]) -> int | None:
    """Check --dataset.root exists; return the dataset fps when it can be read locally."""
    root = flag_value(args, "dataset.root")
    if root is None:
        return None
    info = Path(root) / "meta" / "info.json"
    if not info.is_file():
        raise SystemExit(f"error: no LeRobot dataset at --dataset.root={root} (missing {info}).")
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
    # LeRobot's logger samples the machine's metrics every few seconds in wandb's service process;
    # off unless the user's environment turns it on (WANDB__DISABLE_STATS=false, docs/training.md).
    os.environ.setdefault("WANDB__DISABLE_STATS", "true")
    if not has_flag(args, "dataset.video_backend"):
        extra.append("--dataset.video_backend=pyav")
    if not has_flag(args, "num_workers"):
        extra.append("--num_workers=0")
    return args + extra


# The orbit settings of a TD-MPC run, taken off its command line by `build_argv`.
TDMPC_ORBIT: list = []


def policy_type(args: Sequence[str]) -> str | None:
    """The policy type named by --policy.type, the config.json of --policy.path or the preset."""
    kind = flag_value(args, "policy.type")
    path, preset = flag_value(args, "policy.path"), flag_value(args, "config_path")
    if kind is None and path is not None and (Path(path) / "config.json").is_file():
        kind = json.loads((Path(path) / "config.json").read_text()).get("type")
    if kind is None and preset is not None and Path(preset).is_file():
        kind = ((yaml.safe_load(Path(preset).read_text()) or {}).get("policy") or {}).get("type")
    return kind


def build_argv(argv: Sequence[str]) -> list[str]:
    """`--orbit.*` rewritten and validated, the dataset checked, and the offline defaults added.

    A TD-MPC run's orbit settings are taken off the command line into `TDMPC_ORBIT` (its config
    has no orbit group, so its checkpoint stays a plain `tdmpc` one) and its hub push defaults
    to off, as orbit_wm's does.
    """
    args = rewrite_orbit_args(argv)
    resuming = flag_value(args, "resume") in ("true", "True", "1")
    tdmpc = policy_type(args) == "tdmpc"
    orbit = None if resuming else orbit_config_from_args(args, TDMPCOrbitConfig if tdmpc else OrbitConfig)
    fps = check_dataset_args(args)
    TDMPC_ORBIT.clear()
    if tdmpc:
        fps = None  # TD-MPC's config has no fps field
        if any(a.startswith(ORBIT_PREFIX) for a in args):  # a stock TD-MPC run keeps its flags
            args = [a for a in args if not a.startswith(ORBIT_PREFIX)]
            TDMPC_ORBIT.append(orbit)
            if not resuming and not has_flag(args, "policy.push_to_hub"):
                args.append("--policy.push_to_hub=false")
    return default_args(args, fps)


def reads_no_frames(policy_cfg, camera_keys: Sequence[str] = ()) -> bool:
    """True for a policy that reads no camera frame during training: an orbit_wm config whose
    encoder reads none, or a TD-MPC on a dataset without camera features.

    A TD-MPC config names its image features only once `make_policy` has read the dataset, which
    is after the datasets are built; until then the dataset's `camera_keys` decide, since stock
    TD-MPC reads the dataset's camera whenever it has one.
    """
    from lerobot.policies.tdmpc.configuration_tdmpc import TDMPCConfig

    if isinstance(policy_cfg, TDMPCConfig):
        return not (policy_cfg.image_features if policy_cfg.input_features else camera_keys)
    return isinstance(policy_cfg, OrbitWMConfig) and not policy_cfg.reads_frames


def install_tdmpc_orbit() -> None:
    """Wrap `lerobot-train`'s `make_policy` so a TD-MPC trains with Eq. (repair) (idempotent).

    The wrapper reads `TDMPC_ORBIT` when the policy is made: with no orbit settings (a stock
    TD-MPC run, or any other policy) it returns LeRobot's policy untouched.
    """
    import lerobot.scripts.lerobot_train as lerobot_train

    if getattr(lerobot_train.make_policy, "orbit_original", None) is not None:
        return
    original = lerobot_train.make_policy

    def make_policy(cfg, ds_meta=None, **kwargs):
        from lerobot.policies.tdmpc.configuration_tdmpc import TDMPCConfig

        policy = original(cfg=cfg, ds_meta=ds_meta, **kwargs)
        if not TDMPC_ORBIT or not isinstance(cfg, TDMPCConfig):
            return policy
        orbit = TDMPC_ORBIT[0]
        saved = read_sidecar(cfg.pretrained_path) if cfg.pretrained_path else None
        band = VIEW_BAND
        if saved is not None:  # resuming: the statistics and input bands the run started with
            means, stds, band = saved["view_mean"], saved["view_std"], saved.get("view_band", 0.0)
        else:
            means, stds = window_view_statistics(ds_meta.root, ds_meta.repo_id, cfg.horizon, orbit)
        attach(policy, orbit, ds_meta.stats, means, stds, band)
        logging.getLogger(__name__).info(
            "TD-MPC trains with Eq. (repair): views %s, mode %s, lambda %s, disagreement %s, "
            "counterfactual supervision %s",
            orbit.views,
            orbit.mode,
            orbit.lambda_,
            orbit.disagreement,
            f"{orbit.counterfactual} (weight {orbit.counterfactual_weight})"
            if orbit.counterfactual
            else "off",
        )
        return policy

    make_policy.orbit_original = original
    lerobot_train.make_policy = make_policy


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

        info = None if cfg.dataset.root is None else Path(cfg.dataset.root) / "meta" / "info.json"
        if info is not None and info.is_file():
            features = json.loads(info.read_text()).get("features", {})
            cameras = [k for k, f in features.items() if f.get("dtype") in ("video", "image")]
            check_dataset_files(Path(cfg.dataset.root), videos=not reads_no_frames(cfg.policy, cameras))
        dataset, eval_dataset = original(cfg)
        if not reads_no_frames(cfg.policy, dataset.meta.camera_keys):
            return dataset, eval_dataset
        logging.getLogger(__name__).info(
            "%s reads no frame: serving the dataset from its columns", cfg.policy.type
        )
        wrap = ColumnWindowDataset
        return wrap(dataset), None if eval_dataset is None else wrap(eval_dataset)

    make_train_eval_datasets.orbit_column_reader = True
    lerobot_train.make_train_eval_datasets = make_train_eval_datasets


def install_array_sampler() -> None:
    """Make `lerobot-train` draw its batches' indices with `ArrayEpisodeAwareSampler` (idempotent):
    the same indices in the same order, a tenth of the step faster."""
    import lerobot.scripts.lerobot_train as lerobot_train

    lerobot_train.EpisodeAwareSampler = ArrayEpisodeAwareSampler


TRAIN_LOOP = "lerobot-train"  # the loop's name in `core.steps.LOOPS`
STEP_TIMES = "step_times.json"


def install_step_timer() -> None:
    """Time each step of `lerobot-train`'s loop, from the end of one `update_policy` to the end of
    the next (the next batch's loading included), the first from its own start (idempotent)."""
    import lerobot.scripts.lerobot_train as lerobot_train

    original = lerobot_train.update_policy
    if getattr(original, "orbit_step_timer", False):
        return
    timer, started = step_timer(TRAIN_LOOP), []

    def update_policy(*args, **kwargs):
        if not started:  # the first step is timed from its own start, not from the set-up
            timer.restart()
            started.append(True)
        out = original(*args, **kwargs)
        timer.lap()
        return out

    update_policy.orbit_step_timer = True
    lerobot_train.update_policy = update_policy


def update_last_checkpoint(checkpoint_dir: Path) -> Path:
    """Point `<checkpoints>/last` at `checkpoint_dir` in one rename.

    LeRobot's own version removes the old link, then makes the new one: a run killed between the
    two is left with no `last`, and `--resume=true` has nothing to resume from. Here the new link
    is made under a temporary name beside it and renamed over the old one (atomic on POSIX).
    """
    from lerobot.utils.constants import LAST_CHECKPOINT_LINK

    checkpoint_dir = Path(checkpoint_dir)
    link = checkpoint_dir.parent / LAST_CHECKPOINT_LINK
    temporary = checkpoint_dir.parent / f".last.{os.getpid()}.tmp"
    if temporary.is_symlink() or temporary.exists():
        temporary.unlink()
    temporary.symlink_to(checkpoint_dir.relative_to(checkpoint_dir.parent))
    os.replace(temporary, link)
    return link


def install_atomic_last_link() -> None:
    """Make `lerobot-train` move `checkpoints/last` with `update_last_checkpoint` (idempotent)."""
    import lerobot.scripts.lerobot_train as lerobot_train

    lerobot_train.update_last_checkpoint = update_last_checkpoint


def write_step_times(output_dir: str | None) -> None:
    """`<output_dir>/step_times.json`: the loop's steps, median and slowest (nothing without steps)."""
    times = LOOPS.get(TRAIN_LOOP)
    if output_dir and times and Path(output_dir).is_dir():
        atomic_write_json(Path(output_dir) / STEP_TIMES, summary(times))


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
        if TDMPC_ORBIT:
            install_tdmpc_orbit()
    if policy_type(args) == "orbit_wm" or TDMPC_ORBIT:  # a stock TD-MPC run is left as it is
        install_column_reader()
        install_array_sampler()
        install_step_timer()
        install_atomic_last_link()
        atexit.register(write_step_times, flag_value(args, "output_dir"))
