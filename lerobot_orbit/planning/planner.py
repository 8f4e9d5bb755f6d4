"""Goal-conditioned action selection with a latent world model.

Given the current latent z_t, a goal latent z_g and N candidate windows written in the planner's
notation, every candidate's future is predicted in ONE batched pass and the candidate closest to
the goal (cosine) wins. Optional CEM rounds refine the candidate distribution. The planner never
touches an environment, a dataset or a logger: it sees the model only through `predict`.

Windows are absolute targets internally; `notation` decides how they are written when the model
scores them, and the state used for that writing is the state at planning time.
"""

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

from lerobot_orbit.core.views import check_view_names, from_view, to_view
from lerobot_orbit.envs import env_adapter

# predict(z (N, D), windows (N, T, A), view) -> (N, D)
PredictFn = Callable[[Tensor, Tensor, str], Tensor]
SAMPLERS = ("data", "smooth", "mixed")
MODES = ("select", "control")


@dataclass
class SubgoalConfig:
    """Fixed goal, keypoint encoders: subgoals chained through recorded states (`subgoals.py`)."""

    # Recorded states kept in the checkpoint for the search; 0 turns subgoals off.
    states: int = 0
    # Env steps between consecutive recorded states of an episode.
    stride: int = 10
    # Two states whose blocks lie within this mean keypoint distance (pixels) are linked by a walk.
    link_px: float = 15.0
    # Targets: states whose block is within this of the goal; nearer than it, plan at the goal itself.
    reach_px: float = 40.0
    # The agent's walking speed (pixels per env step) that prices a walk.
    agent_speed: float = 20.0
    # Alignment near the goal (block within reach_px): read the cost this many env steps ahead
    # instead of the whole horizon, where the model is most accurate; 0 keeps the horizon.
    # Applies with or without a subgoal bank.
    align_steps: int = 0


@dataclass
class PlannerConfig:
    """Knobs of the planner used by `select_action`, lerobot-eval and lerobot-orbit-plan-eval."""

    # Candidates per decision (32 is the paper's protocol).
    num_candidates: int = 32
    # View the candidates are written in when the model scores them: abs or rel.
    notation: str = "abs"
    # data: training windows re-anchored to the current state; smooth: random splines; mixed: half each.
    sampler: str = "mixed"
    # CEM refinement rounds after the first draw (0 = plain selection), elites kept per round.
    cem_iterations: int = 0
    cem_elites: int = 4
    # Bounds on the CEM standard deviation, in action units.
    cem_std_min: float = 2.0
    cem_std_max: float = 120.0
    # Receding horizon: execute the first k env steps of the chosen window, then replan.
    n_action_steps: int = 8
    # Knots of the smooth random sampler.
    smooth_knots: int = 4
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

    # Control (mode=control, lerobot_orbit.planning.control): the guarded receding-horizon planner.
    # select: the paper's one-shot goal-conditioned selection; control: rounds on the data manifold.
    mode: str = "select"
    # Rounds of `num_candidates` drawn from the data manifold, then rounds of local refinement.
    rounds: int = 8
    refine_rounds: int = 4
    # Standard deviation (action units) of the smooth local perturbations, and the reach of the
    # local wanders around the agent.
    refine_std: float = 15.0
    # Windows the refinement rounds perturb: the best 1 (a local search around the best so far)
    # or the best k so far, num_candidates / k perturbations each (alternatives stay in play).
    refine_elites: int = 1
    wander_reach: float = 80.0
    # Weight of the agent's distance to its goal against the block's in the cost (pixels).
    agent_weight: float = 1.0
    # Fixed goal, keypoint cost: weight of the predicted agent's distance to the block (pixels), so
    # that far from the block the plans that reach it win (0: off; goal25 never uses it).
    approach_weight: float = 0.0
    # Fixed goal: subgoals through recorded states (`--policy.planner.subgoals.states=2048`).
    subgoals: SubgoalConfig = field(default_factory=SubgoalConfig)
    # Camera encoders with proprioception: weight of the mean squared standardised latent distance
    # over the camera's dims, against the agent's distance in pixels.
    latent_weight: float = 100.0
    # With an ensemble world model: cost = mean over members + ensemble_std x their std.
    ensemble_std: float = 1.0
    # Env steps from the episode start at which the goal must be reached (0: the model's horizon).
    goal_steps: int = 0
    # Training windows kept in the checkpoint for the data-manifold sampler.
    bank_size: int = 1024
    # Control: draw the bank half of each round from the `retrieve` bank windows whose recorded
    # effect (block relative to the agent, at the window's start and end) is nearest to the
    # current state and the goal; 0 draws from the whole bank. Needs a bank with context.
    retrieve: int = 0

    def __post_init__(self) -> None:
        env = env_adapter(self.env)
        self.action_low = env.action_low if self.action_low is None else self.action_low
        self.action_high = env.action_high if self.action_high is None else self.action_high
        self.goal_pose = list(env.default_goal) if self.goal_pose is None else self.goal_pose
        check_view_names([self.notation], flag="--policy.planner.notation")
        if self.mode not in MODES:
            raise ValueError(f"Unknown planner mode {self.mode!r}; expected one of {list(MODES)}.")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"Unknown planner sampler {self.sampler!r}; expected one of {list(SAMPLERS)}.")
        if self.num_candidates < 2 or not 1 <= self.cem_elites <= self.num_candidates:
            raise ValueError(
                f"need num_candidates >= 2 and 1 <= cem_elites <= num_candidates, got "
                f"{self.num_candidates=} {self.cem_elites=}."
            )


