"""The camera registered to the simulator's before the block is read (envs/pusht/register.py)."""

import cv2
import numpy as np
import pytest
import torch
from conftest import save_tiny_resnet
from safetensors.torch import save_file
from test_refine import keypoint_error, simulator_frames

from lerobot_orbit.envs.pusht.perturb import CameraPerturbation, perturb
from lerobot_orbit.envs.pusht.refine import keypoints_of
from lerobot_orbit.envs.pusht.register import CameraRegistration, fit_light
from lerobot_orbit.envs.pusht.render import FrameRenderer
from lerobot_orbit.latents.encoders import PRETRAIN_HEADS, EncoderConfig, make_encoder


@pytest.fixture(scope="module")
def scene():
    frames = simulator_frames(30, seed=3)
    renderer = FrameRenderer(96)
    yield frames, renderer
    renderer.close()


def camera_warp(p: CameraPerturbation) -> np.ndarray:
    m = cv2.getRotationMatrix2D((47.5, 47.5), p.rotate_deg, p.scale)
    m[:, 2] += (p.shift_x, p.shift_y)
    return m


def corner_error(found: np.ndarray, truth: np.ndarray) -> float:
    corners = np.array([[0, 0, 1], [96, 0, 1], [0, 96, 1], [96, 96, 1]], float)
    return float(np.abs(corners @ found.T - corners @ truth.T).max())


@pytest.mark.parametrize(
    "fields", [{"shift_x": 2.0}, {"shift_x": -1.0, "shift_y": 3.0}, {"rotate_deg": 1.5}, {"scale": 1.02}]
)
def test_a_moved_camera_is_found_against_the_scenes_drawing(scene, fields):
    frames, renderer = scene
    registration = CameraRegistration(renderer)
    p = CameraPerturbation(**fields)
    for frame, agent, pose in frames[::10]:
        seen = perturb(frame, p, np.random.default_rng(0))
        _, first = registration(seen, agent)  # no block drawn: a shift only
        _, warp = registration(seen, agent, pose, first)  # the block drawn: the whole warp
        assert corner_error(warp, camera_warp(p)) < 0.4, (fields, warp)
        if not (p.rotate_deg or p.scale != 1.0):
            assert corner_error(first, camera_warp(p)) < 0.5, (fields, first)


def test_the_simulators_own_frame_comes_back_unchanged(scene):
    frames, renderer = scene
    registration = CameraRegistration(renderer)
    for frame, agent, pose in frames[::10]:
        _, first = registration(frame, agent)  # the block missing from the drawing biases a shift
        assert corner_error(first, np.eye(2, 3)) < 0.4
        out, warp = registration(frame, agent, pose, first)
        assert np.array_equal(warp, np.eye(2, 3))
        assert np.array_equal(out, frame)


@pytest.mark.parametrize(
    "fields",
    [
        {"brightness": 40.0},
        {"brightness": -40.0},
        {"contrast": 0.6},
        {"contrast": 1.4},
        {"cast": [0.0, -25.0, -25.0]},
        {"cast": [30.0, 0.0, 0.0]},
    ],
)
def test_the_light_is_undone_per_channel(scene, fields):
    frames, renderer = scene
    registration = CameraRegistration(renderer, geometry=False)
    p = CameraPerturbation(**fields)
    for frame, agent, pose in frames[::10]:
        seen = perturb(frame, p, np.random.default_rng(0))
        out, _ = registration(seen, agent, pose)
        before = np.abs(seen.astype(int) - frame).mean()
        after = np.abs(out.astype(int) - frame).mean()
        assert after < 1.0 and after < before / 3, (fields, before, after)


