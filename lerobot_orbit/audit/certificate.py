"""Admissibility certificate (paper section 3): is a transformation a relabelling or a new input?

- predictive parity (necessary): task R^2 from each view alone; the gap bounds the price of
  enforcing orbit-constancy (Theorem parity);
- reconstructibility (sufficient): ridge regression from one view to the other on the JOINT
  input (view + state), and on the action channel alone, which gives the false negative the
  paper warns of (abs/rel is a bijection only given s_t);
- verdict: `bijective` (reconstructible both ways and parity holds), `quotient` (parity holds but
  not reconstructible), `rejected` (parity fails).
"""

import numpy as np
import torch
from torch import Tensor

PARITY_TOL = 0.01
BIJECTIVE_R2 = 0.99


def standardise(x: Tensor, ref: Tensor) -> Tensor:
    return (x - ref.mean(0)) / ref.std(0).clamp_min(1e-8)


def ridge_fit_r2(
    x_train: Tensor, y_train: Tensor, x_test: Tensor, y_test: Tensor, alpha: float = 1e-5
) -> float:
    """Held-out R^2 (1 - SSE/SST over all outputs) of ridge regression x -> y, inputs standardised.

    `alpha` only keeps the solve well posed: at 1e-3 the penalty shrank exact linear inverses
    of differencing maps (step deltas: small differences of large, nearly collinear inputs)
    to R^2 0.986, under the 0.99 bar, while lossy maps scored the same at either value.
    """
    xs, xt = standardise(x_train, x_train).double(), standardise(x_test, x_train).double()
    xs = torch.cat([xs, torch.ones(len(xs), 1, dtype=xs.dtype)], 1)
    xt = torch.cat([xt, torch.ones(len(xt), 1, dtype=xt.dtype)], 1)
    eye = torch.eye(xs.shape[1], dtype=xs.dtype)
    eye[-1, -1] = 0  # the intercept is not penalised
    w = torch.linalg.solve(xs.T @ xs + alpha * len(xs) * eye, xs.T @ y_train.double())
    resid = y_test.double() - xt @ w
    sst = (y_test.double() - y_train.double().mean(0)).pow(2).sum()
    return float(1 - resid.pow(2).sum() / sst.clamp_min(1e-12))


def flat(x: Tensor) -> Tensor:
    return x.reshape(len(x), -1).float()


def reconstructibility(
    view_a: tuple[Tensor, Tensor], view_b: tuple[Tensor, Tensor], state: tuple[Tensor, Tensor]
) -> dict[str, float]:
    """R^2 of recovering each view from the other, jointly with the state and from the action alone.

    Each argument is a (train, test) pair of tensors with N rows. Reports the worse direction.
    """
    (a_tr, a_te), (b_tr, b_te), (s_tr, s_te) = [(flat(t), flat(u)) for t, u in (view_a, view_b, state)]
    joint_ab = ridge_fit_r2(torch.cat([a_tr, s_tr], 1), b_tr, torch.cat([a_te, s_te], 1), b_te)
    joint_ba = ridge_fit_r2(torch.cat([b_tr, s_tr], 1), a_tr, torch.cat([b_te, s_te], 1), a_te)
    only_ab = ridge_fit_r2(a_tr, b_tr, a_te, b_te)
    only_ba = ridge_fit_r2(b_tr, a_tr, b_te, a_te)
    return {"r2_joint": min(joint_ab, joint_ba), "r2_action_only": min(only_ab, only_ba)}


def predictive_parity(
    z: tuple[Tensor, Tensor], y: tuple[Tensor, Tensor], views: dict[str, tuple[Tensor, Tensor]]
) -> dict[str, float]:
    """Task R^2 of predicting y from [z, view] for each view alone, and the gap (max - min)."""
    (z_tr, z_te), (y_tr, y_te) = (flat(z[0]), flat(z[1])), (flat(y[0]), flat(y[1]))
    r2 = {
        v: ridge_fit_r2(torch.cat([z_tr, flat(tr)], 1), y_tr, torch.cat([z_te, flat(te)], 1), y_te)
        for v, (tr, te) in views.items()
    }
    return {**{f"task_r2_{v}": r for v, r in r2.items()}, "task_r2_gap": max(r2.values()) - min(r2.values())}


def verdict(parity_gap: float, r2_joint: float) -> str:
    if parity_gap > PARITY_TOL:
        return "rejected"
    return "bijective" if r2_joint >= BIJECTIVE_R2 else "quotient"


def certify(
    z: tuple[Tensor, Tensor],
    y: tuple[Tensor, Tensor],
    state: tuple[Tensor, Tensor],
    view_a: tuple[str, tuple[Tensor, Tensor]],
    view_b: tuple[str, tuple[Tensor, Tensor]],
) -> dict[str, object]:
    """Certificate of one axis: parity, reconstructibility and the verdict, with the numbers."""
    (name_a, a), (name_b, b) = view_a, view_b
    parity = predictive_parity(z, y, {name_a: a, name_b: b})
    recon = reconstructibility(a, b, state)
    return {
        "axis": f"{name_a}<->{name_b}",
        **parity,
        **recon,
        "verdict": verdict(parity["task_r2_gap"], recon["r2_joint"]),
    }


def summarise_window(windows: Tensor, how: str) -> Tensor:
    """Lossy window summaries (paper: first/mean/mean_std/concat form a lossy hierarchy)."""
    if how == "first":
        return windows[:, :1]
    if how == "mean":
        return windows.mean(1, keepdim=True)
    if how == "mean_std":
        return torch.cat([windows.mean(1, keepdim=True), windows.std(1, keepdim=True)], 1)
    if how == "concat":
        return windows
    raise ValueError(f"unknown window summary {how!r}; expected first, mean, mean_std or concat.")


def as_pairs(x: np.ndarray | Tensor, train_idx: np.ndarray, test_idx: np.ndarray) -> tuple[Tensor, Tensor]:
    x = torch.as_tensor(x)
    return x[train_idx], x[test_idx]
