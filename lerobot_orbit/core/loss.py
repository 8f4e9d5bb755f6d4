"""The orbit-consistency objective, Eq. (repair) of the paper, and a wrapper for any world model.

    L = (1/K) sum_v l(g(z, phi_v(a)), y) + lambda * 2/(K(K-1)) sum_{v<w} d(g(z, phi_v(a)), g(z, phi_w(a)))

`l` is InfoNCE with in-batch negatives (direction targets) or squared error (regression
targets); `d` is 1 - cosine, squared distance, or a model's own. Modes:

- `teacher`: trained on the canonical view only; the other views are only evaluated,
- `pooled`: every view, lambda = 0,
- `repaired`: every view, lambda > 0 (paper operating point 16),
- `orbit_mean`: every view, target = normalised mean of a teacher's predictions over the views
  (the paper's negative control; Proposition no-Jensen says why it loses).

The wrapper protocol (`ActionConditionedWorldModel`) is two methods, so a model not written
for this project can be trained through `OrbitLoss`; a model with a task loss of its own (TD-MPC's
discounted, padding-masked consistency, see `lerobot_orbit.models.tdmpc`) adds a third,
`task_loss(pred, target, batch)`, and `OrbitLoss` uses it for `l`.
"""

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lerobot_orbit.core.config import MODES, PAPER_LAMBDA, TASKS, TEMPERATURE, OrbitConfig, check_mode

__all__ = [
    "MODES",
    "PAPER_LAMBDA",
    "TASKS",
    "TEMPERATURE",
    "ActionConditionedWorldModel",
    "OrbitLoss",
    "check_mode",
    "info_nce",
    "orbit_consistency_loss",
    "orbit_objective",
    "pairwise_disagreement",
]


def info_nce(pred: Tensor, target: Tensor, temperature: float = TEMPERATURE) -> Tensor:
    """InfoNCE of predictions (B, D) against targets (B, D), in-batch negatives, cosine logits."""
    logits = F.normalize(pred, dim=-1) @ F.normalize(target, dim=-1).T / temperature
    return F.cross_entropy(logits, torch.arange(pred.shape[0], device=pred.device))


TaskLoss = str | Callable[[Tensor, Tensor], Tensor]


def task_loss(
    pred: Tensor, target: Tensor, task: TaskLoss = "infonce", temperature: float = TEMPERATURE
) -> Tensor:
    """Per-view task loss `l`: InfoNCE for direction targets, mean squared error for regression,
    or a model's own `task(pred, target)`."""
    if callable(task):
        return task(pred, target)
    if task == "infonce":
        return info_nce(pred, target, temperature)
    if task == "mse":
        return F.mse_loss(pred, target)
    raise ValueError(f"Unknown task loss {task!r}; expected one of {list(TASKS)}.")


def pairwise_disagreement(preds: Tensor, kind: str = "cosine") -> Tensor:
    """Mean pairwise disagreement 2/(K(K-1)) sum_{v<w} mean_b d(p_v, p_w) over preds (K, B, D).

    Predictions (K, B, H, D) (a rollout of H hops) are compared hop by hop, averaged over hops.

    `cosine`: d = 1 - cos; `sq`: d = squared difference averaged over the D dimensions (the
    scale of the mean-squared-error task loss, so lambda weighs the two alike). Zero when all
    views coincide.
    """
    k = preds.shape[0]
    if k < 2:
        raise ValueError(f"disagreement needs K >= 2 views, got predictions of shape {tuple(preds.shape)}.")
    i, j = torch.triu_indices(k, k, offset=1, device=preds.device)
    if kind == "cosine":
        d = 1.0 - F.cosine_similarity(preds[i], preds[j], dim=-1)
    elif kind == "sq":
        d = (preds[i] - preds[j]).pow(2).mean(-1)
    else:
        raise ValueError(f"Unknown disagreement {kind!r}; expected 'cosine' or 'sq'.")
    return d.mean()


def orbit_consistency_loss(
    preds: Tensor,
    target: Tensor,
    lambda_: float,
    task: TaskLoss = "infonce",
    temperature: float = TEMPERATURE,
    disagreement: str | Callable[[Tensor], Tensor] | None = None,
) -> tuple[Tensor, dict[str, float]]:
    """Eq. (repair) over per-view predictions (K, B, D) and one target (B, D).

    `disagreement`: "cosine", "sq", a function of the stacked predictions, or None (cosine for
    InfoNCE, sq otherwise).

    Returns the scalar loss and an info dict with each view's task loss (`task_loss_v{k}`), the
    disagreement and the mean pairwise cosine agreement.
    """
    if lambda_ < 0:
        raise ValueError(f"lambda must be >= 0, got {lambda_=}.")
    per_view = torch.stack([task_loss(p, target, task, temperature) for p in preds])
    kind = disagreement or ("cosine" if task == "infonce" else "sq")
    loss = per_view.mean()
    info = {f"task_loss_v{k}": float(x) for k, x in enumerate(per_view.detach())}
    if preds.shape[0] >= 2:
        dis = kind(preds) if callable(kind) else pairwise_disagreement(preds, kind)
        if lambda_ > 0:
            loss = loss + lambda_ * dis
        info["disagreement"] = float(dis.detach())
        info["agreement"] = float(1.0 - pairwise_disagreement(preds.detach(), "cosine"))
    return loss, info


