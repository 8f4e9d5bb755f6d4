"""The planner interface: its config (`PlannerConfig`), one decision's inputs (`PlanRequest`) and
the planners that answer it (`PLANNERS`).

The policy builds one request per batch row and makes one call, `make_planner(cfg).plan(request)`;
each planner reads the fields it needs: `select` the one-hop `predict`, `control` the `outcome`
of whole windows and the `cost`. The control planner also answers a whole batch at once,
`plan_rows(requests, outcome_rows)`, searching the rows side by side. `PlannerConfig` holds what
every planner reads (candidates, notation, receding horizon, bounds, goal, seed, bank) and one
group per planner, `select` and `control`, each defined beside its planner.
"""

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from lerobot_orbit.core.views import check_view_names
from lerobot_orbit.envs import env_adapter
from lerobot_orbit.planning.control import ControlConfig, control_search, in_lockstep
from lerobot_orbit.planning.planner import SelectConfig, plan

# predict(z (N, D), windows (N, T, A), view) -> (N, D): one hop of the model.
PredictFn = Callable[[Tensor, Tensor, str], Tensor]
# outcome(z (N, D'), absolute windows (N, T, A)) -> predicted latent at the deadline (N, D).
OutcomeFn = Callable[[Tensor, Tensor], Tensor]
# cost(predictions (N, D)) -> (N,); lower is better.
CostFn = Callable[[Tensor], Tensor]
# outcome_rows(z (N, D'), absolute windows (N, T, A), states (N, A), hops, every_hop) -> (N, D),
# or (N, hops, D) with every_hop: the outcome of candidates from several batch rows in one pass,
# each with its own row's z and state.
RowsOutcomeFn = Callable[[Tensor, Tensor, Tensor, int, bool], Tensor]


@dataclass
class PlannerConfig:
    """Knobs of the planner used by `select_action`, lerobot-eval and lerobot-orbit-plan-eval."""

    # select: the paper's one-shot goal-conditioned selection; control: rounds on the data manifold.
    mode: str = "select"
    # Candidates per decision (32 is the paper's protocol).
    num_candidates: int = 32
    # View the candidates are written in when the model scores them: abs or rel.
    notation: str = "abs"
    # Receding horizon: execute the first k env steps of the chosen window, then replan.
    n_action_steps: int = 8
    # The environment adapter (lerobot_orbit.envs) that supplies the action bounds and the
    # fixed goal; the fields below left unset take its values.
    env: str = "pusht"
    # Action bounds (pusht: [0, 512] on both axes).
    action_low: float | None = None
    action_high: float | None = None
    # The fixed goal (pusht: the block's pose x, y, theta = 256, 256, pi/4).
    goal_pose: list[float] | None = None
    # Latent dimensions the goal is scored on (None = all, or the encoder's BLOCK_DIMS for a
    # fixed goal: a goal pose says nothing about where the agent should be).
    goal_dims: list[int] | None = None
    seed: int = 0
    # Training windows kept in the checkpoint for the data-manifold samplers.
    bank_size: int = 1024
    # Each planner's own settings.
    select: SelectConfig = field(default_factory=SelectConfig)
    control: ControlConfig = field(default_factory=ControlConfig)

    def __post_init__(self) -> None:
        env = env_adapter(self.env)
        self.action_low = env.action_low if self.action_low is None else self.action_low
        self.action_high = env.action_high if self.action_high is None else self.action_high
        self.goal_pose = list(env.default_goal) if self.goal_pose is None else self.goal_pose
        check_view_names([self.notation], flag="--policy.planner.notation")
        if self.mode not in PLANNERS:
            raise ValueError(f"Unknown planner mode {self.mode!r}; expected one of {list(PLANNERS)}.")
        if self.num_candidates < 2:
            raise ValueError(f"need num_candidates >= 2, got {self.num_candidates}.")
        self.select.validate(self.num_candidates)
        self.control.validate()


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
    refine_std: float | None = None  # the refinement's perturbation, when not control.refine_std
    hops: int = 0  # hops of the model `outcome` rolls out (to the deadline)
    every_hop: bool = False  # `outcome` answers every hop's prediction (N, hops, D), `cost` reads them
    extra: Tensor | None = None  # absolute windows (E, T, A) the caller adds to the first round
    # adjust(predictions, the candidates (N, T, A)) -> predictions: the caller's correction of a
    # row's predictions before its cost reads them (the fixed goal's contact gate)
    adjust: Callable[[Tensor, Tensor], Tensor] | None = None


class SelectPlanner:
    """`select`: the paper's 32-candidate goal-conditioned selection (`planner.plan`)."""

    def __init__(self, cfg):
        self.cfg = cfg

    def plan(self, r: PlanRequest) -> dict[str, Tensor]:
        return plan(
            r.predict, r.z, r.goal, r.state, self.cfg, r.offsets, r.action_dim, r.bank_rel, r.generator
        )


class ControlPlanner:
    """`control`: the guarded receding-horizon planner (`control.plan_control`)."""

    def __init__(self, cfg):
        self.cfg = cfg

    def search(self, r: PlanRequest):
        """The request's search (`control.control_search`), its scoring left to the caller."""
        return control_search(
            self.cfg,
            r.state,
            r.steps,
            r.remaining,
            r.bank_rel,
            r.generator,
            r.warm,
            r.goal_agent,
            r.refine_std,
            r.extra,
        )

    def plan(self, r: PlanRequest) -> dict[str, Tensor]:
        """One row's decision (`control.plan_control`): its candidates scored by its own outcome and cost."""

        def score(_rows: list[int], cands: list[Tensor]) -> list[tuple[Tensor, Tensor]]:
            pred = r.outcome(r.z.expand(cands[0].shape[0], -1), cands[0])
            pred = pred if r.adjust is None else r.adjust(pred, cands[0])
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
                for j, pred in zip(group, out.split([len(cands[j]) for j in group]), strict=True):
                    adjust = requests[rows[j]].adjust
                    preds[j] = pred if adjust is None else adjust(pred, cands[j])
            return [(requests[i].cost(preds[j]), preds[j]) for j, i in enumerate(rows)]

        return in_lockstep(searches, score)


PLANNERS = {"select": SelectPlanner, "control": ControlPlanner}


def make_planner(cfg: PlannerConfig):
    """The planner `cfg.mode` names, configured by `cfg`."""
    return PLANNERS[cfg.mode](cfg)
