"""Render and compare (envs/pusht/refine.py): the block's pose read off gym-pusht's own frames."""

import numpy as np
import pytest
import torch
from conftest import save_tiny_resnet
from safetensors.torch import save_file

from lerobot_orbit.envs.pusht.refine import PoseRefiner, keypoints_of
from lerobot_orbit.envs.pusht.sim import ScriptedPusher, agent_xy, block_pose, keypoints, make_env
from lerobot_orbit.latents.encoders import PRETRAIN_HEADS, EncoderConfig, make_encoder


def simulator_frames(steps: int = 60, seed: int = 5):
    """gym-pusht's own 96 px frames of a scripted push, with the agent and the block's true pose."""
    env = make_env("pixels_agent_pos", 96)
    obs, _ = env.reset(seed=seed)
    pusher = ScriptedPusher(np.random.default_rng(seed))
    out = []
    for _ in range(steps):
        out.append((obs["pixels"].copy(), agent_xy(env).astype(np.float64), block_pose(env)))
        obs, *_ = env.step(pusher(env))
    env.close()
    return out


def keypoint_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm((a - b).reshape(8, 2), axis=1).mean())


def test_keypoints_of_a_pose_are_the_simulators():
    env = make_env("state")
    env.reset(seed=2)
    assert np.allclose(keypoints_of(block_pose(env)), keypoints(env), atol=1e-3)
    env.close()


def test_a_few_pixels_of_error_are_refined_to_under_one_on_the_simulators_frames():
    rng = np.random.default_rng(0)
    refiner = PoseRefiner(96)
    before, after = [], []
    for frame, agent, pose in simulator_frames()[::6]:
        truth = keypoints_of(pose)
        first = pose + rng.normal(0.0, [3.0, 3.0, 0.03])
        refined = keypoints_of(refiner(frame, agent, first))
        before.append(keypoint_error(keypoints_of(first), truth))
        after.append(keypoint_error(refined, truth))
    # the reading it starts from is as far off as the pose head's (about 4 px); drawn at 96 px a
    # pose is pinned down to about half a pixel
    assert np.mean(before) > 3.0, before
    assert np.mean(after) < 1.0 and max(after) < 2.5, after
    assert refiner.renders < 80 * len(refiner.starts) * len(after)  # about 60 frames a search


