"""The control planner's costs: how far a predicted latent is from the goal, in the encoder's terms.

A cost maps predictions (N, D) to (N,), lower is better. Which one applies is the encoder's to
say, through what it exposes:
- `keypoint_cost` (encoders with `to_pixels`, `BLOCK_DIMS`, `AGENT_DIMS`: PushT's keypoints):
  the success test's terms in pixels, the block's mean keypoint distance plus a weighted agent
  distance, and for a fixed goal optionally the block's `coverage` of the goal's area;
- `latent_cost` (camera encoders with proprioception: `visual_dim`, `agent_of`): the mean squared
  standardised distance over the camera's dims plus a weighted agent distance in pixels, the
  agent read off observation.state;
- `squared_distance`: any other latent.
`unembed` maps the model's (standardised) latents back to the encoder's raw latents.
"""

from collections.abc import Callable

import torch
from torch import Tensor

CostFn = Callable[[Tensor], Tensor]
Unembed = Callable[[Tensor], Tensor]


def keypoint_cost(
    encoder,
    unembed: Unembed,
    goal: Tensor,
    agent_weight: float,
    approach_weight: float = 0.0,
    coverage_weight: float = 0.0,
    approach_point: Tensor | None = None,
) -> CostFn:
    """Mean block keypoint distance + `agent_weight` x agent distance, both in pixels.

    `approach_weight` x the predicted agent's distance to the predicted block's centre is the
    fixed goal's tie-breaker: far from the block no candidate moves it within the horizon, every
    candidate costs the same and the pick is arbitrary; with it, the plans that bring the agent to
    the block win, and once one pushes, the block's term decides.

    `coverage_weight` x 100 x (1 - the share of the goal's area the predicted block covers) is the
    success test's own term (gym-pusht: coverage > 0.95); at weight 1 a point of coverage weighs
    as a pixel of keypoint distance. It needs the encoder's `BLOCK_PARTS`.

    `approach_point` (2,), pixels: the approach term pulls the agent to it instead of to the
    block's centre (the fixed goal's alignment: where the agent stands to push the block on).
    """
    block, agent = list(encoder.BLOCK_DIMS), list(encoder.AGENT_DIMS)
    goal_px = encoder.to_pixels(unembed(goal))
    goal_kp = goal_px[block].reshape(-1, 2)
    parts = getattr(encoder, "BLOCK_PARTS", None)
    samples = goal_samples(goal_kp, parts) if coverage_weight else None

    def cost(p: Tensor) -> Tensor:
        px = encoder.to_pixels(unembed(p[..., : encoder.latent_dim]))
        kp = px[:, block].reshape(len(px), -1, 2)
        c = (kp - goal_kp).norm(dim=-1).mean(-1)
        c = c + agent_weight * (px[:, agent] - goal_px[agent]).norm(dim=-1)
        if approach_weight:
            towards = kp.mean(1) if approach_point is None else approach_point
            c = c + approach_weight * (px[:, agent] - towards).norm(dim=-1)
        if coverage_weight:
            c = c + coverage_weight * 100.0 * (1.0 - coverage(kp, goal_kp, parts, samples=samples))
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


def part_samples(corners: Tensor, spacing: float) -> Tensor:
    """Points (M, 2) on a grid of about `spacing` pixels inside a convex quad's corners (4, 2),
    given in order around it (one point at the centre of each grid cell)."""
    u, v = corners[1] - corners[0], corners[3] - corners[0]
    nu, nv = max(1, round(float(u.norm()) / spacing)), max(1, round(float(v.norm()) / spacing))
    su = (torch.arange(nu, dtype=corners.dtype) + 0.5) / nu
    sv = (torch.arange(nv, dtype=corners.dtype) + 0.5) / nv
    return (corners[0] + su[:, None, None] * u + sv[None, :, None] * v).reshape(-1, 2)


def inside_parallelograms(points: Tensor, quads: Tensor, soft: float) -> Tensor:
    """How far inside each parallelogram (N, 4, 2) each point (M, 2) lies: (N, M) in [0, 1].

    A parallelogram is spanned at corner 0 by its neighbours 1 and 3 (corners in order around it;
    corner 2 is not read). The answer ramps from 0 to 1 across a band `soft` pixels wide centred
    on the edge (the share of a `soft`-pixel cell on the inside), so a sub-cell move changes it.
    """
    origin = quads[:, 0]
    basis = torch.stack([quads[:, 1] - origin, quads[:, 3] - origin], dim=1)  # (N, 2, 2)
    length = basis.norm(dim=-1, keepdim=True)  # (N, 2, 1)
    unit = basis / length  # rows u / |u|, v / |v| (rectangles)
    along = unit @ points.T - unit @ origin[..., None]  # (N, 2, M) pixels along u and v, in [0, |u|]
    depth = torch.minimum(along, length - along).amin(1)  # (N, M) pixels to the nearest edge
    # In place: the planner calls this on every candidate at every hop, and (N, M) is its largest tensor.
    return depth.div_(soft).add_(0.5).clamp_(0.0, 1.0)


def goal_samples(goal: Tensor, parts, spacing: float = 3.0) -> Tensor:
    """The goal's area (K keypoints (K, 2), pixels) as the centres of a `spacing`-pixel grid over
    its parts (M, 2): computed once per goal, read by every `coverage` of it."""
    return torch.cat([part_samples(goal[list(p)], spacing) for p in parts])


def coverage(
    block: Tensor, goal: Tensor, parts, spacing: float = 3.0, samples: Tensor | None = None
) -> Tensor:
    """The share of the goal's area the block covers (gym-pusht's success test), from keypoints.

    Args:
        block: (N, K, 2) predicted block keypoints; goal: (K, 2) the goal's, both in pixels.
        parts: the block's non-overlapping rectangles as lists of 4 keypoint indices in order
            around each (PushT's T: its two bars). A predicted part is read as the parallelogram
            its first corner spans with its two neighbours.
        samples: `goal_samples(goal, parts, spacing)`, when the caller keeps them.
    Returns:
        (N,) in [0, 1]: the goal's area sampled at the centres of a `spacing`-pixel grid, each
        sample counting the share of its cell inside the block (so the answer moves smoothly with
        the block, not in steps of a cell).
    """
    points = goal_samples(goal, parts, spacing) if samples is None else samples
    covered = inside_parallelograms(points, block[:, list(parts[0])], soft=spacing)
    for p in parts[1:]:
        covered = torch.maximum(covered, inside_parallelograms(points, block[:, list(p)], soft=spacing))
    return covered.mean(-1)
