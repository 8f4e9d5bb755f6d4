"""The second morphology: ALOHA's 14-D bimanual cube transfer, collected in gym-aloha."""

import os

import numpy as np
import pytest
import torch
from conftest import REPO
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_orbit.cli.common import parse
from lerobot_orbit.core.views import to_view
from lerobot_orbit.envs.aloha.collect import CAMERA_KEY, collect_aloha, summarize_aloha
from lerobot_orbit.envs.aloha.sim import GRIPPER_DIMS

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="module")
def aloha_state(tmp_path_factory):
    """3 state-only transfers of 260 steps (5.2 s): one 4 s window and a bit per episode."""
    root = tmp_path_factory.mktemp("aloha") / "aloha_state"
    stats = collect_aloha("local/aloha_state", root, 3, seed=0, min_steps=260, max_steps=260, frames=False)
    return root, stats


@pytest.mark.slow
def test_state_only_collection_loads_and_moves_the_cube(aloha_state):
    root, stats = aloha_state
    ds = LeRobotDataset("local/aloha_state", root=root)
    assert ds.fps == 50 and ds.num_episodes == 3 and ds.num_frames == 3 * 260
    assert ds.meta.camera_keys == []
    item = ds[0]
    assert item["observation.state"].shape == (14,) and item["action"].shape == (14,)
    assert item["observation.environment_state"].shape == (7,)
    summary = summarize_aloha(stats)
    # The script reaches the cube: contact in every episode, and the cube is carried away.
    assert all(s.max_reward >= 1 for s in stats), [s.max_reward for s in stats]
    assert summary["cube_displacement_m_median"] > 0.05, summary
    # Real bimanual motion: both arms' joints move over an episode.
    state = torch.stack([ds[i]["observation.state"] for i in range(0, 260, 10)])
    spread = state.std(0)
    assert spread[:6].max() > 0.05 and spread[7:13].max() > 0.05


@pytest.mark.slow
def test_collection_with_frames_stores_the_top_camera(tmp_path):
    root = tmp_path / "aloha_frames"
    collect_aloha(
        "local/aloha_frames",
        root,
        2,
        seed=1,
        min_steps=20,
        max_steps=20,
        use_videos=False,
        image_size=(48, 64),
    )
    ds = LeRobotDataset("local/aloha_frames", root=root)
    assert ds.meta.camera_keys == [CAMERA_KEY]
    frame = ds[5][CAMERA_KEY]
    assert tuple(frame.shape) == (3, 48, 64) and float(frame.std()) > 0.01  # a rendered scene, not blank


@pytest.mark.slow
def test_grippers_stay_absolute_in_the_rel_view(aloha_state):
    root, _ = aloha_state
    ds = LeRobotDataset("local/aloha_state", root=root)
    batch = {k: torch.stack([ds[i][k] for i in range(0, 200, 7)]) for k in ("action", "observation.state")}
    rel = to_view(batch["action"], batch["observation.state"], "rel", exclude_dims=list(GRIPPER_DIMS))
    joints = [d for d in range(14) if d not in GRIPPER_DIMS]
    assert torch.equal(rel[:, list(GRIPPER_DIMS)], batch["action"][:, list(GRIPPER_DIMS)])
    torch.testing.assert_close(rel[:, joints], (batch["action"] - batch["observation.state"])[:, joints])


@pytest.mark.slow
def test_ablate_runs_on_aloha(aloha_state, tmp_path):
    from lerobot_orbit.cli import ablate

    root, _ = aloha_state
    cfg = parse(
        ablate.AblateConfig,
        [
            f"--config_path={REPO / 'configs' / 'ablate_aloha.yaml'}",
            "--dataset.repo_id=local/aloha_state",
            f"--dataset.root={root}",
            f"--output_dir={tmp_path / 'out'}",
            f"--cache_dir={tmp_path / 'cache'}",
            "--models=[teacher,lambda_16]",
            "--budget.seeds=[0]",
            "--budget.n_train=80",
            "--budget.n_test=32",
            "--train.steps=40",
            "--train.predictor.hidden_dim=64",
            "--rollout_hops=1",
        ],
    )
    assert cfg.exclude_dims == [6, 13] and cfg.encoder.name == "aloha_state"
    results = ablate.run(cfg)
    assert results["provenance"]["horizon_steps"] == 200  # Delta = 4 s at 50 fps
    # The certificate runs on the ALOHA windows (its verdict needs far more than 80 training pairs
    # for 16 x 14 window dims: the benchmark's figures are in the README).
    assert {"abs_rel", "window_mean"} <= set(results["certificate"])
    teacher, repaired = results["models"]["teacher"], results["models"]["lambda_16"]
    assert (
        np.isfinite(teacher["collapse"]["mean"])
        and repaired["cos_worst"]["mean"] > teacher["cos_worst"]["mean"]
    )


def transfer(seed: int, episode: int, noise_std: float = 0.0, wander_prob: float = 0.0, frames=None):
    """One collector episode of the script, 400 steps, its frames kept in a list."""
    from lerobot_orbit.envs.aloha import sim
    from lerobot_orbit.envs.aloha.collect import rollout_episode
    from lerobot_orbit.envs.aloha.script import TransferScript

    scene = sim.load()
    kept: list[dict] = []
    rng = np.random.default_rng([seed, episode])
    stats = rollout_episode(
        TransferScript(scene[0]),
        scene,
        seed * 100_003 + episode,
        rng,
        400,
        kept.append,
        frames,
        wander_prob,
        noise_std,
    )
    return stats, kept


def test_the_clean_script_hands_the_cube_over():
    """gym-aloha's reward 4 (the left gripper holds the cube off the table) in 4 of 5 episodes of a
    seed the script was not written on; the right gripper lifts it in all 5."""
    rewards = [transfer(7, ep)[0].max_reward for ep in range(5)]
    assert min(rewards) >= 2 and sum(r == 4 for r in rewards) >= 4, rewards


def test_the_script_recovers_from_its_perturbation():
    """The script reads the state every step: a perturbed episode's sent targets differ from the
    clean one's, and the cube is still lifted and handed over."""
    clean, clean_frames = transfer(7, 1)
    noisy, noisy_frames = transfer(7, 1, noise_std=0.02)
    sent = lambda frames: np.stack([f["action"] for f in frames])  # noqa: E731
    assert np.abs(sent(noisy_frames) - sent(clean_frames))[:, :6].max() > 0.01
    assert clean.max_reward == 4 and noisy.max_reward == 4, (clean, noisy)


def test_plan_eval_runs_the_transfer_in_closed_loop(tmp_path):
    """`--protocols=[transfer_cube]`: hold never touches the cube, the script hands it over in 2 of
    2 episodes of another seed, each row with gym-aloha's staged rates; a checkpoint is refused."""
    from lerobot_orbit.cli import plan_eval

    cfg = parse(
        plan_eval.PlanEvalConfig,
        ["--protocols=[transfer_cube]", "--episodes=2", "--seed=7", f"--output_dir={tmp_path}"],
    )
    out = plan_eval.run(cfg)["transfer_cube"]
    hold, scripted = out["hold"]["abs"], out["scripted"]["abs"]
    assert hold["touched"] == 0.0 and hold["env_steps"] == 2 * 400
    assert scripted["success"] == 1.0 and scripted["lifted"] == 1.0 and scripted["env_steps"] < 2 * 400
    assert "transfer_cube" in (tmp_path / "report.md").read_text()
    cfg.checkpoints = {"model": str(tmp_path)}
    with pytest.raises(ValueError, match="plans no checkpoint yet"):
        plan_eval.run(cfg)
