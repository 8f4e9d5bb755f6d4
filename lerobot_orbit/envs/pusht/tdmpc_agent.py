"""A TD-MPC checkpoint acting in gym-pusht: through its own MPPI (`TDMPCAgent`), or through the
project's control planner on its latent dynamics (`TDMPCControlAgent`).

TD-MPC's own MPPI, with the actions written in `abs` or in `rel`:

In `abs` the agent is stock TD-MPC: `select_action`, then the checkpoint's postprocessor. In
`rel` the same planner searches the model's action space read as `rel` (the adapter's
normalisation of that view, centred on abs's range: the agent adds the view's input band before
the latent dynamics reads a sampled action); each planned action is turned into the absolute
target it denotes against the state the plan started from (or, with `--orbit.rel_anchor=step`,
the state it is executed in), which is what the env receives. TD-MPC's `pi` and its
reward and value heads were trained on `abs` only (the adapter repairs the latent dynamics), so
`pi_samples` (TD-MPC's `n_pi_samples`) defaults to 0 in both views: MPPI over Gaussian samples,
the same search in both notations. `samples`, `iterations` and `elites` override TD-MPC's
MPPI budget (512 x 6 by default, about 1.5 s per decision on one CPU core), `horizon` the steps
each sample is rolled before the value takes over (the checkpoint's training horizon by default).
"""

import time
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import torch

from lerobot_orbit.core.adapters import env_adapter
from lerobot_orbit.envs.pusht.closed_loop import observe
from lerobot_orbit.planning import PlannerConfig, PlanRequest, make_planner
from lerobot_orbit.planning.control import shift_plan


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
        horizon: int | None = None,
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
        cfg.horizon = horizon or cfg.horizon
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


class TDMPCControlAgent:
    """A TD-MPC checkpoint's latent dynamics planned by the control planner orbit_wm uses.

    The planner is the same object (`make_planner(PlannerConfig(mode="control"))`); only the
    request differs: z is TD-MPC's latent of the observation, `outcome` rolls its
    `latent_dynamics` over a window written in the agent's notation (`TDMPCWorldModel.outcome`),
    the cost is the squared distance to the goal observation's latent. goal25's goal is the
    observation 25 steps on, its agent position included; the fixed goal is the env adapter's
    goal frame (the block at the goal pose, the agent where it is at the first decision).
    Replans every `planner.n_action_steps` env steps over windows of `horizon` steps.
    """

    camera_key = None
    plans_to_goal = True

    def __init__(
        self, policy, preprocessor, world_model, notation: str, planner: PlannerConfig, horizon: int
    ):
        if planner.mode != "control":
            raise ValueError(f"a TD-MPC is planned by the control planner, not {planner.mode!r}.")
        self.policy, self.pre, self.world = policy, preprocessor, world_model
        self.cfg = replace(planner, notation=notation)
        self.planner, self.horizon, self.notation = make_planner(self.cfg), horizon, notation
        self.keys = list(policy.config.input_features)
        self.decision_ms: list[float] = []

    def latent(self, raw: dict) -> torch.Tensor:
        """TD-MPC's latent (1, D) of a raw observation batch of one."""
        return self.world.encode(self.pre({k: raw[k] for k in self.keys}))

    def reset(self, goal_frames: dict | None, goal_steps: int = 0, row: int = 0) -> None:
        self.goal = None if goal_frames is None else self.latent(goal_frames)[0]
        self.goal_agent = None if goal_frames is None else goal_frames["observation.state"][0].float()
        self.goal_steps, self.t, self.queue, self.plan, self.last_plan = goal_steps, 0, [], None, {}
        self.generator = torch.Generator().manual_seed(self.cfg.seed + row)

    def request(self, raw: dict) -> PlanRequest:
        state = raw["observation.state"][0].float()
        if self.goal is None:  # the fixed goal, built once per episode
            frames = env_adapter(self.cfg.env).goal_frames(
                self.cfg.goal_pose, state[None], "observation.image"
            )
            # The block at the goal pose, the agent where it is: the whole latent is scored, and
            # the goal pose says nothing about where the agent should be.
            frames["observation.state"] = state[None]
            self.goal = self.latent(frames)[0]
        steps = self.horizon
        remaining = min(max(self.goal_steps - self.t, 1), steps) if self.goal_steps else steps
        world, notation = self.world, self.notation
        return PlanRequest(
            self.latent(raw)[0],
            self.goal,
            state,
            torch.arange(steps),
            state.shape[-1],
            self.generator,
            outcome=lambda z, cands: world.outcome(z, cands, state.expand(len(cands), -1), notation),
            cost=world.cost(self.goal),
            steps=steps,
            remaining=remaining,
            warm=None if self.plan is None else shift_plan(self.plan, self.cfg.n_action_steps),
            goal_agent=self.goal_agent,
        )

    def act(self, env, obs) -> np.ndarray:
        if not self.queue:
            start = time.perf_counter()
            with torch.no_grad():
                decision = self.planner.plan(self.request(observe(env, obs, None)))
            self.decision_ms.append(1000 * (time.perf_counter() - start))
            self.plan, self.last_plan = decision["window_abs"], decision
            self.queue = list(self.plan[: self.cfg.n_action_steps])
        self.t += 1
        return self.queue.pop(0).numpy().astype(np.float32)

    def exploitation(self, env, obs) -> dict[str, float]:
        """Predicted cost of the last plan against the cost of where the episode ended."""
        if "cost" not in self.last_plan:
            return {}
        with torch.no_grad():
            realised = self.world.cost(self.goal)(self.latent(observe(env, obs, None)))[0]
        return {"predicted_cost": float(self.last_plan["cost"]), "realised_cost": float(realised)}

    @torch.no_grad()
    def prediction_error(self, pairs) -> dict[str, float]:
        """What the model predicts of goal25's goals (`Goal25Pair`s): the latent's squared distance
        to the goal after rolling the dataset's own 25 actions (`replay_cost`), against the start's
        (`start_cost`, where holding still leaves it), and the rank of the true goal among all
        pairs' goals by that distance (1: the replay's prediction is nearest its own goal)."""
        z = torch.cat([self.latent(p.start_frames) for p in pairs])
        goals = torch.cat([self.latent(p.goal_frames) for p in pairs])
        windows = torch.stack([torch.from_numpy(p.replay) for p in pairs])
        state = torch.cat([p.start_frames["observation.state"] for p in pairs]).float()
        pred = self.world.outcome(z, windows, state, self.notation)
        dist = torch.cdist(pred, goals).pow(2)  # (pairs, goals)
        rank = (dist < dist.diagonal()[:, None]).sum(1).float() + 1
        return {
            "horizon_steps": windows.shape[1],
            "replay_cost": float(dist.diagonal().mean()),
            "start_cost": float((z - goals).pow(2).sum(-1).mean()),
            "goal_rank": float(rank.mean()),
        }
