"""Notations beyond abs/rel: the registry round-trips, the certificate sorts them, the CLI runs."""

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lerobot_orbit.audit.axes import certify_notations, measure_notations
from lerobot_orbit.audit.protocol import Budget, Pairs, TrainSettings, train_predictor
from lerobot_orbit.core.views import NOTATIONS, from_view, make_views, register_notation, to_view
from lerobot_orbit.models.predictor import PredictorConfig

INVERTIBLE = [n for n, v in NOTATIONS.items() if not v.lossy]
LOSSY = [n for n, v in NOTATIONS.items() if v.lossy]


@settings(max_examples=30, deadline=None)
@given(
    name=st.sampled_from(INVERTIBLE),
    batch=st.integers(1, 4),
    steps=st.integers(1, 6),
    width=st.integers(2, 4),
    exclude=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_every_invertible_notation_round_trips(name, batch, steps, width, exclude, seed):
    g = torch.Generator().manual_seed(seed)
    window = (torch.rand(batch, steps, width, generator=g, dtype=torch.float64) - 0.5) * 1024
    state = (torch.rand(batch, width, generator=g, dtype=torch.float64) - 0.5) * 1024
    excluded = [width - 1] if exclude else []  # a gripper-like dim stays absolute
    before = window.clone()
    written = to_view(window, state, name, exclude_dims=excluded)
    torch.testing.assert_close(from_view(written, state, name, exclude_dims=excluded), window)
    assert torch.equal(window, before)  # inputs untouched
    if excluded and name != "abs":
        torch.testing.assert_close(written[..., -1], window[..., -1])
    single = to_view(window[:, 0], state, name, exclude_dims=excluded)  # (B, A) actions too
    torch.testing.assert_close(from_view(single, state, name, exclude_dims=excluded), window[:, 0])


def test_lossy_notations_cannot_be_executed_or_trained():
    window, state = torch.rand(2, 4, 2), torch.rand(2, 2)
    for name in LOSSY:
        with pytest.raises(ValueError, match="lossy"):
            from_view(to_view(window, state, name), state, name)
    from lerobot_orbit.core.loss import check_mode

    with pytest.raises(ValueError, match="lossy"):
        check_mode("repaired", ["abs", "window_mean"], "abs", 16.0)


def test_a_user_notation_registers_and_is_refused_twice():
    def write(x, s, m):
        return torch.where(m, 2 * x - s[:, None], x)

    def read(w, s, m):
        return torch.where(m, (w + s[:, None]) / 2, w)

    try:
        register_notation("twice_minus_state", write, read, "2a - s (a test notation)")
        views = make_views(torch.rand(3, 5, 2), torch.rand(3, 2), views=["abs", "twice_minus_state"])
        assert set(views) == {"abs", "twice_minus_state"}
        with pytest.raises(ValueError, match="already registered"):
            register_notation("twice_minus_state", write, read, "again")
    finally:
        NOTATIONS.pop("twice_minus_state", None)


def synthetic_pairs(n: int = 1500, seed: int = 0) -> Pairs:
    """Latents that contain the state (as PushT's keypoint latent holds the agent) and a future
    that depends linearly on the absolute window: every invertible notation keeps parity."""
    g = torch.Generator().manual_seed(seed)
    state = torch.rand(n, 2, generator=g) * 512
    windows = state[:, None] + torch.cumsum(torch.randn(n, 8, 2, generator=g) * 20, dim=1)
    z = torch.cat([state / 128, torch.randn(n, 4, generator=g)], dim=1)
    mix = torch.randn(16, 6, generator=g) / 16
    z_next = torch.cat([windows[:, -1] / 128, torch.zeros(n, 4)], 1) + (windows.reshape(n, -1) / 512) @ mix
    return Pairs(z, z_next, windows, state, np.arange(n) // 50, np.arange(n))


def test_certificate_accepts_every_invertible_notation_and_rejects_every_lossy_one():
    certs = certify_notations(synthetic_pairs(), list(NOTATIONS), seed=0, n_train=1000, n_test=400)
    for name in INVERTIBLE:
        assert certs[name]["certified"], (name, certs[name])
    for name in LOSSY:
        assert not certs[name]["certified"], (name, certs[name])


def test_a_teacher_is_measured_on_notations_it_never_saw():
    pairs = synthetic_pairs(600)
    train, test = pairs.take(np.arange(400)), pairs.take(np.arange(400, 600))
    model = train_predictor(
        train, "teacher", 0.0, TrainSettings(steps=30, predictor=PredictorConfig(hidden_dim=32)), seed=0
    )
    got = measure_notations(model, train, test, ["rel", "flip_x", "milli"], seed=0)
    assert set(got) == {"abs", "rel", "flip_x", "milli"} and "flip_x" in model.views
    # a per-notation normaliser undoes a change of units exactly: the same model output
    assert got["milli"]["cos_worst"] > 0.999
    # a flipped sign it never saw breaks it (collapse 4.0-4.4 over seeds 0-2 at this size)
    assert got["flip_x"]["collapse"] > 2.0 and got["flip_x"]["cos_worst"] < 0.5


def test_repair_trains_on_more_than_two_views():
    pairs = synthetic_pairs(400)
    views = ["abs", "rel", "step_delta", "flip_x"]
    model = train_predictor(
        pairs,
        "repaired",
        16.0,
        TrainSettings(steps=5, predictor=PredictorConfig(hidden_dim=32)),
        0,
        views=views,
    )
    assert model.views == views and model.view_mean.shape[0] == 4


@pytest.mark.slow
def test_axes_cli_writes_every_notation(tiny_dataset, tmp_path):
    from lerobot_orbit.cli.axes import AxesConfig, run
    from lerobot_orbit.cli.common import DatasetArgs

    cfg = AxesConfig(
        dataset=DatasetArgs("local/pusht_tiny", str(tiny_dataset)),
        cache_dir=tmp_path / "cache",
        output_dir=tmp_path / "axes",
        budget=Budget(seeds=[0], n_test=64, horizon_s=2.0, window_points=8),
        transfer=True,
        train=TrainSettings(steps=10, predictor=PredictorConfig(hidden_dim=32)),
    )
    run(cfg)
    results = json.loads((tmp_path / "axes" / "results.json").read_text())
    assert set(results["certificates"]) == set(NOTATIONS) - {"abs"}
    assert (tmp_path / "axes" / "axes.png").stat().st_size > 0
    assert set(results["transfer"]["models"]["teacher"]["axes"]) == {"abs", *results["certified"]}


def test_orbit_wm_trains_on_three_views_through_the_processor(tiny_dataset):
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from test_policy import training_batch

    from lerobot_orbit.datasets.reading import open_dataset
    from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig, OrbitWMConfig

    cfg = OrbitWMConfig(
        device="cpu",
        predictor=PredictorConfig(hidden_dim=32),
        orbit=OrbitConfig(views=["abs", "rel", "flip_x"]),
    )
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    policy = make_policy(cfg, ds_meta=ds.meta)
    assert policy.predictor.views == ["abs", "rel", "flip_x"]
    pre, _ = make_pre_post_processors(cfg, dataset_stats=ds.meta.stats)
    _, batch = training_batch(tiny_dataset, cfg)
    processed = pre(batch)
    assert "action.flip_x" in processed
    loss, info = policy.forward(processed)
    assert torch.isfinite(loss) and "task_loss_v2" in info