def orbit_mean_target(teacher_preds: Tensor) -> Tensor:
    """Normalised mean over views of teacher predictions (K, B, D) -> (B, D) (orbit-mean student)."""
    return F.normalize(teacher_preds.mean(0), dim=-1)


def orbit_objective(
    predict: Callable[[str], Tensor],
    target: Tensor,
    *,
    orbit: OrbitConfig,
    task: TaskLoss | None = None,
    teacher_predict: Callable[[str], Tensor] | None = None,
    disagreement: Callable[[Tensor], Tensor] | None = None,
) -> tuple[Tensor, dict[str, float]]:
    """Eq. (repair) for one batch under `orbit.mode`: the one entry point every trainer calls
    (the orbit_wm policy, the audit protocol, `OrbitLoss` around TD-MPC or a user's model).

    Args:
        predict: view name -> predictions (B, D) of the model being trained.
        target: (B, D) true future.
        orbit: views, canonical view, mode, lambda, task, temperature and disagreement.
        task: a model's own task loss `l(pred, target)` in place of `orbit.task`.
        teacher_predict: view name -> teacher predictions, needed for `orbit_mean`.
        disagreement: a model's own `d` over stacked predictions (K, ...), in place of
            `orbit.disagreement` (auto: cosine for InfoNCE, squared distance otherwise).
    """
    views, canonical, mode, lambda_ = list(orbit.views), orbit.canonical, orbit.mode, orbit.lambda_
    task, temperature = orbit.task if task is None else task, orbit.temperature
    if disagreement is None and orbit.disagreement in ("cosine", "sq"):
        disagreement = orbit.disagreement
    check_mode(mode, views, canonical, lambda_)
    if mode == "teacher":
        pred = predict(canonical)
        loss = task_loss(pred, target, task, temperature)
        info = {"task_loss_canonical": float(loss.detach())}
        with torch.no_grad():
            others = [pred.detach()] + [predict(v) for v in views if v != canonical]
            if len(others) >= 2:
                info["agreement"] = float(1.0 - pairwise_disagreement(torch.stack(others), "cosine"))
        return loss, info
    preds = torch.stack([predict(v) for v in views])
    if mode == "orbit_mean":
        if teacher_predict is None:
            raise ValueError("mode 'orbit_mean' needs a teacher: pass teacher_predict (a trained teacher).")
        with torch.no_grad():
            target = orbit_mean_target(torch.stack([teacher_predict(v) for v in views]))
        lambda_ = 0.0
    if mode == "pooled":
        lambda_ = 0.0
    return orbit_consistency_loss(preds, target, lambda_, task, temperature, disagreement)


@runtime_checkable
class ActionConditionedWorldModel(Protocol):
    """What `OrbitLoss` needs from a world model.

    - `predict(batch, action_view) -> (B, D)`: the predicted future when the action window is
      read from `batch["action.<action_view>"]`;
    - `target(batch) -> (B, D)`: the true future the prediction is scored against.

    Optional: `task_loss(pred, target, batch) -> scalar`, the model's own per-view loss `l`.
    `OrbitLoss(disagreement=f)` takes a model's own `d` as `f(preds (K, ...), batch) -> scalar`.
    """

    def predict(self, batch: dict, action_view: str) -> Tensor: ...

    def target(self, batch: dict) -> Tensor: ...


class OrbitLoss(nn.Module):
    """Eq. (repair) around any `ActionConditionedWorldModel`.

    `forward(batch) -> (loss, info)`; the batch must carry one `action.<view>` key per view (add
    them with `OrbitActionViewsStep` or `lerobot_orbit.core.views.make_views`). The settings are
    an `OrbitConfig`, or its fields as keywords (`OrbitLoss(model, mode="repaired", lambda_=16)`).
    """

    def __init__(
        self,
        model: nn.Module,
        orbit: OrbitConfig | None = None,
        *,
        teacher: nn.Module | None = None,
        disagreement: Callable[[Tensor, dict], Tensor] | None = None,
        **fields,
    ) -> None:
        super().__init__()
        if not isinstance(model, ActionConditionedWorldModel):
            raise TypeError(
                f"{type(model).__name__} does not implement predict(batch, action_view) and target(batch)."
            )
        if orbit is not None and fields:
            raise TypeError(f"pass an OrbitConfig or its fields, not both (got {sorted(fields)}).")
        self.orbit = orbit or OrbitConfig(**fields)
        check_mode(self.orbit.mode, self.orbit.views, self.orbit.canonical, self.orbit.lambda_)
        self.model, self.teacher, self.disagreement = model, teacher, disagreement

    def forward(self, batch: dict) -> tuple[Tensor, dict[str, float]]:
        teacher_predict = None
        if self.teacher is not None:
            teacher_predict = lambda v: self.teacher.predict(batch, v)  # noqa: E731
        task = None
        if callable(getattr(self.model, "task_loss", None)):
            task = lambda p, t: self.model.task_loss(p, t, batch)  # noqa: E731
        disagreement = None
        if self.disagreement is not None:
            disagreement = lambda p: self.disagreement(p, batch)  # noqa: E731
        return orbit_objective(
            lambda v: self.model.predict(batch, v),
            self.model.target(batch),
            orbit=self.orbit,
            task=task,
            teacher_predict=teacher_predict,
            disagreement=disagreement,
        )
