import math
import signal
import subprocess
import time

import numpy as np
import pytest
from conftest import BIN, REPO, run_cli
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_orbit.datasets.reading import open_dataset, read_columns
from lerobot_orbit.envs.pusht.collect import collect, summarize
from lerobot_orbit.envs.pusht.sim import (
    BLOCK_COG,
    GOAL_POSE,
    ScriptedPusher,
    block_pose,
    keypoints,
    make_env,
    outline_points,
    pose_from_keypoints,
    reset_request,
    rotation,
    sim_state,
)


def test_dataset_loads_with_stock_lerobot(tiny_dataset):
    ds = LeRobotDataset("local/pusht_tiny", root=tiny_dataset)
    assert ds.num_episodes == 8 and ds.fps == 10
    item = ds[0]
    assert item["observation.image"].shape == (3, 96, 96)
    assert item["observation.state"].shape == (2,) and item["observation.environment_state"].shape == (16,)
    assert item["action"].shape == (2,) and "task" in item
    for key in ("next.reward", "next.success", "next.done"):
        assert key in ds.meta.features


@pytest.mark.slow
def test_scripted_policy_moves_the_block(tmp_path):
    stats = collect(
        "local/t", tmp_path / "d", num_episodes=4, seed=3, min_steps=100, max_steps=100, use_videos=False
    )
    s = summarize(stats)
    assert s["frames"] == sum(x.frames for x in stats)
    assert s["contact_fraction"] > 0.1
    assert s["block_displacement_px_mean"] > 20


@pytest.mark.slow
def test_same_seed_same_data(tmp_path):
    cols = []
    for name in ("a", "b"):
        collect(
            "local/t", tmp_path / name, num_episodes=2, seed=7, min_steps=60, max_steps=70, use_videos=False
        )
        cols.append(
            read_columns(LeRobotDataset("local/t", root=tmp_path / name), ["action", "observation.state"])
        )
    np.testing.assert_array_equal(cols[0]["action"], cols[1]["action"])
    collect("local/t", tmp_path / "c", num_episodes=2, seed=8, min_steps=60, max_steps=70, use_videos=False)
    other = read_columns(LeRobotDataset("local/t", root=tmp_path / "c"), ["action"])
    assert other["action"].shape != cols[0]["action"].shape or not np.array_equal(
        other["action"], cols[0]["action"]
    )


@pytest.mark.slow
def test_refuses_to_overwrite_without_flag(tiny_dataset):
    proc = run_cli(
        "lerobot-orbit-collect", f"--root={tiny_dataset}", "--num_episodes=1", check=False, timeout=120
    )
    assert proc.returncode != 0 and "--overwrite=true" in proc.stderr
    assert LeRobotDataset("local/pusht_tiny", root=tiny_dataset).num_episodes == 8  # untouched