def test_the_fixed_goals_frame_is_read_to_a_fraction_of_a_pixel():
    """The goal frame (the block at gym-pusht's goal pose) from a reading off in position and
    angle together, as the pose head read it (3.3 px): a search that turned the block about its
    body origin stalled there, since each single move made the match worse."""
    from lerobot_orbit.envs.pusht.sim import GOAL_POSE, goal_frames

    frames = goal_frames(GOAL_POSE, torch.zeros(1, 2))
    frame = (frames["observation.image"][0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    agent = frames["observation.state"][0].double().numpy()
    truth = np.asarray(GOAL_POSE, dtype=np.float64)
    first = truth + np.array([2.66, 2.18, 0.0506])
    assert keypoint_error(keypoints_of(first), keypoints_of(truth)) > 3.0
    assert keypoint_error(keypoints_of(PoseRefiner(96)(frame, agent, first)), keypoints_of(truth)) < 0.5


def test_a_frame_of_another_size_is_refused():
    refiner = PoseRefiner(96)
    with pytest.raises(ValueError, match="96 x 96"):
        refiner(np.zeros((64, 64, 3), np.uint8), (100.0, 100.0), (256.0, 256.0, 0.0))


def test_the_pose_encoder_hands_the_refined_keypoints_to_the_planner(tmp_path):
    from lerobot_orbit.latents.encoders import POSE_CENTER, POSE_SCALE

    frame, agent, pose = simulator_frames(20)[-1]
    truth = keypoints_of(pose)
    # a head that reads this block 4 px right and 3 px down of where it is, whatever the frame
    folder = save_tiny_resnet(tmp_path / "encoder")
    off = truth + np.tile([4.0, 3.0], 8)
    bias = torch.from_numpy((off - POSE_CENTER) / POSE_SCALE).float()
    save_file({"pose_head.weight": torch.zeros(16, 32), "pose_head.bias": bias}, folder / PRETRAIN_HEADS)
    batch = {
        "observation.image": torch.from_numpy(frame).permute(2, 0, 1)[None].float() / 255.0,
        "observation.state": torch.from_numpy(agent)[None].float(),
    }
    plain = make_encoder(EncoderConfig(name="pose", name_or_path=str(folder)))
    refined = make_encoder(EncoderConfig(name="pose", name_or_path=str(folder), refine=True))
    start = plain(batch)[0, :16].double().numpy() * plain.SCALE + plain.CENTER
    read = refined(batch)[0, :16].double().numpy() * plain.SCALE + plain.CENTER
    assert keypoint_error(start, truth) == pytest.approx(5.0, abs=1e-3)
    assert keypoint_error(read, truth) < 1.0
    assert np.allclose(read, PoseRefiner(96).keypoints(frame, agent, start), atol=1e-3)
    assert refined.fingerprint() != plain.fingerprint()


def test_refine_is_refused_for_an_encoder_without_a_pose_head():
    with pytest.raises(ValueError, match="refine=true refines the pose encoder"):
        EncoderConfig(name="resnet", refine=True).validate()


def test_an_episodes_readings_track_the_block_so_a_still_block_reads_still(tmp_path):
    """`observe` starts each row's search from its last refined pose where that matches better:
    two frames of a block that has not moved read the same pose (zero velocity), where two
    independent searches from different head readings land a fraction of a pixel apart."""
    frames = simulator_frames(12)
    still = [(a, b) for a, b in zip(frames, frames[1:], strict=False) if np.allclose(a[2], b[2], atol=1e-9)]
    assert len(still) >= 3, "the scripted push should start with the block at rest"
    folder = save_tiny_resnet(tmp_path / "encoder")
    torch.manual_seed(0)  # a head whose reading moves with the frame (the agent moves)
    save_file(
        {"pose_head.weight": 0.05 * torch.randn(16, 32), "pose_head.bias": torch.zeros(16)},
        folder / PRETRAIN_HEADS,
    )
    encoder = make_encoder(EncoderConfig(name="pose", name_or_path=str(folder), refine=True))

    def batch(sample):
        frame, agent, _ = sample
        return {
            "observation.image": torch.from_numpy(frame).permute(2, 0, 1)[None].float() / 255.0,
            "observation.state": torch.from_numpy(agent)[None].float(),
        }

    # a head reading near the block: its bias puts it 3 px off the true pose of the first frame
    from lerobot_orbit.latents.encoders import POSE_CENTER, POSE_SCALE

    off = keypoints_of(still[0][0][2]) + np.tile([3.0, -2.0], 8)
    state = encoder.head.state_dict()
    state["bias"] = torch.from_numpy((off - POSE_CENTER) / POSE_SCALE).float()
    encoder.head.load_state_dict(state)
    alone = [encoder(batch(b))[0, :16] for _, b in still]
    encoder.reset_stream()
    streamed = [encoder.observe(batch(a))[0, :16] for a, _ in still[:1]]
    streamed += [encoder.observe(batch(b))[0, :16] for _, b in still]
    velocity = [
        float((y - x).abs().max() * encoder.SCALE) for x, y in zip(streamed, streamed[1:], strict=False)
    ]
    independent = [float((y - x).abs().max() * encoder.SCALE) for x, y in zip(alone, alone[1:], strict=False)]
    assert max(velocity) == 0.0, velocity
    assert max(independent) > 0.05, independent  # without tracking the still block would drift
    encoder.reset_stream()  # a new episode reads its first frame as `forward` does
    assert torch.equal(encoder.observe(batch(still[-1][1])), encoder(batch(still[-1][1])))
