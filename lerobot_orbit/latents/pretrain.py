"""An encoder trained on a dataset's own camera frames, self-supervised, then frozen.

The objective is an action-conditioned JEPA (the world-model objective LeWM trains its encoder
with): a ResNet maps a frame to a spatial-softmax latent `z` (the expected image position of each
feature channel), a linear projector maps `z` to an embedding `e`, and a predictor reads `e_t`
and the commanded window `a_{t:t+k}` (written relative to the robot state, so the notation does
not leak a position) and predicts `e_{t+k}`. What is predictable from the actions alone (the
agent) costs the encoder nothing to keep; what the actions move only on contact (the block) has
to be seen. Against collapse, a batch-normalised projector and SIGReg (a characteristic-function
test that the embeddings, projected on random directions, are standard normal) or VICReg's
variance and covariance terms.
Two other objectives share the network: `contrast`, temporal InfoNCE between a frame and the
frame `horizon` steps on, and `masked`, masked latent prediction (the whole frame's embedding
predicted from the frame with random patches hidden, as I-JEPA does with patch tokens, here on
the pooled embedding of a CNN).
No simulator state enters those losses: the frames, the actions and `observation.state` only.
The fourth, `pose`, is supervised: a linear head on `z` regresses the block keypoints the dataset
records with each frame (`observation.environment_state`), the way a simulator hands a camera
model its labels for free. The trained encoder still reads only the camera; its latent is what
the probe scores.

`probe` is the diagnostic: a ridge map from the frozen latent to PushT's block keypoints and
agent position on held-out episodes (R^2 and error in workspace pixels); it reads the simulator
state, which is why it is a probe and never a training signal.

Plain functions and one module; the CLI (`lerobot-orbit-pretrain`) draws the progress bar, logs
to wandb and saves the backbone with `save_pretrained`.
"""

import hashlib
import json
import math
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lerobot_orbit.core.adapters import FrameDrawing, frame_drawing
from lerobot_orbit.core.io import atomic_write
from lerobot_orbit.core.steps import step_timer
from lerobot_orbit.datasets.reading import dataset_fingerprint, iter_frames, read_columns
from lerobot_orbit.latents.encoders import (
    DRAWN_CAMERA,
    IMAGENET_MEAN,
    IMAGENET_STD,
    POSE_CENTER,
    POSE_SCALE,
    spatial_softmax,
)

OBJECTIVES: tuple[str, ...] = ("jepa", "contrast", "masked", "pose", "none")
REGULARISERS: tuple[str, ...] = ("sigreg", "vicreg")


