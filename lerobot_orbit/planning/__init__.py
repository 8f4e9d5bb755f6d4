"""Planners behind one call: `make_planner(cfg).plan(request)` (the control planner also takes a
vector env's rows at once, `plan_rows`).

- `config.py`: `PlannerConfig` (the shared knobs, one group per planner: `select`, `control`)
  and `PlanRequest`, what one decision of one batch row hands a planner;
- `planner.py`: `select`, the paper's one-shot goal-conditioned selection (N candidates, cosine
  to the goal latent, optional CEM);
- `control.py`: `control`, the guarded receding-horizon planner (rounds on the data manifold,
  local refinement, a cost in the encoder's terms from `costs.py`);
- `request.py`: the registry `PLANNERS` (`--policy.planner.mode` picks one) and `make_planner`.
"""

from lerobot_orbit.planning.config import PlannerConfig, PlanRequest
from lerobot_orbit.planning.request import PLANNERS, make_planner

__all__ = ["PLANNERS", "PlanRequest", "PlannerConfig", "make_planner"]
