"""gym-pusht's fixed goal close in (`envs/pusht/align.py`): the alignment applies only near the
goal pose, reads the cost close in, scores a plan by its best hop and pulls the agent to the push
point, which stands clear of the block behind the side that must move."""

import numpy as np
import pytest
import torch

from lerobot_orbit.envs.pusht.align import align, block_distance_px
from lerobot_orbit.models.world_model import best_over_hops
from lerobot_orbit.planning import PlannerConfig
from lerobot_orbit.planning.config import AlignConfig, ControlConfig
from lerobot_orbit.planning.costs import keypoint_cost


def off_goal(policy, shift_px: float) -> dict[str, torch.Tensor]:
    """A frame with the block at the fixed goal moved by shift_px along both axes, the agent at 100, 100."""
    raw = policy.predictor.unembed(policy.goal_for({"observation.state": torch.zeros(1, 2)})[0]).clone()
    raw[:16] += shift_px / policy.encoder.SCALE
    return {
        "observation.environment_state": policy.encoder.to_pixels(raw)[None, :16],
        "observation.state": torch.tensor([[100.0, 100.0]]),
    }


# Every alignment term off (the defaults are the shipped model's, all on): a test turns on its own.
ALIGN_OFF = {"steps": 0, "coverage": 0.0, "push_weight": 0.0, "every_hop": False, "detour": False}


def aligning_policy(root, **align):
    from test_control import control_policy

    control = ControlConfig(rounds=1, refine_rounds=0, align=AlignConfig(**{**ALIGN_OFF, **align}))
    return control_policy(root, planner=PlannerConfig(mode="control", control=control))


def test_align_applies_within_reach_only_and_pulls_only_when_weighted():
    goal = np.zeros(16)
    near, far = goal + 5.0, goal + 50.0  # 7.1 px and 70.7 px from the goal
    assert block_distance_px(near, goal) == pytest.approx(5.0 * 2**0.5)
    agent = np.array([100.0, 100.0])
    assert align(far, goal, agent, AlignConfig(reach_px=40.0)) is None
    on = AlignConfig(**{**ALIGN_OFF, "steps": 10, "coverage": 3.0, "every_hop": True})
    a = align(near, goal, agent, on)
    assert (a.steps, a.coverage, a.every_hop, a.push) == (10, 3.0, True, None)


def test_alignment_reads_the_cost_close_in_only_near_the_goal(tiny_dataset):
    policy = aligning_policy(tiny_dataset, steps=5)  # 3 hops of 5 steps: a 15-step horizon

    def decide(shift_px: float) -> int:
        policy.reset()
        policy.select_action(off_goal(policy, shift_px))
        return policy.last_plan["remaining"]

    assert decide(5.0) == 5  # 7 px from the goal: within reach_px, the cost is read 5 steps ahead
    assert decide(100.0) == 15  # far: the whole horizon


def test_best_over_hops_scores_a_plan_by_its_best_hop():
    best = best_over_hops(lambda p: p.abs().sum(-1))
    preds = torch.tensor([[[3.0, 0.0], [1.0, 0.0]], [[0.5, 0.0], [9.0, 0.0]]])  # (N=2, H=2, D=2)
    torch.testing.assert_close(best(preds), torch.tensor([1.0, 0.5]))  # passing through counts


def test_alignment_scores_every_hop_only_near_the_goal(tiny_dataset):
    policy = aligning_policy(tiny_dataset, steps=10, every_hop=True)

    def decide(shift_px: float):
        policy.reset()
        policy.select_action(off_goal(policy, shift_px))
        return policy.last_plan

    near = decide(5.0)
    assert near["prediction"].shape[0] == 2  # 10 steps ahead: both hops' predictions
    goal = policy.goal_for({"observation.state": torch.zeros(1, 2)})[0]
    plain = policy.world.cost(goal, policy.config.planner.control, with_agent=False)
    torch.testing.assert_close(near["cost"], plain(near["prediction"]).min())  # the plan's best hop
    far = decide(100.0)
    assert far["prediction"].dim() == 1  # far: the last hop alone


