"""The latent world model's verbs, over a predictor and a frozen encoder.

`OrbitWorldModel` holds no weights of its own: the predictor is the policy's module (so the
checkpoint's keys are the predictor's), the encoder is frozen and kept outside the module tree.
The loss, the metrics and the planner use only these verbs:

- `encode(frames) -> z`: the frozen encoder, embedded into the predictor's latent space;
- `predict(z, window, view) -> z_next`: one hop of Delta;
- `rollout(z, windows, view) -> (B, H, D)`: H hops, feeding each prediction back in;
- `outcome(z, windows_abs, state, view, hops)`: where absolute targets lead, each hop's window
  written in `view` against that hop's own start state;
- `objective(z, target, windows)`: Eq. (repair) on one batch (`core.loss.orbit_objective`);
- `cost(goal, ...)`: the control planner's cost in the encoder's terms (`planning.costs`).
"""

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor

from lerobot_orbit.core.adapters import Alignment
from lerobot_orbit.core.loss import orbit_objective
from lerobot_orbit.core.views import to_view
from lerobot_orbit.latents.encoders import FrozenEncoder
from lerobot_orbit.models.predictor import OrbitPredictor
from lerobot_orbit.planning import costs
from lerobot_orbit.planning.config import ControlConfig, CostFn


def best_over_hops(cost: CostFn) -> CostFn:
    """Cost of predictions (..., H, D) -> the best (lowest) over the H hops (...,): a plan that
    passes through the goal on its way counts as reaching it, as a success test held at every
    step counts it."""

    def best(p: Tensor) -> Tensor:
        return cost(p.flatten(0, -2)).view(p.shape[:-1]).amin(-1)

    return best


