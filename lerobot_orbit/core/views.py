"""Action views: the ways of writing one commanded action window.

A view `phi_v` maps the absolute window `a_{t:t+Delta}` (B, T, A) and the state at the window's
first frame `s_t` (B, S) to a presentation of the same trajectory. Two ship here:

- `abs`: the absolute targets as stored by most datasets,
- `rel`: deltas from the current state, `a_rel = a_abs - s_t` on the mapped dimensions.

Given `s_t` the views carry the same information (the admissibility certificate of the paper's
section 3 checks this on data). The conversion itself is LeRobot's `to_relative_actions` /
`to_absolute_actions`; this module adds the dimension mapping, the validation and the view
vocabulary used everywhere else in the project.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from lerobot.processor.relative_action_processor import to_absolute_actions, to_relative_actions
from torch import Tensor

# The pair every model is trained and audited on by default.
VIEWS: tuple[str, ...] = ("abs", "rel")
# The paper's action window: Delta = 4 s, 16 points sampled uniformly across it.
HORIZON_S = 4.0
WINDOW_POINTS = 16

# write(absolute window (B, T, A), anchor (B, A), mask (A,) bool) -> the window in the notation.
WriteFn = Callable[[Tensor, Tensor, Tensor], Tensor]


@dataclass(frozen=True)
class Notation:
    """One way of writing an action window: `write`, and `read` (its inverse) if it has one.

    `read` is None for a lossy summary (a window mean, a quantisation): the admissibility
    certificate rejects those, and nothing can execute them. Both take the anchor state (the
    state at the window's first frame, aligned with the action dims) and the mask of dims that
    are rewritten (a gripper excluded with `exclude_dims` stays absolute).
    """

    name: str
    write: WriteFn
    read: WriteFn | None
    doc: str

    @property
    def lossy(self) -> bool:
        return self.read is None


NOTATIONS: dict[str, Notation] = {}


def register_notation(name: str, write: WriteFn, read: WriteFn | None, doc: str) -> Notation:
    """Add a notation to the registry (a user's own re-writing, say); names are unique.

    `write(abs, anchor, mask)` and `read(written, anchor, mask)` get windows (B, T, A), anchors
    (B, A) and a bool mask (A,); they must not modify their inputs. `read(write(x)) == x` is
    what `tests/test_axes.py` checks for every registered invertible notation.
    """
    if name in NOTATIONS:
        raise ValueError(f"notation {name!r} is already registered.")
    NOTATIONS[name] = Notation(name, write, read, doc)
    return NOTATIONS[name]


def check_view_names(views: Sequence[str], flag: str = "views") -> None:
    """Raise a clear error for an unknown or duplicated view name."""
    unknown = [v for v in views if v not in NOTATIONS]
    if unknown:
        raise ValueError(f"Unknown view(s) {unknown} in {flag}; known views are {list(NOTATIONS)}.")
    if len(set(views)) != len(views):
        raise ValueError(f"Duplicated view in {flag}: {list(views)}.")


def view_key(view: str) -> str:
    """Batch key under which a view of the action window travels, e.g. `action.rel`."""
    return f"action.{view}"


def relative_mask(action_dim: int, exclude_dims: Sequence[int] = ()) -> list[bool]:
    """Which action dimensions are written relative to the state (a gripper, say, stays absolute)."""
    bad = [d for d in exclude_dims if not 0 <= d < action_dim]
    if bad:
        raise ValueError(f"exclude_dims {bad} out of range for an action of width {action_dim}.")
    return [d not in set(exclude_dims) for d in range(action_dim)]


def anchor_state(state: Tensor, action_dim: int, action_to_state: Sequence[int] | None = None) -> Tensor:
    """State aligned with the action dimensions.

    Args:
        state: (B, S) state at the window's first frame.
        action_dim: A, the action width.
        action_to_state: for each action dimension, the state index it is relative to. Needed when
            the action is wider than the state or the two are ordered differently.
    Returns:
        (B, A) anchor, column i = state[:, action_to_state[i]] (identity prefix when None).
    """
    if action_to_state is None:
        if action_dim > state.shape[-1]:
            raise ValueError(
                f"action is wider than observation.state ({action_dim} > {state.shape[-1]}) and no mapping "
                "was given: pass action_to_state (one state index per action dimension)."
            )
        return state[..., :action_dim]
    if len(action_to_state) != action_dim:
        raise ValueError(
            f"action_to_state has {len(action_to_state)} entries but the action has {action_dim} dimensions."
        )
    if max(action_to_state) >= state.shape[-1] or min(action_to_state) < 0:
        raise ValueError(
            f"action_to_state {list(action_to_state)} indexes outside a state of width {state.shape[-1]}."
        )
    return state[..., list(action_to_state)]


def check_action_state(action: Tensor, state: Tensor) -> None:
    """Validate an action window and its anchor state, naming the key and shapes on failure."""
    for key, value in (("action", action), ("observation.state", state)):
        if not isinstance(value, Tensor):
            raise TypeError(f"{key} must be a torch.Tensor, got {type(value).__name__}.")
        if not value.is_floating_point():
            raise TypeError(f"{key} must be a floating point tensor, got dtype {value.dtype}.")
        if not torch.isfinite(value).all():
            raise ValueError(f"{key} contains NaN or inf values (shape {tuple(value.shape)}).")
    if action.ndim not in (2, 3):
        raise ValueError(f"action must be (B, A) or (B, T, A), got shape {tuple(action.shape)}.")
    if state.ndim != 2:
        raise ValueError(f"observation.state must be (B, S) at this point, got shape {tuple(state.shape)}.")
    if action.shape[0] != state.shape[0]:
        raise ValueError(
            f"batch size mismatch: action has {action.shape[0]} rows (shape {tuple(action.shape)}), "
            f"observation.state has {state.shape[0]} (shape {tuple(state.shape)})."
        )


def _apply(
    fn: WriteFn,
    actions: Tensor,
    state: Tensor,
    exclude_dims: Sequence[int],
    action_to_state: Sequence[int] | None,
) -> Tensor:
    """Run a notation's map on (B, T, A) or (B, A) windows (a single action is a window of one)."""
    a = actions.shape[-1]
    anchor = anchor_state(state, a, action_to_state)
    mask = torch.tensor(relative_mask(a, exclude_dims), device=actions.device)
    single = actions.ndim == 2
    out = fn(actions[:, None] if single else actions, anchor, mask)
    return out[:, 0] if single else out


def to_view(
    actions_abs: Tensor,
    state: Tensor,
    view: str,
    exclude_dims: Sequence[int] = (),
    action_to_state: Sequence[int] | None = None,
) -> Tensor:
    """Write an absolute window (B, T, A) or (B, A) in `view`, relative to state (B, S)."""
    check_view_names([view])
    if view == "abs":
        return actions_abs.clone()
    if view == "rel":  # LeRobot's own conversion
        anchor = anchor_state(state, actions_abs.shape[-1], action_to_state)
        return to_relative_actions(actions_abs, anchor, relative_mask(actions_abs.shape[-1], exclude_dims))
    return _apply(NOTATIONS[view].write, actions_abs, state, exclude_dims, action_to_state)


def from_view(
    actions_v: Tensor,
    state: Tensor,
    view: str,
    exclude_dims: Sequence[int] = (),
    action_to_state: Sequence[int] | None = None,
) -> Tensor:
    """Inverse of `to_view`: the absolute window (B, T, A) or (B, A) from its `view` writing."""
    check_view_names([view])
    if view == "abs":
        return actions_v.clone()
    if view == "rel":
        anchor = anchor_state(state, actions_v.shape[-1], action_to_state)
        return to_absolute_actions(actions_v, anchor, relative_mask(actions_v.shape[-1], exclude_dims))
    notation = NOTATIONS[view]
    if notation.lossy:
        raise ValueError(
            f"notation {view!r} is lossy ({notation.doc}): it has no inverse, so its windows cannot be "
            "executed; train and plan in an invertible notation."
        )
    return _apply(notation.read, actions_v, state, exclude_dims, action_to_state)


def make_views(
    actions: Tensor,
    state: Tensor,
    views: Sequence[str] = VIEWS,
    stored: str = "abs",
    exclude_dims: Sequence[int] = (),
    action_to_state: Sequence[int] | None = None,
) -> dict[str, Tensor]:
    """Every requested view of one action window.

    Args:
        actions: (B, T, A) or (B, A), written in the `stored` view (what the dataset holds).
        state: (B, S) state at the window's first frame.
        views: which views to return.
        stored: the view the dataset stores; `rel` datasets get their `abs` view derived.
    Returns:
        {view: tensor shaped like `actions`}; inputs are never modified.
    """
    check_view_names(list(views))
    check_view_names([stored], flag="stored")
    check_action_state(actions, state)
    absolute = from_view(actions, state, stored, exclude_dims, action_to_state)
    return {v: to_view(absolute, state, v, exclude_dims, action_to_state) for v in views}


def window_indices(horizon_steps: int, points: int) -> list[int]:
    """Frame offsets of the action window: `points` samples uniformly across the horizon.

    At 10 fps and Delta = 4 s this is round(linspace(0, 39, 16)); offsets are whole frames so
    that LeRobot's `delta_timestamps` (multiples of 1/fps) accept them.
    """
    if points < 1 or horizon_steps < points:
        raise ValueError(f"need 1 <= points <= horizon_steps, got {points=} {horizon_steps=}.")
    return torch.linspace(0, horizon_steps - 1, points).round().long().tolist()


# Built-in notations ---------------------------------------------------------------------------
# abs and rel are dispatched to LeRobot's conversion in to_view/from_view; their entries here
# give them a place in the registry (and its documentation).
def _where(mask: Tensor, new: Tensor, old: Tensor) -> Tensor:
    return torch.where(mask, new, old)


def _step_delta(x: Tensor, s: Tensor, m: Tensor) -> Tensor:
    prev = torch.cat([s[:, None], x[:, :-1]], dim=1)
    return _where(m, x - prev, x)


def _step_delta_inv(d: Tensor, s: Tensor, m: Tensor) -> Tensor:
    return _where(m, s[:, None] + d.cumsum(dim=1), d)


def _chunk_rel(x: Tensor, s: Tensor, m: Tensor) -> Tensor:
    out = x - x[:, :1]
    out[:, 0] = x[:, 0]
    return _where(m, out, x)


def _chunk_rel_inv(c: Tensor, s: Tensor, m: Tensor) -> Tensor:
    out = c + c[:, :1]
    out[:, 0] = c[:, 0]
    return _where(m, out, c)


def _planar(fn: Callable[[Tensor, Tensor], tuple[Tensor, Tensor]], coupled: bool = False) -> WriteFn:
    """A map of the first two (planar x, y) dims; the others pass through.

    A `coupled` map (a rotation mixes x and y) is applied only when both dims are rewritten: with
    one of them excluded it would not be invertible, so the pair is then left as it is.
    """

    def apply(x: Tensor, s: Tensor, m: Tensor) -> Tensor:
        if x.shape[-1] < 2:
            raise ValueError("a planar notation needs at least two action dims (x, y).")
        if coupled and not bool(m[0] and m[1]):
            return x.clone()
        out = x.clone()
        out[..., 0], out[..., 1] = fn(x[..., 0], x[..., 1])
        return _where(m, out, x)

    return apply


def _scaled(factor: float) -> tuple[WriteFn, WriteFn]:
    return (lambda x, s, m: _where(m, x * factor, x)), (lambda x, s, m: _where(m, x / factor, x))


def _quantised(step: float) -> WriteFn:
    return lambda x, s, m: _where(m, torch.round(x / step) * step, x)


def _window_mean(x: Tensor, s: Tensor, m: Tensor) -> Tensor:
    return _where(m, x.mean(dim=1, keepdim=True).expand_as(x), x)


register_notation("abs", lambda x, s, m: x.clone(), lambda x, s, m: x.clone(), "absolute targets")
register_notation(
    "rel",
    lambda x, s, m: _where(m, x - s[:, None], x),
    lambda x, s, m: _where(m, x + s[:, None], x),
    "deltas from the state at the window's first frame",
)
register_notation(
    "step_delta",
    _step_delta,
    _step_delta_inv,
    "deltas between consecutive targets (the first from the state)",
)
register_notation(
    "chunk_rel", _chunk_rel, _chunk_rel_inv, "the first target absolute, the rest relative to it"
)
register_notation("milli", *_scaled(1000.0), "other units: every rewritten dim x 1000 (m -> mm)")
register_notation(
    "flip_x",
    _planar(lambda x, y: (-x, y)),
    _planar(lambda x, y: (-x, y)),
    "the opposite sign convention on the first dim",
)
register_notation(
    "rot90",
    _planar(lambda x, y: (-y, x), coupled=True),
    _planar(lambda x, y: (y, -x), coupled=True),
    "a base frame rotated by 90 degrees in the plane of the first two dims",
)
register_notation(
    "shifted",
    _planar(lambda x, y: (x + 100.0, y - 50.0)),
    _planar(lambda x, y: (x - 100.0, y + 50.0)),
    "a base frame translated by (+100, -50) in the plane of the first two dims",
)
register_notation("window_mean", _window_mean, None, "every target replaced by the window's mean (lossy)")
register_notation("quantised_64", _quantised(64.0), None, "targets rounded to a 64-unit grid (lossy)")
