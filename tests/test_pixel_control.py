"""Control from a camera: a camera encoder with proprioception, the latent cost, stock lerobot-eval."""

import json

import pytest
import torch
from conftest import REPO, run_cli, run_lerobot_eval, save_tiny_resnet

from lerobot_orbit.latents.encoders import EncoderConfig, make_encoder


@pytest.fixture(scope="module")
def tiny_encoder(tmp_path_factory):
    """A randomly initialised two-stage ResNet saved as lerobot-orbit-pretrain saves one."""
    return save_tiny_resnet(tmp_path_factory.mktemp("encoder") / "resnet")


def encoder_config(folder) -> EncoderConfig:
    return EncoderConfig(name="resnet", name_or_path=str(folder), proprio=True)


def pixel_policy(dataset_root, encoder_folder, **overrides):
    """The tiny control-style policy of test_control on the camera encoder with proprioception."""
    from test_control import control_policy

    policy = control_policy(dataset_root, encoder=encoder_config(encoder_folder), hops=2, **overrides)
    planner = policy.config.planner
    planner.mode, planner.control.rounds, planner.control.refine_rounds = "control", 2, 1
    return policy


def test_proprio_encoder_appends_the_robot_state(tiny_encoder):
    encoder = make_encoder(encoder_config(tiny_encoder), state_dim=2)
    assert encoder.input_keys == ("observation.image", "observation.state")
    frames = {"observation.image": torch.rand(3, 3, 96, 96), "observation.state": torch.rand(3, 2) * 512}
    z = encoder(frames)
    assert z.shape == (3, 32 + 2) and encoder.AGENT_DIMS == (32, 33)
    torch.testing.assert_close(encoder.agent_of(z), frames["observation.state"])
    assert encoder.fingerprint()["proprio"] == "observation.state"
    assert (
        "proprio"
        not in make_encoder(EncoderConfig(name="resnet", name_or_path=str(tiny_encoder))).fingerprint()
    )
    with pytest.raises(ValueError, match=r"must be \(N, 2\)"):
        encoder({**frames, "observation.state": torch.rand(3, 5)})
    with pytest.raises(ValueError, match="reads the state already"):
        EncoderConfig(name="keypoints", proprio=True).validate()


def test_pixel_mode_policy_reads_only_the_camera_and_the_robot_state(tiny_dataset, tiny_encoder):
    policy = pixel_policy(tiny_dataset, tiny_encoder)
    assert set(policy.config.input_features) == {"observation.image", "observation.state"}
    assert set(policy.encoder.input_keys) == {"observation.image", "observation.state"}
    goal = {
        "observation.image": torch.rand(1, 3, 96, 96),
        "observation.state": torch.tensor([[300.0, 200.0]]),
    }
    policy.reset()
    policy.set_goal(goal)
    # A batch with no simulator state plans and acts.
    batch = {
        "observation.image": torch.rand(1, 3, 96, 96),
        "observation.state": torch.tensor([[100.0, 100.0]]),
    }
    action = policy.select_action(batch)
    assert action.shape == (1, 2) and torch.isfinite(action).all()
    torch.testing.assert_close(policy.world.agent_of(policy.goal_latent), goal["observation.state"][0])


def test_latent_cost_is_zero_at_the_goal_and_counts_both_terms(tiny_dataset, tiny_encoder):
    policy = pixel_policy(tiny_dataset, tiny_encoder)
    policy.config.planner.control.latent_weight, policy.config.planner.control.agent_weight = 10.0, 2.0
    frames = {
        "observation.image": torch.rand(1, 3, 96, 96),
        "observation.state": torch.tensor([[300.0, 200.0]]),
    }
    policy.set_goal(frames)
    goal = policy.goal_latent
    cost = policy.world.cost(goal, policy.config.planner.control, with_agent=True)
    assert float(cost(goal[None])) == pytest.approx(0.0, abs=1e-4)
    # The agent 30 px off: 2 x 30; the camera dims 1 standardised unit off each: 10 x 1.
    moved = policy.encode({**frames, "observation.state": torch.tensor([[330.0, 200.0]])})
    assert float(cost(moved)) == pytest.approx(60.0, rel=1e-3)
    seen = goal.clone()
    seen[: policy.encoder.visual_dim] += 1.0
    assert float(cost(seen[None])) == pytest.approx(10.0, rel=1e-3)
    # The multi-hop rollout reads the agent off the proprioception dims.
    torch.testing.assert_close(policy.world.state_of(moved), torch.tensor([[330.0, 200.0]]))


