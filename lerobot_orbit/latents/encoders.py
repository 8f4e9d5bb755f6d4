"""Frozen encoders `E`: observation frames -> latent `z`. Never trained, no gradient.

Registry:
- `keypoints`: the PushT simulator's keypoint state (8 keypoints, 16 numbers) + agent xy,
  standardised with fixed constants of the 512 x 512 workspace. CPU-friendly default for PushT;
  it reads simulator state, not pixels, and every report names it as such.
- `aloha_state`: ALOHA's 14 joint positions (6 joints + gripper per arm) and the cube pose
  (xyz + quaternion), standardised with fixed constants of the gym-aloha scene; the state
  encoder of the bimanual morphology, reads simulator state, not pixels.
- `ijepa`: `transformers` I-JEPA (paper: `facebook/ijepa_vith14_1k`), frames resized to 224,
  embedding = concat(mean, std) over the patch tokens of the 4th-from-last block.
- `dinov2`: `transformers` DINOv2 (the DINO-WM encoder), same pooling options.
- `resnet`: a `transformers` ResNet; its last feature map pooled by a spatial softmax (the
  expected image position of each channel's activation, 2 numbers a channel) or by mean/std.
  The encoder `lerobot-orbit-pretrain` trains on a dataset's own frames is one, saved with
  `save_pretrained` and loaded with `--encoder.name=resnet --encoder.name_or_path=<folder>`.

- `pose`: the block's keypoints read from the camera: a ResNet that `lerobot-orbit-pretrain
  --train.objective=pose` trained to regress the keypoints a dataset records with each frame,
  with its linear head; the agent from `observation.state`. The latent has the keypoint
  encoder's layout (16 + 2, same standardisation), so every consumer of `keypoints` (the block
  frame, the keypoint cost, the fixed goal's close in) reads it unchanged; it reads only the
  camera and the robot state. `--encoder.refine=true` sharpens the head's reading by render and
  compare against gym-pusht's drawing of the block (`envs/pusht/refine.py`).

`--encoder.proprio=true` appends the robot's own state (`observation.state`) to a camera
encoder's latent, as DINO-WM does: the planner then reads the agent from those dims
(`agent_of`), and the camera has to tell it only what the robot cannot sense (PushT: the block).

Each encoder exposes `input_keys` (the batch keys it reads), `latent_dim`, `fingerprint()`
(a JSON-safe dict naming weights and preprocessing) and `forward(frames) -> (N, D)`.
"""

import contextlib
import hashlib
import json
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lerobot_orbit.datasets.hub import hub_error

ENCODERS: tuple[str, ...] = ("keypoints", "aloha_state", "ijepa", "dinov2", "resnet", "pose")
# Encoders that read simulator state columns, never a camera frame.
STATE_ENCODERS: tuple[str, ...] = ("keypoints", "aloha_state")


def reads_frames(name: str) -> bool:
    """Whether the encoder `name` decodes camera frames (its dataset's videos must be readable)."""
    if not isinstance(name, str):
        raise TypeError(
            f"reads_frames takes an encoder name, got {type(name).__name__}; use cfg.reads_frames."
        )
    return name not in STATE_ENCODERS


DEFAULT_WEIGHTS = {
    "ijepa": "facebook/ijepa_vith14_1k",
    "dinov2": "facebook/dinov2-small",
    "resnet": "microsoft/resnet-18",
}
POOLINGS: tuple[str, ...] = ("mean_std", "mean", "cls", "spatial_softmax")
# what the pose encoder registers a frame for before reading it (envs/pusht/register.py)
REGISTRATIONS: tuple[str, ...] = ("none", "geometry", "light", "both")
# Written beside a pretrained encoder's weights: the preprocessing its latents were trained with.
ENCODER_SETTINGS = "orbit_encoder.json"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# A pose encoder's head: its outputs are keypoints (pixels) centred and scaled by these; it is
# saved with the pretraining heads beside the backbone's weights.
POSE_CENTER, POSE_SCALE = 256.0, 100.0
# The camera a state-only PushT dataset has its frames drawn for (gym-pusht's, as lerobot-eval's
# pixels_agent_pos names it): pretraining, the latent cache, goal25's pairs and the policy's input.
DRAWN_CAMERA = "observation.image"
PRETRAIN_HEADS = "pretrain_heads.safetensors"


