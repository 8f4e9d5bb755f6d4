"""Certify a transformation of your own and measure a predictor under it (paper section 3, Def. 1).

Nothing here knows about robots or action windows. A transformation family is given as views:
every sample written K ways, `views (K, N, D)`, view 0 the canonical presentation (the one a
teacher is trained on) and views 1..K-1 drawn from the nuisance sampler. From there:

- `certify_views`: the admissibility certificate (predictive parity over every view, ridge
  reconstructibility of every view from the canonical one, jointly with side information the
  predictor also has), with the verdict `bijective` / `quotient` / `rejected`;
- `orbit_dispersion`: per-sample dispersion of a predictor's outputs over the orbit (variance for
  regression outputs, mean pairwise total variation for class probabilities);
- `fit_regressor`: a small MLP trained as a teacher (canonical view), pooled (every view, lambda
  0) or repaired (Eq. (repair) with squared error and squared disagreement);
- `fit_classifier` / `distill_orbit_mean`: a teacher classifier and the student fitted to the
  teacher's orbit-mean probabilities (Algorithm audit-and-repair for probability outputs);
- `make_break` (re-exported from `metrics`): Definition 1 on the per-sample deltas.

`examples/appendix/` applies them to the paper's appendix systems (Kepler, Lorenz, circular shift,
node permutation, a Lennard-Jones cluster).
"""

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lerobot_orbit.audit.certificate import predictive_parity, reconstructibility, verdict
from lerobot_orbit.audit.metrics import make_break  # noqa: F401  (part of this module's API)
from lerobot_orbit.core.loss import PAPER_LAMBDA, orbit_consistency_loss

Lift = Callable[[Tensor], Tensor]


