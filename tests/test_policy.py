import numpy as np
import pytest
import torch
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors
from torch.testing import assert_close
from transformers import IJepaConfig

from lerobot_orbit.core.views import VIEWS
from lerobot_orbit.datasets.reading import episode_last_index, open_dataset, read_columns
from lerobot_orbit.latents.encoders import EncoderConfig, HFVisionEncoder
from lerobot_orbit.models.predictor import PredictorConfig, view_statistics
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig, OrbitWMConfig
from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy


def training_batch(root, cfg, n=32):
    ds = open_dataset("local/pusht_tiny", root)
    ds = open_dataset("local/pusht_tiny", root, delta_timestamps=resolve_delta_timestamps(cfg, ds.meta))
    loader = torch.utils.data.DataLoader(
        ds, batch_size=n, shuffle=True, generator=torch.Generator().manual_seed(0)
    )
    return ds, next(iter(loader))


@pytest.fixture(scope="module")
def policy_and_batch(tiny_dataset):
    cfg = OrbitWMConfig(device="cpu", predictor=PredictorConfig(hidden_dim=64))
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    policy = make_policy(cfg, ds_meta=ds.meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=ds.meta.stats)
    _, batch = training_batch(tiny_dataset, cfg)
    return policy, pre, batch


def test_views_reach_forward_and_info_has_each_view(policy_and_batch):
    policy, pre, batch = policy_and_batch
    processed = pre(batch)
    assert "action.abs" in processed and "action.rel" in processed
    loss, info = policy.forward(processed)
    assert torch.isfinite(loss)
    assert {"task_loss_v0", "task_loss_v1", "agreement", "disagreement"} <= set(info)
    with pytest.raises(KeyError, match="orbit_action_views"):
        policy.forward({k: v for k, v in processed.items() if k != "action.rel"})


def test_forward_does_not_mutate_batch(policy_and_batch):
    policy, pre, batch = policy_and_batch
    processed = pre(batch)
    before = {k: v.clone() for k, v in processed.items() if isinstance(v, torch.Tensor)}
    policy.forward(processed)
    for k, v in before.items():
        assert_close(processed[k], v)


def test_statistics_from_dataset_stats(policy_and_batch, tiny_dataset):
    """View statistics come from the dataset's valid windows (the protocol's own function)."""
    policy = policy_and_batch[0]
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    cols = read_columns(ds, ["action", "observation.state", "episode_index"])
    last = episode_last_index(cols["episode_index"].reshape(-1))
    t = np.flatnonzero(np.arange(len(last)) + policy.config.horizon_steps <= last)
    actions = torch.from_numpy(cols["action"]).float()
    windows = actions[torch.from_numpy(t)[:, None] + torch.as_tensor(policy.config.window_offsets)]
    means, stds = view_statistics(windows, torch.from_numpy(cols["observation.state"][t]).float(), VIEWS)
    p = policy.predictor
    for k, v in enumerate(VIEWS):
        assert_close(p.view_mean[k], means[v])
        assert_close(p.view_std[k], stds[v])
    assert float((p.view_std[1] - p.view_std[0]).abs().max()) > 1.0  # rel has its own scale now
    kp_mean = torch.as_tensor(ds.meta.stats["observation.environment_state"]["mean"]).float()
    assert_close(p.latent_mean[:16], (kp_mean - 256.0) / 128.0)


def test_save_load_gives_identical_predictions(policy_and_batch, tmp_path):
    policy, pre, batch = policy_and_batch
    processed = pre(batch)
    policy.save_pretrained(tmp_path)
    loaded = OrbitWMPolicy.from_pretrained(tmp_path).eval()
    policy.eval()
    z, _, _ = policy.training_latents(processed)
    for view in ("abs", "rel"):
        assert_close(
            loaded.predict(z, processed[f"action.{view}"], view),
            policy.predict(z, processed[f"action.{view}"], view),
        )


def test_checkpoint_naming_an_option_the_config_does_not_have_is_refused(policy_and_batch, tmp_path):
    """A config.json with a field OrbitWMConfig does not have (an option written by hand, or one
    removed) is refused with one error naming the file and the field; nothing is guessed."""
    import json

    from lerobot_orbit.core.errors import DamagedInputError
    from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint

    policy, _, _ = policy_and_batch
    policy.save_pretrained(tmp_path)
    raw = json.loads((tmp_path / "config.json").read_text())
    raw["hidden_dim"] = 64  # a flat field of the predictor group's
    (tmp_path / "config.json").write_text(json.dumps(raw))
    with pytest.raises(DamagedInputError, match=r"config\.json.*does not decode.*hidden_dim"):
        load_orbit_checkpoint(tmp_path)


def test_planner_takes_bounds_and_goal_from_the_environment_adapter():
    import math

    from lerobot_orbit.core.adapters import EnvAdapter, register_env
    from lerobot_orbit.planning import PlannerConfig

    cfg = PlannerConfig()
    assert (cfg.env, cfg.action_low, cfg.action_high) == ("pusht", 0.0, 512.0)
    assert cfg.goal_pose == [256.0, 256.0, math.pi / 4]
    assert PlannerConfig(action_high=300.0).action_high == 300.0  # a set field wins
    register_env(EnvAdapter("unit_box", -1.0, 1.0, (0.5,), goal_frames=lambda goal, state, key: {}))
    box = PlannerConfig(env="unit_box")
    assert (box.action_low, box.action_high, box.goal_pose) == (-1.0, 1.0, [0.5])
    with pytest.raises(ValueError, match="no environment adapter 'nowhere'"):
        PlannerConfig(env="nowhere")


