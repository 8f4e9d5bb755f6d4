"""The planners behind one call, `make_planner(cfg).plan(request)`, and their registry `PLANNERS`.

The policy builds one `PlanRequest` per batch row (`planning/config.py`) and makes one call; each
planner reads the fields it needs: `select` the one-hop `predict`, `control` the `outcome` of
whole windows and the `cost`. The control planner also answers a whole batch at once,
`plan_rows(requests, outcome_rows)`, searching the rows side by side.
"""

import torch
from torch import Tensor

from lerobot_orbit.planning.config import PLANNER_MODES, PlannerConfig, PlanRequest, RowsOutcomeFn
from lerobot_orbit.planning.control import Search, control_search, in_lockstep
from lerobot_orbit.planning.planner import plan


class SelectPlanner:
    """`select`: the paper's 32-candidate goal-conditioned selection (`planner.plan`)."""

    def __init__(self, cfg: PlannerConfig):
        self.cfg = cfg

    def plan(self, r: PlanRequest) -> dict[str, Tensor]:
        return plan(
            r.predict, r.z, r.goal, r.state, self.cfg, r.offsets, r.action_dim, r.bank_rel, r.generator
        )


class ControlPlanner:
    """`control`: the guarded receding-horizon planner (`control.control_search`)."""

    def __init__(self, cfg: PlannerConfig):
        self.cfg = cfg

    def search(self, r: PlanRequest) -> Search:
        """The request's search, its scoring left to the caller."""
        return control_search(
            self.cfg, r.state, r.steps, r.remaining, r.bank_rel, r.generator, r.warm, r.goal_agent
        )

    def plan(self, r: PlanRequest) -> dict[str, Tensor]:
        """One row's decision: its candidates scored by its own outcome and cost."""

        def score(_rows: list[int], cands: list[Tensor]) -> list[tuple[Tensor, Tensor]]:
            pred = r.outcome(r.z.expand(cands[0].shape[0], -1), cands[0])
            return [(r.cost(pred), pred)]

        return in_lockstep([self.search(r)], score)[0]

    def plan_rows(self, requests: list[PlanRequest], outcome_rows: RowsOutcomeFn) -> list[dict[str, Tensor]]:
        """Every batch row's decision, the rows searched side by side (`control.in_lockstep`): each
        round's candidates of all rows go through the model in one pass per hop count (and per
        `every_hop`), and each row's candidates are scored by its own cost. Each row draws from its
        own generator, so its decision is the one `plan` makes for it alone, up to the model's
        float rounding."""
        searches = [self.search(r) for r in requests]

        def score(rows: list[int], cands: list[Tensor]) -> list[tuple[Tensor, Tensor]]:
            preds: dict[int, Tensor] = {}
            kinds = [(requests[i].hops, requests[i].every_hop) for i in rows]
            for hops, every in sorted(set(kinds)):
                group = [j for j, kind in enumerate(kinds) if kind == (hops, every)]
                z = torch.cat([requests[rows[j]].z.expand(len(cands[j]), -1) for j in group])
                state = torch.cat([requests[rows[j]].state.expand(len(cands[j]), -1) for j in group])
                out = outcome_rows(z, torch.cat([cands[j] for j in group]), state, hops, every)
                preds.update(zip(group, out.split([len(cands[j]) for j in group]), strict=True))
            return [(requests[i].cost(preds[j]), preds[j]) for j, i in enumerate(rows)]

        return in_lockstep(searches, score)


PLANNERS = {"select": SelectPlanner, "control": ControlPlanner}
assert tuple(PLANNERS) == PLANNER_MODES


def make_planner(cfg: PlannerConfig) -> SelectPlanner | ControlPlanner:
    """The planner `cfg.mode` names, configured by `cfg`."""
    return PLANNERS[cfg.mode](cfg)
