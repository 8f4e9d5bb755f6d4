"""What the planner samples from and searches through, cut from the training dataset's columns.

- the window bank: planning-length action windows, written relative to their start state (the
  data-manifold sampler re-anchors them at the current state), with what each one did (the
  block relative to the agent at its start and end, keypoint encoders) for retrieval;
- the subgoal bank: every `stride`-th state of whole episodes, for the subgoal search
  (`subgoals.py`).

Plain functions on numpy columns ({key: (N, ...)} as `datasets.reading.read_columns` gives);
the policy keeps the results in its buffers, so a checkpoint carries them.
"""

import numpy as np
import torch
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor

from lerobot_orbit.core.views import from_view, to_view


def block_from_agent(encoder, raw: Tensor, raw_agent: Tensor) -> Tensor:
    """Block dims of raw keypoint latents (N, D) relative to the agent of `raw_agent` (N, D), in pixels."""
    px, agent_px = encoder.to_pixels(raw), encoder.to_pixels(raw_agent)[:, list(encoder.AGENT_DIMS)]
    block = px[:, list(encoder.BLOCK_DIMS)].reshape(len(px), -1, 2) - agent_px[:, None]
    return block.reshape(len(px), -1)


@torch.no_grad()
def cut_window_bank(
    cols: dict, last: np.ndarray, size: int, span: int, orbit, encoder=None
) -> tuple[Tensor, Tensor | None]:
    """Up to `size` windows of `span` steps (rel to their start) from whole episodes, and with an
    `encoder` that has keypoints and its input columns at hand, what each did (N, 2 x block dims).

    A multi-hop plan spans hops x Delta, longer than any training sample, so the bank is cut
    from the dataset's own action sequences rather than remembered from training batches.
    `orbit` (an `OrbitConfig`) says how the actions are stored and which dims stay absolute.
    """
    from lerobot_orbit.datasets.reading import sample_anchors

    anchors = sample_anchors(last, span - 1, size, seed=1)
    actions = torch.from_numpy(cols[ACTION]).float()
    windows = actions[torch.from_numpy(anchors)[:, None] + torch.arange(span)[None]]
    state = torch.from_numpy(cols[OBS_STATE][anchors]).float()
    if orbit.stored == "rel":
        windows = from_view(windows, state, "rel", orbit.exclude_dims, orbit.action_to_state)
    rel = to_view(windows, state, "rel", orbit.exclude_dims, orbit.action_to_state)
    if encoder is None or not all(k in cols for k in encoder.input_keys):
        return rel, None

    def frames(rows):
        return {k: torch.from_numpy(cols[k][rows]).float() for k in encoder.input_keys}

    start, end = encoder(frames(anchors)), encoder(frames(anchors + span - 1))
    context = torch.cat([block_from_agent(encoder, start, start), block_from_agent(encoder, end, start)], 1)
    return rel, context


def nearest_effect(bank: Tensor, context: Tensor, want: Tensor, k: int) -> Tensor:
    """The `k` windows of `bank` (M, T, A) whose recorded effect `context` (M, C) is nearest to
    `want` (1, C): mean distance over the (x, y) pairs."""
    dist = (context - want).reshape(len(bank), -1, 2).norm(dim=-1).mean(-1)
    return bank[dist.topk(min(k, len(bank)), largest=False).indices]


@torch.no_grad()
def cut_subgoal_bank(cols: dict, size: int, stride: int, encoder) -> tuple[Tensor, Tensor]:
    """Every `stride`-th state of whole episodes, drawn at random, in recording order: their raw
    latents (n, D) and episode ids (n,), n <= size (the episode that would overflow is left out)."""
    episode = cols["episode_index"].reshape(-1)
    first = np.r_[0, np.flatnonzero(np.diff(episode)) + 1]
    keep = np.zeros(len(episode), dtype=bool)
    for e in np.random.default_rng(2).permutation(np.unique(episode)):
        start = first[np.searchsorted(np.unique(episode), e)]
        rows = np.arange(start, start + int((episode == e).sum()), stride)
        if keep.sum() + len(rows) > size:
            break
        keep[rows] = True
    rows = np.flatnonzero(keep)
    frames = {k: torch.from_numpy(cols[k][rows]).float() for k in encoder.input_keys}
    return encoder(frames), torch.from_numpy(episode[rows].astype(np.int64))


def rigid_fit(source: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
    """The rotations (M, 2, 2) and shifts (M, 2) that best map each point set `source` (M, K, 2)
    onto `target` (K, 2) (2-D Procrustes, least squares, no scaling)."""
    cs, ct = source.mean(1, keepdim=True), target.mean(0, keepdim=True)
    h = torch.einsum("mki,kj->mij", source - cs, target - ct)
    theta = torch.atan2(h[:, 0, 1] - h[:, 1, 0], h[:, 0, 0] + h[:, 1, 1])
    c, s = torch.cos(theta), torch.sin(theta)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)
    return rot, ct[0] - torch.einsum("mij,mj->mi", rot, cs[:, 0])


def block_frame_windows(bank: Tensor, context: Tensor, block: Tensor, agent: Tensor, k: int) -> Tensor:
    """Bank windows moved rigidly onto the block where it lies now, the `k` that start nearest the agent.

    A window (rel to its recorded agent) is carried by the rigid map from the block it met
    (its context's start: keypoints relative to the recorded agent) onto `block` (K, 2, pixels),
    so it meets this block as it met that one: the same contact, whatever the block's pose on the
    table. The map places the recorded agent at its shift; the `k` windows whose recorded agent
    lands nearest the real `agent` (2,) are kept, as the agent can follow them from where it is.
    Returns them rel to `agent` (k, T, 2), as the bank sampler takes them.
    """
    recorded = context[:, : block.numel()].reshape(len(bank), -1, 2)
    rot, shift = rigid_fit(recorded, block)
    keep = (shift - agent).norm(dim=-1).topk(min(k, len(bank)), largest=False).indices
    moved = torch.einsum("mij,mtj->mti", rot[keep], bank[keep]) + shift[keep, None]
    return moved - agent