def test_rollout_feeds_predictions_back(policy_and_batch):
    policy, pre, batch = policy_and_batch
    processed = pre(batch)
    z, _, _ = policy.training_latents(processed)
    w = processed["action.abs"]
    out = policy.rollout(z, torch.stack([w, w], 1), "abs")
    assert out.shape == (z.shape[0], 2, z.shape[1])
    assert_close(out[:, 1], policy.predict(policy.predict(z, w, "abs"), w, "abs"))
    assert_close(out.norm(dim=-1), torch.ones(out.shape[:2]))


def test_vision_encoder_policy_trains_a_step(tiny_dataset):
    """A tiny randomly initialised I-JEPA stands in for the hub weights (none are reachable here)."""
    cfg = OrbitWMConfig(
        device="cpu",
        encoder=EncoderConfig(name="ijepa", image_size=32),
        predictor=PredictorConfig(hidden_dim=32),
        orbit=OrbitConfig(mode="pooled", lambda_=0.0),
    )
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    tiny = IJepaConfig(
        hidden_size=32,
        num_hidden_layers=6,
        num_attention_heads=2,
        intermediate_size=64,
        image_size=32,
        patch_size=8,
    )
    enc = HFVisionEncoder("ijepa", config=tiny, image_size=32)
    cfg.input_features, cfg.output_features = {}, {}
    from lerobot.utils.feature_utils import dataset_to_policy_features

    feats = dataset_to_policy_features(ds.meta.features)
    cfg.output_features = {k: f for k, f in feats.items() if k == "action"}
    cfg.input_features = {k: f for k, f in feats.items() if k != "action"}
    policy = OrbitWMPolicy(cfg, dataset_stats=ds.meta.stats, encoder=enc)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=ds.meta.stats)
    _, batch = training_batch(tiny_dataset, cfg, n=8)
    loss, info = policy.forward(pre(batch))
    loss.backward()
    assert torch.isfinite(loss) and policy.predictor.net[0].weight.grad is not None
    assert all(p.grad is None for p in enc.parameters())  # the encoder stays frozen
    assert "encoder" not in "".join(policy.state_dict())  # checkpoints hold the predictor only


def test_keypoint_policy_requires_environment_state():
    cfg = OrbitWMConfig(device="cpu")
    from lerobot.configs.types import FeatureType, PolicyFeature

    cfg.input_features = {"observation.state": PolicyFeature(FeatureType.STATE, (2,))}
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (2,))}
    with pytest.raises(ValueError, match="environment_state"):
        OrbitWMPolicy(cfg)


def test_policy_reads_latents_from_the_cache(tiny_dataset, tmp_path, policy_and_batch):
    from lerobot_orbit.latents.encode import encode_dataset
    from lerobot_orbit.latents.encoders import KeypointEncoder

    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    cache, _ = encode_dataset(ds, KeypointEncoder(), tmp_path)
    cfg = OrbitWMConfig(device="cpu", predictor=PredictorConfig(hidden_dim=64), latent_cache=str(cache.path))
    cached = make_policy(cfg, ds_meta=ds.meta)
    direct, pre, batch = policy_and_batch
    processed = pre(batch)
    z_c, y_c, valid_c = cached.training_latents(processed)
    z_d, y_d, valid_d = direct.training_latents(processed)
    assert_close(valid_c, valid_d)
    assert_close(cached.predictor.latent_mean, cache.mean)
    # same raw latents, centred with the cache mean instead of the stats-derived mean
    assert_close(cached.predictor.embed(cache.rows(processed["index"].long())), z_c[:, :18])
    raw = cached.encoder({k: processed[k][:, 0] for k in cached.encoder.input_keys})
    assert_close(cache.rows(processed["index"].long()), raw)
    del y_c, y_d, z_d
    other = tmp_path / "other"
    from lerobot_orbit.envs.pusht.collect import collect

    collect("local/other", other, num_episodes=1, seed=5, min_steps=60, max_steps=60, use_videos=False)
    with pytest.raises(ValueError, match="built for a different input"):
        make_policy(
            OrbitWMConfig(
                device="cpu", predictor=PredictorConfig(hidden_dim=64), latent_cache=str(cache.path)
            ),
            ds_meta=open_dataset("local/other", other).meta,
        )


def test_learning_rate_decays_when_asked():
    assert OrbitWMConfig(device="cpu").get_scheduler_preset() is None  # constant by default
    cfg = OrbitWMConfig(device="cpu", optimizer_lr=1e-3, optimizer_decay_steps=100, optimizer_lr_final=1e-4)
    opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=cfg.optimizer_lr)
    scheduler = cfg.get_scheduler_preset().build(opt, num_training_steps=100)
    rates = []
    for _ in range(100):
        rates.append(opt.param_groups[0]["lr"])
        opt.step()
        scheduler.step()
    assert rates[0] == pytest.approx(1e-3) and opt.param_groups[0]["lr"] == pytest.approx(1e-4)
    assert all(a >= b for a, b in zip(rates, rates[1:], strict=False))
    with pytest.raises(ValueError, match="optimizer_decay_steps"):
        OrbitWMConfig(device="cpu", optimizer_decay_steps=0)