def tensors_sha256(named: dict[str, Tensor]) -> str:
    """sha256 over named tensors (names, shapes, bytes), in name order: a weights fingerprint."""
    h = hashlib.sha256()
    for name, t in sorted(named.items()):
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


class FrozenEncoder(nn.Module):
    """Base class: frozen, eval mode, no gradient."""

    input_keys: tuple[str, ...] = ()
    latent_dim: int = 0

    def freeze(self) -> "FrozenEncoder":
        self.eval()
        for p in self.parameters():
            p.requires_grad_(False)
        return self

    def train(self, mode: bool = True) -> "FrozenEncoder":  # a frozen encoder stays in eval mode
        return super().train(False)

    def fingerprint(self) -> dict[str, Any]:
        raise NotImplementedError

    def observe(self, frames: dict[str, Tensor]) -> Tensor:
        """The next observation of a stream (an episode, one per batch row): what `forward`
        reads, unless the encoder tracks its readings (the refined pose encoder)."""
        return self(frames)

    def reset_stream(self) -> None:
        """A new stream: forget what `observe` read before."""


def state_columns(encoder: FrozenEncoder, frames: dict[str, Tensor], name: str, widths: str) -> Tensor:
    """The state columns a state encoder reads, concatenated (B, D), their total width checked."""
    x = torch.cat([frames[k].float() for k in encoder.input_keys], dim=-1)
    if x.shape[-1] != encoder.latent_dim:
        raise ValueError(
            f"{name} encoder expects {encoder.input_keys} of widths {widths}, got total width {x.shape[-1]}."
        )
    return x


class KeypointEncoder(FrozenEncoder):
    """PushT keypoints (B, 16) and agent xy (B, 2) -> standardised (B, 18), fixed constants."""

    CENTER, SCALE = 256.0, 128.0

    def __init__(self, env_key: str = "observation.environment_state", state_key: str = "observation.state"):
        super().__init__()
        self.input_keys = (env_key, state_key)
        self.latent_dim = 18
        self.freeze()

    def forward(self, frames: dict[str, Tensor]) -> Tensor:
        return (state_columns(self, frames, "keypoints", "16 + 2") - self.CENTER) / self.SCALE

    # Which latent dims are the block's 8 keypoints and the agent's xy (for a planner's cost).
    BLOCK_DIMS, AGENT_DIMS = tuple(range(16)), (16, 17)
    # The block's rectangles (the T's two bars) by keypoint index, corners in order around each
    # (gym-pusht's keypoints are its shapes' vertices), for the success test's coverage.
    BLOCK_PARTS = ((0, 1, 2, 3), (4, 5, 6, 7))
    # Where the block meets gym-pusht's walls (segments at 5 and 506 px of radius 2), the same on
    # both axes, in pixels: the predictor's `walls` input.
    ARENA = (7.0, 504.0)

    def to_pixels(self, z: Tensor) -> Tensor:
        """Latents (..., 18) back to pixel coordinates (the inverse of the standardisation)."""
        return z * self.SCALE + self.CENTER

    def agent_of(self, z: Tensor) -> Tensor:
        """The agent (..., 2) a raw latent encodes, in action units (pixels)."""
        return self.to_pixels(z)[..., list(self.AGENT_DIMS)]

    def fingerprint(self) -> dict[str, Any]:
        return {
            "encoder": "keypoints",
            "inputs": list(self.input_keys),
            "center": self.CENTER,
            "scale": self.SCALE,
            "version": 1,
        }


