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

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lerobot_orbit.core.views import VIEWS, check_view_names

MODES: tuple[str, ...] = ("teacher", "pooled", "repaired", "orbit_mean")
TASKS: tuple[str, ...] = ("infonce", "mse")


# InfoNCE temperature, the paper's; the default of --orbit.temperature and --train.temperature.
TEMPERATURE = 0.1
# The paper's operating point for lambda in Eq. (repair); the default of every lambda flag.
PAPER_LAMBDA = 16.0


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
    views: Sequence[str],
    canonical: str,
    mode: str,
    lambda_: float,
    task: TaskLoss = "infonce",
    temperature: float = TEMPERATURE,
    teacher_predict: Callable[[str], Tensor] | None = None,
    disagreement: str | Callable[[Tensor], Tensor] | None = None,
) -> tuple[Tensor, dict[str, float]]:
    """The training objective for one batch under `mode`.

    Args:
        predict: view name -> predictions (B, D) of the model being trained.
        target: (B, D) true future.
        teacher_predict: view name -> teacher predictions, needed for `orbit_mean`.
    """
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


def check_mode(mode: str, views: Sequence[str], canonical: str, lambda_: float) -> None:
    """Validate the orbit settings with messages naming the offending flag."""
    if mode not in MODES:
        raise ValueError(f"Unknown --orbit.mode={mode!r}; expected one of {list(MODES)}.")
    check_view_names(list(views), flag="--orbit.views")
    from lerobot_orbit.core.views import NOTATIONS

    lossy = [v for v in views if NOTATIONS[v].lossy]
    if lossy:
        raise ValueError(
            f"--orbit.views has lossy notation(s) {lossy}: they are not relabellings of the window "
            "(the certificate rejects them) and cannot be executed; train on invertible ones."
        )
    if canonical not in views:
        raise ValueError(f"--orbit.canonical={canonical!r} must be one of --orbit.views={list(views)}.")
    if mode != "teacher" and len(views) < 2:
        raise ValueError(f"mode {mode!r} needs at least two --orbit.views, got {list(views)}.")
    if not isinstance(lambda_, (int, float)) or lambda_ != lambda_ or lambda_ < 0:
        raise ValueError(f"--orbit.lambda must be a number >= 0, got {lambda_!r}.")
    if mode == "repaired" and lambda_ == 0:
        raise ValueError("--orbit.mode=repaired needs --orbit.lambda > 0 (use --orbit.mode=pooled for 0).")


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
    them with `OrbitActionViewsStep` or `lerobot_orbit.core.views.make_views`).
    """

    def __init__(
        self,
        model: nn.Module,
        views: Sequence[str] = VIEWS,
        canonical: str = "abs",
        mode: str = "repaired",
        lambda_: float = PAPER_LAMBDA,
        task: str = "infonce",
        temperature: float = TEMPERATURE,
        teacher: nn.Module | None = None,
        disagreement: str | Callable[[Tensor, dict], Tensor] | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(model, ActionConditionedWorldModel):
            raise TypeError(
                f"{type(model).__name__} does not implement predict(batch, action_view) and target(batch)."
            )
        check_mode(mode, views, canonical, lambda_)
        self.model, self.teacher = model, teacher
        self.views, self.canonical, self.mode = list(views), canonical, mode
        self.lambda_, self.task, self.temperature = float(lambda_), task, temperature
        self.disagreement = disagreement

    def forward(self, batch: dict) -> tuple[Tensor, dict[str, float]]:
        teacher_predict = None
        if self.teacher is not None:
            teacher_predict = lambda v: self.teacher.predict(batch, v)  # noqa: E731
        task = self.task
        if callable(getattr(self.model, "task_loss", None)):
            task = lambda p, t: self.model.task_loss(p, t, batch)  # noqa: E731
        disagreement = self.disagreement
        if callable(disagreement):
            disagreement = lambda p: self.disagreement(p, batch)  # noqa: E731
        return orbit_objective(
            lambda v: self.model.predict(batch, v),
            self.model.target(batch),
            self.views,
            self.canonical,
            self.mode,
            self.lambda_,
            task,
            self.temperature,
            teacher_predict,
            disagreement,
        )
