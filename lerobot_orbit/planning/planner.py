"""Goal-conditioned action selection with a latent world model.

Given the current latent z_t, a goal latent z_g and N candidate windows written in the planner's
notation, every candidate's future is predicted in ONE batched pass and the candidate closest to
the goal (cosine) wins. Optional CEM rounds refine the candidate distribution. The planner never
touches an environment, a dataset or a logger: it sees the model only through `predict`.

Windows are absolute targets internally; `notation` decides how they are written when the model
scores them, and the state used for that writing is the state at planning time.
"""

import torch
import torch.nn.functional as F
from torch import Tensor

from lerobot_orbit.core.views import from_view, to_view
from lerobot_orbit.planning.config import PlannerConfig, PredictFn


def score_candidates(
    predict: PredictFn, z: Tensor, goal: Tensor, windows: Tensor, view: str, dims: list[int] | None = None
) -> Tensor:
    """Cosine to the goal of every candidate's predicted future, in one batched pass.

    Args:
        z: (D,) current latent (embedded); goal: (D,) goal latent (embedded).
        windows: (N, T, A) candidates already written in `view`.
        dims: latent dimensions to compare (None = all).
    Returns:
        (N,) scores.
    """
    n = windows.shape[0]
    pred = predict(z.expand(n, -1), windows, view)
    goal = goal.expand_as(pred)
    if dims is not None:
        pred, goal = pred[:, dims], goal[:, dims]
    return F.cosine_similarity(pred, goal, dim=-1)


def select_window(
    predict: PredictFn,
    z: Tensor,
    goal: Tensor,
    candidates_abs: Tensor,
    state: Tensor,
    view: str,
    dims: list[int] | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Best of N absolute candidates (N, T, A) scored in `view` relative to `state` (S,).

    Returns (best window in `view` (T, A), best window absolute (T, A), all scores (N,)).
    """
    written = to_view(candidates_abs, state.expand(candidates_abs.shape[0], -1), view)
    scores = score_candidates(predict, z, goal, written, view, dims)
    best = int(scores.argmax())
    return written[best], candidates_abs[best], scores


def sample_smooth(
    n: int, offsets: Tensor, start: Tensor, low: float, high: float, knots: int, generator: torch.Generator
) -> Tensor:
    """Smooth random windows (n, T, A): piecewise-linear through random knots, starting at `start`."""
    a = start.shape[-1]
    knot_t = torch.linspace(0, float(offsets[-1]), knots + 1)
    values = torch.rand(n, knots, a, generator=generator) * (high - low) + low
    values = torch.cat([start.expand(n, 1, a), values], dim=1)  # (n, knots + 1, A)
    return interpolate_window(values, knot_t, offsets.float())


def interpolate_window(values: Tensor, times: Tensor, query: Tensor) -> Tensor:
    """Linear interpolation of values (n, K, A) known at times (K,) onto query times (T,)."""
    idx = torch.searchsorted(times, query.clamp(times[0], times[-1]), right=True).clamp(1, len(times) - 1)
    t0, t1 = times[idx - 1], times[idx]
    w = ((query - t0) / (t1 - t0).clamp_min(1e-9))[None, :, None]
    return values[:, idx - 1] * (1 - w) + values[:, idx] * w


def sample_from_bank(n: int, bank_rel: Tensor, state: Tensor, generator: torch.Generator) -> Tensor:
    """Training windows written relative to their own start state (M, T, A), re-anchored at `state`."""
    pick = torch.randint(0, bank_rel.shape[0], (n,), generator=generator)
    return from_view(bank_rel[pick], state.expand(n, -1), "rel")


def draw_candidates(
    cfg: PlannerConfig,
    offsets: Tensor,
    state: Tensor,
    action_dim: int,
    bank_rel: Tensor | None,
    generator: torch.Generator,
) -> Tensor:
    """First draw of absolute candidate windows (N, T, A) according to `cfg.select.sampler`."""
    n, sampler = cfg.num_candidates, cfg.select.sampler
    if sampler == "data" and bank_rel is None:
        raise ValueError("planner sampler 'data' needs a bank of training windows; use sampler 'smooth'.")
    n_data = 0 if bank_rel is None else {"data": n, "smooth": 0, "mixed": n // 2}[sampler]
    parts = []
    if n_data:
        parts.append(sample_from_bank(n_data, bank_rel, state, generator))
    if n - n_data:
        parts.append(
            sample_smooth(
                n - n_data,
                offsets,
                state[:action_dim],
                cfg.action_low,
                cfg.action_high,
                cfg.select.smooth_knots,
                generator,
            )
        )
    return torch.cat(parts).clamp(cfg.action_low, cfg.action_high)


def plan(
    predict: PredictFn,
    z: Tensor,
    goal: Tensor,
    state: Tensor,
    cfg: PlannerConfig,
    offsets: Tensor,
    action_dim: int,
    bank_rel: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> dict[str, Tensor]:
    """One decision: draw candidates, optionally refine by CEM, return the best.

    Args:
        z, goal: (D,) embedded current and goal latents; state: (S,) state at planning time.
        offsets: (T,) frame offsets of the window points; action_dim: A.
    Returns:
        {"window": best window in cfg.notation (T, A), "window_abs": (T, A), "score": ()}.
    """
    generator = generator or torch.Generator().manual_seed(cfg.seed)
    candidates = draw_candidates(cfg, offsets, state, action_dim, bank_rel, generator)
    best_view, best_abs, scores = select_window(
        predict, z, goal, candidates, state, cfg.notation, cfg.goal_dims
    )
    best_score, sel = scores.max(), cfg.select
    for _ in range(sel.cem_iterations):
        elites = candidates[scores.topk(sel.cem_elites).indices]
        mean, std = elites.mean(0), elites.std(0, unbiased=False).clamp(sel.cem_std_min, sel.cem_std_max)
        noise = torch.randn(cfg.num_candidates, *mean.shape, generator=generator)
        candidates = (mean + std * noise).clamp(cfg.action_low, cfg.action_high)
        candidates[0] = best_abs  # keep the incumbent so a round never makes the decision worse
        v, a, scores = select_window(predict, z, goal, candidates, state, cfg.notation, cfg.goal_dims)
        if scores.max() >= best_score:
            best_view, best_abs, best_score = v, a, scores.max()
    return {"window": best_view, "window_abs": best_abs, "score": best_score}


def window_to_steps(window_abs: Tensor, offsets: Tensor, n_steps: int) -> Tensor:
    """Per-env-step targets (n_steps, A) from a window (T, A) known at frame `offsets` (T,)."""
    query = torch.arange(n_steps, dtype=torch.float32)
    return interpolate_window(window_abs[None], offsets.float(), query)[0]
