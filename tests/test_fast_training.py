"""The frame-free training path: column reader, episode-aware anchors, stock `lerobot-train --orbit.*`."""

import subprocess
import sys

import numpy as np
import pytest
import torch
from accelerate.utils import send_to_device
from conftest import REPO, run_cli
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.sampler import EpisodeAwareSampler

from lerobot_orbit.datasets.reading import open_dataset
from lerobot_orbit.datasets.windows import ColumnWindowDataset
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig


def windowed(root, config=None):
    config = config or OrbitWMConfig(device="cpu")
    meta = open_dataset("local/pusht_tiny", root).meta
    return open_dataset("local/pusht_tiny", root, delta_timestamps=resolve_delta_timestamps(config, meta))


def test_column_reader_matches_lerobot_items(tiny_dataset):
    ds = windowed(tiny_dataset)
    fast = ColumnWindowDataset(ds)
    rows = [0, 5, 99, 100, 400, len(ds) - 1]  # episode starts, ends and the last frame (padding)
    for row, got in zip(rows, fast.__getitems__(rows), strict=True):
        want = ds[row]
        for key, value in got.items():
            if key == "task":
                assert value == want[key]
                continue
            torch.testing.assert_close(value, want[key], msg=f"{key} at row {row}")
        frames = {k for c in ds.meta.camera_keys for k in (c, f"{c}_is_pad")}
        missing = set(want) - set(got) - frames
        assert not missing, missing
        assert "observation.image" not in got
    batch = fast.get_batch(torch.as_tensor(rows))
    assert batch["task"] == [ds[row]["task"] for row in rows]
    # accelerate's device move hands the strings back as they are, not walked one by one
    assert send_to_device(batch, "cpu")["task"] is batch["task"]


@pytest.mark.slow
def test_sampler_anchors_all_have_their_future_frame(tiny_dataset):
    config = OrbitWMConfig(device="cpu")
    ds = windowed(tiny_dataset, config)
    sampler = EpisodeAwareSampler(
        ds.meta.episodes["dataset_from_index"],
        ds.meta.episodes["dataset_to_index"],
        drop_n_last_frames=config.drop_n_last_frames,
        shuffle=True,
    )
    anchors = np.array(list(iter(sampler)))
    fast = ColumnWindowDataset(ds)
    batch = fast.get_batch(torch.as_tensor(anchors))
    assert not batch["observation.environment_state_is_pad"].any()
    assert not batch["action_is_pad"].any()
    # Every frame that has its future inside the episode is an anchor: nothing valid is dropped.
    ep = fast.columns["episode_index"].numpy()
    last = np.array([ds.meta.episodes["dataset_to_index"][e] - 1 for e in ep])
    valid = np.flatnonzero(np.arange(len(ep)) + config.horizon_steps <= last)
    assert sorted(anchors.tolist()) == valid.tolist()


@pytest.fixture(scope="module")
def video_dataset(tmp_path_factory):
    from lerobot_orbit.envs.pusht.collect import collect

    root = tmp_path_factory.mktemp("video") / "pusht_video"
    collect("local/pusht_video", root, num_episodes=2, seed=3, min_steps=60, max_steps=60, use_videos=True)
    return root


COUNT_DECODES = """
import sys
import lerobot.datasets.dataset_reader as reader
calls = []
original = reader.decode_video_frames
def counted(*args, **kwargs):
    calls.append(1)
    return original(*args, **kwargs)
reader.decode_video_frames = counted
from lerobot_orbit.cli.train import main
try:
    main(sys.argv[1:])
finally:
    print(f"DECODE_CALLS={len(calls)}")
"""


@pytest.mark.slow
def test_training_on_a_video_dataset_decodes_no_frame(video_dataset, tmp_path):
    args = [
        "--dataset.repo_id=local/pusht_video",
        f"--dataset.root={video_dataset}",
        f"--output_dir={tmp_path / 'run'}",
        "--steps=4",
        "--batch_size=16",
        "--policy.device=cpu",
        "--policy.predictor.hidden_dim=32",
        "--policy.horizon_s=2.0",
        "--save_freq=4",
        "--log_freq=1",
    ]
    proc = subprocess.run(
        [sys.executable, "-c", COUNT_DECODES, *args], capture_output=True, text=True, cwd=REPO, timeout=300
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-3000:]
    assert "DECODE_CALLS=0" in log, log[-2000:]
    assert "valid_fraction:1.000" in log or "valid_fraction:1.0" in log, log[-2000:]
    assert (tmp_path / "run" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()


@pytest.mark.slow
def test_stock_lerobot_train_takes_orbit_flags(tiny_dataset, tmp_path):
    proc = run_cli(
        "lerobot-train",
        "--orbit.lambda=4",
        "--orbit.mode=repaired",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        f"--output_dir={tmp_path / 'run'}",
        "--steps=3",
        "--batch_size=16",
        "--policy.device=cpu",
        "--policy.predictor.hidden_dim=32",
        "--save_freq=3",
    )
    assert "End of training" in proc.stdout + proc.stderr
    from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy

    policy = OrbitWMPolicy.from_pretrained(
        str(tmp_path / "run" / "checkpoints" / "last" / "pretrained_model")
    )
    assert policy.config.orbit.lambda_ == 4.0 and policy.config.type == "orbit_wm"


def test_hook_leaves_other_lerobot_clis_alone(monkeypatch):
    from lerobot_orbit.integration import hook_stock_lerobot_train

    argv = ["/venv/bin/lerobot-eval", "--orbit.lambda=4", "--policy.path=x"]
    monkeypatch.setattr(sys, "argv", list(argv))
    hook_stock_lerobot_train()
    assert sys.argv == argv
    monkeypatch.setattr(sys, "argv", ["/venv/bin/lerobot-train", "--orbit.lambda=4"])
    hook_stock_lerobot_train()
    assert "--policy.orbit.lambda_=4" in sys.argv and "--policy.type=orbit_wm" in sys.argv


@pytest.mark.slow
def test_import_lerobot_orbit_registers_steps_and_policy():
    code = (
        "import lerobot_orbit\n"
        "from lerobot.processor.pipeline import ProcessorStepRegistry\n"
        "from lerobot.configs import PreTrainedConfig\n"
        "print(ProcessorStepRegistry.get('orbit_action_views').__name__,"
        " PreTrainedConfig.get_choice_class('orbit_wm').__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["OrbitActionViewsStep", "OrbitWMConfig"], out.stderr[-2000:]