class AlohaStateEncoder(FrozenEncoder):
    """ALOHA cube pose (B, 7) and joint positions (B, 14) -> standardised (B, 21), fixed constants.

    Joints are in radians and grippers in [0, 1] (gym-aloha's layout): centred on the arms' start
    pose, in units of 0.5 rad (grippers: centred on 0.5, units of 0.5). The cube's xyz is centred
    on the middle of its spawn area, in units of 10 cm; its quaternion is kept as is.
    """

    START = (0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.5)  # per arm: 6 joints, then the gripper
    CUBE_CENTER, CUBE_SCALE = (0.1, 0.5, 0.05), 0.1

    def __init__(self, env_key: str = "observation.environment_state", state_key: str = "observation.state"):
        super().__init__()
        self.input_keys = (env_key, state_key)
        self.latent_dim = 21
        center = [*self.CUBE_CENTER, 0.0, 0.0, 0.0, 0.0, *self.START, *self.START]
        scale = [self.CUBE_SCALE] * 3 + [1.0] * 4 + [0.5] * 14
        self.register_buffer("center", torch.tensor(center), persistent=False)
        self.register_buffer("scale", torch.tensor(scale), persistent=False)
        self.freeze()

    def forward(self, frames: dict[str, Tensor]) -> Tensor:
        x = state_columns(self, frames, "aloha_state", "7 + 14")
        return (x - self.center.to(x.device)) / self.scale.to(x.device)

    @property
    def SCALE(self) -> Tensor:  # noqa: N802  (the keypoint encoder's name for its scale)
        return self.scale

    def fingerprint(self) -> dict[str, Any]:
        return {
            "encoder": "aloha_state",
            "inputs": list(self.input_keys),
            "center": self.center.tolist(),
            "scale": self.scale.tolist(),
            "version": 1,
        }


def spatial_softmax(features: Tensor) -> Tensor:
    """Feature maps (N, C, h, w) -> (N, 2C): per channel, the expected (x, y) in [-1, 1] under a
    softmax of its activations over the image (where that channel fires)."""
    n, c, h, w = features.shape
    attention = features.flatten(2).softmax(-1).view(n, c, h, w)
    ys = torch.linspace(-1, 1, h, device=features.device, dtype=features.dtype)
    xs = torch.linspace(-1, 1, w, device=features.device, dtype=features.dtype)
    x = (attention.sum(2) * xs).sum(-1)
    y = (attention.sum(3) * ys).sum(-1)
    return torch.cat([x, y], dim=-1)


def pool_feature_map(features: Tensor, pooling: str) -> Tensor:
    """Pool a convolutional feature map (N, C, h, w) into one vector per frame."""
    if pooling == "spatial_softmax":
        return spatial_softmax(features)
    if pooling in ("mean", "mean_std"):
        return pool_tokens(features.flatten(2).transpose(1, 2), pooling, has_cls=False)
    raise ValueError(
        f"pooling {pooling!r} does not apply to a feature map; use spatial_softmax, mean or mean_std."
    )


def pool_tokens(tokens: Tensor, pooling: str, has_cls: bool) -> Tensor:
    """Pool hidden states (N, L, H) into (N, 2H) for mean_std, (N, H) for mean or cls."""
    if pooling == "cls":
        if not has_cls:
            raise ValueError("pooling 'cls' needs a model with a CLS token; I-JEPA has none: use mean_std.")
        return tokens[:, 0]
    patches = tokens[:, 1:] if has_cls else tokens
    if pooling == "mean":
        return patches.mean(1)
    if pooling == "mean_std":
        return torch.cat([patches.mean(1), patches.std(1, unbiased=False)], dim=-1)
    raise ValueError(f"Unknown pooling {pooling!r}; expected one of {list(POOLINGS)}.")


