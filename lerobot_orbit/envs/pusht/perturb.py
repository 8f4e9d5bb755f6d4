"""A real camera's departures from gym-pusht's renderer, applied to the frame the env returns.

`CameraPerturbation` names them (each off at its default): the camera moved (shifted, turned,
zoomed), the light (brightness, contrast), the colour (a tint or a white-balance cast: per-channel
offsets), the optics (blur), the sensor (gaussian noise) and the link (JPEG compression). They are
applied in that order, as light passes lens, sensor and encoder, to `obs["pixels"]` alone
(`PerturbedCamera`, a gymnasium observation wrapper): the simulator, its state, its reward and its
success test are untouched, so a policy reads the perturbed frame where a camera would hand it one.

Stock `lerobot-eval` gets it through an env config this plugin registers (`pusht_camera`):

    lerobot-eval --policy.path=pretrained/orbit_wm_pusht_pixels --env.type=pusht_camera \\
        --env.obs_type=pixels_agent_pos --env.observation_height=96 --env.observation_width=96 \\
        --env.perturbation.shift_x=1 --env.perturbation.cast="[0,-25,-25]" ...
"""

from dataclasses import dataclass, field

import cv2
import gymnasium as gym
import numpy as np
from lerobot.envs.configs import EnvConfig, PushtEnv


@dataclass
class CameraPerturbation:
    """What a real camera does to the frame (`--env.perturbation.X`); every default leaves it as is."""

    # The camera moved: the image shifted by (shift_x, shift_y) pixels of the frame, turned by
    # rotate_deg about its centre, zoomed by scale (1.02: 2% closer); the edge repeats what was there.
    shift_x: float = 0.0
    shift_y: float = 0.0
    rotate_deg: float = 0.0
    scale: float = 1.0
    # Optics: gaussian blur of this standard deviation in pixels (0: off).
    blur_sigma: float = 0.0
    # Light: every value times contrast about mid-grey (128), then plus brightness (levels of 255).
    contrast: float = 1.0
    brightness: float = 0.0
    # Colour: per-channel offsets (R, G, B) in levels, a tint (one channel) or a white-balance cast
    # (one channel held while the others darken or brighten: [0, -25, -25]).
    cast: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Sensor: gaussian noise of this standard deviation in levels, drawn from `seed` per episode.
    noise_std: float = 0.0
    # The link: JPEG at this quality (1-100; 0: off).
    jpeg_quality: int = 0
    seed: int = 0

    def validate(self) -> None:
        if len(self.cast) != 3:
            raise ValueError(f"--env.perturbation.cast takes three offsets (R, G, B), got {self.cast}.")
        if self.scale <= 0 or self.contrast < 0 or self.blur_sigma < 0 or self.noise_std < 0:
            raise ValueError(
                "--env.perturbation: scale must be > 0 and contrast, blur_sigma, noise_std >= 0, got "
                f"{self.scale}, {self.contrast}, {self.blur_sigma}, {self.noise_std}."
            )
        if not 0 <= self.jpeg_quality <= 100:
            raise ValueError(
                f"--env.perturbation.jpeg_quality must be in 0-100 (0: off), got {self.jpeg_quality}."
            )

    @property
    def moves_camera(self) -> bool:
        return (self.shift_x, self.shift_y, self.rotate_deg, self.scale) != (0.0, 0.0, 0.0, 1.0)


def perturb(frame: np.ndarray, p: CameraPerturbation, rng: np.random.Generator) -> np.ndarray:
    """`frame` (H, W, 3) uint8 as the perturbed camera shows it (a new array, uint8)."""
    x = frame
    h, w = x.shape[:2]
    if p.moves_camera:
        m = cv2.getRotationMatrix2D((w / 2 - 0.5, h / 2 - 0.5), p.rotate_deg, p.scale)
        m[:, 2] += (p.shift_x, p.shift_y)
        x = cv2.warpAffine(x, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if p.blur_sigma > 0:
        x = cv2.GaussianBlur(x, (0, 0), p.blur_sigma)
    y = x.astype(np.float32)
    if p.contrast != 1.0 or p.brightness or any(p.cast):
        y = (y - 128.0) * p.contrast + 128.0 + p.brightness + np.asarray(p.cast, dtype=np.float32)
    if p.noise_std > 0:
        y = y + rng.normal(0.0, p.noise_std, size=y.shape).astype(np.float32)
    out = np.clip(np.rint(y), 0, 255).astype(np.uint8)
    if p.jpeg_quality:
        ok, data = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, p.jpeg_quality])
        out = np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])
    return out if out is not frame else frame.copy()


class PerturbedCamera(gym.ObservationWrapper):
    """gym-pusht with `obs["pixels"]` perturbed (`perturb`); the noise stream restarts from
    (`seed`, the reset's seed) at every seeded reset, so a seeded episode sees the same frames."""

    def __init__(self, env: gym.Env, perturbation: CameraPerturbation):
        super().__init__(env)
        perturbation.validate()
        self.perturbation = perturbation
        self.rng = np.random.default_rng(perturbation.seed)

    def reset(self, *, seed: int | None = None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng([self.perturbation.seed, seed])
        return super().reset(seed=seed, options=options)

    def observation(self, observation):
        if not isinstance(observation, dict) or "pixels" not in observation:
            return observation
        return {**observation, "pixels": perturb(observation["pixels"], self.perturbation, self.rng)}


@EnvConfig.register_subclass("pusht_camera")
@dataclass
class PushtCameraEnv(PushtEnv):
    """gym-pusht seen through a perturbed camera (`--env.type=pusht_camera --env.perturbation.X`)."""

    perturbation: CameraPerturbation = field(default_factory=CameraPerturbation)

    def __post_init__(self):
        super().__post_init__()
        self.perturbation.validate()

    @property
    def package_name(self) -> str:
        return "gym_pusht"

    @property
    def gym_id(self) -> str:
        return f"gym_pusht/{self.task}"

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        """A synchronous vector env of perturbed gym-pusht envs (gym-pusht's async workers cannot
        start under LeRobot 0.6.1, README), reset as LeRobot's own (same-step autoreset)."""
        import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
        from gymnasium.vector import AutoresetMode

        def make_one():
            env = gym.make(self.gym_id, disable_env_checker=self.disable_env_checker, **self.gym_kwargs)
            return PerturbedCamera(env, self.perturbation)

        vec = gym.vector.SyncVectorEnv([make_one] * n_envs, autoreset_mode=AutoresetMode.SAME_STEP)
        return {self.type: {0: vec}}