def test_push_point_stands_clear_of_the_block_behind_the_side_that_must_move():
    """The contact for a block off the target: pushed towards the move it needs, by a fair share
    of it, and the agent's stand behind it is clear of the whole T, for any pose off the target."""
    from lerobot_orbit.envs.pusht.sim import (
        AGENT_RADIUS,
        GOAL_POSE,
        T_EDGES,
        push_contact,
        rotation,
        stand_point,
    )

    def clearance(point: np.ndarray) -> float:  # distance of a body-frame point to the T's outline
        return min(
            float(
                np.linalg.norm(
                    point - (a + np.clip((point - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1) * (b - a))
                )
            )
            for a, b, _ in T_EDGES
        )

    target = np.array(GOAL_POSE)
    block = target - np.array([20.0, 0.0, 0.0])  # needs 20 px along +x
    contact, normal, depth = push_contact(block, target)
    assert normal[0] > 0.6  # pushed towards +x (the T's edges lie at 45 degrees here)
    assert 13.0 < depth < 15.0  # 20 px along a normal 45 degrees off the move
    rng = np.random.default_rng(0)
    for _ in range(100):
        block = target + rng.normal(0, [40.0, 40.0, 1.0])
        contact, normal, depth = push_contact(block, target)
        assert depth > 0
        stand = (stand_point(contact, normal) - block[:2]) @ rotation(block[2])  # in the T's frame
        assert clearance(stand) >= AGENT_RADIUS + 8.0 - 1e-6
    turned = target + np.array([0.0, 0.0, 0.2])  # centred on the target, turned 0.2 rad too far
    assert 0.0 < push_contact(turned, target)[2] < 40.0
    assert push_contact(target, target)[2] == 0.0  # at the target no point has anything to move


def test_alignment_pulls_to_the_push_point_when_weighted(tiny_dataset):
    policy = aligning_policy(tiny_dataset, push_weight=1.0)
    goal = policy.goal_for({"observation.state": torch.zeros(1, 2)})[0]
    frame = off_goal(policy, 6.0)  # the block 6 px too far along +x and +y
    pixels = policy.world.block_pixels(policy.encode(frame)[0], goal)
    point = align(*pixels, frame["observation.state"][0].numpy(), policy.config.planner.control.align).push
    centre = frame["observation.environment_state"][0].reshape(8, 2).mean(0)
    assert point is not None and float((point - centre).sum()) > 0  # behind the block, on its +x+y side
    assert float((point - centre).norm()) > 30.0  # outside the T
    encoder, identity = policy.encoder, lambda x: x
    raw_goal = policy.predictor.unembed(goal)
    at = raw_goal.clone()
    at[16:18] = (point - encoder.CENTER) / encoder.SCALE  # the block at the goal, the agent on the point
    cost = keypoint_cost(encoder, identity, raw_goal, 0.0, approach_weight=1.0, approach_point=point)
    assert float(cost(at[None])) == pytest.approx(0.0, abs=1e-3)
    off = at.clone()
    off[16] += 10.0 / encoder.SCALE
    assert float(cost(off[None])) == pytest.approx(10.0, abs=1e-2)
    assert policy.select_action(frame).shape == (1, 2)  # a decision near the goal runs with the pull


def test_detour_walks_around_the_block_to_a_push_point_behind_it():
    """A push point on the far side of the block: with `detour` the agent is pulled to a waypoint
    around the block, whose straight way is clear, not through the block; in sight, straight on."""
    from lerobot_orbit.envs.pusht.align import clear_path, pull_point
    from lerobot_orbit.envs.pusht.refine import keypoints_of as kp
    from lerobot_orbit.envs.pusht.sim import GOAL_POSE, T_BOXES, push_point

    np.testing.assert_array_equal(T_BOXES, [[-60, 0, 60, 30], [-15, 30, 15, 120]])  # the bar, the stem

    goal = np.array(GOAL_POSE)
    block = goal - np.array([8.4, 7.3, 0.0])  # needs +x +y: pushed from its upper left
    push = push_point(kp(block), kp(goal))
    below = np.array([245.0, 320.0])  # the agent under the stem, the block between it and the point
    assert not clear_path(block, below, push)
    waypoint = pull_point(kp(block), below, push)
    assert np.linalg.norm(waypoint - push) > 25.0 and clear_path(block, below, waypoint)
    beside = push + np.array([-30.0, 0.0])  # in sight of the point
    assert clear_path(block, beside, push)
    np.testing.assert_allclose(pull_point(kp(block), beside, push), push)
    cfg = AlignConfig(push_weight=0.3, detour=False)
    straight = align(kp(block), kp(goal), below, cfg).push
    torch.testing.assert_close(straight, torch.as_tensor(push, dtype=torch.float32))  # detour off
    detoured = align(kp(block), kp(goal), below, AlignConfig(push_weight=0.3, detour=True)).push
    torch.testing.assert_close(detoured, torch.as_tensor(waypoint, dtype=torch.float32))
