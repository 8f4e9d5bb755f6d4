"""Receding-horizon control with a world model that is not fooled by its own errors.

A free optimiser (CEM over unconstrained knots) finds windows where the model's error happens to
predict a low cost, and executes them. This planner searches only where the model was trained:

1. rounds of 32 candidates drawn from the data manifold: training windows re-anchored at the
   current state, and smooth local wanders (the behaviour mix the control data holds), plus the
   previous plan shifted by the steps already executed (warm start);
2. a few rounds of small smooth perturbations of the best window (bounded, so the search stays
   next to windows the model knows);
3. every candidate is scored by the cost the success test uses, in the cost space the caller
   supplies (pixels for PushT), predicted for all 32 candidates in one batched pass.

The goal has a deadline: `remaining` env steps. When the caller knows where the agent must end
(`goal_agent`), half of each round ends on it, since success asks for the agent there too; a
window's steps after the deadline hold its last target, so the state at the model's horizon is
the state at the deadline.
"""

from collections.abc import Callable, Generator

import torch
from torch import Tensor

from lerobot_orbit.core.views import from_view
from lerobot_orbit.planning.config import PlannerConfig
from lerobot_orbit.planning.planner import interpolate_window


def hold_after(windows: Tensor, remaining: int) -> Tensor:
    """Windows (N, T, A) whose targets from step `remaining` on repeat the target at remaining - 1."""
    if remaining >= windows.shape[1]:
        return windows
    out = windows.clone()
    out[:, remaining:] = windows[:, remaining - 1 : remaining]
    return out


def end_on(windows: Tensor, goal_agent: Tensor, remaining: int, ramp: int = 5) -> Tensor:
    """Windows (N, T, A) bent to reach `goal_agent` (A,) at step remaining - 1 and stay there.

    The last `ramp` steps before the deadline blend linearly from the window to the goal.
    """
    t = torch.arange(windows.shape[1], dtype=windows.dtype)
    start = max(remaining - ramp, 0)
    alpha = ((t - start + 1) / (remaining - start)).clamp(0, 1)[None, :, None]
    return windows * (1 - alpha) + goal_agent * alpha


def local_wanders(n: int, start: Tensor, steps: int, reach: float, generator: torch.Generator) -> Tensor:
    """Smooth windows (n, steps, A) through 1-3 random waypoints within `reach` of `start` (A,)."""
    a = start.shape[-1]
    knots = 3
    offsets = torch.cumsum((torch.rand(n, knots, a, generator=generator) * 2 - 1) * reach, dim=1)
    values = torch.cat([start.expand(n, 1, a), start + offsets], dim=1)
    times = torch.linspace(0, steps - 1, knots + 1)
    return interpolate_window(values, times, torch.arange(steps, dtype=torch.float32))


def smooth_noise(n: int, steps: int, a: int, std: float, generator: torch.Generator) -> Tensor:
    """Smooth perturbations (n, steps, A): linear through 4 knots of N(0, std), zero at step 0."""
    knots = torch.randn(n, 4, a, generator=generator) * std
    values = torch.cat([torch.zeros(n, 1, a), knots], dim=1)
    times = torch.linspace(0, steps - 1, 5)
    return interpolate_window(values, times, torch.arange(steps, dtype=torch.float32))


def propose(
    cfg: PlannerConfig,
    state: Tensor,
    steps: int,
    bank_rel: Tensor | None,
    generator: torch.Generator,
) -> Tensor:
    """One round's absolute candidates (N, T, A) from the data manifold."""
    n, _a = cfg.num_candidates, state.shape[-1]
    n_bank = 0 if bank_rel is None else n // 2
    parts = []
    if n_bank:
        pick = torch.randint(0, bank_rel.shape[0], (n_bank,), generator=generator)
        parts.append(from_view(bank_rel[pick], state.expand(n_bank, -1), "rel"))
    parts.append(local_wanders(n - n_bank, state, steps, cfg.control.wander_reach, generator))
    return torch.cat(parts)


