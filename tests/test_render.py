"""FrameRenderer draws what gym-pusht's camera showed, from what a state-only collection records."""

import numpy as np

from lerobot_orbit.envs.pusht.render import FrameRenderer, render_rows
from lerobot_orbit.envs.pusht.sim import ScriptedPusher, agent_xy, keypoints, make_env


def played_frames(steps: int = 80):
    env = make_env("pixels_agent_pos", 96)
    obs, _ = env.reset(seed=3)
    pusher = ScriptedPusher(np.random.default_rng(3))
    frames, agent, kp = [], [], []
    for _ in range(steps):
        frames.append(obs["pixels"])
        agent.append(agent_xy(env))
        kp.append(keypoints(env))
        obs, *_ = env.step(pusher(env))
    env.close()
    return np.stack(frames), np.stack(agent), np.stack(kp)


def test_frames_drawn_from_recorded_keypoints_match_the_simulators():
    frames, agent, kp = played_frames()
    moved = np.abs(np.diff(kp, axis=0)).max()
    assert moved > 5, "the pusher never moved the block: the test would not see the block's pose"
    drawn = render_rows(agent, kp)
    assert drawn.shape == frames.shape and drawn.dtype == np.uint8
    differing = (np.abs(drawn.astype(int) - frames).max(-1) > 0).sum(axis=(1, 2))
    # a dataset keeps float32 keypoints: the last bits of the pose are gone, so an edge pixel of
    # the 512 px raster may flip; a wrong pose (the block turned about its centre of gravity
    # after being placed) moves ~100 pixels of a frame
    assert differing.max() <= 8, differing
    assert (differing == 0).mean() >= 0.5, differing


def test_renderer_is_stateless_between_frames():
    _, agent, kp = played_frames(30)
    renderer = FrameRenderer(96)
    first = renderer.from_keypoints(agent[20], kp[20])
    for i in range(20):
        renderer.from_keypoints(agent[i], kp[i])
    assert np.array_equal(renderer.from_keypoints(agent[20], kp[20]), first)


def test_latent_cache_batches_draw_the_same_frames_streamed_or_kept(tmp_path):
    import torch

    from lerobot_orbit.datasets.reading import open_dataset, read_columns
    from lerobot_orbit.envs.pusht.collect import collect
    from lerobot_orbit.latents.encode import frame_batches

    collect("local/bare", tmp_path / "bare", 2, seed=1, min_steps=20, max_steps=20, frames=False)
    ds = open_dataset("local/bare", tmp_path / "bare")
    keys = ("observation.image", "observation.state")
    streamed = torch.cat([b["observation.image"] for b in frame_batches(ds, keys, 16, None)])
    kept = torch.cat([b["observation.image"] for b in frame_batches(ds, keys, 16, tmp_path / "frames")])
    cols = read_columns(ds, ["observation.state", "observation.environment_state"])
    drawn = render_rows(cols["observation.state"], cols["observation.environment_state"])
    expected = torch.from_numpy(drawn).permute(0, 3, 1, 2).float() / 255.0
    assert streamed.shape == (40, 3, 96, 96)
    assert torch.equal(streamed, expected) and torch.equal(kept, expected)


def test_a_camera_is_drawn_only_where_the_adapter_knows_the_recorded_columns():
    from lerobot_orbit.core.adapters import frame_drawing

    state_only = {"observation.state": {"shape": (2,)}, "observation.environment_state": {"shape": (16,)}}
    drawing = frame_drawing("pusht", state_only, "observation.image")
    assert drawing is not None and set(drawing.columns) == set(state_only)
    _, agent, kp = played_frames(5)
    draw = drawing.open(96)
    try:
        frames = draw({"observation.state": agent, "observation.environment_state": kp})
    finally:
        draw.close()
    assert np.array_equal(frames, render_rows(agent, kp))
    stored = {**state_only, "observation.image": {"shape": (3, 96, 96)}}
    assert frame_drawing("pusht", stored, "observation.image") is None  # the dataset has it
    assert frame_drawing("pusht", state_only, "observation.images.top") is None  # another camera
    keypoints_of_4 = {**state_only, "observation.environment_state": {"shape": (8,)}}
    assert frame_drawing("pusht", keypoints_of_4, "observation.image") is None
    assert frame_drawing("aloha", state_only, "observation.image") is None  # no such adapter
    assert frame_drawing(None, state_only, "observation.image") is None