class HFVisionEncoder(FrozenEncoder):
    """A `transformers` vision backbone: a ViT (I-JEPA, DINOv2) pooled from one hidden layer, or a
    ResNet pooled from its last feature map.

    Args:
        kind: `ijepa`, `dinov2` or `resnet`.
        camera_key: batch key of the frames, (N, 3, H, W) floats in [0, 1].
        name_or_path: hub id or local folder of the weights; ignored when `config` is given.
        config: a `transformers` config to build a randomly initialised model (tests, benchmarks).
        image_size: frames are resized to this square before encoding (224 in the paper).
        layer: hidden_states index of a ViT; -4 is the 4th-from-last block (a ResNet's last
            feature map is always the one pooled).
        dtype: "float16" on GPU as in the paper, "float32" on CPU.
    """

    def __init__(
        self,
        kind: str,
        camera_key: str = "observation.image",
        name_or_path: str | None = None,
        config: Any = None,
        image_size: int = 224,
        pooling: str = "mean_std",
        layer: int = -4,
        dtype: str = "float32",
    ):
        super().__init__()
        self.kind, self.pooling, self.layer, self.image_size = kind, pooling, layer, image_size
        self.input_keys = (camera_key,)
        self.name_or_path = name_or_path or DEFAULT_WEIGHTS[kind]
        self.backbone = load_backbone(kind, self.name_or_path, config).to(getattr(torch, dtype))
        self.has_cls = kind == "dinov2"
        if kind == "resnet":
            if pooling == "cls":
                raise ValueError(
                    "a ResNet has no CLS token: use --encoder.pooling=spatial_softmax or mean_std."
                )
            hidden = self.backbone.config.hidden_sizes[-1]
            self.latent_dim = hidden if pooling == "mean" else 2 * hidden
        else:
            if pooling == "spatial_softmax":
                raise ValueError(f"spatial_softmax pools a feature map; {kind} gives tokens: use mean_std.")
            hidden = self.backbone.config.hidden_size
            self.latent_dim = 2 * hidden if pooling == "mean_std" else hidden
        self.register_buffer("pixel_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self._weights_hash: str | None = None
        self.freeze()

    @torch.no_grad()
    def forward(self, frames: dict[str, Tensor]) -> Tensor:
        x = frames[self.input_keys[0]]
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"{self.input_keys[0]} must be (N, 3, H, W), got {tuple(x.shape)}.")
        x = x.to(self.pixel_mean.device, torch.float32)
        if x.max() > 1.5:  # uint8-range frames
            x = x / 255.0
        x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear", align_corners=False)
        x = ((x - self.pixel_mean) / self.pixel_std).to(next(self.backbone.parameters()).dtype)
        if self.kind == "resnet":
            return pool_feature_map(self.backbone(pixel_values=x).last_hidden_state.float(), self.pooling)
        out = self.backbone(pixel_values=x, output_hidden_states=True)
        return pool_tokens(out.hidden_states[self.layer].float(), self.pooling, self.has_cls)

    def weights_hash(self) -> str:
        """sha256 over the backbone's parameters (names, shapes, bytes); computed once."""
        if self._weights_hash is None:
            self._weights_hash = tensors_sha256(self.backbone.state_dict())
        return self._weights_hash

    def fingerprint(self) -> dict[str, Any]:
        return {
            "encoder": self.kind,
            "weights": self.name_or_path,
            "weights_sha256": self.weights_hash(),
            "camera": self.input_keys[0],
            "resize": self.image_size,
            "pooling": self.pooling,
            "layer": self.layer,
            "version": 1,
        }


