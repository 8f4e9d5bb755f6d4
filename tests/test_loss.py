import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn
from torch.testing import assert_close

from lerobot_orbit.core.config import OrbitConfig
from lerobot_orbit.core.loss import (
    OrbitLoss,
    info_nce,
    orbit_consistency_loss,
    orbit_mean_target,
    orbit_objective,
    pairwise_disagreement,
)
from lerobot_orbit.core.views import make_views


def unit(*shape, seed=0):
    return F.normalize(torch.randn(*shape, generator=torch.Generator().manual_seed(seed)), dim=-1)


def test_disagreement_zero_when_views_coincide():
    p = unit(8, 5)
    preds = torch.stack([p, p, p])
    assert float(pairwise_disagreement(preds)) == pytest.approx(0.0, abs=1e-6)
    loss, info = orbit_consistency_loss(preds, unit(8, 5, seed=1), lambda_=16.0)
    base, _ = orbit_consistency_loss(preds, unit(8, 5, seed=1), lambda_=0.0)
    assert float(loss) == pytest.approx(float(base), abs=1e-5)
    assert info["agreement"] == pytest.approx(1.0, abs=1e-6)


def test_disagreement_hand_case():
    a = torch.tensor([[1.0, 0.0]])
    b = torch.tensor([[0.0, 1.0]])
    c = torch.tensor([[-1.0, 0.0]])
    # pairs: (a,b) 1-0=1, (a,c) 1-(-1)=2, (b,c) 1-0=1 -> mean 4/3
    assert float(pairwise_disagreement(torch.stack([a, b, c]))) == pytest.approx(4 / 3)
    # squared difference (1, 1) averaged over the 2 dimensions
    assert float(pairwise_disagreement(torch.stack([a, b]), "sq")) == pytest.approx(1.0)


def test_eq_repair_value():
    preds = torch.stack([unit(6, 4, seed=2), unit(6, 4, seed=3)])
    y = unit(6, 4, seed=4)
    loss, _ = orbit_consistency_loss(preds, y, lambda_=4.0, temperature=0.1)
    expected = (info_nce(preds[0], y) + info_nce(preds[1], y)) / 2 + 4.0 * (
        1 - F.cosine_similarity(preds[0], preds[1]).mean()
    )
    assert_close(loss, expected)


def test_info_nce_prefers_the_true_pair():
    y = unit(16, 8)
    assert float(info_nce(y, y)) < float(info_nce(y.roll(1, 0), y))


@settings(max_examples=40, deadline=None)
@given(k=st.integers(2, 4), b=st.integers(1, 6), seed=st.integers(0, 1000))
def test_disagreement_symmetric_and_non_negative(k, b, seed):
    preds = torch.stack([unit(b, 3, seed=seed + i) for i in range(k)])
    d = pairwise_disagreement(preds)
    assert float(d) >= -1e-6
    assert_close(d, pairwise_disagreement(preds.flip(0)))
    assert_close(pairwise_disagreement(preds, "sq"), pairwise_disagreement(preds.flip(0), "sq"))


def test_orbit_mean_no_jensen_witness():
    """Proposition 2: the normalised mean of three unit vectors scores below every member."""
    y = torch.tensor([[1.0, 0.0]])
    s = (1 - 0.81) ** 0.5
    u = torch.tensor([[[1.0, 0.0]], [[-0.9, s]], [[-0.9, -s]]])
    members = F.cosine_similarity(u, y, dim=-1).squeeze(-1)
    mean = F.cosine_similarity(orbit_mean_target(u), y, dim=-1)
    assert_close(mean, torch.tensor([-1.0]))
    assert bool((mean < members).all())


def test_negative_lambda_and_bad_mode():
    with pytest.raises(ValueError, match="lambda"):
        orbit_consistency_loss(torch.stack([unit(2, 2)] * 2), unit(2, 2), lambda_=-1)
    with pytest.raises(ValueError, match="orbit.mode"):
        orbit_objective(lambda v: unit(2, 2), unit(2, 2), orbit=OrbitConfig(mode="median", lambda_=0.0))
    with pytest.raises(ValueError, match="canonical"):
        orbit_objective(
            lambda v: unit(2, 2), unit(2, 2), orbit=OrbitConfig(canonical="xyz", mode="pooled", lambda_=0)
        )


class UserWorldModel(nn.Module):
    """A model not written by this project: its own layers, the two-method protocol."""

    def __init__(self):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(3 + 4 * 2, 32), nn.Tanh(), nn.Linear(32, 3))

    def predict(self, batch, action_view):
        x = torch.cat([batch["obs"], batch[f"action.{action_view}"].flatten(1)], 1)
        return F.normalize(self.body(x), dim=-1)

    def target(self, batch):
        return F.normalize(batch["next_obs"], dim=-1)


def user_batch(n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    state = torch.randn(n, 2, generator=g)
    actions = state[:, None] + torch.randn(n, 4, 2, generator=g)
    obs = torch.cat([state, torch.ones(n, 1)], 1)
    nxt = torch.cat([actions[:, -1], actions[:, -1].norm(dim=1, keepdim=True)], 1)
    views = make_views(actions, state)
    return {"obs": obs, "next_obs": nxt, "action.abs": views["abs"], "action.rel": views["rel"]}


@pytest.mark.parametrize("mode,lam", [("repaired", 16.0), ("pooled", 0.0), ("teacher", 0.0)])
def test_wrapper_trains_a_user_model(mode, lam):
    torch.manual_seed(0)
    model = UserWorldModel()
    wrapper = OrbitLoss(model, mode=mode, lambda_=lam)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    batch = user_batch()
    before = {k: v.clone() for k, v in batch.items()}
    first = float(wrapper(batch)[0].detach())
    for _ in range(150):
        loss, info = wrapper(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < first
    assert "agreement" in info
    for k in batch:  # the wrapper never mutates the batch
        assert_close(batch[k], before[k])


def test_wrapper_repaired_agrees_more_than_teacher():
    agreements = {}
    for mode, lam in (("teacher", 0.0), ("repaired", 16.0)):
        torch.manual_seed(0)
        model = UserWorldModel()
        wrapper = OrbitLoss(model, mode=mode, lambda_=lam)
        opt = torch.optim.Adam(model.parameters(), lr=3e-3)
        for step in range(200):
            loss, info = wrapper(user_batch(seed=step))
            opt.zero_grad()
            loss.backward()
            opt.step()
        agreements[mode] = OrbitLoss(model, mode="pooled", lambda_=0.0)(user_batch(seed=999))[1]["agreement"]
    assert agreements["repaired"] > agreements["teacher"]
    assert agreements["repaired"] > 0.95


def test_orbit_mean_mode_needs_teacher():
    model = UserWorldModel()
    with pytest.raises(ValueError, match="teacher"):
        OrbitLoss(model, mode="orbit_mean", lambda_=0.0)(user_batch())
    loss, _ = OrbitLoss(model, mode="orbit_mean", lambda_=0.0, teacher=UserWorldModel())(user_batch())
    assert torch.isfinite(loss)


def test_wrapper_rejects_model_without_protocol():
    with pytest.raises(TypeError, match="predict"):
        OrbitLoss(nn.Linear(2, 2))