def finish(candidates: Tensor, cfg: PlannerConfig, remaining: int, goal_agent: Tensor | None) -> Tensor:
    """Clamp to the workspace, hold after the deadline, and end half the candidates on the goal."""
    out = hold_after(candidates.clamp(cfg.action_low, cfg.action_high), remaining)
    if goal_agent is not None:
        half = out.shape[0] // 2
        out = torch.cat([end_on(out[:half], goal_agent, remaining), out[half:]])
    return out


# A search yields the candidates (N, T, A) it wants scored and is sent back their
# (costs (N,), predictions (N, D)); it returns the decision.
Search = Generator[Tensor, tuple[Tensor, Tensor], dict[str, Tensor]]


def control_search(
    cfg: PlannerConfig,
    state: Tensor,
    steps: int,
    remaining: int,
    bank_rel: Tensor | None,
    generator: torch.Generator,
    warm: Tensor | None = None,
    goal_agent: Tensor | None = None,
) -> Search:
    """One decision's search. z is not needed: the scoring is left to whoever drives the search
    (`in_lockstep`), so that the rows of a batch are scored in one pass of the model per round.
    state: (A,) agent at t. The decision is {"window_abs": (T, A), "cost": (), "prediction": (D,)}."""
    # The proposal rounds do not depend on each other: draw them in order, score them in one pass
    # (the same candidates and the same pick as round by round, in a fraction of the time).
    ctl = cfg.control
    rounds = [propose(cfg, state, steps, bank_rel, generator) for _ in range(ctl.rounds)]
    if warm is not None:
        rounds[0][0] = warm
    cands = torch.cat([finish(r, cfg, remaining, goal_agent) for r in rounds])
    costs, preds = yield cands
    i = int(costs.argmin())
    best, best_cost, best_pred = cands[i], costs[i], preds[i]
    k = max(1, min(ctl.refine_elites, cfg.num_candidates))
    top = costs.topk(k, largest=False).indices
    elites, elite_costs = cands[top], costs[top]
    for _ in range(ctl.refine_rounds):  # perturb the best k so far (k = 1: the best alone)
        noise = smooth_noise(cfg.num_candidates, steps, state.shape[-1], ctl.refine_std, generator)
        parents = elites.repeat_interleave(-(-cfg.num_candidates // k), dim=0)[: cfg.num_candidates]
        cands = parents + noise
        cands[0] = best
        cands = finish(cands, cfg, remaining, goal_agent)
        costs, preds = yield cands
        i = int(costs.argmin())
        if costs[i] < best_cost:
            best, best_cost, best_pred = cands[i], costs[i], preds[i]
        if k > 1:
            pool, pool_costs = torch.cat([elites, cands]), torch.cat([elite_costs, costs])
            keep = pool_costs.topk(k, largest=False).indices
            elites, elite_costs = pool[keep], pool_costs[keep]
        else:
            elites = best[None]
    return {"window_abs": best, "cost": best_cost, "prediction": best_pred}


# score(rows, candidates of each) -> (costs, predictions) of each.
RowsScoreFn = Callable[[list[int], list[Tensor]], list[tuple[Tensor, Tensor]]]


def in_lockstep(searches: list[Search], score: RowsScoreFn) -> list[dict[str, Tensor]]:
    """Run searches side by side: at each round, `score` gets the indices of the unfinished
    searches and their candidates, and answers (costs, predictions) for each; returns each
    search's decision. Each search draws from its own generator, so its decision is the one it
    makes alone, whatever runs beside it."""
    pending = {i: next(s) for i, s in enumerate(searches)}
    decisions: dict[int, dict[str, Tensor]] = {}
    while pending:
        rows = list(pending)
        for i, answer in zip(rows, score(rows, [pending[i] for i in rows]), strict=True):
            try:
                pending[i] = searches[i].send(answer)
            except StopIteration as done:
                decisions[i] = done.value
                del pending[i]
    return [decisions[i] for i in range(len(searches))]


def shift_plan(window_abs: Tensor, executed: int) -> Tensor:
    """The previous plan (T, A) advanced by `executed` steps, its last target held (warm start)."""
    tail = window_abs[-1:].expand(executed, -1)
    return torch.cat([window_abs[executed:], tail])
