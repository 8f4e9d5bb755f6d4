"""envs/pusht/coverage.py: gym-pusht's coverage no longer depends on the order of a Python set."""

import numpy as np
from gym_pusht.envs.pusht import PushTEnv, pymunk_to_shapely

from lerobot_orbit.envs.pusht.coverage import ordered_coverage
from lerobot_orbit.envs.pusht.sim import make_env, reset_request


def in_order(env, shapes) -> float:
    goal = pymunk_to_shapely(env.get_goal_pose_body(env.goal_pose), shapes)
    return goal.intersection(pymunk_to_shapely(env.block, shapes)).area / goal.area


def test_coverage_is_computed_in_one_order_of_the_blocks_shapes():
    """Near the goal the two orders of the T's bars give areas that differ in their last bits on
    about a third of the poses; the env's own coverage (the reward and the success test) is now
    always the creation order's, whatever order the set `body.shapes` iterates in this run."""
    env, rng = make_env("state"), np.random.default_rng(0)
    u, orders_differ = env.unwrapped, 0
    for _ in range(100):
        pose = [*(256 + rng.normal(0, 8, 2)), np.pi / 4 + rng.normal(0, 0.1)]
        env.reset(seed=0, options={"reset_to_state": reset_request(np.array([30.0, 30.0, *pose]))})
        forward, backward = in_order(u, u._block_shapes), in_order(u, u._block_shapes[::-1])
        orders_differ += forward != backward
        assert u._get_coverage() == forward  # bit for bit
        assert abs(forward - backward) < 1e-12
    env.close()
    assert orders_differ > 10  # the order did matter on these poses


def test_the_plugin_pins_the_order_for_stock_lerobot_eval():
    import lerobot_policy_orbit  # noqa: F401  (what register_third_party_plugins imports)

    assert PushTEnv._get_coverage is ordered_coverage
