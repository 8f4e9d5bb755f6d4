"""The block's own frame: the scene seen from the pushed object (`--policy.predictor.frame=block`).

PushT's physics does not depend on where the table the block stands or how it is turned: a push
from the stem's left moves the block the same way at every pose. In table coordinates an MLP must
learn that contact once per place and angle; written relative to the block (origin at its
keypoints' mean, x axis along its own axis) every contact is one pattern, met at every pose.

The frame is read off the block's keypoints alone, so it turns and moves with the block: rotating
and shifting the whole scene (block, agent, targets, velocities) leaves every coordinate in it
unchanged. Plain functions on tensors; the predictor composes them (`OrbitPredictor`).

The walls are the exception: where the block meets one, where it stands on the table matters.
`--policy.predictor.walls=true` gives the predictor the walls within reach, read in the same frame
(`OrbitPredictor.wall_features`), and nothing away from them.
"""

from dataclasses import dataclass

import torch
from torch import Tensor

FRAMES = ("world", "block")


@dataclass(frozen=True)
class KeypointLayout:
    """Where a keypoint latent keeps the block and the agent, and how its units map to pixels.

    `parts` are two groups of block keypoints (the T's bar and stem); the frame's x axis points from
    the second group's mean to the first's. `center` and `scale` invert the encoder's
    standardisation (pixels = raw * scale + center). `arena` is where the block meets the walls
    (low, high, the same on both axes, in pixels), None for an encoder that does not say.
    """

    block_dims: tuple[int, ...]
    agent_dims: tuple[int, ...]
    parts: tuple[tuple[int, ...], tuple[int, ...]]
    center: float
    scale: float
    arena: tuple[float, float] | None = None

    @property
    def order(self) -> list[int]:
        """Latent dims as (x, y) points: the block's keypoints, then the agent."""
        return [*self.block_dims, *self.agent_dims]

    @classmethod
    def of(cls, encoder) -> "KeypointLayout":
        """The layout of an encoder with block keypoints (`KeypointEncoder`); refuses others."""
        needed = ("BLOCK_DIMS", "AGENT_DIMS", "BLOCK_PARTS", "CENTER", "SCALE")
        missing = [n for n in needed if not hasattr(encoder, n)]
        if missing:
            raise ValueError(
                f"--policy.predictor.frame=block needs an encoder with block keypoints "
                f"(--policy.encoder.name=keypoints); {type(encoder).__name__} has no {missing}."
            )
        parts = tuple(tuple(p) for p in encoder.BLOCK_PARTS)
        arena = getattr(encoder, "ARENA", None)
        return cls(
            tuple(encoder.BLOCK_DIMS),
            tuple(encoder.AGENT_DIMS),
            parts,
            encoder.CENTER,
            encoder.SCALE,
            None if arena is None else tuple(arena),
        )


def as_points(flat: Tensor) -> Tensor:
    """Flat coordinates (..., 2N) as N points in the complex plane (..., N), x + iy (a view)."""
    return torch.view_as_complex(flat.unflatten(-1, (-1, 2)))


def as_flat(points: Tensor) -> Tensor:
    """Inverse of `as_points`: complex points (..., N) -> flat coordinates (..., 2N)."""
    return torch.view_as_real(points).flatten(-2)


def pose_weights(parts: tuple[tuple[int, ...], tuple[int, ...]], keypoints: int) -> Tensor:
    """The linear map (2K, 4) from flat block keypoints (..., 2K) to the frame's origin and axis,
    flat (..., 4): the origin is all keypoints' mean, the axis the first part's mean minus the second's."""
    weights = torch.zeros(keypoints, 2)
    weights[:, 0] = 1 / keypoints
    weights[list(parts[0]), 1] = 1 / len(parts[0])
    weights[list(parts[1]), 1] = -1 / len(parts[1])
    # x and y are mapped alike and apart: (K, 2) -> (2K, 4), [k, xy] x [origin|axis, xy].
    return torch.kron(weights, torch.eye(2))


# Walls as their outward normals (complex), in the order of `wall_distances`: low x, high x, low y, high y.
WALL_NORMALS = (-1 + 0j, 1 + 0j, -1j, 1j)


def wall_distances(block_px: Tensor, arena: tuple[float, float]) -> Tensor:
    """Block keypoints (..., K) in pixels, complex -> each keypoint's distance to each wall
    (..., K, 4) in pixels, in `WALL_NORMALS` order; negative once it presses into one. The T's
    outline is a polygon of its keypoints, so the block's distance to a wall is its keypoints' least."""
    low, high = arena
    x, y = block_px.real, block_px.imag
    return torch.stack([x - low, high - x, y - low, high - y], -1)


def block_pose(block: Tensor, weights: Tensor) -> tuple[Tensor, Tensor]:
    """Flat block keypoints (..., 2K) -> the frame's origin (...,) and turn (...,), both complex,
    world to frame: a frame vector is a world vector times `turn` (a unit complex number,
    e^{-i theta}); times `turn.conj()` takes it back. One matrix product and two elementwise ops:
    the planner calls this on every model call, where small ops, not the MLP, set the time."""
    origin, axis = as_points(block @ weights).unbind(-1)
    return origin, axis.conj() / axis.abs()
