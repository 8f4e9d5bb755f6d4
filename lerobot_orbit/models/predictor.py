"""The predictor `g_theta(z_t, phi_v(a_{t:t+Delta})) -> z_{t+Delta}` (paper section 5.1).

An MLP on [z_t || flattened normalised window] predicting the l2-normalised future latent.
Latents enter centred (train-split mean) and l2-normalised, the same space the predictions live
in, so a rollout can feed a prediction back in. Each view is standardised with its own
statistics, as a LeRobot normaliser would standardise whichever notation a dataset stores.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from einops import rearrange
from torch import Tensor, nn

from lerobot_orbit.core.views import to_view
from lerobot_orbit.models.frames import (
    FRAMES,
    WALL_NORMALS,
    KeypointLayout,
    as_flat,
    as_points,
    block_pose,
    pose_weights,
)

ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU, "silu": nn.SiLU}


def mlp(in_dim: int, hidden_dim: int, depth: int, out_dim: int, activation: str = "gelu") -> nn.Sequential:
    """`depth` linear layers (depth - 1 hidden layers of width `hidden_dim`, `activation` between).

    The paper's "hidden 1024, depth 2" is read as two linear layers, in -> 1024 -> out; its
    capacity axis "2048/3" is then in -> 2048 -> 2048 -> out.
    """
    if depth < 1:
        raise ValueError(f"depth counts linear layers and must be >= 1, got {depth=}.")
    dims = [in_dim] + [hidden_dim] * (depth - 1) + [out_dim]
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < depth - 1:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


LATENT_SPACES = ("sphere", "standardised")
# Adam learning rate of the predictor: the default of --policy.optimizer_lr and --train.lr.
LR = 1e-3


@dataclass
class PredictorConfig:
    """The predictor MLP's shape: the policy's `--policy.predictor.*` and the protocol's
    `--train.predictor.*` are this dataclass."""

    hidden_dim: int = 1024
    # Linear layers of the MLP: 2 is in -> hidden -> out (the paper's "depth 2").
    depth: int = 2
    # relu | gelu | silu.
    activation: str = "gelu"
    # world: the MLP reads the scene in table coordinates. block: in the block's own frame
    # (models/frames.py), so a contact is one pattern at every pose (keypoint encoder, standardised).
    frame: str = "world"
    # block frame only: also read the arena's walls within reach, in the block's frame
    # (`OrbitPredictor.wall_features`). The block frame hides where the table ends, and a push
    # into a wall is where a model without them errs most.
    walls: bool = False

    def validate(self, flag: str = "--predictor") -> None:
        if self.hidden_dim < 1 or self.depth < 1:
            raise ValueError(f"{flag}.hidden_dim and {flag}.depth must be >= 1, got {self}.")
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"Unknown {flag}.activation={self.activation!r}; expected one of {list(ACTIVATIONS)}."
            )
        if self.frame not in FRAMES:
            raise ValueError(f"Unknown {flag}.frame={self.frame!r}; expected one of {list(FRAMES)}.")
        if self.walls and self.frame != "block":
            raise ValueError(
                f"{flag}.walls=true reads the walls in the block's frame: pass {flag}.frame=block."
            )


class OrbitPredictor(nn.Module):
    """MLP predictor with per-view window standardisation and latent centring buffers.

    Two latent spaces:
    - `sphere` (the paper's): latents centred and l2-normalised, predictions l2-normalised; the
      direction is what InfoNCE scores;
    - `standardised` (for control): latents standardised per dimension, the prediction is
      z_t + MLP(...) (a residual), scored by squared error, so distances keep their units.
    With `extra_dim > 0` the MLP also reads a context vector beside z (a velocity, say), and with
    `predict_extra` predicts it at the horizon too (residually, like z).
    With a keypoint `frame` layout the MLP reads and predicts the scene in the block's own frame
    (`block_forward`); inputs and outputs stay standardised world latents. With `walls` it also
    reads the walls within reach in that frame (`wall_features`).
    """

    def __init__(
        self,
        latent_dim: int,
        action_dim: int,
        window_points: int,
        views: Sequence[str],
        hidden_dim: int = 1024,
        depth: int = 2,
        activation: str = "gelu",
        space: str = "sphere",
        extra_dim: int = 0,
        predict_extra: bool = False,
        view_token: bool = False,
        frame: KeypointLayout | None = None,
        walls: bool = False,
    ):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; expected one of {list(ACTIVATIONS)}.")
        if space not in LATENT_SPACES:
            raise ValueError(f"unknown latent space {space!r}; expected one of {list(LATENT_SPACES)}.")
        self.views, self.space, self.extra_dim = list(views), space, extra_dim
        self.view_token, self.latent_dim = view_token, latent_dim
        self.frame, self.walls = frame, walls
        if frame is not None:
            self.check_frame(frame, latent_dim, extra_dim)
        if walls and (frame is None or frame.arena is None):
            raise ValueError(
                "--policy.predictor.walls=true needs the block frame of an encoder that knows its arena "
                "(the PushT keypoint encoders' ARENA)."
            )
        in_dim = latent_dim + extra_dim + window_points * action_dim + (len(self.views) if view_token else 0)
        if walls:
            self.build_wall_map(frame)
            in_dim += wall_features_dim(len(frame.block_dims) // 2)
        # With `predict_extra` the MLP also predicts the context at the horizon (the velocity there),
        # so its output can be fed back in for the next hop.
        out_dim = latent_dim + (extra_dim if predict_extra else 0)
        self.net = mlp(in_dim, hidden_dim, depth, out_dim, activation)
        self.register_buffer("latent_mean", torch.zeros(latent_dim))
        self.register_buffer("latent_std", torch.ones(latent_dim))
        self.register_buffer("view_mean", torch.zeros(len(self.views), action_dim))
        self.register_buffer("view_std", torch.ones(len(self.views), action_dim))

    def set_statistics(
        self,
        latent_mean: Tensor,
        view_mean: dict[str, Tensor],
        view_std: dict[str, Tensor],
        latent_std: Tensor | None = None,
    ) -> None:
        """Copy train-split statistics into the buffers (saved with the weights)."""
        with torch.no_grad():
            self.latent_mean.copy_(latent_mean)
            if latent_std is not None:
                self.latent_std.copy_(latent_std.clamp_min(1e-6))
            for k, v in enumerate(self.views):
                self.view_mean[k].copy_(view_mean[v])
                self.view_std[k].copy_(view_std[v].clamp_min(1e-6))

    def add_view(self, view: str, mean: Tensor, std: Tensor) -> None:
        """Give the model a notation it was not built with, standardised by its own statistics.

        The held-out case of the audit: a model fed a dataset stored in another notation, with
        that notation's normaliser (as LeRobot would fit one to whatever a dataset stores).
        """
        if view in self.views:
            return
        if self.frame is not None and view not in BLOCK_FRAME_VIEWS:
            raise ValueError(f"a block-frame model reads {BLOCK_FRAME_VIEWS} windows, not {view!r}.")
        if self.view_token:
            raise ValueError(
                f"a view-token model reads only the views it was built with; {view!r} is not one."
            )
        self.views.append(view)
        self.view_mean = torch.cat([self.view_mean, mean.to(self.view_mean)[None]])
        self.view_std = torch.cat([self.view_std, std.to(self.view_std).clamp_min(1e-6)[None]])

    def embed(self, z_raw: Tensor) -> Tensor:
        """Raw latents (..., D) -> the model's latent space (see the class docstring)."""
        if self.space == "standardised":
            return (z_raw - self.latent_mean) / self.latent_std
        return F.normalize(z_raw - self.latent_mean, dim=-1)

    def unembed(self, z: Tensor) -> Tensor:
        """Standardised latents back to raw encoder units (only the `standardised` space inverts)."""
        if self.space != "standardised":
            raise ValueError("only a 'standardised' latent space maps back to encoder units.")
        return z * self.latent_std + self.latent_mean

    def output(self, z: Tensor, out: Tensor) -> Tensor:
        return z[..., : out.shape[-1]] + out if self.space == "standardised" else F.normalize(out, dim=-1)

    def forward(self, z: Tensor, window: Tensor, view: str) -> Tensor:
        """Predict the future (B, D) from embedded z (B, D [+ extra]) and a window (B, T, A) in `view`."""
        k = self.views.index(view)
        if self.frame is not None:
            tokens = self.token(k, z.shape[:-1], z)
            return self.block_forward(z, window, view == "abs", self.view_std[k].mean(), tokens)
        w = (window - self.view_mean[k]) / self.view_std[k]
        x = torch.cat([z, rearrange(w, "b t a -> b (t a)"), *self.token(k, z.shape[:-1], z)], dim=-1)
        return self.output(z, self.net(x))

    def token(self, k: int | Tensor, batch_shape, like: Tensor) -> list[Tensor]:
        """With `view_token`, a one-hot of the view index per row: the notation is told, not guessed.

        Each view is standardised with its own statistics, so a centred abs window and a centred
        rel window look alike to the MLP; one network serving both views then cannot tell whether
        to add the state, and averages (measured: 11 px agent error vs 1.7 px for a one-view model).
        """
        if not self.view_token:
            return []
        # Rows of an identity, not F.one_hot: it checks its input's range on every model call.
        hot = torch.eye(len(self.views), dtype=like.dtype, device=like.device)[k]
        return [
            hot.expand(*batch_shape, len(self.views))
            if hot.ndim == 1
            else hot[:, None].expand(*batch_shape, -1)
        ]

    def forward_views(self, z: Tensor, windows: Tensor, views: Sequence[str]) -> Tensor:
        """All views in one batched pass: z (B, D [+ extra]), windows (K, B, T, A) -> (K, B, D)."""
        idx = torch.tensor([self.views.index(v) for v in views], device=z.device)
        if self.frame is not None:
            zk = z.expand(len(views), *z.shape)
            anchored = torch.tensor([float(v == "abs") for v in views], device=z.device)[:, None, None]
            scale = self.view_std[idx].mean(-1)[:, None, None]
            return self.block_forward(zk, windows, anchored, scale, self.token(idx, zk.shape[:-1], z))
        w = (windows - self.view_mean[idx][:, None, None]) / self.view_std[idx][:, None, None]
        zk = z.expand(len(views), *z.shape)
        x = torch.cat([zk, rearrange(w, "k b t a -> k b (t a)"), *self.token(idx, zk.shape[:-1], z)], dim=-1)
        return self.output(z, self.net(x))

    # The block frame ----------------------------------------------------------------------------
    def check_frame(self, frame: KeypointLayout, latent_dim: int, extra_dim: int) -> None:
        """Refuse a block frame the latent cannot be read in."""
        if self.space != "standardised":
            raise ValueError("--policy.predictor.frame=block needs --policy.latent_space=standardised.")
        if sorted(frame.order) != list(range(latent_dim)):
            raise ValueError(f"block frame: the keypoint layout {frame.order} does not cover {latent_dim=}.")
        if extra_dim not in (0, latent_dim):
            raise ValueError(f"block frame: the extra input must be the latent's velocity ({latent_dim}).")
        if not set(self.views) <= set(BLOCK_FRAME_VIEWS):
            raise ValueError(f"a block-frame model reads {BLOCK_FRAME_VIEWS} windows, got {self.views}.")
        # The keypoint encoder's dims are already block then agent: no permutation on every call.
        identity = frame.order == list(range(latent_dim))
        self.order = None if identity else frame.order
        self.unorder = None if identity else np.argsort(frame.order).tolist()
        weights = pose_weights(frame.parts, len(frame.block_dims) // 2)
        self.register_buffer("pose_weights", weights, persistent=False)

    def block_local(self, z: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor]:
        """Embedded z (..., D [+ D]) -> its points in the block frame (..., P), complex, in raw
        encoder units (pixels / scale), the frame's origin (...,) in those units and its turn (...,),
        the velocities in it (..., P) in VELOCITY_PX, or None, and the points where they stand
        (..., 2P), flat, in raw units. The frame's shift cancels the encoder's centring, so raw units
        serve as they are."""
        lay, d = self.frame, self.latent_dim
        raw = permute(torch.addcmul(self.latent_mean, z[..., :d], self.latent_std), self.order)
        origin, turn = block_pose(raw[..., : len(lay.block_dims)], self.pose_weights)
        local = (as_points(raw) - origin[..., None]) * turn[..., None]
        if not self.extra_dim:
            return local, origin, turn, None, raw
        vel = permute(z[..., d:] * self.latent_std, self.order) * (lay.scale / VELOCITY_PX)
        return local, origin, turn, as_points(vel) * turn[..., None], raw

    def block_forward(
        self, z: Tensor, w: Tensor, anchored: bool | Tensor, scale: Tensor, tokens: list
    ) -> Tensor:
        """The prediction in the block frame: z (..., D [+ D]) embedded, view windows w (..., T, 2)
        in pixels; `anchored` (a bool, or a 0/1 tensor broadcasting to the window's points (..., T))
        says where a window holds positions (abs: moved to the frame's origin) and where offsets
        (rel: only turned); `scale` (pixels) divides it. The MLP reads and predicts the scene in
        the frame (points in raw units, velocities in VELOCITY_PX); the result is mapped back to
        embedded world latents (..., D [+ D])."""
        lay, d = self.frame, self.latent_dim
        local, origin, turn, vel, raw = self.block_local(z)
        window = torch.view_as_complex(w.contiguous())
        if anchored is not False:  # abs windows hold positions: move them to the frame's origin
            origin_px = (origin * lay.scale + lay.center * (1 + 1j))[..., None]
            # views side by side: a 0/1 tensor moves the abs rows only
            window = window - (origin_px if anchored is True else origin_px * anchored)
        feats = [local] + ([] if vel is None else [vel]) + [window * (turn[..., None] / scale)]
        if self.walls:
            tokens = [self.wall_features(raw[..., : len(lay.block_dims)], turn), *tokens]
        out = self.net(torch.cat([*map(as_flat, feats), *tokens], dim=-1))
        back = turn.conj()[..., None]
        raw = as_flat((local + as_points(out[..., :d])) * back + origin[..., None])
        z_next = self.embed(permute(raw, self.unorder))
        if out.shape[-1] == d:
            return z_next
        v_new = as_flat((vel + as_points(out[..., d:])) * back)
        v_next = permute(v_new, self.unorder) / (lay.scale / VELOCITY_PX) / self.latent_std
        return torch.cat([z_next, v_next], dim=-1)

    def wall_features(self, block: Tensor, turn: Tensor) -> Tensor:
        """The walls within `WALL_REACH_PX` of the block, in its frame (..., 4K + 8), from its
        keypoints (..., 2K), flat, in raw units, and the frame's turn (...,): each keypoint's
        nearness to each wall (1 at contact, 0 from the reach on), and each wall's outward normal
        turned into the frame, scaled by its nearest keypoint's nearness. Away from every wall all
        are 0, so there the scene is still one pattern at every pose. The nearness is linear in the
        keypoints up to its clamp: one matrix product (`wall_map`, built once)."""
        near = torch.addmm(self.wall_bias, block.flatten(0, -2), self.wall_map).clamp_min(0)
        near = near.view(*block.shape[:-1], -1)
        wall_near = near.unflatten(-1, (-1, len(WALL_NORMALS))).amax(-2)
        return torch.cat([near, as_flat(self.wall_normals * turn[..., None] * wall_near)], dim=-1)

    def build_wall_map(self, lay: KeypointLayout) -> None:
        """`wall_features`' nearness as a linear map of flat raw keypoints, (2K, 4K) and (4K,): per
        keypoint and wall (`WALL_NORMALS` order) 1 - distance / reach, the distance in pixels
        (`wall_distances`) of coordinates raw * scale + center."""
        k = len(lay.block_dims) // 2
        low, high = lay.arena
        step = lay.scale / WALL_REACH_PX  # nearness lost per raw unit towards the table's middle
        # distance to each wall = sign * (raw * scale + center) + offset, as wall_distances has it
        sign = torch.tensor([1.0, -1.0, 1.0, -1.0])
        offset = torch.tensor([-low, high, -low, high])
        axis = torch.tensor([0, 0, 1, 1])  # x for the x walls, y for the y walls
        weights, bias = torch.zeros(2 * k, 4 * k), torch.zeros(4 * k)
        for i in range(k):
            for j in range(4):
                weights[2 * i + axis[j], 4 * i + j] = -sign[j] * step
                bias[4 * i + j] = 1 - (sign[j] * lay.center + offset[j]) / WALL_REACH_PX
        self.register_buffer("wall_map", weights, persistent=False)
        self.register_buffer("wall_bias", bias, persistent=False)
        self.register_buffer(
            "wall_normals", torch.tensor(WALL_NORMALS, dtype=torch.complex64), persistent=False
        )


def wall_features_dim(keypoints: int) -> int:
    """`wall_features`' width for a block of `keypoints` keypoints: a nearness per keypoint and
    wall, and a normal (x, y) per wall."""
    return 4 * keypoints + 4 * 2


# How near a wall the block must be for `wall_features` to see it: about the most a fast push
# carries the block in one 5-step hop.
WALL_REACH_PX = 100.0


def permute(x: Tensor, order: list[int] | None) -> Tensor:
    """x (..., D) with its last dim reordered by `order`; None leaves it as it is."""
    return x if order is None else x[..., order]


# The views a block-frame model reads: positions (abs) and offsets from the agent (rel).
BLOCK_FRAME_VIEWS = ("abs", "rel")
# The block frame's velocity unit (pixels per env step), inputs and outputs alike.
VELOCITY_PX = 10.0


def window_statistics(windows: Tensor) -> tuple[Tensor, Tensor]:
    """Per-dimension mean and std (A,) of windows (N, T, A), pooled over samples and time."""
    flat = rearrange(windows, "n t a -> (n t) a")
    return flat.mean(0), flat.std(0).clamp_min(1e-6)


def view_statistics(
    windows_abs: Tensor, state: Tensor, views: Sequence[str], **view_kwargs
) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """Per-view window mean and std {view: (A,)} of absolute windows (N, T, A) anchored at state (N, S).

    The one place both the offline protocol and the `orbit_wm` policy get their view statistics.
    """

    stats = {v: window_statistics(to_view(windows_abs, state, v, **view_kwargs)) for v in views}
    return {v: s[0] for v, s in stats.items()}, {v: s[1] for v, s in stats.items()}
