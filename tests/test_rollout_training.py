"""`--policy.train_hops`: the training loss over the model's own multi-hop rollout."""

import pytest
import torch
from lerobot.policies.factory import make_pre_post_processors
from test_control import control_policy
from test_policy import training_batch
from torch.testing import assert_close

from lerobot_orbit.models.predictor import PredictorConfig
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig, OrbitWMConfig

H = 5  # steps of one hop in control_policy


def test_rollout_reads_every_hop_end_and_window():
    cfg = OrbitWMConfig(
        device="cpu",
        latent_space="standardised",
        velocity=True,
        horizon_s=0.5,
        window_points=5,
        train_hops=3,
        orbit=OrbitConfig(task="mse"),
    )
    assert cfg.observation_delta_indices == [0, 5, 10, 15, -1, 4, 9, 14]
    assert cfg.action_delta_indices == list(range(15))
    assert cfg.drop_n_last_frames == 15
    one = OrbitWMConfig(
        device="cpu", latent_space="standardised", velocity=True, orbit=OrbitConfig(task="mse")
    )
    assert one.observation_delta_indices == [0, 40, -1, 39]  # one hop: as before the option
    with pytest.raises(ValueError, match="train_hops"):
        OrbitWMConfig(device="cpu", train_hops=2)  # the sphere: no state to read off a prediction


def processed_batch(policy, root, n=48):
    from lerobot_orbit.datasets.reading import open_dataset

    stats = open_dataset("local/pusht_tiny", root).meta.stats
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=stats)
    return pre(training_batch(root, policy.config, n=n)[1])


def test_each_hop_target_is_the_frame_at_its_end(tiny_dataset, tmp_path):
    from lerobot_orbit.datasets.reading import open_dataset
    from lerobot_orbit.latents.encode import encode_dataset
    from lerobot_orbit.latents.encoders import KeypointEncoder

    direct = control_policy(tiny_dataset, train_hops=2)
    batch = processed_batch(direct, tiny_dataset)
    z, targets, valid = direct.training_latents(batch)
    assert targets.shape == (48, 2, 36) and z.shape == (48, 36)
    cache, _ = encode_dataset(open_dataset("local/pusht_tiny", tiny_dataset), KeypointEncoder(), tmp_path)
    index = batch["index"].long()
    inside = valid.nonzero().flatten()
    assert 0 < len(inside) < 48  # some anchors sit within two hops of their episode's end
    for k in (1, 2):
        raw = direct.predictor.unembed(targets[inside, k - 1, :18])
        assert_close(raw, cache.rows(index[inside] + k * H), atol=1e-4, rtol=0)
        velocity = cache.rows(index[inside] + k * H) - cache.rows(index[inside] + k * H - 1)
        assert_close(targets[inside, k - 1, 18:] * direct.predictor.latent_std, velocity, atol=1e-4, rtol=0)
    end = cache.episode_last[index]
    assert torch.equal(valid, index + 2 * H <= end)
    cached = control_policy(tiny_dataset, train_hops=2, latent_cache=str(cache.path))
    z_c, targets_c, valid_c = cached.training_latents(batch)
    assert torch.equal(valid_c, valid)
    assert_close(
        cached.predictor.unembed(targets_c[inside, :, :18]), direct.predictor.unembed(targets[inside, :, :18])
    )


def test_one_hop_of_the_rollout_loss_is_the_one_hop_loss(tiny_dataset):
    """Each hop's window is written by `outcome`, not the processor: on one hop both agree."""
    policy = control_policy(tiny_dataset, orbit=OrbitConfig(task="mse", lambda_=16.0))
    batch = processed_batch(policy, tiny_dataset)
    z, target, valid = policy.training_latents(batch)
    views = torch.stack([batch[f"action.{v}"][valid] for v in policy.config.orbit.views])
    one, _ = policy.world.objective(z[valid], target[valid], views)
    state = batch["observation.state"][:, 0][valid]
    rolled, info = policy.world.rollout_objective(
        z[valid], target[valid][:, None], batch["action.abs"][valid], state
    )
    assert_close(rolled, one)
    assert info["last_hop_mse"] > 0


def test_multi_hop_loss_reaches_back_through_the_read_state(tiny_dataset):
    """Hop 2's window is anchored at the agent read off hop 1's prediction, so its loss moves the
    predictor through that reading: with the read state cut off the gradient changes."""
    policy = control_policy(
        tiny_dataset, train_hops=2, predictor=PredictorConfig(hidden_dim=32, frame="block")
    )
    policy.train()
    batch = processed_batch(policy, tiny_dataset)
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and {"task_loss_v0", "task_loss_v1", "last_hop_mse"} <= set(info)
    loss.backward()
    through = [p.grad.clone() for p in policy.predictor.parameters()]
    policy.zero_grad()
    world, read = policy.world, policy.world.state_of
    world.state_of = lambda z: read(z).detach()
    try:
        policy.forward(batch)[0].backward()
    finally:
        del world.state_of
    cut = [p.grad for p in policy.predictor.parameters()]
    assert any(not torch.allclose(a, b) for a, b in zip(through, cut, strict=True))
