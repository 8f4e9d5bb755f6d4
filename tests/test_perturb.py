"""The camera perturbations: each changes the frame as its name says and nothing else; stock
LeRobot builds the perturbed env from `--env.type=pusht_camera`."""

from dataclasses import dataclass

import draccus
import numpy as np
import pytest
from lerobot.envs.configs import EnvConfig

import lerobot_policy_orbit  # noqa: F401  (registers pusht_camera, as lerobot-eval's plugin import does)
from lerobot_orbit.envs.pusht.perturb import CameraPerturbation, PerturbedCamera, PushtCameraEnv, perturb
from lerobot_orbit.envs.pusht.sim import make_env


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    env = make_env("pixels_agent_pos")
    obs, _ = env.reset(seed=3)
    env.close()
    return obs["pixels"]


def with_(**kw) -> CameraPerturbation:
    return CameraPerturbation(**kw)


def test_the_defaults_leave_the_frame_as_it_is_and_never_alias_it(frame):
    out = perturb(frame, CameraPerturbation(), np.random.default_rng(0))
    assert np.array_equal(out, frame) and out is not frame


def test_a_shift_moves_the_image_by_whole_pixels_and_repeats_the_edge(frame):
    out = perturb(frame, with_(shift_x=2, shift_y=1), np.random.default_rng(0))
    assert np.array_equal(out[1:, 2:], frame[:-1, :-2])
    assert np.array_equal(out[1:, 0], frame[:-1, 0]) and np.array_equal(out[1:, 1], frame[:-1, 0])


def test_a_turn_and_a_zoom_keep_the_centre_and_move_the_rest(frame):
    for p in (with_(rotate_deg=2.0), with_(scale=1.02)):
        out = perturb(frame, p, np.random.default_rng(0)).astype(int)
        assert np.abs(out - frame).max() > 50  # edges moved
        c = frame.shape[0] // 2
        assert np.abs(out[c - 1 : c + 1, c - 1 : c + 1] - frame[c - 1 : c + 1, c - 1 : c + 1]).max() <= 60


def test_light_and_colour_change_the_values_as_named(frame):
    f = frame.astype(float)
    mid = (f > 60) & (f < 190)  # away from clipping
    brighter = perturb(frame, with_(brightness=40), np.random.default_rng(0)).astype(float)
    assert np.allclose((brighter - f)[mid], 40)
    flat = perturb(frame, with_(contrast=0.6), np.random.default_rng(0)).astype(float)
    np.testing.assert_allclose((flat - 128)[mid], 0.6 * (f - 128)[mid], atol=0.51)
    cast = perturb(frame, with_(cast=[0, -25, -25]), np.random.default_rng(0)).astype(float)
    d = cast - f
    assert np.array_equal(d[..., 0], np.zeros_like(d[..., 0]))  # red held
    for c in (1, 2):
        assert np.allclose(d[..., c][f[..., c] >= 25], -25)


def test_noise_blur_and_jpeg_degrade_without_shifting_the_mean(frame):
    f = frame.astype(float)
    noisy = perturb(frame, with_(noise_std=10), np.random.default_rng(0)).astype(float)
    mid = (f > 40) & (f < 215)
    assert 9.0 < (noisy - f)[mid].std() < 11.0 and abs((noisy - f)[mid].mean()) < 0.5
    blurred = perturb(frame, with_(blur_sigma=1.0), np.random.default_rng(0)).astype(float)
    assert np.abs(np.diff(blurred, axis=1)).mean() < np.abs(np.diff(f, axis=1)).mean()
    jpeg = perturb(frame, with_(jpeg_quality=50), np.random.default_rng(0)).astype(float)
    assert 0 < np.abs(jpeg - f).mean() < 8


def test_bad_settings_are_refused_naming_the_flag():
    for bad in (with_(cast=[1, 2]), with_(scale=0.0), with_(jpeg_quality=101), with_(noise_std=-1)):
        with pytest.raises(ValueError, match="--env.perturbation"):
            bad.validate()


def test_the_wrapper_changes_the_frame_and_leaves_the_simulator_untouched():
    plain, seen = (
        make_env("pixels_agent_pos"),
        PerturbedCamera(make_env("pixels_agent_pos"), with_(shift_x=1, noise_std=8)),
    )
    a, _ = plain.reset(seed=5)
    b, _ = seen.reset(seed=5)
    assert np.array_equal(a["agent_pos"], b["agent_pos"]) and not np.array_equal(a["pixels"], b["pixels"])
    rng = np.random.default_rng(1)
    for _ in range(5):
        action = rng.uniform(0, 512, size=2)
        a, ra, ta, _, ia = plain.step(action)
        b, rb, tb, _, ib = seen.step(action)
        assert np.array_equal(a["agent_pos"], b["agent_pos"]) and (ra, ta) == (rb, tb)
        assert ia["coverage"] == ib["coverage"]
    seen.reset(seed=5)
    again = seen.observation({"pixels": a["pixels"]})["pixels"]
    seen.reset(seed=5)
    assert np.array_equal(again, seen.observation({"pixels": a["pixels"]})["pixels"])  # seeded noise


@dataclass
class EvalLike:
    env: EnvConfig  # lerobot-eval's --env group


def test_stock_lerobot_parses_and_builds_the_perturbed_env():
    flags = ["type=pusht_camera", "obs_type=pixels_agent_pos", "observation_height=96"]
    flags += ["observation_width=96", "perturbation.shift_x=1", "perturbation.cast=[0,-25,-25]"]
    cfg = draccus.parse(EvalLike, args=[f"--env.{f}" for f in flags]).env
    assert isinstance(cfg, PushtCameraEnv) and cfg.perturbation.cast == [0, -25, -25]
    from lerobot.envs.factory import make_env as lerobot_make_env

    vec = lerobot_make_env(cfg, n_envs=2)["pusht_camera"][0]
    obs, _ = vec.reset(seed=[0, 1])
    assert obs["pixels"].shape == (2, 96, 96, 3)
    plain, _ = make_env("pixels_agent_pos").reset(seed=0)
    red = obs["pixels"][0][..., 0]  # the cast holds red: only the shift moved it
    assert np.array_equal(red[:, 1:], plain["pixels"][:, :-1, 0])
    vec.close()