class ProprioEncoder(FrozenEncoder):
    """A camera encoder's latent with the robot state appended: (B, D_v) ++ (B, S).

    The state dims are the robot's own reading, in its units (PushT: the agent's xy in pixels,
    the action's units), so `agent_of` hands the planner where the agent is or will be.
    """

    def __init__(self, visual: FrozenEncoder, state_key: str = "observation.state", state_dim: int = 2):
        super().__init__()
        self.visual = visual
        self.input_keys = (*visual.input_keys, state_key)
        self.visual_dim = visual.latent_dim
        self.latent_dim = visual.latent_dim + state_dim
        self.AGENT_DIMS = tuple(range(self.visual_dim, self.latent_dim))
        self.freeze()

    def forward(self, frames: dict[str, Tensor]) -> Tensor:
        z = self.visual(frames)
        state = frames[self.input_keys[-1]].to(z.device, torch.float32)
        if state.ndim != 2 or state.shape[1] != len(self.AGENT_DIMS):
            raise ValueError(
                f"{self.input_keys[-1]} must be (N, {len(self.AGENT_DIMS)}) for --encoder.proprio, "
                f"got {tuple(state.shape)}."
            )
        return torch.cat([z, state], dim=1)

    def agent_of(self, z: Tensor) -> Tensor:
        """The robot state (..., S) of raw latents, in its own units."""
        return z[..., self.visual_dim :]

    def fingerprint(self) -> dict[str, Any]:
        return {**self.visual.fingerprint(), "proprio": self.input_keys[-1], "proprio_version": 1}