@dataclass
class PretrainSettings:
    """How the encoder is trained (`--train.*` of lerobot-orbit-pretrain)."""

    # jepa: the action-conditioned prediction objective; contrast: temporal InfoNCE (a frame and
    # the frame `horizon` steps on are positives, the batch's other frames negatives); masked:
    # masked latent prediction (the embedding of the whole frame predicted from the frame with
    # random patches hidden, against the same anti-collapse term); pose: regress the recorded
    # block keypoints (observation.environment_state) from the frame, supervised; none: keep the
    # random initialisation (the baseline every probe is read against).
    objective: str = "jepa"
    # contrast: the InfoNCE temperature.
    temperature: float = 0.1
    # masked: the fraction of square patches hidden, and their side in pixels of the encoder's
    # input (96 px frames, 16 px patches: a 6 x 6 grid).
    mask_ratio: float = 0.5
    mask_patch: int = 16
    # Anti-collapse term: sigreg (LeWM's) or vicreg (variance + covariance).
    regulariser: str = "sigreg"
    # Weight of the anti-collapse term against the prediction loss.
    reg_weight: float = 1.0
    # Frames between the observed and the predicted frame.
    horizon: int = 4
    # Anchors drawn from each episode of a batch (batch_size / per_episode episodes). 1 draws
    # every anchor independently; more makes other moments of the same episode the negatives of
    # `contrast`, where the background and the scene layout are shared and only what moved (the
    # block pushed, the agent) tells the frames apart.
    per_episode: int = 1
    steps: int = 1500
    batch_size: int = 64
    lr: float = 1e-3
    # ResNet widths of its two stages (the feature map pooled has hidden_sizes[-1] channels).
    hidden_sizes: tuple[int, ...] = (32, 64)
    # Embedding width the predictor and the regulariser work in.
    embed_dim: int = 64
    # Weight of the proprioception complement: the squared cross-correlation between the embedding
    # and quadratic features of the robot state (observation.state) of the same frame. The robot
    # knows its own state; the encoder is asked for what it does not know (for PushT, the block),
    # and the predictor is handed the state. 0 leaves the encoder free to spend its variance on
    # the agent, which the actions alone predict.
    proprio_weight: float = 0.0

    def validate(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(
                f"Unknown --train.objective={self.objective!r}; expected one of {list(OBJECTIVES)}."
            )
        if self.regulariser not in REGULARISERS:
            raise ValueError(
                f"Unknown --train.regulariser={self.regulariser!r}; expected one of {list(REGULARISERS)}."
            )
        if self.temperature <= 0:
            raise ValueError(f"--train.temperature must be > 0, got {self.temperature}.")
        if self.proprio_weight < 0:
            raise ValueError(f"--train.proprio_weight must be >= 0, got {self.proprio_weight}.")
        if not 0 < self.mask_ratio < 1 or self.mask_patch < 1:
            raise ValueError(
                f"need 0 < --train.mask_ratio < 1 and --train.mask_patch >= 1, got {self.mask_ratio} "
                f"and {self.mask_patch}."
            )
        if self.horizon < 1 or self.steps < 0 or self.batch_size < 2:
            raise ValueError(f"need horizon >= 1, steps >= 0, batch_size >= 2; got {self}.")
        if self.per_episode < 1 or self.batch_size % self.per_episode:
            raise ValueError(
                f"--train.per_episode={self.per_episode} must be >= 1 and divide "
                f"--train.batch_size={self.batch_size}."
            )


def resnet_config(hidden_sizes: tuple[int, ...], embedding_size: int | None = None):
    """A small `transformers` ResNet: one basic block a stage, the first stage at stride 1, so a
    96 px frame gives a 12 x 12 map after two stages (the stem divides by 4)."""
    from transformers import ResNetConfig

    return ResNetConfig(
        embedding_size=embedding_size or hidden_sizes[0],
        hidden_sizes=list(hidden_sizes),
        depths=[1] * len(hidden_sizes),
        layer_type="basic",
        downsample_in_first_stage=False,
    )


def to_pixels(frames: Tensor, image_size: int) -> Tensor:
    """uint8 or [0, 1] frames (B, 3, H, W) -> ImageNet-normalised floats at image_size (the
    preprocessing `HFVisionEncoder` applies, so the frozen latents are the trained ones)."""
    x = frames.float()
    if frames.dtype == torch.uint8:
        x = x / 255.0
    if x.shape[-1] != image_size or x.shape[-2] != image_size:
        x = F.interpolate(x, size=(image_size, image_size), mode="bilinear", align_corners=False)
    mean = torch.tensor(IMAGENET_MEAN, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


class PixelJEPA(nn.Module):
    """ResNet -> spatial softmax `z` -> projector `e`; predictor (e_t, a_rel window) -> e_{t+k}."""

    def __init__(
        self, settings: PretrainSettings, action_dim: int, image_size: int, state_dim: int = 0
    ) -> None:
        super().__init__()
        from transformers import ResNetModel

        self.settings, self.image_size = settings, image_size
        self.backbone = ResNetModel(resnet_config(tuple(settings.hidden_sizes)))
        latent = 2 * settings.hidden_sizes[-1]
        # Batch-normalised, so the embedding cannot shrink towards a point: a spatial softmax starts
        # near-uniform (every coordinate near 0), where SIGReg's gradient vanishes.
        self.projector = nn.Sequential(
            nn.Linear(latent, settings.embed_dim), nn.BatchNorm1d(settings.embed_dim, affine=False)
        )
        self.state_dim = state_dim if settings.proprio_weight > 0 else 0
        width = settings.embed_dim + settings.horizon * action_dim + self.state_dim
        if settings.objective == "masked":  # the predictor reads the masked frame's embedding only
            width = settings.embed_dim
        if settings.objective == "pose":  # block keypoints (16) read linearly off the latent
            self.pose_head = nn.Linear(latent, 16)
        self.predictor = nn.Sequential(
            nn.Linear(width, 256),
            nn.GELU(),
            nn.Linear(256, 256),
            nn.GELU(),
            nn.Linear(256, settings.embed_dim),
        )

    def latent(self, frames: Tensor) -> Tensor:
        """The frozen encoder's latent (B, 2C) of frames (B, 3, H, W)."""
        return self.latent_of_pixels(to_pixels(frames, self.image_size))

    def latent_of_pixels(self, x: Tensor) -> Tensor:
        """The latent (B, 2C) of already normalised pixels (B, 3, S, S)."""
        return spatial_softmax(self.backbone(pixel_values=x).last_hidden_state)

    def loss(
        self,
        frames: Tensor,
        future: Tensor,
        actions: Tensor,
        states: Tensor | None = None,
        keypoints: Tensor | None = None,
    ) -> tuple[Tensor, dict[str, float]]:
        """Prediction + anti-collapse (+ proprioception complement) loss on frames (B, 3, H, W),
        their futures k steps on, the relative action windows (B, k, A) between them and, for the
        complement, the robot states (2B, S) of frames then futures; `pose` reads the frames and
        their block keypoints (B, 16) only."""
        if self.settings.objective == "masked":
            return self.masked_loss(frames)
        if self.settings.objective == "pose":
            return self.pose_loss(frames, keypoints)
        e = self.projector(self.latent(torch.cat([frames, future])))
        if self.settings.objective == "contrast":
            return self.contrast_loss(e)
        e_now, e_next = e.chunk(2)
        inputs = [e_now, actions.flatten(1)]
        if self.state_dim:  # standardised over the batch: raw states can be hundreds of pixels
            inputs.append((states[: len(frames)] - states.mean(0)) / states.std(0).clamp_min(1e-6))
        pred = self.predictor(torch.cat(inputs, 1))
        predict = F.mse_loss(pred, e_next)
        reg = sigreg(e) if self.settings.regulariser == "sigreg" else vicreg(e)
        loss = predict + self.settings.reg_weight * reg
        info = {"predict": float(predict.detach()), "reg": float(reg.detach())}
        if self.state_dim:
            proprio = cross_correlation(e, quadratic_features(states))
            loss = loss + self.settings.proprio_weight * proprio
            info["proprio"] = float(proprio.detach())
        return loss, {"loss": float(loss.detach()), **info}

    def contrast_loss(self, e: Tensor) -> tuple[Tensor, dict[str, float]]:
        """Symmetric InfoNCE between the embeddings (2B, E) of frames and of their futures.

        Within `horizon` steps the agent moves and the block mostly stays; across the batch the
        block's pose is what tells one episode's frames from another's. So the encoder is paid to
        see the block and to be indifferent to where the agent went (the robot knows that from its
        own state).
        """
        e_now, e_next = F.normalize(e, dim=1).chunk(2)
        logits = e_now @ e_next.T / self.settings.temperature
        target = torch.arange(len(e_now), device=e.device)
        loss = 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))
        accuracy = (logits.argmax(1) == target).float().mean()
        return loss, {
            "loss": float(loss.detach()),
            "contrast": float(loss.detach()),
            "accuracy": float(accuracy),
        }

    def pose_loss(self, frames: Tensor, keypoints: Tensor | None) -> tuple[Tensor, dict[str, float]]:
        """Squared error of the keypoints (B, 16) read off the latent, in units of 100 px; the
        info also reports the mean keypoint error in workspace pixels."""
        if keypoints is None:
            raise ValueError(
                "--train.objective=pose regresses observation.environment_state: this dataset has none."
            )
        pred = self.pose_head(self.latent(frames))
        target = (keypoints - POSE_CENTER) / POSE_SCALE
        loss = F.mse_loss(pred, target)
        error = ((pred.detach() - target).reshape(len(pred), 8, 2).norm(dim=-1).mean()) * POSE_SCALE
        return loss, {"loss": float(loss.detach()), "keypoint_px": float(error)}

    def masked_loss(self, frames: Tensor) -> tuple[Tensor, dict[str, float]]:
        """Masked latent prediction: the embedding of each whole frame (B, 3, H, W), its gradient
        stopped, predicted from the embedding of the same frame with `mask_ratio` of its square
        patches set to the mean colour; the anti-collapse term on both embeddings.

        What a hidden patch held has to be inferred from the rest of the scene, so the encoder is
        paid for a summary of the whole layout that survives occlusion, not for any one patch.
        """
        x = to_pixels(frames, self.image_size)
        keep = patch_mask(len(x), x.shape[-1], self.settings.mask_patch, self.settings.mask_ratio, x.device)
        e = self.projector(self.latent_of_pixels(torch.cat([x * keep, x])))
        e_masked, e_full = e.chunk(2)
        predict = F.mse_loss(self.predictor(e_masked), e_full.detach())
        reg = sigreg(e) if self.settings.regulariser == "sigreg" else vicreg(e)
        loss = predict + self.settings.reg_weight * reg
        return loss, {
            "loss": float(loss.detach()),
            "predict": float(predict.detach()),
            "reg": float(reg.detach()),
        }


