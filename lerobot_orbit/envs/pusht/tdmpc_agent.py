"""TD-MPC's own MPPI in gym-pusht, with the actions written in `abs` or in `rel`.

In `abs` the agent is stock TD-MPC: `select_action`, then the checkpoint's postprocessor. In
`rel` the same planner searches the model's action space read as `rel` (the adapter's
normalisation of that view, centred on abs's range: the agent adds the view's input band before
the latent dynamics reads a sampled action); each planned action is turned into the absolute
target it denotes against the state the plan started from (or, with `--orbit.rel_anchor=step`,
the state it is executed in), which is what the env receives. TD-MPC's `pi` and its
reward and value heads were trained on `abs` only (the adapter repairs the latent dynamics), so
`pi_samples` (TD-MPC's `n_pi_samples`) defaults to 0 in both views: MPPI over Gaussian samples,
the same search in both notations. `samples`, `iterations` and `elites` override TD-MPC's
MPPI budget (512 x 6 by default, about 1.5 s per decision on one CPU core).
"""

import time
from contextlib import contextmanager

import numpy as np
import torch

from lerobot_orbit.envs.pusht.closed_loop import observe


class TDMPCAgent:
    """A TD-MPC checkpoint acting in gym-pusht through its own MPPI planner."""

    camera_key = None

    def __init__(
        self,
        policy,
        preprocessor,
        postprocessor,
        world_model,
        view: str,
        pi_samples: int = 0,
        samples: int | None = None,
        iterations: int | None = None,
        elites: int | None = None,
    ):
        if view not in ("abs", "rel"):
            raise ValueError(f"TD-MPC plans in 'abs' or 'rel', not {view!r}.")
        self.policy, self.pre, self.post, self.world, self.view = (
            policy,
            preprocessor,
            postprocessor,
            world_model,
            view,
        )
        cfg = self.policy.config
        cfg.n_pi_samples = pi_samples
        cfg.n_gaussian_samples = samples or cfg.n_gaussian_samples
        cfg.cem_iterations = iterations or cfg.cem_iterations
        cfg.n_elites = min(elites or cfg.n_elites, cfg.n_gaussian_samples + cfg.n_pi_samples)
        self.decision_ms: list[float] = []
        self.anchor = None
        self.band = world_model.band(view)

    @contextmanager
    def banded(self):
        """While planning in a view with an input band, the latent dynamics reads each sampled
        action in that band; the reward and value heads read it as sampled (trained on abs)."""
        if not self.band:
            yield
            return
        model, band = self.policy.model, self.band

        def dynamics(z, a):
            return model._dynamics(torch.cat([z, a + band], dim=-1))

        def dynamics_and_reward(z, a):
            return dynamics(z, a), model._reward(torch.cat([z, a], dim=-1)).squeeze(-1)

        model.latent_dynamics, model.latent_dynamics_and_reward = dynamics, dynamics_and_reward
        try:
            yield
        finally:
            del model.latent_dynamics, model.latent_dynamics_and_reward  # back to the class methods

    def reset(self, goal_frames=None) -> None:
        self.policy.reset()
        self.anchor = None

    def act(self, env, obs) -> np.ndarray:
        raw = observe(env, obs, None)
        planning = len(self.policy._queues["action"]) == 0
        if planning or self.world.orbit.rel_anchor == "step":
            # rel actions are relative to the state the plan started from, or (step) to the
            # state each is executed in
            self.anchor = raw["observation.state"].float()
        start = time.perf_counter()
        with torch.no_grad(), self.banded():
            action = self.policy.select_action(self.pre(dict(raw)))
        if planning:
            self.decision_ms.append(1000 * (time.perf_counter() - start))
        if self.view == "abs":
            target = self.post(action)
        else:
            target = self.world.execute(action.cpu() + self.band, self.anchor, "rel")
        return target[0].cpu().numpy().astype(np.float32)
