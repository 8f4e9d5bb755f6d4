"""A keypoint-trained checkpoint made to read the camera (policies/orbit_wm/camera.py)."""

import json

import pytest
import torch
from conftest import run_cli, save_tiny_resnet
from safetensors.torch import save_file

from lerobot_orbit.core.errors import OrbitInputError
from lerobot_orbit.latents.encoders import PRETRAIN_HEADS
from lerobot_orbit.policies.orbit_wm.camera import read_camera
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint


@pytest.fixture(scope="module")
def pose_encoder(tmp_path_factory):
    """A random pose encoder, saved as lerobot-orbit-pretrain --train.objective=pose saves one."""
    out = save_tiny_resnet(tmp_path_factory.mktemp("pose") / "encoder")
    head = {"pose_head.weight": torch.randn(16, 32) * 0.01, "pose_head.bias": torch.zeros(16)}
    save_file(head, out / PRETRAIN_HEADS)
    return out


@pytest.fixture(scope="module")
def keypoint_checkpoint(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("kp") / "run"
    run_cli(
        "lerobot-orbit-train",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        f"--output_dir={out}",
        "--steps=2",
        "--batch_size=16",
        "--save_freq=2",
        "--policy.predictor.hidden_dim=32",
    )
    return out / "checkpoints" / "last" / "pretrained_model"


@pytest.mark.slow
def test_keypoint_checkpoint_reads_the_camera_with_its_weights_unchanged(
    keypoint_checkpoint, pose_encoder, tmp_path
):
    out = read_camera(keypoint_checkpoint, pose_encoder, tmp_path / "camera")
    policy, state_model = load_orbit_checkpoint(out), load_orbit_checkpoint(keypoint_checkpoint)
    assert set(policy.config.input_features) == {"observation.image", "observation.state"}
    assert policy.config.encoder.name == "pose" and policy.encoder.input_keys[0] == "observation.image"
    assert policy.config.encoder.refine and policy.encoder.refine  # render and compare, by default
    for (name, a), (_, b) in zip(policy.state_dict().items(), state_model.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    pre = json.loads((out / "policy_preprocessor.json").read_text())
    assert "observation.environment_state" not in json.dumps(pre)
    batch = {
        "observation.image": torch.rand(1, 3, 96, 96),
        "observation.state": torch.tensor([[200.0, 300.0]]),
    }
    action = policy.select_action(batch)
    assert action.shape == (1, 2) and torch.isfinite(action).all()
    with pytest.raises(FileExistsError, match="--overwrite"):
        read_camera(keypoint_checkpoint, pose_encoder, out)
    with pytest.raises(OrbitInputError, match="only a model trained on the keypoint encoder"):
        read_camera(out, pose_encoder, tmp_path / "again")
    assert not (tmp_path / "again").exists()
