"""envs/pusht/sim.py: the simulator copy benchmarks/close_in.py replays plans in."""

import numpy as np

from lerobot_orbit.envs.pusht.sim import block_pose, copy_state, make_env


def test_a_copied_env_replays_a_push_as_the_original_does():
    env, copy = make_env("state", max_episode_steps=500), make_env("state", max_episode_steps=500)
    env.reset(seed=3)
    for _ in range(100):  # walk through the block until it slides, so both bodies move when copied
        env.step(block_pose(env)[:2].astype(np.float64))
        if (
            np.linalg.norm(env.unwrapped.block.velocity) > 5
            and np.linalg.norm(env.unwrapped.agent.velocity) > 5
        ):
            break
    assert np.linalg.norm(env.unwrapped.block.velocity) > 5, "the block never slid"
    copy_state(env, copy)
    pushes = np.random.default_rng(0).uniform(100, 400, size=(10, 2))
    for action in pushes:
        a, *_ = env.step(action)
        b, *_ = copy.step(action)
        np.testing.assert_allclose(a, b, atol=1e-3)
