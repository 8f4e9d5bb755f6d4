import math

import numpy as np
import torch
import torch.nn.functional as F
from torch.testing import assert_close

from lerobot_orbit.core.views import from_view, to_view
from lerobot_orbit.planning import PlannerConfig
from lerobot_orbit.planning.config import SelectConfig
from lerobot_orbit.planning.planner import (
    interpolate_window,
    plan,
    score_candidates,
    window_to_steps,
)

OFFSETS = torch.tensor([0, 3, 5, 8, 10, 13, 16, 18, 21, 23, 26, 29, 31, 34, 36, 39])


def linear_world_model(z, windows, view, state=None):
    """Toy dynamics: the future is the window's last target (abs), lifted to 3-D and normalised."""
    last = windows[:, -1]
    if view == "rel":
        last = last + z[:, :2] * 256  # z holds the current position / 256 in its first two dims
    return F.normalize(torch.cat([last / 256, torch.ones(len(z), 1)], 1), dim=-1)


def test_batched_scoring_equals_a_per_candidate_loop():
    g = torch.Generator().manual_seed(0)
    z = torch.tensor([0.5, 0.5, 1.0])
    goal = F.normalize(torch.tensor([1.0, 1.5, 1.0]), dim=0)
    windows = torch.rand(32, 16, 2, generator=g) * 512
    batched = score_candidates(linear_world_model, z, goal, windows, "abs")
    loop = torch.stack([score_candidates(linear_world_model, z, goal, w[None], "abs")[0] for w in windows])
    assert_close(batched, loop)


def test_planner_reaches_goal_on_toy_model_in_both_notations():
    state = torch.tensor([128.0, 128.0])
    z = torch.tensor([0.5, 0.5, 1.0])
    target = torch.tensor([400.0, 300.0])
    goal = F.normalize(torch.cat([target / 256, torch.ones(1)]), dim=0)
    for notation in ("abs", "rel"):
        cfg = PlannerConfig(
            notation=notation, num_candidates=64, select=SelectConfig(sampler="smooth", cem_iterations=4)
        )
        out = plan(linear_world_model, z, goal, state, cfg, OFFSETS, 2)
        assert torch.linalg.norm(out["window_abs"][-1] - target) < 40
        assert_close(from_view(out["window"][None], state[None], notation)[0], out["window_abs"])


def test_cem_never_makes_the_decision_worse():
    state, z = torch.tensor([128.0, 128.0]), torch.tensor([0.5, 0.5, 1.0])
    goal = F.normalize(torch.tensor([1.2, 0.3, 1.0]), dim=0)
    base = plan(
        linear_world_model, z, goal, state, PlannerConfig(select=SelectConfig(sampler="smooth")), OFFSETS, 2
    )
    refined = plan(
        linear_world_model,
        z,
        goal,
        state,
        PlannerConfig(select=SelectConfig(sampler="smooth", cem_iterations=3)),
        OFFSETS,
        2,
    )
    assert float(refined["score"]) >= float(base["score"]) - 1e-6


def test_data_sampler_reanchors_bank_windows_at_the_current_state():
    bank = torch.zeros(4, 16, 2)
    bank[:, :, 0] = torch.arange(16.0)  # rel windows moving +x
    state = torch.tensor([100.0, 50.0])
    cfg = PlannerConfig(num_candidates=8, select=SelectConfig(sampler="data"))
    out = plan(
        linear_world_model,
        torch.tensor([0.4, 0.2, 1.0]),
        F.normalize(torch.ones(3), dim=0),
        state,
        cfg,
        OFFSETS,
        2,
        bank_rel=bank,
    )
    assert_close(out["window_abs"], bank[0] + state)


def test_window_to_steps_interpolates_between_points():
    window = torch.stack([OFFSETS.float(), 2 * OFFSETS.float()], 1)  # linear in time
    steps = window_to_steps(window, OFFSETS, 8)
    assert_close(steps, torch.stack([torch.arange(8.0), 2 * torch.arange(8.0)], 1))


def test_interpolate_hand_case():
    values = torch.tensor([[[0.0], [10.0]]])
    assert_close(
        interpolate_window(values, torch.tensor([0.0, 10.0]), torch.tensor([0.0, 2.5, 10.0])),
        torch.tensor([[[0.0], [2.5], [10.0]]]),
    )


def test_notation_round_trip_for_candidates():
    cands = torch.rand(32, 16, 2) * 512
    state = torch.tensor([[200.0, 300.0]]).expand(32, -1)
    assert_close(from_view(to_view(cands, state, "rel"), state, "rel"), cands)


def test_goal_dims_ignore_other_dims():
    z = torch.tensor([0.5, 0.5, 1.0])
    goal = torch.tensor([0.3, 0.4, -math.inf])
    windows = torch.rand(4, 16, 2) * 512
    scores = score_candidates(linear_world_model, z, goal, windows, "abs", dims=[0, 1])
    assert torch.isfinite(scores).all() and np.allclose(
        scores.numpy(),
        F.cosine_similarity(
            linear_world_model(z.expand(4, -1), windows, "abs")[:, :2], goal[:2].expand(4, -1), dim=-1
        ).numpy(),
        atol=1e-6,
    )
