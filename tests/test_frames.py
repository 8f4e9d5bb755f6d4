"""The block frame (models/frames.py): a predictor that reads the scene relative to the block."""

import math

import pytest
import torch
from torch.testing import assert_close

from lerobot_orbit.latents.encoders import EncoderConfig, KeypointEncoder
from lerobot_orbit.models.frames import KeypointLayout, as_flat, as_points, block_pose, pose_weights
from lerobot_orbit.models.predictor import OrbitPredictor, PredictorConfig
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig

# The T's keypoints at pose (0, 0, 0): the bar's four corners, then the stem's.
T_LOCAL = torch.tensor(
    [[-60, 0], [60, 0], [60, 30], [-60, 30], [-15, 30], [15, 30], [15, 120], [-15, 120]], dtype=torch.float32
)


def rotation(theta: float) -> torch.Tensor:
    c, s = math.cos(theta), math.sin(theta)
    return torch.tensor([[c, -s], [s, c]])


def velocity_predictor(layout: KeypointLayout | None, walls: bool = False) -> OrbitPredictor:
    """A control-style predictor (velocity in and out, view token) in `layout`'s frame, or the table's."""
    return OrbitPredictor(
        18,
        2,
        5,
        ["abs", "rel"],
        64,
        3,
        space="standardised",
        extra_dim=18,
        predict_extra=True,
        view_token=True,
        frame=layout,
        walls=walls,
    )


def control_predictor(frame: bool, seed: int = 0) -> OrbitPredictor:
    torch.manual_seed(seed)
    m = velocity_predictor(KeypointLayout.of(KeypointEncoder()) if frame else None)
    gen = torch.Generator().manual_seed(1)
    m.set_statistics(
        0.1 * torch.randn(18, generator=gen),
        {"abs": torch.tensor([250.0, 260.0]), "rel": torch.zeros(2)},
        {"abs": torch.tensor([100.0, 90.0]), "rel": torch.tensor([20.0, 25.0])},
        0.3 + torch.rand(18, generator=gen),
    )
    return m.eval()


def scene(theta: float, shift: torch.Tensor):
    """A block, the agent behind it, their velocities and a 5-step push, all turned by `theta`
    about the origin and moved by `shift` (pixels)."""
    turn = rotation(theta)
    block = T_LOCAL @ rotation(0.3).T + torch.tensor([200.0, 240.0])
    points = torch.cat([block, torch.tensor([[150.0, 180.0]])])
    velocity = 3 * torch.randn(9, 2, generator=torch.Generator().manual_seed(2))
    targets = torch.tensor([[160.0, 190.0], [170, 200], [180, 205], [190, 210], [200, 215]])
    return points @ turn.T + shift, velocity @ turn.T, targets @ turn.T + shift


def predict_scene(m: OrbitPredictor, theta: float, shift: torch.Tensor, view: str):
    """The prediction (block and agent (9, 2), velocities (9, 2), pixels) for the turned scene."""
    points, velocity, targets = scene(theta, shift)
    z = ((points.flatten() - 256) / 128 - m.latent_mean) / m.latent_std
    v = velocity.flatten() / 128 / m.latent_std
    window = targets if view == "abs" else targets - points[-1]
    with torch.no_grad():
        out = m(torch.cat([z, v])[None], window[None], view)[0]
    return (m.unembed(out[:18]) * 128 + 256).view(9, 2), (out[18:] * m.latent_std * 128).view(9, 2)


@pytest.mark.parametrize("view", ["abs", "rel"])
def test_block_frame_prediction_turns_and_moves_with_the_scene(view):
    theta, shift = 0.7, torch.tensor([30.0, -20.0])
    turn = rotation(theta)
    block = control_predictor(frame=True)
    points, velocity = predict_scene(block, 0.0, torch.zeros(2), view)
    moved_points, moved_velocity = predict_scene(block, theta, shift, view)
    assert_close(moved_points, points @ turn.T + shift, atol=1e-3, rtol=0)
    assert_close(moved_velocity, velocity @ turn.T, atol=1e-4, rtol=0)
    # The same weights reading table coordinates do not: the test tells the two apart.
    world = control_predictor(frame=False)
    world.net.load_state_dict(block.net.state_dict())
    points, _ = predict_scene(world, 0.0, torch.zeros(2), view)
    moved_points, _ = predict_scene(world, theta, shift, view)
    assert (moved_points - (points @ turn.T + shift)).abs().max() > 1.0


def test_block_frame_views_in_one_pass_match_one_view_at_a_time():
    m = control_predictor(frame=True)
    z, w = torch.randn(4, 36), 100 * torch.randn(2, 4, 5, 2) + 256
    with torch.no_grad():
        both = m.forward_views(z, w, ["abs", "rel"])
        assert_close(both[0], m(z, w[0], "abs"))
        assert_close(both[1], m(z, w[1], "rel"))