class CameraKeypointEncoder(KeypointEncoder):
    """The keypoint encoder's latent (B, 18) with the block's keypoints read from the camera.

    `visual` is a ResNet pooled by a spatial softmax, `head` the linear map its pose training
    learned from that latent to the 16 keypoint coordinates (in units of POSE_SCALE around
    POSE_CENTER); the agent comes from `observation.state`, as in the keypoint encoder.
    """

    def __init__(
        self,
        visual: "HFVisionEncoder",
        head: nn.Linear,
        state_key: str = "observation.state",
        refine: bool = False,
        register: str = "none",
    ):
        FrozenEncoder.__init__(self)
        if head.out_features != 16 or head.in_features != visual.latent_dim:
            raise ValueError(
                f"a pose head maps the {visual.latent_dim}-d latent to 16 keypoint coordinates, got "
                f"{head.in_features} -> {head.out_features}."
            )
        self.visual, self.head = visual, head
        self.input_keys = (*visual.input_keys, state_key)
        self.latent_dim = 18
        self.refine, self.register = refine, register
        self._refiners: dict[int, Any] = {}  # one renderer per frame size, made on first use
        self._registrations: dict[int, Any] = {}
        self.reset_stream()
        self.freeze()

    @torch.no_grad()
    def forward(self, frames: dict[str, Tensor]) -> Tensor:
        state = frames[self.input_keys[-1]]
        if state.ndim != 2 or state.shape[1] != 2:
            raise ValueError(
                f"{self.input_keys[-1]} must be (N, 2) for the pose encoder, got {tuple(state.shape)}."
            )
        image_key = self.input_keys[0]
        raw = frames[image_key]
        registered = None
        if self.register != "none":  # the frame as the simulator's camera shows it, for the head
            registered = self.registered(raw, state)
            frames = {**frames, image_key: self.as_input(registered[0], raw)}
        keypoints = self.head(self.visual(frames)) * POSE_SCALE + POSE_CENTER
        state = state.to(keypoints.device, torch.float32)
        if self.refine:
            keypoints = self.refined(raw, state, keypoints, registered)
        return (torch.cat([keypoints, state], dim=1) - self.CENTER) / self.SCALE

    def observe(self, frames: dict[str, Tensor]) -> Tensor:
        """With `refine`, each row's search also starts from that row's last refined pose."""
        if not self.refine:
            return self(frames)
        self._tracking = True
        try:
            return self(frames)
        finally:
            self._tracking = False

    @contextlib.contextmanager
    def drawn(self):
        """Read frames the simulator's own camera drew (an adapter's goal frames) as they are:
        there is no other camera to register them against."""
        register, self.register = self.register, "none"
        try:
            yield self
        finally:
            self.register = register

    def reset_stream(self) -> None:
        self._track: np.ndarray | None = None  # (N, 3) last refined pose of each stream row
        self._warps: np.ndarray | None = None  # (N, 2, 3) last camera warp of each stream row
        self._tracking = False

    @staticmethod
    def as_pixels(images: Tensor) -> np.ndarray:
        """(N, H, W, 3) uint8 of (N, 3, H, W) frames, [0, 1] floats (as LeRobot hands them) or 0-255."""
        images = images.detach().cpu().float()
        if images.max() <= 1.5:
            images = images * 255.0
        return images.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()

    @staticmethod
    def as_input(pixels: np.ndarray, like: Tensor) -> Tensor:
        """`pixels` (N, H, W, 3) uint8 back in `like`'s layout, scale and dtype."""
        out = torch.from_numpy(np.ascontiguousarray(pixels)).permute(0, 3, 1, 2).float()
        if like.detach().float().max() <= 1.5:
            out = out / 255.0
        return out.to(like.device, like.dtype)

    def _stream(self, n: int) -> tuple[list, list]:
        """Each row's last refined pose and camera warp while observing a stream (else None)."""
        track = self._track if self._tracking and self._track is not None else None
        track = list(track) if track is not None and len(track) == n else [None] * n
        warps = self._warps if self._tracking and self._warps is not None else None
        warps = list(warps) if warps is not None and len(warps) == n else [None] * n
        return track, warps

    def _tools(self, size: int):
        from lerobot_orbit.envs.pusht.refine import PoseRefiner
        from lerobot_orbit.envs.pusht.register import CameraRegistration

        if size not in self._refiners:
            self._refiners[size] = PoseRefiner(size)
        if size not in self._registrations:
            geometry, light = self.register in ("geometry", "both"), self.register in ("light", "both")
            self._registrations[size] = CameraRegistration(self._refiners[size].renderer, geometry, light)
        return self._refiners[size], self._registrations[size]

    def registered(self, images: Tensor, state: Tensor) -> tuple[np.ndarray, list]:
        """Each frame registered to the simulator's camera (`envs/pusht/register.py`): against the
        scene with the block where the stream last read it, or without the block on a first frame."""
        pixels = self.as_pixels(images)
        _, registration = self._tools(pixels.shape[1])
        agent = state.detach().cpu().double().numpy()
        track, warps = self._stream(len(pixels))
        found = [
            registration(pixels[i], agent[i], track[i], warps[i], stream=True) for i in range(len(pixels))
        ]
        return np.stack([f[0] for f in found]), [f[1] for f in found]

    def refined(
        self, images: Tensor, state: Tensor, keypoints: Tensor, registered: tuple | None = None
    ) -> Tensor:
        """The head's keypoints (N, 16) refined frame by frame against the camera's frames; with
        `registered` (the frames as `registered` made them, and their warps), against those, and a
        frame registered without the block drawn is registered again with it drawn where it was read."""
        from lerobot_orbit.envs.pusht.refine import keypoints_of
        from lerobot_orbit.envs.pusht.sim import pose_from_keypoints

        pixels = self.as_pixels(images)
        refiner, registration = self._tools(pixels.shape[1])
        agent = state.detach().cpu().double().numpy()
        first = keypoints.detach().cpu().double().numpy()
        priors, _ = self._stream(len(first))
        poses, out_warps = [], []
        for i, (k, prior) in enumerate(zip(first, priors, strict=True)):
            frame, warp = (pixels[i], None) if registered is None else (registered[0][i], registered[1][i])
            pose = refiner(frame, agent[i], pose_from_keypoints(k), prior)
            if registered is not None and prior is None:
                frame, warp = registration(pixels[i], agent[i], pose, warp)
                pose = refiner(frame, agent[i], pose, pose)
            poses.append(pose)
            out_warps.append(warp)
        if self._tracking:
            self._track = np.stack(poses)
            self._warps = np.stack(out_warps) if registered is not None else None
        out = np.stack([keypoints_of(p) for p in poses])
        return torch.as_tensor(out, dtype=keypoints.dtype, device=keypoints.device)

    def fingerprint(self) -> dict[str, Any]:
        return {
            **self.visual.fingerprint(),
            "encoder": "pose",
            "head_sha256": tensors_sha256(self.head.state_dict()),
            "state": self.input_keys[-1],
            **({"refine": "render_and_compare_v2"} if self.refine else {}),
            **({"register": f"lucas_kanade_v1_{self.register}"} if self.register != "none" else {}),
            "center": self.CENTER,
            "scale": self.SCALE,
        }


