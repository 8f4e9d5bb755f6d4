"""A damaged file on disk gets one `error:` line that names it, and nothing is written.

Each case damages a copy of a tiny fixture (dataset, latent cache or checkpoint) the way a
crashed copy or a wrong file would, runs a CLI on it as a user would and checks: exit status
non-zero, exactly one `error:` line, no traceback, the damaged file named, and every folder the
command writes to (output, cache) without a new file.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from lerobot_orbit.models.predictor import PredictorConfig


def files_under(*folders: Path) -> set[Path]:
    return {p for f in folders if f.exists() for p in f.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def fixtures(tiny_dataset, tmp_path_factory):
    """Pristine inputs: a frame-free and a video dataset, a keypoint cache, two checkpoints, a tiny ViT."""
    from lerobot.policies.factory import make_policy
    from test_encoders_cache import tiny_ijepa
    from transformers import IJepaModel

    from lerobot_orbit.datasets.reading import open_dataset
    from lerobot_orbit.envs.pusht.collect import collect
    from lerobot_orbit.latents.encode import encode_dataset
    from lerobot_orbit.latents.encoders import KeypointEncoder
    from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig

    base = tmp_path_factory.mktemp("pristine")
    video = base / "video"
    collect("local/video", video, num_episodes=2, seed=3, min_steps=40, max_steps=40, use_videos=True)
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    cache, _ = encode_dataset(ds, KeypointEncoder(), base / "cache")
    small, big = base / "ckpt32", base / "ckpt64"
    make_policy(
        OrbitWMConfig(device="cpu", predictor=PredictorConfig(hidden_dim=32)), ds_meta=ds.meta
    ).save_pretrained(small)
    make_policy(
        OrbitWMConfig(device="cpu", predictor=PredictorConfig(hidden_dim=64)), ds_meta=ds.meta
    ).save_pretrained(big)
    vit = base / "tiny_ijepa"
    IJepaModel(tiny_ijepa()).save_pretrained(vit)
    return {
        "dataset": tiny_dataset,
        "video": video,
        "cache": cache.path,
        "ckpt": small,
        "other": big,
        "vit": vit,
    }


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def garbage(path: Path) -> None:
    path.write_bytes(np.random.default_rng(0).bytes(path.stat().st_size))


def edit_json(path: Path, change) -> None:
    obj = json.loads(path.read_text())
    change(obj)
    path.write_text(json.dumps(obj))


PARQUET = "data/chunk-000/file-000.parquet"
VIDEO = "videos/observation.image/chunk-000/file-000.mp4"
# case: (what is copied, the damaged file inside it, the damage, the command, its extra flags)
CASES = {
    "parquet_truncated": ("dataset", PARQUET, truncate, "lerobot-orbit-encode", []),
    "parquet_garbage": ("dataset", PARQUET, garbage, "lerobot-orbit-train", ["--steps=1"]),
    "video_truncated": ("video", VIDEO, truncate, "lerobot-orbit-encode", ["--encoder.name=ijepa"]),
    "info_not_json": (
        "dataset",
        "meta/info.json",
        lambda p: p.write_text('{"codebase_version": "v3.0", "fps": 1'),
        "lerobot-orbit-ablate",
        ["--budget.n_train=10", "--budget.n_test=32"],
    ),
    "info_without_features": (
        "dataset",
        "meta/info.json",
        lambda p: edit_json(p, lambda o: o.pop("features")),
        "lerobot-orbit-plan-eval",
        ["--protocols=[goal25]", "--episodes=1"],
    ),
    "cache_truncated_after_checksum": (
        "cache",
        "latents.npy",
        truncate,
        "lerobot-orbit-train",
        ["--steps=1"],
    ),
    "config_wrong_type": (
        "ckpt",
        "config.json",
        lambda p: edit_json(p, lambda o: o["predictor"].update(hidden_dim="big")),
        "lerobot-orbit-audit",
        [],
    ),
    "config_unknown_field": (
        "ckpt",
        "config.json",
        lambda p: edit_json(p, lambda o: o.update(bogus_field=1)),
        "lerobot-orbit-plan-eval",
        ["--protocols=[goal25]", "--episodes=1"],
    ),
    "weights_of_another_model": (
        "ckpt",
        "model.safetensors",
        lambda p: shutil.copy(p.parents[1] / "ckpt64" / "model.safetensors", p),
        "lerobot-orbit-plan-eval",
        ["--protocols=[goal25]", "--episodes=1"],
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_damaged_input_gets_one_error_naming_the_file(fixtures, tmp_path, case):
    what, name, damage, command, flags = CASES[case]
    work = {k: tmp_path / "pristine" / Path(v).name for k, v in fixtures.items()}
    work[what].parent.mkdir(parents=True, exist_ok=True)
    (shutil.copytree if Path(fixtures[what]).is_dir() else shutil.copy)(fixtures[what], work[what])
    if what == "ckpt":  # the other model's weights, for the last case
        shutil.copytree(fixtures["other"], work["other"])
    damaged = work[what] / name
    damage(damaged)
    dataset = (
        work["video"] if what == "video" else fixtures["dataset"] if what != "dataset" else work["dataset"]
    )
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = ["--dataset.repo_id=local/damaged", f"--dataset.root={dataset}"]
    if command == "lerobot-orbit-train":
        args += [
            f"--output_dir={out}",
            "--num_workers=0",
            "--batch_size=4",
            "--policy.predictor.hidden_dim=32",
        ]
        if what == "cache":
            args.append(f"--policy.latent_cache={work['cache']}")
    else:
        if command != "lerobot-orbit-plan-eval":
            args.append(f"--cache_dir={cache}")
        if command != "lerobot-orbit-encode":
            args.append(f"--output_dir={out}")
    if command == "lerobot-orbit-audit":
        args.append(f"--policy_path={work['ckpt'] if what == 'ckpt' else fixtures['ckpt']}")
    if command == "lerobot-orbit-plan-eval":
        args.append(f"--checkpoints.model={work['ckpt'] if what == 'ckpt' else fixtures['ckpt']}")
    if flags == ["--encoder.name=ijepa"]:
        flags = [*flags, f"--encoder.name_or_path={fixtures['vit']}", "--encoder.image_size=32"]
    before = files_under(work[what])
    proc = run_cli(command, *args, *flags, check=False, timeout=300)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert proc.returncode != 0, proc.stderr[-2000:]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert str(damaged) in errors[0], errors[0]
    assert not files_under(out, cache), "a damaged input must leave nothing behind"
    assert files_under(work[what]) == before  # nothing written next to the damaged input


@pytest.mark.slow
def test_debug_switch_shows_the_traceback(fixtures, tmp_path):
    """LEROBOT_ORBIT_DEBUG=1 re-raises: the traceback a bug report needs, kept off the default screen."""
    import os
    import subprocess

    from conftest import BIN

    root = tmp_path / "ds"
    shutil.copytree(fixtures["dataset"], root)
    truncate(root / PARQUET)
    cmd = [str(BIN / "lerobot-orbit-encode"), "--dataset.repo_id=local/d", f"--dataset.root={root}"]
    cmd.append(f"--cache_dir={tmp_path / 'cache'}")
    env = {**os.environ, "LEROBOT_ORBIT_DEBUG": "1", "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode != 0
    assert "Traceback" in proc.stderr and "DamagedInputError" in proc.stderr
