"""Audit metrics (paper appendix A): retrieval rank, R@k, agreement, collapse, action selection,
rollout agreement, bootstrap intervals and the make/break verdict of Definition 1.

All functions take a `predict(z (N, D), windows (N, T, A), view) -> (N, D)` callable (the world
model's `predict` verb), plain tensors, and return numbers or tensors; nothing is logged here.
"""

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from lerobot_orbit.core.stats import bootstrap_ci
from lerobot_orbit.core.views import to_view

PredictFn = Callable[[Tensor, Tensor, str], Tensor]


def retrieval_ranks(preds: Tensor, pool: Tensor) -> Tensor:
    """1-based rank of the true future pool[i] among all of `pool` (N, D) by cosine to preds[i].

    Ties count against the prediction (a tie with the truth is not a win).
    """
    sims = F.normalize(preds, dim=-1) @ F.normalize(pool, dim=-1).T
    true = sims.diagonal()[:, None]
    return 1 + (sims > true).sum(1) + ((sims == true).sum(1) - 1)


def recall_at_k(ranks: Tensor, k: int = 10) -> float:
    return float((ranks <= k).float().mean())


def cosine(a: Tensor, b: Tensor) -> Tensor:
    """Per-row cosine (N,) between a and b (N, D)."""
    return F.cosine_similarity(a, b, dim=-1)


def agreement_stats(preds: Tensor) -> dict[str, float]:
    """Cross-view agreement of predictions (K, N, D): mean and worst over samples and view pairs."""
    k = preds.shape[0]
    i, j = torch.triu_indices(k, k, offset=1)
    cos = cosine(preds[i], preds[j])  # (pairs, N)
    return {"cos_mean": float(cos.mean()), "cos_worst": float(cos.min())}


def candidate_indices(n: int, n_candidates: int, generator: torch.Generator) -> Tensor:
    """(n, C) candidate rows: column 0 is the true row i, the rest are distinct other rows."""
    if n < n_candidates:
        raise ValueError(f"action selection needs at least {n_candidates} test samples, got {n}.")
    scores = torch.rand(n, n, generator=generator)
    scores.fill_diagonal_(-1.0)  # never draw the true window as a distractor
    others = scores.topk(n_candidates - 1, dim=1).indices
    return torch.cat([torch.arange(n)[:, None], others], dim=1)


def action_selection(
    predict: PredictFn,
    z: Tensor,
    target: Tensor,
    windows_abs: Tensor,
    states: Tensor,
    view: str,
    candidates: Tensor,
) -> float:
    """Top-1 of goal-conditioned selection over candidate windows, one batched pass.

    Every candidate is a commanded trajectory (an absolute window of some test sample) written in
    `view` relative to the CURRENT state, so the candidate set is the same in every view.

    Args:
        z, target: (N, D) embedded current and true future latents.
        windows_abs: (N, T, A); states: (N, S); candidates: (N, C), column 0 the true window.
    Returns:
        Fraction of samples whose true window scores strictly highest (chance 1/C).
    """
    n, c = candidates.shape
    flat = windows_abs[candidates.reshape(-1)]  # (N*C, T, A)
    anchor = states.repeat_interleave(c, dim=0)
    written = to_view(flat, anchor, view)
    preds = predict(z.repeat_interleave(c, dim=0), written, view).reshape(n, c, -1)
    scores = cosine(preds, target[:, None].expand_as(preds))
    return float((scores[:, 0] > scores[:, 1:].max(1).values).float().mean())


def rollout_agreement(
    predict: PredictFn, z0: Tensor, windows_abs: Tensor, states: Tensor, views: Sequence[str]
) -> dict[str, list[float]]:
    """Latent rollout agreement per hop (paper Table 4).

    Each hop feeds the model's own prediction back in, with the true window and the true state
    at that hop. z0: (N, D); windows_abs: (N, H, T, A); states: (N, H, S).
    Returns {"mean": [per hop], "worst": [per hop]} of cross-view cosine.
    """
    chains = {}
    for v in views:
        z, preds = z0, []
        for h in range(windows_abs.shape[1]):
            z = predict(z, to_view(windows_abs[:, h], states[:, h], v), v)
            preds.append(z)
        chains[v] = torch.stack(preds)  # (H, N, D)
    stacked = torch.stack([chains[v] for v in views])  # (K, H, N, D)
    per_hop = [agreement_stats(stacked[:, h]) for h in range(stacked.shape[1])]
    return {"mean": [p["cos_mean"] for p in per_hop], "worst": [p["cos_worst"] for p in per_hop]}


def make_break(
    delta_metric: np.ndarray, delta_dispersion: np.ndarray, epsilon: float, seed: int = 0
) -> dict[str, object]:
    """Definition 1: MAKE iff CI(delta dispersion) < 0 and CI(delta metric) >= -epsilon.

    Both deltas are per test sample (repaired minus reference), paired, metric higher-is-better.
    """
    ci_m = bootstrap_ci(delta_metric, seed=seed)
    ci_a = bootstrap_ci(delta_dispersion, seed=seed + 1)
    verdict = "MAKE" if ci_a[1] < 0 and ci_m[0] >= -epsilon else "BREAK"
    return {
        "verdict": verdict,
        "delta_metric_ci": list(ci_m),
        "delta_dispersion_ci": list(ci_a),
        "delta_metric_mean": float(np.mean(delta_metric)),
        "delta_dispersion_mean": float(np.mean(delta_dispersion)),
        "epsilon": epsilon,
    }