class OrbitWorldModel:
    """The verbs of `g(z_t, phi_v(a_{t:t+Delta})) -> z_{t+Delta}` on a frozen encoder.

    `encoder_ref` is a one-item list the owner may swap the encoder in (a device move).
    """

    def __init__(self, predictor: OrbitPredictor, encoder_ref: list[FrozenEncoder], config) -> None:
        self.predictor, self._encoder, self.config = predictor, encoder_ref, config

    @property
    def encoder(self) -> FrozenEncoder:
        return self._encoder[0]

    @property
    def device(self) -> torch.device:
        return self.predictor.latent_mean.device

    @torch.no_grad()
    def encode(self, frames: dict[str, Tensor]) -> Tensor:
        """Frames {key: (B, ...)} -> embedded latents (B, D)."""
        return self.predictor.embed(self.encoder(frames).to(self.device))

    @torch.no_grad()
    def observe(self, frames: dict[str, Tensor]) -> Tensor:
        """`encode` for a stream's next observation (`FrozenEncoder.observe`)."""
        return self.predictor.embed(self.encoder.observe(frames).to(self.device))

    def model_input(self, z: Tensor, z_prev: Tensor | None) -> Tensor:
        """What the predictor reads besides the window: z (B, D), and z - z_prev with `velocity`."""
        return torch.cat([z, z - z_prev], dim=-1) if self.config.velocity else z

    def predict(self, z: Tensor, window: Tensor, view: str) -> Tensor:
        """One hop: embedded z (B, D'), window (B, T, A) written in `view` -> future (B, D')."""
        return self.predictor(z, window, view)

    def rollout(self, z: Tensor, windows: Tensor, view: str) -> Tensor:
        """H hops: z (B, D), windows (B, H, T, A) -> predictions (B, H, D), own output fed back."""
        preds = []
        for h in range(windows.shape[1]):
            z = self.predict(z, windows[:, h], view)
            preds.append(z)
        return torch.stack(preds, dim=1)

    def outcome(
        self,
        z: Tensor,
        windows_abs: Tensor,
        state: Tensor,
        view: str,
        hops: int | None = None,
        every_hop: bool = False,
    ) -> Tensor:
        """Where `hops` (default `config.hops`) hops of targets lead: z (N, D'), windows
        (N, >= hops * T, A), state (N, S).

        Each hop's window is written in `view` against that hop's own start state: the true
        `state` for the first, the agent read off the prediction for the next (`state_of`), as
        the training windows were written against each sample's own state.
        Returns the final prediction (N, D'), or with `every_hop` each hop's (N, hops, D').
        """
        t, hops = self.config.window_points, hops or self.config.hops
        preds = []
        for h in range(hops):
            chunk = windows_abs[:, h * t : (h + 1) * t]
            z = self.predict(z, to_view(chunk, state, view), view)
            preds.append(z)
            if h + 1 < hops:
                state = self.state_of(z)
        return torch.stack(preds, dim=1) if every_hop else z

    def state_of(self, z: Tensor) -> Tensor:
        """The agent state (N, A) a standardised latent (N, D') encodes, in action units: read off
        the keypoints, or off the proprioception dims of a camera encoder with `proprio`."""
        if not self.reads_agent:
            raise ValueError(
                "multi-hop planning reads the agent from the latent: use the keypoint encoder, or a "
                "camera encoder with --policy.encoder.proprio=true, in the standardised latent space."
            )
        return self.encoder.agent_of(self.predictor.unembed(z[..., : self.encoder.latent_dim]))

    # Training ---------------------------------------------------------------------------------
    def objective(
        self, z: Tensor, target: Tensor, windows: Tensor, teacher: "OrbitWorldModel | None" = None
    ) -> tuple[Tensor, dict]:
        """Eq. (repair) on one batch: z, target (B, D'), windows (K, B, T, A) in `orbit.views` order."""
        orbit = self.config.orbit
        preds = dict(zip(orbit.views, self.predictor.forward_views(z, windows, orbit.views), strict=True))
        teacher_predict = None
        if teacher is not None:
            teacher_predict = lambda v: teacher.predict(z, windows[orbit.views.index(v)], v)  # noqa: E731
        return orbit_objective(
            preds.__getitem__, target, orbit=orbit, task=self.task_loss(), teacher_predict=teacher_predict
        )

    def task_loss(self) -> Callable[[Tensor, Tensor], Tensor] | None:
        """With `balance_proprio`, an mse whose camera and robot-state dims weigh half each (the
        velocity dims alike); None leaves `orbit.task`."""
        cfg = self.config
        if not (cfg.balance_proprio and cfg.orbit.task == "mse" and hasattr(self.encoder, "visual_dim")):
            return None
        d, visual = self.encoder.latent_dim, self.encoder.visual_dim
        one = torch.cat([torch.full((visual,), 0.5 / visual), torch.full((d - visual,), 0.5 / (d - visual))])
        weight = (one.repeat(2 if cfg.velocity else 1) * d).to(self.device)

        def balanced_mse(pred: Tensor, target: Tensor) -> Tensor:
            return (weight * (pred - target).pow(2)).mean()

        return balanced_mse

    # Reading a latent -------------------------------------------------------------------------
    @property
    def pixel_cost(self) -> bool:
        """Whether predictions map back to pixels (standardised keypoint latent)."""
        return self.config.latent_space == "standardised" and hasattr(self.encoder, "to_pixels")

    @property
    def reads_agent(self) -> bool:
        """Whether the agent's position can be read off a prediction (keypoints, or proprioception)."""
        return self.config.latent_space == "standardised" and hasattr(self.encoder, "agent_of")

    def agent_of(self, z: Tensor) -> Tensor | None:
        """The agent (A,) an embedded latent (D,) places, in action units; None when it cannot say."""
        return self.encoder.agent_of(self.predictor.unembed(z)) if self.reads_agent else None

    def block_pixels(self, z: Tensor, goal: Tensor) -> tuple[np.ndarray, np.ndarray] | None:
        """The block's keypoints in z (D') and in the goal (D), in pixels (K * 2,) each; None when
        the encoder has no block keypoints."""
        if not self.pixel_cost:
            return None
        enc, block = self.encoder, list(self.encoder.BLOCK_DIMS)
        both = torch.stack([z[: enc.latent_dim], goal[: enc.latent_dim]]).to(self.device)
        px = enc.to_pixels(self.predictor.unembed(both))[:, block].double().cpu().numpy()
        return px[0], px[1]

    def cost(
        self, goal: Tensor, ctl: ControlConfig, with_agent: bool, align: Alignment | None = None
    ) -> CostFn:
        """The control planner's cost for one goal (D,), in the encoder's terms (`planning.costs`):
        keypoints in pixels, a camera latent with the agent from observation.state, or squared
        distance in the model's latent space. `with_agent`: whether the goal says where the agent
        ends. `align`: the fixed goal's last pixels (`EnvAdapter.align`), keypoint costs only."""
        enc, unembed = self.encoder, self.predictor.unembed
        weight = ctl.agent_weight if with_agent else 0.0
        if self.pixel_cost:
            approach = 0.0 if with_agent else ctl.approach_weight
            cover, push = 0.0, None
            if align is not None:
                cover, push = align.coverage, align.push
                approach = approach if push is None else align.push_weight
            cost = costs.keypoint_cost(enc, unembed, goal, weight, approach, cover, push)
        elif self.reads_agent:
            cost = costs.latent_cost(enc, unembed, goal, ctl.latent_weight, weight)
        else:
            cost = costs.squared_distance(goal)
        return best_over_hops(cost) if align is not None and align.every_hop else cost
