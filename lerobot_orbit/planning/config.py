"""What every planner shares: its settings (`PlannerConfig` and one group per planner) and one
decision's inputs (`PlanRequest`). This module imports no planner, so planners, the policy and the
environment adapters all import it without a cycle.

`PlannerConfig` holds what every planner reads (candidates, notation, receding horizon, bounds,
goal, seed, bank), `select` the paper's one-shot selection's group and `control` the guarded
receding-horizon planner's, with `control.align` for the last pixels near a fixed goal.
"""

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from lerobot_orbit.core.adapters import env_adapter
from lerobot_orbit.core.views import check_view_names

# predict(z (N, D), windows (N, T, A), view) -> (N, D): one hop of the model.
PredictFn = Callable[[Tensor, Tensor, str], Tensor]
# outcome(z (N, D'), absolute windows (N, T, A)) -> predicted latent at the deadline (N, D), or
# each hop's (N, hops, D) when the request scores every hop.
OutcomeFn = Callable[[Tensor, Tensor], Tensor]
# cost(predictions (N, D) or (N, hops, D)) -> (N,); lower is better.
CostFn = Callable[[Tensor], Tensor]
# outcome_rows(z (N, D'), absolute windows (N, T, A), states (N, A), hops, every_hop) -> (N, D),
# or (N, hops, D) with every_hop: the outcome of candidates from several batch rows in one pass,
# each with its own row's z and state.
RowsOutcomeFn = Callable[[Tensor, Tensor, Tensor, int, bool], Tensor]

PLANNER_MODES: tuple[str, ...] = ("select", "control")
SAMPLERS: tuple[str, ...] = ("data", "smooth", "mixed")


@dataclass
class SelectConfig:
    """`select` (`--policy.planner.select.X`): how the candidates are drawn and refined."""

    # data: training windows re-anchored to the current state; smooth: random splines; mixed: half each.
    sampler: str = "mixed"
    # CEM refinement rounds after the first draw (0 = plain selection), elites kept per round.
    cem_iterations: int = 0
    cem_elites: int = 4
    # Bounds on the CEM standard deviation, in action units.
    cem_std_min: float = 2.0
    cem_std_max: float = 120.0
    # Knots of the smooth random sampler.
    smooth_knots: int = 4

    def validate(self, num_candidates: int) -> None:
        if self.sampler not in SAMPLERS:
            raise ValueError(f"Unknown planner sampler {self.sampler!r}; expected one of {list(SAMPLERS)}.")
        if not 1 <= self.cem_elites <= num_candidates:
            raise ValueError(
                f"need 1 <= cem_elites <= num_candidates, got cem_elites={self.cem_elites} "
                f"num_candidates={num_candidates}."
            )


@dataclass
class AlignConfig:
    """Near a fixed goal pose (`--policy.planner.control.align.X`): the block within `reach_px`
    of the goal, the environment adapter reads the success test's last pixels into the request
    (`EnvAdapter.align`). The defaults are the settings measured best on gym-pusht's fixed goal
    (docs/control.md, "What the pieces are worth"); every weight at 0 leaves the request as it is."""

    # The block's mean keypoint distance to the goal (pixels) under which alignment applies.
    reach_px: float = 40.0
    # Read the cost this many env steps ahead instead of the whole horizon (0: the horizon).
    steps: int = 10
    # Keypoint cost: weight of the success test's own term, 100 x (1 - the predicted block's
    # coverage of the goal's area); at 1 a point of coverage weighs as a pixel (0: off).
    coverage: float = 3.0
    # Keypoint cost: weight of the predicted agent's distance (pixels) to the push point, where it
    # stands to push the block's worst-placed outline point towards the goal pose, in place of
    # `control.approach_weight`'s pull to the block's centre (0: off).
    push_weight: float = 0.3
    # Score a candidate by its best hop up to the deadline instead of its last: the success test
    # holds at any step, so a push through the goal pose succeeds as it passes.
    every_hop: bool = True
    # Pull the agent to the push point by the waypoints around the block when the straight way
    # there runs into it (envs/pusht/align.py), as the scripted pusher walks.
    detour: bool = True

    def validate(self) -> None:
        if self.reach_px < 0 or self.steps < 0 or self.coverage < 0 or self.push_weight < 0:
            raise ValueError(
                "--policy.planner.control.align.{reach_px,steps,coverage,push_weight} must be >= 0, got "
                f"{self.reach_px}, {self.steps}, {self.coverage} and {self.push_weight}."
            )


@dataclass
class ControlConfig:
    """`control` (`--policy.planner.control.X`): the search rounds and the cost's weights; the
    defaults are the shipped controller's (docs/control.md)."""

    # Rounds of `num_candidates` drawn from the data manifold, then rounds of local refinement.
    rounds: int = 8
    refine_rounds: int = 8
    # Standard deviation (action units) of the smooth local perturbations, and the reach of the
    # local wanders around the agent.
    refine_std: float = 15.0
    # Windows the refinement rounds perturb: the best 1 (a local search around the best so far)
    # or the best k so far, num_candidates / k perturbations each (alternatives stay in play).
    refine_elites: int = 8
    wander_reach: float = 80.0
    # Weight of the agent's distance to its goal against the block's in the cost (pixels).
    agent_weight: float = 1.0
    # Fixed goal, keypoint cost: weight of the predicted agent's distance to the block (pixels), so
    # that far from the block the plans that reach it win (0: off; goal25 never uses it).
    approach_weight: float = 0.1
    # Camera encoders with proprioception: weight of the mean squared standardised latent distance
    # over the camera's dims, against the agent's distance in pixels.
    latent_weight: float = 100.0
    # Env steps from the episode start at which the goal must be reached (0: the model's horizon).
    goal_steps: int = 0
    # Several batch rows (a vector env): search them side by side, one pass of the model per round
    # for all rows (false: one row after another; the decisions are the same up to float rounding).
    lockstep: bool = True
    # Near a fixed goal pose.
    align: AlignConfig = field(default_factory=AlignConfig)

    def validate(self) -> None:
        if self.rounds < 1 or self.refine_rounds < 0 or self.refine_elites < 1:
            raise ValueError(
                f"need control.rounds >= 1, control.refine_rounds >= 0 and control.refine_elites >= 1, "
                f"got {self.rounds}, {self.refine_rounds} and {self.refine_elites}."
            )
        self.align.validate()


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
        if self.mode not in PLANNER_MODES:
            raise ValueError(f"Unknown planner mode {self.mode!r}; expected one of {list(PLANNER_MODES)}.")
        if self.num_candidates < 2:
            raise ValueError(f"need num_candidates >= 2, got {self.num_candidates}.")
        self.select.validate(self.num_candidates)
        self.control.validate()


@dataclass
class PlanRequest:
    """What one decision of one batch row needs (all tensors on the CPU). `select` reads the
    one-hop `predict`; `control` reads `outcome`, `cost` and the deadline fields."""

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
    hops: int = 0  # hops of the model `outcome` rolls out (to the deadline)
    every_hop: bool = True  # `outcome` answers every hop's prediction (N, hops, D), `cost` reads them