def test_the_light_fit_is_not_pulled_by_what_the_drawing_lacks():
    """The light of a drawing seen whole, and one with a block the drawing lacks over a twentieth
    of it (Huber's weights let it pull the gain a little; the offsets' fit alone, none)."""
    drawn = np.full((48, 48, 3), 200.0, np.float32)
    drawn[:, 24:] = 100.0
    drawn[10:20, 5:15] = 150.0
    eye = np.eye(2, 3, dtype=np.float32)
    gain, offset = fit_light(0.8 * drawn + 30.0, drawn, eye)
    assert gain == pytest.approx(0.8, abs=0.005) and np.allclose(offset, 30.0, atol=0.5), (gain, offset)
    seen = 0.8 * drawn + 30.0
    seen[5:15, 28:38] = 10.0  # the block, over the darker level, not drawn
    gain, offset = fit_light(seen, drawn, eye)
    assert gain == pytest.approx(0.8, abs=0.04) and np.allclose(offset, 30.0, atol=6.0), (gain, offset)
    gain, offset = fit_light(drawn + 25.0, drawn, eye)  # a brightness: offsets only
    assert gain == pytest.approx(1.0, abs=1e-3) and np.allclose(offset, 25.0, atol=0.1), (gain, offset)


def test_the_pose_encoder_reads_the_block_through_a_moved_camera_in_another_light(tmp_path, scene):
    frames, _ = scene
    frame, agent, pose = frames[-1]
    truth = keypoints_of(pose)
    from lerobot_orbit.latents.encoders import POSE_CENTER, POSE_SCALE

    # a head that reads the block 3 px right and 2 px up of where it is, whatever the frame
    folder = save_tiny_resnet(tmp_path / "encoder")
    bias = torch.from_numpy((truth + np.tile([3.0, -2.0], 8) - POSE_CENTER) / POSE_SCALE).float()
    save_file({"pose_head.weight": torch.zeros(16, 32), "pose_head.bias": bias}, folder / PRETRAIN_HEADS)
    seen = perturb(frame, CameraPerturbation(shift_x=2.0, shift_y=1.0, brightness=-30.0), None)
    batch = {
        "observation.image": torch.from_numpy(seen).permute(2, 0, 1)[None].float() / 255.0,
        "observation.state": torch.from_numpy(agent)[None].float(),
    }
    read = {}
    for register in ("none", "both"):
        cfg = EncoderConfig(name="pose", name_or_path=str(folder), refine=True, register=register)
        encoder = make_encoder(cfg)
        read[register] = keypoint_error(encoder(batch)[0, :16].double().numpy() * 128.0 + 256.0, truth)
    # the camera moved by 2 frame pixels right and 1 down: about 11 px of the workspace
    assert read["none"] > 5.0 and read["both"] < 1.0, read


def test_register_needs_the_refiner_and_a_known_lever():
    with pytest.raises(ValueError, match="needs --encoder.refine=true"):
        EncoderConfig(name="pose", register="both").validate()
    with pytest.raises(ValueError, match="Unknown --encoder.register"):
        EncoderConfig(name="pose", refine=True, register="everything").validate()


def test_the_cards_perturbation_table_says_how_each_figure_was_read():
    from lerobot_orbit.bench.card import perturbation_lines

    reading = {"mean_px": 1.0, "p90_px": 0.5, "angle_rad": 0.02}
    loop = {"success": 0.9, "success_ci": [0.84, 0.95], "episodes": 100, "register": "both"}
    results = {
        "clean": {"reading": {"refined": reading, "both": reading}, "abs": loop},
        "shift 1 px": {"reading": {"refined": {**reading, "p90_px": 5.4}, "both": reading}},
    }
    text = "\n".join(perturbation_lines(results))
    assert "| clean | 0.50 | 1.00 | 0.50 | 0.020 | 90.0% [84, 95] (100 registered) |" in text
    assert "| shift 1 px | 5.40 | 1.00 | 0.50 | 0.020 | not run |" in text
    assert "rel success" not in text and "--policy.encoder.register=both" in text
    shipped = {**loop, "register": "as shipped"}  # the benchmark's run of the checkpoint as it is
    as_is = "\n".join(perturbation_lines({"clean": {"reading": {"refined": reading}, "abs": shipped}}))
    assert "| clean | 0.50 | 90.0% [84, 95] (100) |" in as_is
    unregistered = {"clean": {"reading": {"refined": reading}}}
    assert "registered" not in "\n".join(perturbation_lines(unregistered)).replace("not measured", "")