def patch_mask(n: int, size: int, patch: int, ratio: float, device=None) -> Tensor:
    """(n, 1, size, size) of 0 on a random `ratio` of the square `patch` cells of each image (at
    least one cell hidden, at least one kept), 1 elsewhere."""
    cells = -(-size // patch)
    hidden = min(max(round(ratio * cells * cells), 1), cells * cells - 1)
    order = torch.rand(n, cells * cells, device=device).argsort(dim=1)
    keep = torch.ones(n, cells * cells, device=device)
    keep.scatter_(1, order[:, :hidden], 0.0)
    grid = keep.view(n, 1, cells, cells)
    return grid.repeat_interleave(patch, dim=2).repeat_interleave(patch, dim=3)[..., :size, :size]


def sigreg(e: Tensor, directions: int = 64, knots: int = 17) -> Tensor:
    """Sketched isotropic Gaussian regulariser: the Epps-Pulley distance between the empirical
    characteristic function of e (B, D) projected on random unit directions and the standard
    normal's, weighted by exp(-t^2 / 2) on t in [-4, 4]. Zero for e ~ N(0, I)."""
    u = F.normalize(torch.randn(e.shape[1], directions, device=e.device, dtype=e.dtype), dim=0)
    x = e @ u  # (B, M)
    t = torch.linspace(-4, 4, knots, device=e.device, dtype=e.dtype)
    tx = x[..., None] * t  # (B, M, T)
    gauss = torch.exp(-0.5 * t**2)
    err = (tx.cos().mean(0) - gauss).pow(2) + tx.sin().mean(0).pow(2)
    return (err * gauss).mean() * (t[1] - t[0]) * knots / math.sqrt(2 * math.pi)


def quadratic_features(state: Tensor) -> Tensor:
    """The state (B, S) with its squares and pairwise products, (B, S + S(S+1)/2)."""
    i, j = torch.triu_indices(state.shape[1], state.shape[1])
    return torch.cat([state, state[:, i] * state[:, j]], 1)


def cross_correlation(e: Tensor, f: Tensor) -> Tensor:
    """Mean squared correlation between every embedding dim (B, D) and every feature (B, F): 0 when
    no feature linearly explains any embedding dim."""
    ez = (e - e.mean(0)) / e.std(0).clamp_min(1e-4)
    fz = (f - f.mean(0)) / f.std(0).clamp_min(1e-4)
    return (ez.T @ fz / (len(e) - 1)).pow(2).mean()


def vicreg(e: Tensor, gamma: float = 1.0) -> Tensor:
    """VICReg's variance hinge (std of every dim >= gamma) plus its off-diagonal covariance."""
    std = e.var(0).add(1e-4).sqrt()
    centred = e - e.mean(0)
    cov = centred.T @ centred / (len(e) - 1)
    off = cov - torch.diag(torch.diag(cov))
    return F.relu(gamma - std).mean() + off.pow(2).sum() / e.shape[1]


@dataclass
class FrameData:
    """Every frame of a dataset in memory, with what the objective and the probe read."""

    frames: Tensor  # (N, 3, H, W) uint8
    actions: Tensor  # (N, A) absolute commands
    state: Tensor  # (N, S) robot state (the agent's position for PushT)
    episode: np.ndarray  # (N,)
    env_state: Tensor | None = None  # (N, E) simulator state, for the probe only

    def windows(self, rows: np.ndarray, horizon: int) -> tuple[Tensor, Tensor, Tensor]:
        """(frames t, frames t + k, actions t..t+k-1 relative to the state at t) for anchors `rows`
        whose future lies in the same episode."""
        steps = torch.as_tensor(rows)[:, None] + torch.arange(horizon)
        rel = self.actions[steps] - self.state[torch.as_tensor(rows)][:, None, : self.actions.shape[1]]
        return self.frames[rows], self.frames[rows + horizon], rel


def anchors(episode: np.ndarray, horizon: int, episodes: set[int]) -> np.ndarray:
    """Rows t of the given episodes whose frame t + horizon belongs to the same episode."""
    rows = np.arange(len(episode) - horizon)
    keep = (episode[rows] == episode[rows + horizon]) & np.isin(episode[rows], list(episodes))
    return rows[keep]


def draw_anchors(
    rows: np.ndarray, episode: np.ndarray, batch_size: int, per_episode: int, rng: np.random.Generator
) -> np.ndarray:
    """`batch_size` distinct anchors of `rows`: independent draws, or `per_episode` from each of
    batch_size / per_episode episodes (an episode with fewer anchors gives what it has, and the
    rest come from the other rows)."""
    if per_episode == 1:
        return rng.choice(rows, batch_size, replace=False)
    owners = episode[rows]
    episodes = np.unique(owners)
    chosen = rng.choice(episodes, min(len(episodes), batch_size // per_episode), replace=False)
    picked = [rng.permutation(rows[owners == e])[:per_episode] for e in chosen]
    picked = np.concatenate(picked)
    short = batch_size - len(picked)
    if short:
        picked = np.concatenate([picked, rng.choice(np.setdiff1d(rows, picked), short, replace=False)])
    return picked


def train_encoder(
    model: PixelJEPA,
    data: FrameData,
    train_episodes: set[int],
    seed: int = 0,
    progress: Callable[[int, dict[str, float]], None] | None = None,
) -> list[dict[str, float]]:
    """Train `model` with its objective on windows of the training episodes; returns the loss
    history (one entry per step, with its wall time `step_s`). `progress(step, info)` is called
    after every step."""
    s = model.settings
    rows = anchors(data.episode, s.horizon, train_episodes)
    if len(rows) < s.batch_size:
        raise ValueError(f"only {len(rows)} training windows of {s.horizon} steps; collect more episodes.")
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    opt = torch.optim.AdamW(model.parameters(), lr=s.lr, weight_decay=1e-4)
    history = []
    model.train()
    torch.set_grad_enabled(True)  # a caller may have turned gradients off (an evaluation CLI does)
    timer = step_timer(f"pretrain {s.objective}")
    for step in range(s.steps):
        picked = draw_anchors(rows, data.episode, s.batch_size, s.per_episode, rng)
        frames, future, actions = data.windows(picked, s.horizon)
        states = data.state[np.concatenate([picked, picked + s.horizon])]
        keypoints = None if data.env_state is None else data.env_state[picked]
        loss, info = model.loss(frames, future, actions, states, keypoints)
        opt.zero_grad()
        loss.backward()
        opt.step()
        history.append({**info, "step_s": timer.lap()})
        if progress:
            progress(step, info)
    return history


@torch.no_grad()
def latents(model: PixelJEPA, frames: Tensor, batch_size: int = 256) -> Tensor:
    """The frozen latent (N, 2C) of frames (N, 3, H, W), in eval mode."""
    model.eval()
    return torch.cat([model.latent(frames[i : i + batch_size]) for i in range(0, len(frames), batch_size)])


def ridge_predict(x_train: Tensor, y_train: Tensor, x_test: Tensor, alpha: float = 1e-3) -> Tensor:
    """Ridge regression x -> y (inputs standardised, intercept unpenalised), predictions on x_test."""
    mean, std = x_train.mean(0), x_train.std(0).clamp_min(1e-8)
    a = torch.cat([(x_train - mean) / std, torch.ones(len(x_train), 1)], 1).double()
    b = torch.cat([(x_test - mean) / std, torch.ones(len(x_test), 1)], 1).double()
    eye = torch.eye(a.shape[1], dtype=a.dtype)
    eye[-1, -1] = 0
    w = torch.linalg.solve(a.T @ a + alpha * len(a) * eye, a.T @ y_train.double())
    return (b @ w).float()


def ridge_scores(
    z: Tensor, y: Tensor, train: np.ndarray, test: np.ndarray, point_dim: int
) -> tuple[float, float]:
    """(R^2, mean Euclidean error of each `point_dim`-D point) of a ridge map z -> y on the test rows."""
    pred = ridge_predict(z[train], y[train], z[test])
    truth = y[test]
    sst = (truth - y[train].mean(0)).pow(2).sum()
    r2 = float(1 - (pred - truth).pow(2).sum() / sst)
    return r2, float((pred - truth).view(len(truth), -1, point_dim).norm(dim=-1).mean())


def probe(z: Tensor, block: Tensor, agent: Tensor, train: np.ndarray, test: np.ndarray) -> dict[str, float]:
    """How well a linear map of the latent z (N, D) recovers PushT's 8 block keypoints (N, 16) and
    the agent (N, 2) on the test rows: R^2 and mean Euclidean error in workspace pixels."""
    out = {}
    for name, y in (("block", block), ("agent", agent)):
        out[f"{name}_r2"], out[f"{name}_px"] = ridge_scores(z, y, train, test, 2)
    return out


def probe_aloha(
    z: Tensor, cube: Tensor, joints: Tensor, train: np.ndarray, test: np.ndarray
) -> dict[str, float]:
    """ALOHA's probe: the cube's position (N, 3, metres; error in cm) and the 14 joint positions
    (N, 14; mean absolute error, the joints' units) from a linear map of z (N, D)."""
    cube_r2, cube_m = ridge_scores(z, cube, train, test, 3)
    joints_r2, joints_err = ridge_scores(z, joints, train, test, 1)
    return {"cube_r2": cube_r2, "cube_cm": 100 * cube_m, "joints_r2": joints_r2, "joints_err": joints_err}


def dataset_drawing(dataset, camera_key: str = DRAWN_CAMERA) -> FrameDrawing | None:
    """How a state-only dataset's environment adapter draws `camera_key` from the recorded states
    (`core.adapters.FrameDrawing`; gym-pusht's for PushT), or None where it is not drawn."""
    return frame_drawing(dataset.meta.robot_type, dataset.meta.features, camera_key)


def can_draw_frames(dataset, camera_key: str = DRAWN_CAMERA) -> bool:
    return dataset_drawing(dataset, camera_key) is not None


def drawn_frames(
    dataset, camera_key: str = DRAWN_CAMERA, progress: Callable[[int], None] | None = None
) -> Tensor:
    """uint8 (N, 3, H, W) frames of a state-only dataset, drawn from its recorded states by its
    environment's adapter: what the camera showed."""
    drawing = dataset_drawing(dataset, camera_key)
    cols = read_columns(dataset, list(drawing.columns))
    step = (lambda i: progress(1)) if progress else None
    with closing(drawing.open(96)) as draw:
        frames = draw(cols, step)
    return torch.from_numpy(frames).permute(0, 3, 1, 2).contiguous()


def decoded_frames(
    dataset, camera_key: str, cache_dir=None, progress: Callable[[int], None] | None = None
) -> Tensor | np.ndarray:
    """Every frame of `camera_key` as uint8 (N, 3, H, W) (a tensor, or a read-only memory map of
    the kept file), decoded once (drawn from the recorded states for a state-only PushT dataset,
    `drawn_frames`): with `cache_dir`, kept
    there as `frames-<key>.npy`, keyed by the dataset's fingerprint and the camera, written
    atomically, so a later run (another objective, another seed) skips the decoding."""

    drawn = camera_key not in dataset.meta.camera_keys
    if drawn and not can_draw_frames(dataset, camera_key):
        raise KeyError(
            f"camera {camera_key!r} is not in the dataset (cameras: {dataset.meta.camera_keys}); "
            "pass --camera_key, or collect with frames (lerobot-orbit-collect --frames=true)."
        )
    path = None
    if cache_dir is not None:
        key = {"dataset": dataset_fingerprint(dataset), "camera": camera_key}
        key = json.dumps({**key, "drawn": True} if drawn else key, sort_keys=True)
        path = Path(cache_dir) / f"frames-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npy"
        if path.is_file():
            frames = np.load(path, mmap_mode="r")  # read as needed: a large dataset stays on disk
            if len(frames) == dataset.num_frames:
                if progress:
                    progress(len(frames))
                return frames
    if drawn:
        frames = drawn_frames(dataset, camera_key, progress)
        if path is not None:
            atomic_write(path, lambda f: np.save(f, frames.numpy()))
        return frames
    chunks = []
    for batch in iter_frames(dataset, [camera_key], 64):
        chunks.append((batch[camera_key] * 255).round().clamp(0, 255).to(torch.uint8))
        if progress:
            progress(len(chunks[-1]))
    frames = torch.cat(chunks)
    if path is not None:
        atomic_write(path, lambda f: np.save(f, frames.numpy()))
    return frames


def load_frame_data(
    dataset, camera_key: str, cache_dir=None, progress: Callable[[int], None] | None = None
) -> FrameData:
    """The camera's frames (see `decoded_frames`) with the action, state and episode columns, and
    the simulator state when the dataset has it (for the probe only)."""

    frames = torch.as_tensor(np.asarray(decoded_frames(dataset, camera_key, cache_dir, progress)))
    keys = ["action", "observation.state", "episode_index"]
    has_env = "observation.environment_state" in dataset.meta.features
    cols = read_columns(dataset, keys + (["observation.environment_state"] if has_env else []))
    env = cols.get("observation.environment_state")
    return FrameData(
        frames=frames,
        actions=torch.as_tensor(cols["action"], dtype=torch.float32),
        state=torch.as_tensor(cols["observation.state"], dtype=torch.float32),
        episode=cols["episode_index"].astype(np.int64).reshape(-1),
        env_state=None if env is None else torch.as_tensor(env, dtype=torch.float32),
    )


def probe_rows(
    data: FrameData, train_episodes: set[int], max_rows: int = 20_000
) -> tuple[np.ndarray, np.ndarray]:
    """(train, test) rows of the probe: the encoder's training episodes and the held-out ones; at
    most `max_rows` frames in all, drawn at random (seed 0) on a large dataset."""
    rows = np.arange(len(data.episode))
    if len(rows) > max_rows:
        rows = np.sort(np.random.default_rng(0).choice(rows, max_rows, replace=False))
    inside = np.isin(data.episode[rows], list(train_episodes))
    return rows[inside], rows[~inside]


def probe_encoder(model: PixelJEPA, data: FrameData, train_episodes: set[int]) -> dict[str, float] | None:
    """The probe of the model's frozen latent on the held-out episodes: PushT's (block keypoints,
    agent; simulator state of 16) or ALOHA's (cube position, joints; cube pose of 7); None when
    the dataset has no simulator state to read."""
    width = None if data.env_state is None else data.env_state.shape[1]
    if width not in (16, 7):
        return None
    train, test = probe_rows(data, train_episodes)
    rows = torch.as_tensor(np.concatenate([train, test]))
    if len(rows) == len(data.episode):  # every frame: encode them in order
        rows, local_train, local_test = slice(None), train, test
        z = latents(model, data.frames)
    else:
        local = np.arange(len(rows))
        local_train, local_test = local[: len(train)], local[len(train) :]
        z = latents(model, data.frames[rows])
    env, state = data.env_state[rows], data.state[rows]
    if width == 16:
        return probe(z, env, state[:, :2], local_train, local_test)
    return probe_aloha(z, env[:, :3], state, local_train, local_test)