def split_rows(n: int, n_test: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded split of n rows into (train, test) index arrays, test of size n_test."""
    if not 0 < n_test < n:
        raise ValueError(f"n_test must be in (0, {n}), got {n_test}.")
    order = np.random.default_rng(seed).permutation(n)
    return np.sort(order[n_test:]), np.sort(order[:n_test])


def check_views(views: Tensor, target: Tensor) -> None:
    if views.ndim != 3 or views.shape[0] < 2:
        raise ValueError(f"views must be (K >= 2, N, D), got {tuple(views.shape)}.")
    if target.shape[0] != views.shape[1]:
        raise ValueError(f"target has {target.shape[0]} rows but views have {views.shape[1]} samples.")


def certify_views(
    views: Tensor,
    target: Tensor,
    train: np.ndarray,
    test: np.ndarray,
    side: Tensor | None = None,
    lift: Lift | None = None,
) -> dict[str, object]:
    """The certificate of one transformation family.

    Args:
        views: (K, N, D) every sample in K presentations, view 0 canonical.
        target: (N,) or (N, T) what is predicted (invariant under the family).
        train, test: row indices of the ridge fits.
        side: (N, S) information the predictor has besides the view (the robot axis's state);
            reconstructibility is measured jointly with it, and from the view alone.
        lift: features the parity ridge reads, `lift(view (N, D)) -> (N, F)` (e.g. quadratic
            monomials for a quadratic target); identity if None.

    Returns parity per view and its gap, the worst joint and view-only reconstruction R^2 of any
    view from the canonical one (either direction), and the verdict.
    """
    check_views(views, target)
    lift = lift or (lambda x: x)
    y = target.reshape(len(target), -1)
    side = torch.zeros(views.shape[1], 0, dtype=views.dtype) if side is None else side

    def pair(x: Tensor) -> tuple[Tensor, Tensor]:
        return x[train], x[test]

    parity = predictive_parity(pair(side), pair(y), {f"v{k}": pair(lift(v)) for k, v in enumerate(views)})
    recon = [reconstructibility(pair(views[0]), pair(views[k]), pair(side)) for k in range(1, len(views))]
    joint = min(r["r2_joint"] for r in recon)
    only = min(r["r2_action_only"] for r in recon)
    r2 = {k: v for k, v in parity.items() if k.startswith("task_r2_v")}
    return {
        "task_r2_min": min(r2.values()),
        "task_r2_max": max(r2.values()),
        "task_r2_gap": parity["task_r2_gap"],
        "r2_joint": joint,
        "r2_view_only": only,
        "verdict": verdict(parity["task_r2_gap"], joint),
    }


def orbit_dispersion(preds: Tensor) -> Tensor:
    """Per-sample dispersion (N,) of regression outputs (K, N) or (K, N, T) over the K views:
    the standard deviation across views (population), averaged over output dims, in the
    target's units (0 for an orbit-constant predictor)."""
    preds = preds.reshape(preds.shape[0], preds.shape[1], -1)
    return preds.std(0, unbiased=False).mean(-1)


def tv_dispersion(probs: Tensor) -> Tensor:
    """Per-sample mean pairwise total variation (N,) between class probabilities (K, N, C)."""
    k = probs.shape[0]
    i, j = torch.triu_indices(k, k, offset=1)
    return 0.5 * (probs[i] - probs[j]).abs().sum(-1).mean(0)


def mlp(d_in: int, d_out: int, hidden: int, depth: int, dtype: torch.dtype) -> nn.Module:
    """`depth` linear layers with GELU between them (the project's predictor convention)."""
    dims = [d_in] + [hidden] * (depth - 1) + [d_out]
    layers: list[nn.Module] = []
    for a, b in zip(dims[:-1], dims[1:], strict=True):
        layers += [nn.Linear(a, b), nn.GELU()]
    return nn.Sequential(*layers[:-1]).to(dtype)


class Standardised(nn.Module):
    """A network between fixed input and output standardisations (train-split statistics)."""

    def __init__(self, net: nn.Module, x: Tensor, y: Tensor) -> None:
        super().__init__()
        self.net = net
        self.register_buffer("x_mean", x.mean(0))
        self.register_buffer("x_std", x.std(0).clamp_min(1e-8))
        self.register_buffer("y_mean", y.mean(0))
        self.register_buffer("y_std", y.std(0).clamp_min(1e-8))

    def forward(self, x: Tensor) -> Tensor:
        return self.net((x - self.x_mean) / self.x_std) * self.y_std + self.y_mean


def fit_regressor(
    views: Tensor,
    target: Tensor,
    mode: str = "teacher",
    lambda_: float = 0.0,
    steps: int = 600,
    hidden: int = 64,
    depth: int = 3,
    batch_size: int = 128,
    lr: float = 1e-3,
    seed: int = 0,
) -> nn.Module:
    """An MLP from a view (D,) to the target (T,), on the training rows `views (K, N, D)`.

    `teacher`: canonical view only; `pooled`: every view, lambda 0; `repaired`: every view with
    Eq. (repair), squared-error task loss and squared disagreement in standardised target units.
    Trained in the views' dtype (float64 keeps round-off visible).
    """
    if mode not in ("teacher", "pooled", "repaired"):
        raise ValueError(f"mode must be teacher, pooled or repaired, got {mode!r}.")
    torch.manual_seed(seed)
    y = target.reshape(len(target), -1).to(views.dtype)
    model = Standardised(mlp(views.shape[-1], y.shape[1], hidden, depth, views.dtype), views[0], y)
    used = views[:1] if mode == "teacher" else views
    scale, lam = model.y_std, lambda_ if mode == "repaired" else 0.0

    def loss_of(rows: Tensor) -> Tensor:
        preds = torch.stack([model(v[rows]) for v in used]) / scale
        return orbit_consistency_loss(preds, y[rows] / scale, lam, task="mse", disagreement="sq")[0]

    return optimise(model, loss_of, y.shape[0], steps, batch_size, lr, seed)


def optimise(
    model: nn.Module,
    loss_of: Callable[[Tensor], Tensor],
    n: int,
    steps: int,
    batch_size: int,
    lr: float,
    seed: int,
) -> nn.Module:
    """Adam on `loss_of(rows)` for random batches of rows out of n (seeded); the model in eval mode."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    with torch.enable_grad():  # a caller may have turned gradients off (an evaluation CLI does)
        for _ in range(steps):
            loss = loss_of(torch.randint(0, n, (min(batch_size, n),), generator=gen))
            opt.zero_grad()
            loss.backward()
            opt.step()
    return model.eval()


def predict_views(model: nn.Module, views: Tensor) -> Tensor:
    """Outputs (K, N, T) of `model` on every view."""
    with torch.no_grad():
        return torch.stack([model(v) for v in views])


def fit_classifier(
    x: Tensor,
    labels: Tensor | None = None,
    soft: Tensor | None = None,
    n_classes: int = 2,
    steps: int = 800,
    hidden: int = 64,
    lr: float = 3e-3,
    seed: int = 0,
) -> nn.Module:
    """An MLP classifier on inputs x (N, D) (or (K, N, D), every view a training sample), fitted
    to hard `labels` (N,) or to soft targets `soft` (N, C); returns logits."""
    if (labels is None) == (soft is None):
        raise ValueError("pass exactly one of labels= or soft=.")
    torch.manual_seed(seed)
    flat = x.reshape(-1, x.shape[-1])
    reps = flat.shape[0] // (labels if labels is not None else soft).shape[0]
    target = F.one_hot(labels, n_classes).to(flat.dtype) if labels is not None else soft.to(flat.dtype)
    target = target.repeat(reps, 1)
    dummy = torch.zeros(flat.shape[0], 1, dtype=flat.dtype)
    model = Standardised(mlp(flat.shape[1], n_classes, hidden, 2, flat.dtype), flat, dummy)
    model.y_mean.zero_()  # logits are not standardised
    model.y_std.fill_(1.0)

    def loss_of(rows: Tensor) -> Tensor:
        return -(target[rows] * F.log_softmax(model(flat[rows]), -1)).sum(-1).mean()

    return optimise(model, loss_of, flat.shape[0], steps, 256, lr, seed)


def class_probs(model: nn.Module, views: Tensor) -> Tensor:
    """Class probabilities (K, N, C) of a classifier on every view (K, N, D)."""
    with torch.no_grad():
        return torch.stack([F.softmax(model(v), -1) for v in views])


def distill_orbit_mean(teacher: nn.Module, views: Tensor, n_classes: int, seed: int = 0, **kw) -> nn.Module:
    """The student fitted on every view to the teacher's orbit-mean probabilities (the paper's
    distillation step for probability outputs)."""
    soft = class_probs(teacher, views).mean(0)
    return fit_classifier(views, soft=soft, n_classes=n_classes, seed=seed, **kw)


def reduction(before: float, after: float, floor: float = 1e-9) -> float | None:
    """Relative dispersion reduction 1 - after/before; None where `before` is at round-off
    (there is no departure to remove)."""
    return None if before <= floor else 1.0 - after / before


def summarise_seeds(rows: Sequence[dict]) -> dict:
    """Mean and std over seeds of every numeric entry; strings (verdicts) listed per seed."""
    out: dict = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        if all(isinstance(v, (int, float)) for v in values):
            out[key] = {"mean": float(np.mean(values)), "std": float(np.std(values)), "per_seed": values}
        else:
            out[key] = values
    return out


def audit_axis(
    views: Tensor,
    target: Tensor,
    n_test: int,
    seed: int,
    lift: Lift | None = None,
    side: Tensor | None = None,
    lambda_: float = PAPER_LAMBDA,
    epsilon: float = 0.05,
    **fit,
) -> dict:
    """One seed of the appendix protocol on a regression axis: certificate, then the teacher,
    pooled and repaired regressors' dispersion over the orbit and error on the test rows, the
    reduction, and make/break of the repaired model against the teacher (metric: minus the
    squared error on the canonical view, in units of the target's variance; tolerance epsilon).
    """
    check_views(views, target)
    train, test = split_rows(views.shape[1], n_test, seed)
    y = target.reshape(len(target), -1)
    out = certify_views(views, target, train, test, side=side, lift=lift)
    var = float(y[train].var(0).mean())
    per_sample = {}
    for mode, lam in (("teacher", 0.0), ("pooled", 0.0), ("repaired", lambda_)):
        model = fit_regressor(views[:, train], y[train], mode, lam, seed=seed, **fit)
        preds = predict_views(model, views[:, test])
        disp = orbit_dispersion(preds)
        err = (preds[0] - y[test]).pow(2).mean(-1) / var
        per_sample[mode] = (disp, err)
        out[f"dispersion_{mode}"] = float(disp.mean())
        out[f"error_{mode}"] = float(err.mean())
    out["reduction_repaired"] = reduction(out["dispersion_teacher"], out["dispersion_repaired"])
    out["reduction_pooled"] = reduction(out["dispersion_teacher"], out["dispersion_pooled"])
    (d_t, e_t), (d_r, e_r) = per_sample["teacher"], per_sample["repaired"]
    mb = make_break((e_t - e_r).numpy(), (d_r - d_t).numpy(), epsilon, seed=seed)
    # Definition 1 asks for a dispersion to remove; at round-off there is none to judge.
    out["make_break"] = mb["verdict"] if out["reduction_repaired"] is not None else "n/a"
    out["delta_dispersion_ci"] = mb["delta_dispersion_ci"]
    return out