@pytest.mark.slow
def test_killed_collect_leaves_no_complete_dataset(tmp_path):
    root = tmp_path / "killed"
    proc = subprocess.Popen(
        [str(BIN / "lerobot-orbit-collect"), f"--root={root}", "--num_episodes=50", "--use_videos=false"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    partial = root.with_name(root.name + ".partial")
    deadline = time.time() + 120
    while time.time() < deadline and not (partial / "data").exists():
        time.sleep(0.5)
    time.sleep(2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not root.exists()  # only a .partial folder, which no reader takes for a dataset
    with pytest.raises(FileNotFoundError):
        open_dataset("local/x", root)


def test_pose_recovered_from_keypoints():
    env = make_env("state")
    for seed in range(5):
        env.reset(seed=seed)
        np.testing.assert_allclose(pose_from_keypoints(keypoints(env)), sim_state(env)[2:], atol=1e-3)


@pytest.mark.slow
def test_hub_id_offline_names_the_root_flag(tmp_path):
    proc = run_cli(
        "lerobot-orbit-encode",
        "--dataset.repo_id=lerobot/pusht",
        f"--cache_dir={tmp_path}",
        check=False,
        timeout=120,
    )
    assert proc.returncode != 0 and "--dataset.root" in proc.stderr


def test_reset_request_lands_the_block_on_the_pose():
    from lerobot_orbit.envs.pusht.sim import block_pose, reset_request

    env = make_env("state")
    for seed in range(3):
        env.reset(seed=seed)
        want = sim_state(env)
        env.reset(seed=0, options={"reset_to_state": reset_request(want)})
        np.testing.assert_allclose(block_pose(env), want[2:], atol=1e-3)


def test_hold_baseline_leaves_agent_and_block_where_they_start():
    from lerobot_orbit.envs.pusht.closed_loop import HoldAgent, goal25_episode

    env = make_env("environment_state_agent_pos")
    env.reset(seed=1)
    start = sim_state(env)
    goal = start + np.array([30.0, 0.0, 40.0, 0.0, 0.5])
    out = goal25_episode(HoldAgent(), env, start, goal, goal_frames=None, replay=None, budget=15)
    assert abs(out["agent_err_px"] - 30.0) < 1.0
    assert abs(out["block_err_px"] - 40.0) < 1.0 and abs(out["angle_err_rad"] - 0.5) < 0.02
    assert not out["success"]


def test_replay_reproduces_the_recorded_windows(tiny_dataset):
    """The simulator, started at rest from a window's first frame, follows the recorded frames
    under the recorded commands: the block within a pixel, the agent within a fraction of its
    move (the recorded agent was already moving)."""
    from lerobot_orbit.core.adapters import env_adapter

    cols = read_columns(
        open_dataset("local/pusht_tiny", tiny_dataset),
        ["action", "observation.state", "observation.environment_state", "episode_index"],
    )
    ep, h = cols["episode_index"].reshape(-1), 5
    rows = np.array([r for r in range(0, len(ep) - h, 23) if ep[r] == ep[r + h]])
    frames = rows[:, None] + np.arange(h)[None]
    state, kps = cols["observation.state"], cols["observation.environment_state"]
    out = env_adapter("pusht").replay(state[rows], kps[rows], cols["action"][frames])
    assert out["observation.state"].shape == (len(rows), h, 2)
    assert np.abs(out["observation.environment_state"] - kps[frames + 1]).mean() < 1.0
    agent_err = np.abs(out["observation.state"] - state[frames + 1]).mean((0, 2))
    agent_move = np.abs(state[frames + 1] - state[rows][:, None]).mean((0, 2))
    assert (agent_err < 0.5 * agent_move).all(), (agent_err, agent_move)
    # Other commands from the same start go elsewhere.
    other = env_adapter("pusht").replay(state[rows], kps[rows], cols["action"][np.roll(frames, 1, 0)])
    assert np.abs(other["observation.state"] - out["observation.state"]).mean() > 5.0


@pytest.mark.slow
@pytest.mark.parametrize("file_mb", [None, 0.001], ids=["one_video_file", "a_file_per_episode"])
def test_video_frames_decode_per_episode_as_the_dataset_gives_them(tmp_path, monkeypatch, file_mb):
    """iter_frames decodes each episode of an mp4 dataset in one pass; the frames must be the
    ones `dataset[i]` seeks to, in index order, across episode boundaries, batch edges and
    video files (the collector bounds each file's size)."""
    import torch

    from lerobot_orbit.datasets import writer
    from lerobot_orbit.datasets.reading import iter_frames

    if file_mb is not None:
        monkeypatch.setattr(writer, "VIDEO_FILE_MB", file_mb)
    root = tmp_path / "video"
    collect("local/video", root, num_episodes=3, seed=0, min_steps=20, max_steps=30, use_videos=True)
    ds = open_dataset("local/video", root, videos=True)
    assert ds.meta.video_keys == ["observation.image"]
    n_files = len(list((root / "videos").rglob("*.mp4")))
    assert n_files == (1 if file_mb is None else 3), n_files
    batches = list(iter_frames(ds, ["observation.image", "observation.state"], batch_size=16))
    frames = torch.cat([b["observation.image"] for b in batches])
    state = torch.cat([b["observation.state"] for b in batches])
    assert len(frames) == ds.num_frames and all(
        len(b["observation.state"]) == len(b["observation.image"]) for b in batches
    )
    expected = torch.stack([ds[i]["observation.image"] for i in range(ds.num_frames)])
    assert torch.equal(frames, expected)
    assert torch.equal(state, torch.stack([ds[i]["observation.state"] for i in range(ds.num_frames)]))


def body_inside_t(p: np.ndarray) -> bool:
    """Whether a body-frame point lies inside gym-pusht's T (the 120 x 30 bar and the 30 x 90 stem)."""
    return bool((abs(p[0]) < 60 and 0 < p[1] < 30) or (abs(p[0]) < 15 and 30 <= p[1] < 120))


def test_outline_points_lie_on_the_t_with_inward_normals():
    points, normals = outline_points()
    assert len(points) > 20
    for p, n in zip(points, normals, strict=True):
        assert body_inside_t(p + n) and not body_inside_t(p - n), (p, n)


def test_pose_pushes_bring_the_block_to_a_target_pose():
    """Chained pose pushes towards one fixed target shrink the pose error to a few pixels."""
    env = make_env("state", max_episode_steps=5000)
    target = np.array([230.0, 280.0, 0.6])
    pusher = ScriptedPusher(np.random.default_rng(0), pose_push_prob=1.0, random_segment_prob=0.0)
    pusher.draw_target = lambda block: target
    env.reset(seed=0, options={"reset_to_state": reset_request(np.array([60.0, 60.0, 280.0, 250.0, 1.2]))})

    def error() -> tuple[float, float]:
        b = block_pose(env)
        return float(np.linalg.norm(b[:2] - target[:2])), abs(math.remainder(b[2] - target[2], 2 * math.pi))

    start = error()
    for _ in range(25):
        pusher._plan = []
        pusher(env)
        for _ in range(80):
            if not pusher._plan:
                break
            env.step(pusher(env))
    env.close()
    end = error()
    assert start[0] > 40 and start[1] > 0.5
    assert end[0] < 6 and end[1] < 0.06, (start, end)


def test_near_starts_put_the_block_near_the_target_and_the_agent_clear():
    pusher = ScriptedPusher(np.random.default_rng(1), goal_pose_share=1.0)
    for _ in range(50):
        state = pusher.near_start()
        np.testing.assert_array_equal(pusher._target, GOAL_POSE)
        assert np.linalg.norm(state[2:4] - GOAL_POSE[:2]) < 4 * pusher.pose_offset_px / 2
        centre = state[2:4] + rotation(state[4]) @ BLOCK_COG
        assert np.linalg.norm(state[:2] - centre) >= 100


def test_goal_pose_share_draws_gym_pushts_goal_pose_itself():
    pusher = ScriptedPusher(np.random.default_rng(3), goal_pose_share=1.0)
    np.testing.assert_array_equal(pusher.draw_target(None), GOAL_POSE)
    state = pusher.near_start()  # a near start's anchor is such a target, and becomes the target
    np.testing.assert_array_equal(pusher._target, GOAL_POSE)
    assert np.linalg.norm(state[2:4] - pusher._target[:2]) < 4 * pusher.pose_offset_px / 2


def test_pose_push_collection_records_its_mix_and_defaults_replay(tmp_path):
    """The new behaviours are off by default, so an older seed's dataset is unchanged by them."""
    kwargs = dict(num_episodes=2, seed=7, min_steps=60, max_steps=70, use_videos=False, frames=False)
    collect("local/t", tmp_path / "old", **kwargs)
    collect("local/t", tmp_path / "zero", **kwargs, pose_push_prob=0.0, near_start_prob=0.0)
    collect(
        "local/t", tmp_path / "mix", **kwargs, pose_push_prob=0.6, near_start_prob=1.0, goal_pose_share=1.0
    )
    cols = {
        k: read_columns(LeRobotDataset("local/t", root=tmp_path / k), ["action"])
        for k in ("old", "zero", "mix")
    }
    np.testing.assert_array_equal(cols["old"]["action"], cols["zero"]["action"])
    mix = read_columns(LeRobotDataset("local/t", root=tmp_path / "mix"), ["observation.environment_state"])
    first = pose_from_keypoints(mix["observation.environment_state"][0])
    assert np.linalg.norm(first[:2] - GOAL_POSE[:2]) < 50  # a near start: the block begins by the goal


@pytest.mark.slow
def test_collect_cli_refuses_pose_pushes_out_of_range(tmp_path):
    for flag in ("--pose_push_prob=1.5", "--near_start_prob=-0.1"):
        proc = run_cli(
            "lerobot-orbit-collect",
            f"--root={tmp_path / 'd'}",
            flag,
            "--num_episodes=1",
            check=False,
            timeout=120,
        )
        assert proc.returncode != 0 and flag.split("=")[0] in proc.stderr, proc.stderr
    assert not (tmp_path / "d").exists()


def test_video_collection_leaves_the_callers_scheduling_policy(tmp_path):
    """LeRobot's default codec (SVT-AV1) turns the encoding thread real-time (SCHED_FIFO 99) when
    run as root; the writer must hand the collector's thread back as it was, or every thread
    started later (torch's pool, wandb) inherits a policy that can starve the machine."""
    import os

    if not hasattr(os, "sched_getscheduler"):
        pytest.skip("scheduling policies are Linux's")
    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    collect("local/video_sched", tmp_path / "v", num_episodes=1, seed=0, min_steps=12, max_steps=12)
    assert (tmp_path / "v" / "videos").is_dir()
    assert (os.sched_getscheduler(0), os.sched_getparam(0)) == before