def drawn_frames(encoder: FrozenEncoder):
    """A context in which `encoder` reads frames the simulator drew (no camera registration)."""
    return encoder.drawn() if isinstance(encoder, CameraKeypointEncoder) else contextlib.nullcontext()


def load_pose_head(folder: str | Path, latent_dim: int) -> nn.Linear:
    """The linear head `lerobot-orbit-pretrain --train.objective=pose` saved in `folder`."""
    from safetensors.torch import load_file

    path = Path(folder) / PRETRAIN_HEADS
    weights = load_file(str(path)) if path.is_file() else {}
    if "pose_head.weight" not in weights:
        raise FileNotFoundError(
            f"--encoder.name=pose needs a pose head in {path}: train the encoder with "
            "lerobot-orbit-pretrain --train.objective=pose, or use --encoder.name=resnet for a "
            "self-supervised one."
        )
    head = nn.Linear(latent_dim, 16)
    head.load_state_dict(
        {k.removeprefix("pose_head."): v for k, v in weights.items() if k.startswith("pose_head.")}
    )
    return head


def load_backbone(kind: str, name_or_path: str, config: Any = None) -> nn.Module:
    """The `transformers` model for `kind`, from a config (random init) or pretrained weights."""
    from transformers import Dinov2Model, IJepaModel, ResNetModel

    cls = {"ijepa": IJepaModel, "dinov2": Dinov2Model, "resnet": ResNetModel}.get(kind)
    if cls is None:
        raise ValueError(f"Unknown vision encoder {kind!r}; expected 'ijepa', 'dinov2' or 'resnet'.")
    if config is not None:
        return cls(config)
    try:
        return cls.from_pretrained(name_or_path)
    except OSError as e:
        raise hub_error(
            f"weights of the {kind} encoder", name_or_path, "--encoder.name_or_path=/local/folder"
        ) from e


@dataclass
class EncoderConfig:
    """Which frozen encoder `E`, and how it reads frames.

    The one encoder config of the project: the policy's `--policy.encoder.*` and the CLIs'
    `--encoder.*` (lerobot-orbit-encode, -ablate, -axes) are this dataclass.
    """

    # keypoints (PushT simulator state, CPU default) | aloha_state (ALOHA joints + cube) |
    # ijepa | dinov2 | resnet (lerobot-orbit-pretrain's encoder, or a hub ResNet).
    name: str = "keypoints"
    # Hub id or local folder of the weights (ijepa: facebook/ijepa_vith14_1k).
    name_or_path: str | None = None
    # The camera a vision encoder reads.
    camera_key: str = "observation.image"
    # Frames are resized to this square (224 in the paper).
    image_size: int = 224
    # mean_std (the paper's concat(mean, std) of patch tokens) | mean | cls | spatial_softmax
    # (resnet: the expected image position of each feature channel).
    pooling: str = "mean_std"
    # Hidden layer the tokens are pooled from; -4 is the 4th-from-last block.
    layer: int = -4
    # float16 on GPU as in the paper, float32 on CPU; None picks by device.
    dtype: str | None = None
    # Append observation.state (the robot's proprioception) to a camera encoder's latent, as
    # DINO-WM does; the control planner reads the agent from it. Camera encoders only.
    proprio: bool = False
    # pose encoder only: refine the pose head's reading of the block by render and compare
    # against gym-pusht's drawing (envs/pusht/refine.py; about 40 frames drawn a reading).
    refine: bool = False
    # pose encoder with refine only: register each frame to the simulator's camera before the
    # block is read (envs/pusht/register.py): none | geometry (the camera moved: a shift, turn
    # and zoom found against the scene's drawing) | light (a gain, and an offset per channel) | both.
    register: str = "none"

    def validate(self, flag: str = "--encoder") -> None:
        if self.name not in ENCODERS:
            raise ValueError(
                f"Unknown encoder {self.name!r} ({flag}.name); expected one of {list(ENCODERS)}."
            )
        if self.pooling not in POOLINGS:
            raise ValueError(f"Unknown {flag}.pooling={self.pooling!r}; expected one of {list(POOLINGS)}.")
        if self.dtype not in (None, "float32", "float16", "bfloat16"):
            raise ValueError(f"Unknown {flag}.dtype={self.dtype!r}; expected float32, float16 or bfloat16.")
        if self.proprio and (not self.reads_frames or self.name == "pose"):
            raise ValueError(
                f"{flag}.proprio=true appends observation.state to a camera encoder's latent; the "
                f"{self.name!r} encoder reads the state already."
            )
        if self.register not in REGISTRATIONS:
            raise ValueError(
                f"Unknown {flag}.register={self.register!r}; expected one of {list(REGISTRATIONS)}."
            )
        if self.register != "none" and not self.refine:
            raise ValueError(
                f"{flag}.register={self.register} registers the frame against the scene the "
                f"refiner draws: it needs {flag}.refine=true (and {flag}.name=pose)."
            )
        if self.refine and self.name != "pose":
            raise ValueError(
                f"{flag}.refine=true refines the pose encoder's reading of the block; the "
                f"{self.name!r} encoder has none: use {flag}.name=pose."
            )

    @property
    def reads_frames(self) -> bool:
        return reads_frames(self.name)

    def dtype_for(self, device: str) -> str:
        return self.dtype or ("float16" if str(device).startswith("cuda") else "float32")


