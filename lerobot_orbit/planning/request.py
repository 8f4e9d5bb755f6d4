"""One decision's inputs (`PlanRequest`) and the planners that answer it (`PLANNERS`).

The policy builds one request per batch row and makes one call, `make_planner(cfg).plan(request)`;
each planner reads the fields it needs: `select` the one-hop `predict`, `control` the `outcome`
of whole windows and the `cost`.
"""

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

# predict(z (N, D), windows (N, T, A), view) -> (N, D): one hop of the model.
PredictFn = Callable[[Tensor, Tensor, str], Tensor]
# outcome(z (N, D'), absolute windows (N, T, A)) -> predicted latent at the deadline (N, D).
OutcomeFn = Callable[[Tensor, Tensor], Tensor]
# cost(predictions (N, D)) -> (N,); lower is better.
CostFn = Callable[[Tensor], Tensor]


@dataclass
class PlanRequest:
    """What one decision of one batch row needs (all tensors on the CPU)."""

    z: Tensor  # (D',) model input at t (the latent, and its velocity with `velocity`)
    goal: Tensor  # (D,) embedded goal latent
    state: Tensor  # (A,) the robot state at t, in action units
    offsets: Tensor  # (T,) frame offsets of the model's window points
    action_dim: int
    generator: torch.Generator
    bank_rel: Tensor | None = None  # training windows written relative to their start
    predict: PredictFn | None = None
    outcome: OutcomeFn | None = None
    cost: CostFn | None = None
    steps: int = 0  # env steps a control window spans
    remaining: int = 0  # env steps to the goal's deadline
    warm: Tensor | None = None  # the previous plan, shifted (T, A)
    goal_agent: Tensor | None = None  # where the agent must end, when the goal says


class SelectPlanner:
    """`select`: the paper's 32-candidate goal-conditioned selection (`planner.plan`)."""

    def __init__(self, cfg):
        self.cfg = cfg

    def plan(self, r: PlanRequest) -> dict[str, Tensor]:
        from lerobot_orbit.planning.planner import plan

        return plan(
            r.predict, r.z, r.goal, r.state, self.cfg, r.offsets, r.action_dim, r.bank_rel, r.generator
        )


class ControlPlanner:
    """`control`: the guarded receding-horizon planner (`control.plan_control`)."""

    def __init__(self, cfg):
        self.cfg = cfg

    def plan(self, r: PlanRequest) -> dict[str, Tensor]:
        from lerobot_orbit.planning.control import plan_control

        return plan_control(
            r.outcome,
            r.z,
            r.cost,
            r.state,
            self.cfg,
            r.steps,
            r.remaining,
            r.bank_rel,
            r.generator,
            r.warm,
            r.goal_agent,
        )


PLANNERS = {"select": SelectPlanner, "control": ControlPlanner}


def make_planner(cfg):
    """The planner `cfg.mode` names, configured by `cfg` (a `PlannerConfig`)."""
    return PLANNERS[cfg.mode](cfg)