@pytest.mark.slow
def test_pixel_checkpoint_runs_in_stock_lerobot_eval_with_pixels_agent_pos(
    tiny_dataset, tiny_encoder, tmp_path
):
    run_cli(
        "lerobot-orbit-encode",
        f"--dataset.root={tiny_dataset}",
        "--dataset.repo_id=local/pusht_tiny",
        "--encoder.name=resnet",
        f"--encoder.name_or_path={tiny_encoder}",
        "--encoder.proprio=true",
        f"--cache_dir={tmp_path / 'cache'}",
    )
    cache = next(p.parent for p in (tmp_path / "cache").rglob("meta.json"))
    run = tmp_path / "run"
    run_cli(
        "lerobot-orbit-train",
        f"--config_path={REPO / 'configs' / 'train_control_pusht.yaml'}",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        f"--output_dir={run}",
        "--steps=4",
        "--batch_size=32",
        "--save_freq=4",
        "--policy.predictor.hidden_dim=32",
        "--policy.encoder.name=resnet",
        f"--policy.encoder.name_or_path={tiny_encoder}",
        "--policy.encoder.proprio=true",
        f"--policy.latent_cache={cache}",
        "--policy.predictor.frame=world",  # the preset's block frame reads keypoints
    )
    ckpt = run / "checkpoints" / "last" / "pretrained_model"
    saved = json.loads((ckpt / "config.json").read_text())
    assert set(saved["input_features"]) == {"observation.image", "observation.state"}
    # gym-pusht renders at 384 by default; the collector's frames are 96 x 96.
    size = ("--env.observation_height=96", "--env.observation_width=96")
    run_lerobot_eval(ckpt, tmp_path / "eval", 6, 1, "pixels_agent_pos", *size)
    # same seed, same machine: the same decisions from the camera, twice (hashed per episode)
    args = [
        f"--checkpoints.lambda_16={ckpt}",
        f"--dataset.root={tiny_dataset}",
        "--dataset.repo_id=local/pusht_tiny",
        "--protocols=[fixed_goal]",
        "--fixed_goal_episodes=1",
        "--max_steps=15",
    ]
    runs = []
    for name in ("x", "y"):  # the second in a fresh process (tests/warm_cli.py)
        run_cli("lerobot-orbit-plan-eval", *args, f"--output_dir={tmp_path / name}", fresh=name == "y")
        rows = json.loads((tmp_path / name / "results.json").read_text())["fixed_goal"]["lambda_16"]
        runs.append({notation: row["per_episode"] for notation, row in rows.items()})
    assert runs[0] == runs[1] and all(e["actions_sha256"] for row in runs[0].values() for e in row)


def test_balanced_task_loss_weighs_the_camera_and_the_robot_state_alike(tiny_dataset, tiny_encoder):
    policy = pixel_policy(tiny_dataset, tiny_encoder, balance_proprio=True)
    loss = policy.world.task_loss()
    d = policy.encoder.latent_dim  # 32 camera dims + 2 state dims, and their velocities
    target = torch.zeros(4, 2 * d)
    camera_off, state_off = target.clone(), target.clone()
    camera_off[:, :32] = 1.0  # every camera dim off by 1
    state_off[:, 32:34] = 1.0  # both state dims off by 1
    assert float(loss(camera_off, target)) == pytest.approx(float(loss(state_off, target)))
    # a quarter: the camera half of the latent, which itself weighs half beside its velocity
    assert float(loss(camera_off, target)) == pytest.approx(0.25)
    assert pixel_policy(tiny_dataset, tiny_encoder).world.task_loss() is None  # off by default: orbit.task


def test_state_only_pusht_dataset_gives_a_camera_policy_the_drawn_camera():
    from lerobot.configs import FeatureType, PolicyFeature

    from lerobot_orbit.core.errors import OrbitInputError
    from lerobot_orbit.latents.encoders import EncoderConfig
    from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig

    def config(camera_key):
        cfg = OrbitWMConfig(device="cpu", encoder=EncoderConfig(name="pose", camera_key=camera_key))
        cfg.input_features = {
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(2,)),
            "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(16,)),
        }
        cfg.output_features = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(2,))}
        cfg.validate_features()
        return cfg

    # the camera lerobot-eval's pixels_agent_pos gives, and nothing of the simulator's state
    assert set(config("observation.image").input_features) == {"observation.image", "observation.state"}
    with pytest.raises(OrbitInputError, match="'observation.imag' is not an image feature"):
        config("observation.imag")  # a typo is not a camera to draw
