"""Configuration of `orbit_wm`, the latent world model trained with Eq. (repair)."""

import logging
from dataclasses import dataclass, field
from pathlib import Path

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.optim import AdamWConfig, CosineDecayWithWarmupSchedulerConfig
from lerobot.utils.constants import OBS_STATE

from lerobot_orbit.core.config import OrbitConfig
from lerobot_orbit.core.errors import OrbitInputError
from lerobot_orbit.core.views import HORIZON_S, WINDOW_POINTS, window_indices
from lerobot_orbit.latents.encoders import DRAWN_CAMERA, EncoderConfig
from lerobot_orbit.models.predictor import LATENT_SPACES, LR, PredictorConfig
from lerobot_orbit.planning.config import PlannerConfig

log = logging.getLogger(__name__)


@PreTrainedConfig.register_subclass("orbit_wm")
@dataclass
class OrbitWMConfig(PreTrainedConfig):
    """Latent world model `g(z_t, phi_v(a_{t:t+Delta})) -> z_{t+Delta}` on a frozen encoder.

    Defaults follow the paper (Delta = 4 s, 16 window points, MLP 1024 x 2, InfoNCE) on PushT at
    10 fps with the keypoint encoder. For a 50 fps dataset pass `--policy.fps=50`.
    """

    # Orbit.
    orbit: OrbitConfig = field(default_factory=OrbitConfig)

    # Frozen encoder (`--policy.encoder.name=ijepa --policy.encoder.camera_key=...`).
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    # Folder of a latent cache built by lerobot-orbit-encode; latents are then read, not computed.
    latent_cache: str | None = None

    # Window.
    fps: int = 10
    horizon_s: float = HORIZON_S
    window_points: int = WINDOW_POINTS

    # Predictor MLP (`--policy.predictor.hidden_dim=512 --policy.predictor.depth=3`).
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    # sphere: centred, l2-normalised latents (the paper's, InfoNCE); standardised: per-dim
    # standardised latents with a residual prediction (control; pair with --orbit.task=mse).
    latent_space: str = "sphere"
    # Also read the latent's one-step change z_t - z_{t-1} (the agent's velocity, for control);
    # the model then predicts the change at the horizon too, so predictions feed back in.
    velocity: bool = False
    # Task loss mse with a camera encoder and proprioception (`encoder.proprio`): balance the
    # robot-state dims against the camera's, so each group weighs half the per-dim mean (with the
    # plain mean 2 agent dims of 130 weigh 2/130, and the disagreement term can buy agreement by
    # ignoring the action). false: the plain mean.
    balance_proprio: bool = False
    # Tell the predictor which view a window is written in (a one-hot beside the window).
    view_token: bool = False
    # Hops of Delta the planner rolls the model out over (each hop's rel view anchored at that
    # hop's own start state, predicted); 1 is the paper's one-hop model.
    hops: int = 1

    # Planner (select_action, lerobot-eval).
    planner: PlannerConfig = field(default_factory=PlannerConfig)

    # Optimizer.
    optimizer_lr: float = LR
    # Cosine decay of the learning rate from optimizer_lr to optimizer_lr_final over this many
    # steps (set it to --steps); None keeps the rate constant.
    optimizer_decay_steps: int | None = None
    optimizer_lr_final: float = LR / 10
    optimizer_weight_decay: float = 0.0
    grad_clip_norm: float = 10.0

    # The model standardises each view itself; LeRobot's normaliser leaves inputs untouched.
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ENV": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )
    # Offline by default: push only when asked (`--policy.push_to_hub=true --policy.repo_id=...`).
    push_to_hub: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        self.orbit.validate()
        self.encoder.validate("--policy.encoder")
        self.predictor.validate("--policy.predictor")
        if self.optimizer_decay_steps is not None and self.optimizer_decay_steps < 1:
            raise ValueError(
                f"--policy.optimizer_decay_steps={self.optimizer_decay_steps}: give the number of "
                "steps to decay over (usually --steps), or leave it unset for a constant rate."
            )
        if self.latent_space not in LATENT_SPACES:
            raise ValueError(
                f"Unknown --policy.latent_space={self.latent_space!r}; expected one of {list(LATENT_SPACES)}."
            )
        if self.hops < 1:
            raise ValueError(f"--policy.hops must be >= 1, got {self.hops=}.")
        if self.predictor.frame == "block" and self.latent_space != "standardised":
            raise ValueError(
                "--policy.predictor.frame=block needs --policy.latent_space=standardised "
                f"(the block frame maps latents to pixels), got {self.latent_space=}."
            )
        if self.predictor.frame == "block" and self.encoder.name not in ("keypoints", "pose"):
            raise ValueError(
                "--policy.predictor.frame=block reads the block's keypoints (--policy.encoder.name="
                f"keypoints, or pose from the camera); with {self.encoder.name=} pass "
                "--policy.predictor.frame=world."
            )
        if self.velocity and self.latent_space != "standardised":
            raise ValueError("--policy.velocity=true needs --policy.latent_space=standardised.")
        if self.fps <= 0 or self.horizon_s <= 0:
            raise ValueError(f"fps and horizon_s must be positive, got {self.fps=} {self.horizon_s=}.")
        window_indices(self.horizon_steps, self.window_points)

    @property
    def horizon_steps(self) -> int:
        """Delta in frames: 40 at 10 fps, 200 at 50 fps."""
        return int(round(self.horizon_s * self.fps))

    @property
    def window_offsets(self) -> list[int]:
        return window_indices(self.horizon_steps, self.window_points)

    @property
    def reads_frames(self) -> bool:
        """Whether training decodes camera frames: not for the state encoder or a built latent cache."""
        if not self.encoder.reads_frames:
            return False
        return not (self.latent_cache and (Path(self.latent_cache) / "meta.json").is_file())

    @property
    def drop_n_last_frames(self) -> int:
        """LeRobot's `EpisodeAwareSampler` drops these: no anchor lacks its future frame Delta ahead."""
        return self.horizon_steps

    @property
    def observation_delta_indices(self) -> list[int]:
        """Frames read per sample: t, the future t + Delta, and t - 1, t + Delta - 1 for the velocity.

        t comes first: processor steps anchor the rel view at the first frame's state.
        """
        h = self.horizon_steps
        return [0, h] + ([-1, h - 1] if self.velocity else [])

    @property
    def action_delta_indices(self) -> list[int]:
        return self.window_offsets

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay, grad_clip_norm=self.grad_clip_norm
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig | None:
        if self.optimizer_decay_steps is None:
            return None
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=0,
            num_decay_steps=self.optimizer_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=self.optimizer_lr_final,
        )

    def validate_features(self) -> None:
        if self.action_feature is None:
            raise OrbitInputError("orbit_wm needs an 'action' output feature.")
        if self.robot_state_feature is None:
            raise OrbitInputError(
                "orbit_wm needs 'observation.state' to write actions relative to the state; the dataset "
                f"features are {sorted(self.input_features)}."
            )
        if not self.encoder.reads_frames and self.env_state_feature is None:
            raise OrbitInputError(
                f"encoder {self.encoder.name!r} needs 'observation.environment_state'; pick a vision encoder "
                "(--policy.encoder.name=ijepa) for datasets without it."
            )
        env = self.env_state_feature
        if (
            self.encoder.reads_frames
            and self.encoder.camera_key == DRAWN_CAMERA
            and not self.image_features
            and env is not None
            and tuple(env.shape) == (16,)
            and tuple(self.robot_state_feature.shape) == (2,)
        ):
            # A state-only PushT dataset: its frames are drawn from the recorded states for the
            # latent cache (lerobot_orbit.envs.pusht.render), and the policy reads the camera that
            # gym-pusht's pixels_agent_pos gives.
            log.info(
                "%s: no camera in the dataset; frames drawn from its recorded states", self.encoder.camera_key
            )
            self.input_features = {
                **self.input_features,
                self.encoder.camera_key: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 96, 96)),
            }
        if self.encoder.reads_frames and self.encoder.camera_key not in self.image_features:
            raise OrbitInputError(
                f"camera {self.encoder.camera_key!r} is not an image feature of the dataset "
                f"({sorted(self.image_features)}); pass --policy.encoder.camera_key."
            )
        if self.encoder.reads_frames:
            # From a camera the policy reads that camera and the robot state, nothing else: the
            # same checkpoint runs where no simulator state exists (lerobot-eval pixels_agent_pos).
            keep = (self.encoder.camera_key, OBS_STATE)
            self.input_features = {k: v for k, v in self.input_features.items() if k in keep}
