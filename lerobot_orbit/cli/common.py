"""Shared CLI plumbing: draccus parsing, logging, seeding, wandb defaults, results metadata and
writing, the encode step with its progress bar."""

import json
import logging
import os
import platform
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TypeVar

import draccus
import numpy as np
import torch

from lerobot_orbit.core.console import quiet_cli_noise
from lerobot_orbit.core.errors import debug_enabled
from lerobot_orbit.core.io import atomic_write, atomic_write_json
from lerobot_orbit.latents.encode import encode_dataset

T = TypeVar("T")


@dataclass
class DatasetArgs:
    """`--dataset.*` of the project's CLIs (lerobot-orbit-train takes LeRobot's own group)."""

    # Hub id (users with the hub) or the id of a local dataset under --dataset.root.
    repo_id: str = "local/pusht_orbit"
    root: str | None = None


def parse[T](config_class: type[T], argv: Sequence[str] | None = None) -> T:
    """Parse `--field=value` flags into `config_class` with draccus; exit with the message on error."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = draccus.argparsing.ArgumentParser(config_class=config_class)
        drop_repeated_options(parser.parser)
        cfg = parser.parse_args(args)
    except (draccus.utils.DecodingError, ValueError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from e
    return cfg


def drop_repeated_options(parser) -> None:
    """draccus 0.11 registers a group's config-file option (`--<group> str`, "Config file for
    <group>") twice: the parser keeps the second, its help section lists both. Keep in the help
    only the copy the parser uses, so `--help` lists each option once."""
    live = {id(a) for a in parser._actions}
    for group in parser._action_groups:
        group._group_actions[:] = [a for a in group._group_actions if id(a) in live or not a.option_strings]


USER_ERRORS = (FileNotFoundError, FileExistsError, RuntimeError, KeyError, ValueError)


def run_or_exit(run, cfg):
    """`run(cfg)`, turning the errors bad input raises into one `error: ...` line and exit status 1.

    The traceback goes to the log at DEBUG level; `LEROBOT_ORBIT_DEBUG=1` re-raises it instead.
    """

    try:
        return run(cfg)
    except USER_ERRORS as e:
        if debug_enabled():
            raise
        logging.getLogger("lerobot_orbit").debug("traceback of the error below", exc_info=True)
        message = e.args[0] if isinstance(e, KeyError) and e.args else e
        raise SystemExit(f"error: {message}") from e


def setup_logging(level: int = logging.INFO) -> None:
    """LeRobot's `init_logging` (its console format), with known library noise condensed."""
    from lerobot.utils.utils import init_logging

    quiet_cli_noise()
    init_logging(console_level=logging.getLevelName(level))


def seed_everything(seed: int) -> None:
    """The one seeding call of an entry point: LeRobot's `set_seed` (python, numpy, torch, CUDA)."""
    from lerobot.utils.random_utils import set_seed

    set_seed(seed)


def run_metadata(device: str) -> dict:
    """Device and library versions recorded in every results.json."""
    import lerobot
    import transformers

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return {
        "device": device if device != "cpu" else f"cpu ({cpu}, {torch.get_num_threads()} threads)",
        "versions": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "lerobot": lerobot.__version__,
            "transformers": transformers.__version__,
            "numpy": np.__version__,
        },
    }


def config_record(cfg) -> dict:
    """A CLI config as JSON-ready data (paths and enums as strings), for results.json."""
    return json.loads(json.dumps(asdict(cfg), default=str))


def dataset_record(args: DatasetArgs, dataset) -> dict:
    """Where a run's data came from: the folder (or hub id), its frames and episodes."""
    return {
        "dataset": str(args.root or args.repo_id),
        "frames": dataset.num_frames,
        "episodes": dataset.num_episodes,
    }


def write_results(out_dir, results: dict, report: str) -> None:
    """results.json and report.md in `out_dir`, each written atomically."""

    out = Path(out_dir)
    atomic_write_json(out / "results.json", results)
    atomic_write(out / "report.md", lambda f: f.write(report), mode="w")


def encode_with_progress(dataset, encoder, cache_dir):
    """The dataset's latent cache (built or reused), with a progress bar over its frames."""
    from tqdm import tqdm

    with tqdm(total=dataset.num_frames, desc="encode", unit="frame", leave=False) as bar:
        cache, _ = encode_dataset(dataset, encoder, cache_dir, progress=bar.update)
    return cache


@dataclass
class WandbArgs:
    """wandb logging; offline by default (runs land in <output_dir>/wandb, sync them later with
    `wandb sync <output_dir>/wandb/offline-run-*`, or pass --wandb.mode=online)."""

    enable: bool = True
    mode: str = "offline"
    project: str = "lerobot-orbit"
    entity: str | None = None
    # Sample the machine's CPU, memory and disk into each run (wandb's system metrics); off, since
    # the sampling runs beside the work for as long as the run is open.
    system_metrics: bool = False


def wandb_cell(
    args: WandbArgs, out_dir, group: str, name: str, config: dict, metrics: dict, images: dict | None = None
) -> None:
    """Log one grid cell as its own wandb run (offline unless asked otherwise)."""
    if not args.enable:
        return

    import wandb

    os.environ.setdefault("WANDB_SILENT", "true")
    run = wandb.init(
        project=args.project,
        entity=args.entity,
        mode=args.mode,
        dir=str(out_dir),
        group=group,
        name=name,
        config=config,
        reinit="create_new",
        settings=wandb.Settings(console="off", x_disable_stats=not args.system_metrics),
    )
    run.log({k: v for k, v in flatten(metrics).items()})
    for key, path in (images or {}).items():
        run.log({key: wandb.Image(str(path))})
    run.finish()


def flatten(d: dict, prefix: str = "") -> dict:
    """LeRobot's `flatten_dict` ("a/b" keys), lists first spread into "key/0", "key/1", ..."""
    from lerobot.utils.utils import flatten_dict

    def spread(v):
        if isinstance(v, dict):
            return {k: spread(x) for k, x in v.items()}
        if isinstance(v, list):
            return {str(i): spread(x) for i, x in enumerate(v)}
        return v

    return flatten_dict(spread(d), parent_key=prefix.rstrip("/"))