def test_block_pose_turns_with_the_block_and_round_trips():
    theta, shift = 1.1, torch.tensor([256.0, 200.0])
    weights = pose_weights(KeypointEncoder.BLOCK_PARTS, len(T_LOCAL))
    origin0, turn0 = block_pose(T_LOCAL.flatten(), weights)
    origin1, turn1 = block_pose((T_LOCAL @ rotation(theta).T + shift).flatten(), weights)
    assert_close(as_flat(origin1[None]), as_flat(origin0[None]) @ rotation(theta).T + shift)
    # At pose 0 the T's axis (stem to bar) points along -y: the frame is the table turned by -pi/2.
    assert_close(turn0, torch.tensor(1j))
    assert_close(turn1, turn0 * torch.tensor(complex(math.cos(-theta), math.sin(-theta))))
    # Into the frame and back is the identity; the frame keeps lengths.
    v = as_points(torch.randn(3, 10))
    assert_close(v * turn1 * turn1.conj(), v)
    assert_close((v * turn1).abs(), v.abs())


def test_block_frame_refuses_what_it_cannot_read():
    layout = KeypointLayout.of(KeypointEncoder())
    with pytest.raises(ValueError, match="latent_space=standardised"):
        OrbitPredictor(18, 2, 5, ["abs", "rel"], 8, 2, frame=layout)
    with pytest.raises(ValueError, match="does not cover"):
        OrbitPredictor(20, 2, 5, ["abs", "rel"], 8, 2, space="standardised", frame=layout)
    with pytest.raises(ValueError, match="windows"):
        OrbitPredictor(18, 2, 5, ["abs", "rel", "chunk_rel"], 8, 2, space="standardised", frame=layout)
    m = OrbitPredictor(18, 2, 5, ["abs", "rel"], 8, 2, space="standardised", frame=layout)
    with pytest.raises(ValueError, match="windows"):
        m.add_view("chunk_rel", torch.zeros(2), torch.ones(2))
    with pytest.raises(ValueError, match="encoder.name=keypoints"):
        KeypointLayout.of(torch.nn.Identity())
    with pytest.raises(ValueError, match="frame"):
        PredictorConfig(frame="table").validate()
    with pytest.raises(ValueError, match="predictor.frame=world"):
        OrbitWMConfig(
            latent_space="standardised",
            predictor=PredictorConfig(frame="block"),
            encoder=EncoderConfig(name="resnet", name_or_path="some/encoder"),
        )


@pytest.mark.parametrize("walls", [False, True])
def test_block_frame_policy_trains_and_round_trips(tiny_dataset, tmp_path, walls):
    from lerobot.policies.factory import make_pre_post_processors
    from test_control import control_policy
    from test_policy import training_batch

    from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy

    predictor = PredictorConfig(hidden_dim=32, frame="block", walls=walls)
    policy = control_policy(tiny_dataset, predictor=predictor)
    assert policy.predictor.frame is not None and policy.predictor.walls == walls
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=None)
    _, batch = training_batch(tiny_dataset, policy.config)
    batch = pre(batch)
    policy.train()
    loss, _ = policy.forward(batch)
    loss.backward()
    assert torch.isfinite(loss) and policy.predictor.net[0].weight.grad.abs().sum() > 0
    policy.eval().save_pretrained(tmp_path)
    loaded = OrbitWMPolicy.from_pretrained(tmp_path).eval()
    assert loaded.config.predictor.frame == "block" and loaded.predictor.walls == walls
    z, _, _ = policy.training_latents(batch)
    for view in ("abs", "rel"):
        window = batch[f"action.{view}"]
        assert_close(loaded.predict(z, window, view), policy.predict(z, window, view))


def test_a_layout_in_another_order_reads_the_same_scene():
    """A latent that keeps the agent first (dims 0-1, then the block's keypoints) predicts what the
    keypoint encoder's order predicts, in its own order."""
    from dataclasses import replace

    same = control_predictor(frame=True)
    layout = replace(same.frame, block_dims=tuple(range(2, 18)), agent_dims=(0, 1))
    moved = velocity_predictor(layout).eval()
    moved.net.load_state_dict(same.net.state_dict())
    order = torch.tensor(layout.order).argsort()  # the encoder's dims in the moved latent's places
    stats = (
        {"abs": same.view_mean[0], "rel": same.view_mean[1]},
        {"abs": same.view_std[0], "rel": same.view_std[1]},
    )
    moved.set_statistics(same.latent_mean[order], *stats, same.latent_std[order])
    z, w = torch.randn(4, 36), 100 * torch.randn(4, 5, 2) + 256
    with torch.no_grad():
        for view in ("abs", "rel"):
            want = same(z, w, view)
            got = moved(torch.cat([z[:, :18][:, order], z[:, 18:][:, order]], -1), w, view)
            assert_close(got[:, :18], want[:, :18][:, order], atol=1e-5, rtol=1e-5)
            assert_close(got[:, 18:], want[:, 18:][:, order], atol=1e-5, rtol=1e-5)


