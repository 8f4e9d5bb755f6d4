"""The control planner's costs: how far a predicted latent is from the goal, in the encoder's terms.

A cost maps predictions (N, D) to (N,), lower is better. Which one applies is the encoder's to
say, through what it exposes:
- `keypoint_cost` (encoders with `to_pixels`, `BLOCK_DIMS`, `AGENT_DIMS`: PushT's keypoints):
  the success test's terms in pixels, the block's mean keypoint distance plus a weighted agent
  distance;
- `latent_cost` (camera encoders with proprioception: `visual_dim`, `agent_of`): the mean squared
  standardised distance over the camera's dims plus a weighted agent distance in pixels, the
  agent read off observation.state;
- `squared_distance`: any other latent.
`unembed` maps the model's (standardised) latents back to the encoder's raw latents.
"""

from collections.abc import Callable

from torch import Tensor

CostFn = Callable[[Tensor], Tensor]
Unembed = Callable[[Tensor], Tensor]


def keypoint_cost(
    encoder, unembed: Unembed, goal: Tensor, agent_weight: float, approach_weight: float = 0.0
) -> CostFn:
    """Mean block keypoint distance + `agent_weight` x agent distance, both in pixels.

    `approach_weight` x the predicted agent's distance to the predicted block's centre is the
    fixed goal's tie-breaker: far from the block no candidate moves it within the horizon, every
    candidate costs the same and the pick is arbitrary; with it, the plans that bring the agent to
    the block win, and once one pushes, the block's term decides.
    """
    block, agent = list(encoder.BLOCK_DIMS), list(encoder.AGENT_DIMS)
    goal_px = encoder.to_pixels(unembed(goal))

    def cost(p: Tensor) -> Tensor:
        px = encoder.to_pixels(unembed(p[..., : encoder.latent_dim]))
        kp = px[:, block].reshape(len(px), -1, 2)
        c = (kp - goal_px[block].reshape(-1, 2)).norm(dim=-1).mean(-1)
        c = c + agent_weight * (px[:, agent] - goal_px[agent]).norm(dim=-1)
        if approach_weight:
            c = c + approach_weight * (px[:, agent] - kp.mean(1)).norm(dim=-1)
        return c

    return cost


def latent_cost(encoder, unembed: Unembed, goal: Tensor, latent_weight: float, agent_weight: float) -> CostFn:
    """`latent_weight` x mean squared distance over the camera's dims (standardised units) +
    `agent_weight` x the agent's distance in its own units (pixels for PushT)."""
    visual, goal_agent = encoder.visual_dim, encoder.agent_of(unembed(goal))

    def cost(p: Tensor) -> Tensor:
        p = p[..., : encoder.latent_dim]
        seen = (p[:, :visual] - goal[:visual]).pow(2).mean(-1)
        return latent_weight * seen + agent_weight * (encoder.agent_of(unembed(p)) - goal_agent).norm(dim=-1)

    return cost


def squared_distance(goal: Tensor) -> CostFn:
    return lambda p: (p[..., : goal.shape[-1]] - goal).pow(2).sum(-1)