def score_candidates(
    predict: PredictFn, z: Tensor, goal: Tensor, windows: Tensor, view: str, dims: list[int] | None = None
) -> Tensor:
    """Cosine to the goal of every candidate's predicted future, in one batched pass.

    Args:
        z: (D,) current latent (embedded); goal: (D,) goal latent (embedded).
        windows: (N, T, A) candidates already written in `view`.
        dims: latent dimensions to compare (None = all).
    Returns:
        (N,) scores.
    """
    n = windows.shape[0]
    pred = predict(z.expand(n, -1), windows, view)
    goal = goal.expand_as(pred)
    if dims is not None:
        pred, goal = pred[:, dims], goal[:, dims]
    return F.cosine_similarity(pred, goal, dim=-1)


def select_window(
    predict: PredictFn,
    z: Tensor,
    goal: Tensor,
    candidates_abs: Tensor,
    state: Tensor,
    view: str,
    dims: list[int] | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Best of N absolute candidates (N, T, A) scored in `view` relative to `state` (S,).

    Returns (best window in `view` (T, A), best window absolute (T, A), all scores (N,)).
    """
    written = to_view(candidates_abs, state.expand(candidates_abs.shape[0], -1), view)
    scores = score_candidates(predict, z, goal, written, view, dims)
    best = int(scores.argmax())
    return written[best], candidates_abs[best], scores


def sample_smooth(
    n: int, offsets: Tensor, start: Tensor, low: float, high: float, knots: int, generator: torch.Generator
) -> Tensor:
    """Smooth random windows (n, T, A): piecewise-linear through random knots, starting at `start`."""
    a = start.shape[-1]
    knot_t = torch.linspace(0, float(offsets[-1]), knots + 1)
    values = torch.rand(n, knots, a, generator=generator) * (high - low) + low
    values = torch.cat([start.expand(n, 1, a), values], dim=1)  # (n, knots + 1, A)
    return interpolate_window(values, knot_t, offsets.float())


def interpolate_window(values: Tensor, times: Tensor, query: Tensor) -> Tensor:
    """Linear interpolation of values (n, K, A) known at times (K,) onto query times (T,)."""
    idx = torch.searchsorted(times, query.clamp(times[0], times[-1]), right=True).clamp(1, len(times) - 1)
    t0, t1 = times[idx - 1], times[idx]
    w = ((query - t0) / (t1 - t0).clamp_min(1e-9))[None, :, None]
    return values[:, idx - 1] * (1 - w) + values[:, idx] * w


def sample_from_bank(n: int, bank_rel: Tensor, state: Tensor, generator: torch.Generator) -> Tensor:
    """Training windows written relative to their own start state (M, T, A), re-anchored at `state`."""
    pick = torch.randint(0, bank_rel.shape[0], (n,), generator=generator)
    return from_view(bank_rel[pick], state.expand(n, -1), "rel")


def draw_candidates(
    cfg: PlannerConfig,
    offsets: Tensor,
    state: Tensor,
    action_dim: int,
    bank_rel: Tensor | None,
    generator: torch.Generator,
) -> Tensor:
    """First draw of absolute candidate windows (N, T, A) according to `cfg.sampler`."""
    n = cfg.num_candidates
    if cfg.sampler == "data" and bank_rel is None:
        raise ValueError("planner sampler 'data' needs a bank of training windows; use sampler 'smooth'.")
    n_data = 0 if bank_rel is None else {"data": n, "smooth": 0, "mixed": n // 2}[cfg.sampler]
    parts = []
    if n_data:
        parts.append(sample_from_bank(n_data, bank_rel, state, generator))
    if n - n_data:
        parts.append(
            sample_smooth(
                n - n_data,
                offsets,
                state[:action_dim],
                cfg.action_low,
                cfg.action_high,
                cfg.smooth_knots,
                generator,
            )
        )
    return torch.cat(parts).clamp(cfg.action_low, cfg.action_high)


def plan(
    predict: PredictFn,
    z: Tensor,
    goal: Tensor,
    state: Tensor,
    cfg: PlannerConfig,
    offsets: Tensor,
    action_dim: int,
    bank_rel: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> dict[str, Tensor]:
    """One decision: draw candidates, optionally refine by CEM, return the best.

    Args:
        z, goal: (D,) embedded current and goal latents; state: (S,) state at planning time.
        offsets: (T,) frame offsets of the window points; action_dim: A.
    Returns:
        {"window": best window in cfg.notation (T, A), "window_abs": (T, A), "score": ()}.
    """
    generator = generator or torch.Generator().manual_seed(cfg.seed)
    candidates = draw_candidates(cfg, offsets, state, action_dim, bank_rel, generator)
    best_view, best_abs, scores = select_window(
        predict, z, goal, candidates, state, cfg.notation, cfg.goal_dims
    )
    best_score = scores.max()
    for _ in range(cfg.cem_iterations):
        elites = candidates[scores.topk(cfg.cem_elites).indices]
        mean, std = elites.mean(0), elites.std(0, unbiased=False).clamp(cfg.cem_std_min, cfg.cem_std_max)
        noise = torch.randn(cfg.num_candidates, *mean.shape, generator=generator)
        candidates = (mean + std * noise).clamp(cfg.action_low, cfg.action_high)
        candidates[0] = best_abs  # keep the incumbent so a round never makes the decision worse
        v, a, scores = select_window(predict, z, goal, candidates, state, cfg.notation, cfg.goal_dims)
        if scores.max() >= best_score:
            best_view, best_abs, best_score = v, a, scores.max()
    return {"window": best_view, "window_abs": best_abs, "score": best_score}


def window_to_steps(window_abs: Tensor, offsets: Tensor, n_steps: int) -> Tensor:
    """Per-env-step targets (n_steps, A) from a window (T, A) known at frame `offsets` (T,)."""
    query = torch.arange(n_steps, dtype=torch.float32)
    return interpolate_window(window_abs[None], offsets.float(), query)[0]
