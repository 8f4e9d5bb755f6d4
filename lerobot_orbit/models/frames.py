"""The block's own frame: the scene seen from the pushed object (`--policy.predictor.frame=block`).

PushT's physics does not depend on where the table the block stands or how it is turned: a push
from the stem's left moves the block the same way at every pose. In table coordinates an MLP must
learn that contact once per place and angle; written relative to the block (origin at its
keypoints' mean, x axis along its own axis) every contact is one pattern, met at every pose.

The frame is read off the block's keypoints alone, so it turns and moves with the block: rotating
and shifting the whole scene (block, agent, targets, velocities) leaves every coordinate in it
unchanged. Plain functions on tensors; the predictor composes them (`OrbitPredictor`).
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

FRAMES = ("world", "block")


@dataclass(frozen=True)
class KeypointLayout:
    """Where a keypoint latent keeps the block and the agent, and how its units map to pixels.

    `parts` are two groups of block keypoints (the T's bar and stem); the frame's x axis points from
    the second group's mean to the first's. `center` and `scale` invert the encoder's
    standardisation (pixels = raw * scale + center).
    """

    block_dims: tuple[int, ...]
    agent_dims: tuple[int, ...]
    parts: tuple[tuple[int, ...], tuple[int, ...]]
    center: float
    scale: float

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
        return cls(tuple(encoder.BLOCK_DIMS), tuple(encoder.AGENT_DIMS), parts, encoder.CENTER, encoder.SCALE)


def block_pose(block: Tensor, parts: tuple[tuple[int, ...], tuple[int, ...]]) -> tuple[Tensor, Tensor]:
    """Block keypoints (..., K, 2) -> the frame's origin (..., 2) and rotation (..., 2, 2), world to frame."""
    origin = block.mean(-2)
    axis = block[..., list(parts[0]), :].mean(-2) - block[..., list(parts[1]), :].mean(-2)
    c, s = F.normalize(axis, dim=-1).unbind(-1)
    rot = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], -2)
    return origin, rot


def into_frame(vectors: Tensor, rot: Tensor) -> Tensor:
    """World vectors (..., N, 2) written in a frame with rotation (..., 2, 2) (world to frame)."""
    return torch.einsum("...ij,...nj->...ni", rot, vectors)


def out_of_frame(vectors: Tensor, rot: Tensor) -> Tensor:
    """Inverse of `into_frame`: frame vectors (..., N, 2) back in world axes."""
    return torch.einsum("...ji,...nj->...ni", rot, vectors)