def with_saved_settings(cfg: EncoderConfig) -> EncoderConfig:
    """`cfg` with the preprocessing a pretrained folder was trained with (`orbit_encoder.json`:
    camera, resize, pooling) filled in where `cfg` keeps the default; a value set to something
    else is refused, since the latents would not be the ones the encoder learned."""

    path = Path(cfg.name_or_path or "") / ENCODER_SETTINGS
    if not cfg.name_or_path or not path.is_file():
        return cfg
    saved, defaults = json.loads(path.read_text()), {f.name: f.default for f in fields(EncoderConfig)}
    updates = {}
    for key in ("camera_key", "image_size", "pooling"):
        given = getattr(cfg, key)
        if given != saved[key] and given != defaults[key]:
            raise ValueError(
                f"--encoder.{key}={given!r} differs from {saved[key]!r}, which the encoder at "
                f"{cfg.name_or_path} was trained with ({path}); drop the flag or pass "
                f"--encoder.{key}={saved[key]!r}."
            )
        updates[key] = saved[key]
    return replace(cfg, **updates)


def make_encoder(cfg: EncoderConfig | None = None, device: str = "cpu", state_dim: int = 2) -> FrozenEncoder:
    """The frozen encoder `cfg` names (see the module docstring), on `device`; `state_dim` is the
    width of observation.state that `--encoder.proprio=true` appends."""
    cfg = with_saved_settings(cfg or EncoderConfig())
    cfg.validate()
    if cfg.name == "keypoints":
        return KeypointEncoder()
    if cfg.name == "aloha_state":
        return AlohaStateEncoder()
    if cfg.name == "pose" and not cfg.name_or_path:
        raise ValueError("--encoder.name=pose needs --encoder.name_or_path=<a pose-trained encoder folder>.")
    encoder = HFVisionEncoder(
        "resnet" if cfg.name == "pose" else cfg.name,
        camera_key=cfg.camera_key,
        name_or_path=cfg.name_or_path,
        image_size=cfg.image_size,
        pooling=cfg.pooling,
        layer=cfg.layer,
        dtype=cfg.dtype_for(device),
    )
    if cfg.name == "pose":
        head = load_pose_head(cfg.name_or_path, encoder.latent_dim)
        return CameraKeypointEncoder(encoder, head, refine=cfg.refine, register=cfg.register).to(device)
    return (ProprioEncoder(encoder, state_dim=state_dim) if cfg.proprio else encoder).to(device)