def wall_predictor(seed: int = 0) -> OrbitPredictor:
    """The control-style block-frame predictor with the walls, its statistics `control_predictor`'s."""
    torch.manual_seed(seed)
    m = velocity_predictor(KeypointLayout.of(KeypointEncoder()), walls=True)
    reference = control_predictor(frame=True)
    m.set_statistics(
        reference.latent_mean,
        {"abs": reference.view_mean[0], "rel": reference.view_mean[1]},
        {"abs": reference.view_std[0], "rel": reference.view_std[1]},
        reference.latent_std,
    )
    return m.eval()


def walls_of(m: OrbitPredictor, theta: float, shift: torch.Tensor) -> torch.Tensor:
    """The wall features (40,) the predictor reads in the scene turned by theta and moved by shift."""
    points, _, _ = scene(theta, shift)
    z = ((points.flatten() - 256) / 128 - m.latent_mean) / m.latent_std
    _, _, turn, _, raw = m.block_local(torch.cat([z, torch.zeros(18)])[None])
    return m.wall_features(raw[..., :16], turn)[0]


def test_walls_are_seen_only_within_reach_and_in_the_block_frame():
    from lerobot_orbit.models.predictor import WALL_REACH_PX

    m = wall_predictor()
    # The scene's block spans x 134-266 and y 207-328 px: more than the reach from every wall.
    assert_close(walls_of(m, 0.0, torch.zeros(2)), torch.zeros(40), atol=1e-5, rtol=0)
    # Moved left until its leftmost keypoint is 30 px from the low-x wall (its face at 7 px).
    points, _, _ = scene(0.0, torch.zeros(2))
    dx = float(points[:8, 0].min()) - (7.0 + 30.0)
    near_left = walls_of(m, 0.0, torch.tensor([-dx, 0.0]))
    keypoints, normal_part = near_left[:32].view(8, 4), near_left[32:]
    # Each keypoint's nearness to that wall follows its own distance; the other walls stay unseen.
    want = (1 - (points[:8, 0] - dx - 7.0) / WALL_REACH_PX).clamp_min(0)
    assert_close(keypoints[:, 0], want, atol=1e-4, rtol=0)
    assert float(keypoints[:, 0].max()) == pytest.approx(1 - 30.0 / WALL_REACH_PX, abs=1e-4)
    assert_close(keypoints[:, 1:], torch.zeros(8, 3), atol=1e-5, rtol=0)
    # The wall's normal (-1, 0) read in the block's frame: turned like every other vector there.
    moved_z = (
        (points.flatten() - 256 - torch.tensor([dx, 0.0]).repeat(9)) / 128 - m.latent_mean
    ) / m.latent_std
    turn = m.block_local(torch.cat([moved_z, torch.zeros(18)])[None])[2][0]
    normal = torch.view_as_real(torch.tensor(-1 + 0j) * turn) * keypoints[:, 0].max()
    assert_close(normal_part[:2], normal, atol=1e-4, rtol=0)
    assert_close(normal_part[2:], torch.zeros(6), atol=1e-5, rtol=0)


def test_a_wall_changes_the_prediction_only_within_reach():
    m = wall_predictor()
    theta = 0.7
    turn = rotation(theta)
    center = torch.tensor([256.0, 256.0])
    shift = center - center @ turn.T + torch.tensor([10.0, -10.0])  # turned about the table's middle
    assert_close(walls_of(m, theta, shift), torch.zeros(40), atol=1e-5, rtol=0)
    # Away from the walls the scene is still one pattern at every pose.
    points, _ = predict_scene(m, 0.0, torch.zeros(2), "abs")
    moved, _ = predict_scene(m, theta, shift, "abs")
    assert_close(moved, points @ turn.T + shift, atol=1e-3, rtol=0)
    # Against a wall it is not: the same scene moved there predicts another motion.
    scene_points, _, _ = scene(0.0, torch.zeros(2))
    to_wall = torch.tensor([8.0 - float(scene_points[:8, 0].min()), 0.0])
    at_wall, _ = predict_scene(m, 0.0, to_wall, "abs")
    assert (at_wall - (points + to_wall)).abs().max() > 1e-3


def test_walls_need_the_block_frame_of_an_encoder_with_an_arena():
    from dataclasses import replace

    with pytest.raises(ValueError, match="frame=block"):
        PredictorConfig(walls=True).validate()
    layout = replace(KeypointLayout.of(KeypointEncoder()), arena=None)
    with pytest.raises(ValueError, match="arena"):
        OrbitPredictor(18, 2, 5, ["abs", "rel"], 8, 2, space="standardised", frame=layout, walls=True)
