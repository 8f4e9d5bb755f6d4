import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch.testing import assert_close

from lerobot_orbit.audit.certificate import certify, ridge_fit_r2, summarise_window, verdict
from lerobot_orbit.audit.metrics import (
    action_selection,
    agreement_stats,
    bootstrap_ci,
    candidate_indices,
    make_break,
    recall_at_k,
    retrieval_ranks,
    rollout_agreement,
)
from lerobot_orbit.core.views import to_view


def test_retrieval_ranks_hand_case():
    pool = torch.eye(3)
    preds = torch.tensor([[1.0, 0.0, 0.0], [0.9, 0.1, 0.0], [0.0, 0.5, 0.5]])
    # row 0 ranks its truth first; row 1 prefers item 0 -> rank 2; row 2 ties items 1 and 2 -> rank 2
    assert retrieval_ranks(preds, pool).tolist() == [1, 2, 2]
    assert recall_at_k(torch.tensor([1, 5, 11, 10]), 10) == 0.75


def test_agreement_mean_and_worst():
    a = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    b = torch.tensor([[1.0, 0.0], [-1.0, 0.0]])
    out = agreement_stats(torch.stack([a, b]))
    assert out == {"cos_mean": 0.0, "cos_worst": -1.0}


def test_candidates_are_distinct_and_exclude_the_truth():
    c = candidate_indices(40, 32, torch.Generator().manual_seed(0))
    assert c.shape == (40, 32) and (c[:, 0] == torch.arange(40)).all()
    assert all(len(set(row.tolist())) == 32 and i not in row[1:].tolist() for i, row in enumerate(c))
    with pytest.raises(ValueError, match="at least 32"):
        candidate_indices(10, 32, torch.Generator())


def oracle(z, windows, view):
    """Predicts the window's absolute end point: perfect in abs, and in rel when it adds z back."""
    end = windows[:, -1]
    if view == "rel":
        end = end + z
    return F.normalize(torch.cat([end, torch.ones(len(end), 1)], 1), dim=-1)


def test_action_selection_oracle_and_notation():
    g = torch.Generator().manual_seed(0)
    n = 64
    state = torch.rand(n, 2, generator=g)
    windows = state[:, None] + torch.rand(n, 16, 2, generator=g) * 3
    target = F.normalize(torch.cat([windows[:, -1], torch.ones(n, 1)], 1), dim=-1)
    cands = candidate_indices(n, 32, g)
    assert action_selection(oracle, state, target, windows, state, "abs", cands) == 1.0
    assert action_selection(oracle, state, target, windows, state, "rel", cands) == 1.0

    def blind(z, w, view):  # ignores the action: chance-level or worse (ties count as misses)
        return F.normalize(torch.ones(len(z), 3), dim=-1)

    assert action_selection(blind, state, target, windows, state, "abs", cands) == 0.0


def test_rollout_agreement_per_hop():
    n, hops = 8, 2
    state = torch.rand(n, hops, 2)
    windows = state[:, :, None] + torch.rand(n, hops, 16, 2)
    z0 = F.normalize(torch.rand(n, 3), dim=-1)

    def notation_blind(z, w, view):  # same belief whatever the notation: agreement 1 at every hop
        return F.normalize(z + 0.5, dim=-1)

    def opposed(z, w, view):  # the two notations' beliefs point in opposite directions
        out = F.normalize(z.abs() + 1.0, dim=-1)
        return out if view == "abs" else -out

    same = rollout_agreement(notation_blind, z0, windows, state, ("abs", "rel"))
    assert_close(torch.tensor(same["mean"]), torch.ones(hops))
    assert_close(torch.tensor(same["worst"]), torch.ones(hops))
    flip = rollout_agreement(opposed, z0, windows, state, ("abs", "rel"))
    assert flip["worst"][0] == pytest.approx(-1.0, abs=1e-5) and len(flip["mean"]) == hops


def test_bootstrap_ci_covers_the_mean_and_make_break():
    rng = np.random.default_rng(0)
    x = rng.normal(1.0, 0.1, 500)
    lo, hi = bootstrap_ci(x)
    assert lo < 1.0 < hi and hi - lo < 0.05
    make = make_break(rng.normal(0.0, 0.1, 500), rng.normal(-0.2, 0.05, 500), epsilon=0.1)
    assert make["verdict"] == "MAKE"
    costly = make_break(rng.normal(-1.0, 0.1, 500), rng.normal(-0.2, 0.05, 500), epsilon=0.1)
    assert costly["verdict"] == "BREAK"  # dispersion fell but the metric dropped past epsilon
    no_gain = make_break(rng.normal(0.0, 0.1, 500), rng.normal(0.0, 0.05, 500), epsilon=0.1)
    assert no_gain["verdict"] == "BREAK"


def test_ridge_r2_exact_for_linear_maps():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(300, 4, generator=g)
    y = x @ torch.randn(4, 2, generator=g) + 3.0
    assert ridge_fit_r2(x[:200], y[:200], x[200:], y[200:], alpha=1e-8) == pytest.approx(1.0, abs=1e-6)
    noise = torch.randn(300, 2, generator=g)
    assert ridge_fit_r2(x[:200], noise[:200], x[200:], noise[200:]) < 0.1


def test_certificate_abs_rel_bijective_and_lossy_summary_rejected():
    g = torch.Generator().manual_seed(0)
    n = 600
    state = torch.rand(n, 2, generator=g) * 500
    windows = state[:, None] + torch.cumsum(torch.randn(n, 16, 2, generator=g) * 10, 1)
    z = torch.cat([state / 500, torch.randn(n, 3, generator=g)], 1)
    y = windows[:, -1] / 500  # the future is where the window ends
    tr, te = slice(0, 450), slice(450, None)

    def sp(t):
        return t[tr], t[te]

    rel = to_view(windows, state, "rel")
    cert = certify(sp(z), sp(y), sp(state), ("abs", sp(windows)), ("rel", sp(rel)))
    assert cert["verdict"] == "bijective" and cert["r2_joint"] > 0.99
    assert cert["r2_action_only"] < cert["r2_joint"]  # the false negative of testing a channel alone
    lossy = certify(
        sp(z), sp(y), sp(state), ("concat", sp(windows)), ("first", sp(summarise_window(windows, "first")))
    )
    assert lossy["verdict"] == "rejected" and lossy["task_r2_gap"] > 0.01
    assert verdict(0.0, 0.5) == "quotient"


def test_hand_rank_matches_bruteforce():
    g = torch.Generator().manual_seed(1)
    preds, pool = torch.randn(20, 5, generator=g), torch.randn(20, 5, generator=g)
    sims = F.normalize(preds, dim=-1) @ F.normalize(pool, dim=-1).T
    brute = torch.tensor([1 + int((sims[i] > sims[i, i]).sum()) for i in range(20)])
    assert_close(retrieval_ranks(preds, pool), brute)
