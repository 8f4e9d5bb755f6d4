"""Subgoal search over recorded states: the shortest chain, an unreachable goal, the graph's edges."""

import math

import pytest
import torch

from lerobot_orbit.planning.subgoals import UnreachableGoalError, shortest_chain, state_graph

INF = float("inf")


def toy_graph() -> torch.Tensor:
    """0 -> 1 -> 3 costs 2 + 2; 0 -> 2 -> 3 costs 1 + 5; 0 -> 4 -> 5 -> 3 costs 1 + 1 + 1; 6 is cut off."""
    edges = torch.full((7, 7), INF)
    for i, j, c in ((0, 1, 2), (1, 3, 2), (0, 2, 1), (2, 3, 5), (0, 4, 1), (4, 5, 1), (5, 3, 1), (3, 6, 1)):
        edges[i, j] = c
    return edges


def test_shortest_chain_on_a_toy_graph():
    edges = toy_graph()
    source = torch.tensor([0.0, INF, INF, INF, INF, INF, INF])
    targets = torch.zeros(7, dtype=torch.bool)
    targets[3] = True
    chain, cost = shortest_chain(edges, source, targets)
    assert chain == [0, 4, 5, 3] and cost == 3.0
    # A source that costs something to enter competes with the others: 1 is 2 away from 3.
    source[1] = 0.5
    assert shortest_chain(edges, source, targets) == ([1, 3], 2.5)
    # A source that is a target is its own chain.
    targets[0] = True
    assert shortest_chain(edges, source, targets) == ([0], 0.0)


def test_an_unreachable_goal_is_refused():
    edges = toy_graph()
    targets = torch.zeros(7, dtype=torch.bool)
    targets[0] = True  # nothing leads into 0
    source = torch.full((7,), INF)
    source[6] = 0.0
    with pytest.raises(UnreachableGoalError):
        shortest_chain(edges, source, targets)
    with pytest.raises(ValueError, match="need edges"):
        shortest_chain(edges[:3], source, targets)


def test_state_graph_links_episode_steps_and_walks_between_equal_blocks():
    block = torch.tensor([[[0.0, 0.0]], [[50.0, 0.0]], [[100.0, 0.0]], [[100.0, 2.0]]])
    agent = torch.tensor([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [60.0, 0.0]])
    episode = torch.tensor([0, 0, 0, 1])
    edges = state_graph(block, agent, episode, stride=5, link_px=10.0, agent_speed=10.0)
    assert edges[0, 1] == 5 and edges[1, 2] == 5 and edges[1, 0] == INF  # recorded order only
    assert edges[2, 3] == edges[3, 2] == pytest.approx(40.0 / 10.0 + 1.0)  # same place: a walk
    assert edges[0, 3] == INF and torch.isinf(edges.diagonal()).all()
    targets = torch.tensor([False, False, False, True])
    source = torch.tensor([0.0, INF, INF, INF])
    assert shortest_chain(edges, source, targets) == ([0, 1, 2, 3], 15.0)


def test_policy_aims_at_a_recorded_state_far_from_the_goal_and_at_the_goal_near_it(tiny_dataset):
    from test_control import control_policy

    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.control import ControlConfig
    from lerobot_orbit.planning.subgoals import SubgoalConfig

    subgoals = SubgoalConfig(states=64, link_px=5.0, reach_px=5.0)
    policy = control_policy(
        tiny_dataset, planner=PlannerConfig(mode="control", control=ControlConfig(subgoals=subgoals))
    )
    episode = policy.subgoal_episode
    filled = int((episode >= 0).sum())
    assert 0 < filled <= 64 and (episode[:filled].diff() >= 0).all()  # whole episodes, in order
    # From an episode's first recorded state towards its last: the chain follows what was recorded.
    rows = torch.nonzero(episode == episode[0]).flatten()
    embedded = policy.predictor.embed(policy.subgoal_bank[:filled])
    start, goal = embedded[rows[0]], embedded[rows[-1]]
    sub = policy.subgoal(start, goal, horizon=25)
    assert sub is not None
    picked = int((embedded - sub).abs().sum(-1).argmin())
    assert (embedded[picked] - sub).abs().max() < 1e-5  # a recorded state...
    assert picked in rows[1:].tolist()  # ...of this episode, on the way
    # Near the goal there is nothing to chain: plan at the goal itself.
    assert policy.subgoal(goal, goal, horizon=25) is None
    # Off by default: no bank, no subgoal.
    assert control_policy(tiny_dataset).subgoal_bank.shape[0] == 0


def off_goal(policy, shift_px: float) -> dict[str, torch.Tensor]:
    """A frame with the block at the fixed goal moved by shift_px along both axes, the agent at 100, 100."""
    raw = policy.predictor.unembed(policy.goal_for({"observation.state": torch.zeros(1, 2)})[0]).clone()
    raw[:16] += shift_px / policy.encoder.SCALE
    return {
        "observation.environment_state": policy.encoder.to_pixels(raw)[None, :16],
        "observation.state": torch.tensor([[100.0, 100.0]]),
    }


def test_alignment_reads_the_cost_close_in_only_near_the_goal(tiny_dataset):
    from test_control import control_policy

    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.control import ControlConfig
    from lerobot_orbit.planning.subgoals import SubgoalConfig

    planner = PlannerConfig(
        mode="control",
        control=ControlConfig(rounds=1, refine_rounds=0, subgoals=SubgoalConfig(align_steps=5)),
    )
    policy = control_policy(tiny_dataset, planner=planner)  # 3 hops of 5 steps: a 15-step horizon

    def decide(shift_px: float) -> int:
        policy.reset()
        policy.select_action(off_goal(policy, shift_px))
        return policy.last_plan["remaining"]

    assert decide(5.0) == 5  # 7 px from the goal: within reach_px, the cost is read 5 steps ahead
    assert decide(100.0) == 15  # far: the whole horizon


def test_best_over_hops_scores_a_plan_by_its_best_hop():
    from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import best_over_hops

    best = best_over_hops(lambda p: p.abs().sum(-1))
    preds = torch.tensor([[[3.0, 0.0], [1.0, 0.0]], [[0.5, 0.0], [9.0, 0.0]]])  # (N=2, H=2, D=2)
    torch.testing.assert_close(best(preds), torch.tensor([1.0, 0.5]))  # passing through counts
    members = preds[:, None].expand(2, 3, 2, 2)  # (N, K, H, D): an ensemble's members
    torch.testing.assert_close(best(members), torch.tensor([[1.0] * 3, [0.5] * 3]))


def test_alignment_scores_every_hop_only_near_the_goal(tiny_dataset):
    from test_control import control_policy

    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.control import ControlConfig
    from lerobot_orbit.planning.subgoals import SubgoalConfig

    subgoals = SubgoalConfig(align_steps=10, align_every_hop=True)
    control = ControlConfig(rounds=1, refine_rounds=0, subgoals=subgoals)
    policy = control_policy(tiny_dataset, planner=PlannerConfig(mode="control", control=control))

    def decide(shift_px: float):
        policy.reset()
        policy.select_action(off_goal(policy, shift_px))
        return policy.last_plan

    near = decide(5.0)
    assert near["prediction"].shape[0] == 2  # 10 steps ahead: both hops' predictions
    plain = policy.cost_fn(policy.goal_for({"observation.state": torch.zeros(1, 2)})[0], near=True)
    hop_costs = plain(near["prediction"])
    torch.testing.assert_close(near["cost"], hop_costs.min())  # the plan's best hop
    far = decide(100.0)
    assert far["prediction"].dim() == 1  # far: the last hop alone


def test_first_reach_is_the_step_a_window_first_comes_near_the_block():
    import numpy as np

    from lerobot_orbit.envs.pusht.sim import GOAL_POSE, first_reach, goal_frames, outline_distance

    kp = goal_frames(GOAL_POSE, torch.zeros(1, 2))["observation.environment_state"][0, :16].numpy()
    corners = torch.as_tensor(kp).reshape(8, 2)
    centre = corners[:4].mean(0)  # inside the bar
    out = centre + 3 * (corners[1] - corners[0])  # 2.5 bar lengths beyond its end, along its axis
    d = outline_distance(kp, torch.stack([centre, corners[0], out]))
    assert d[0] == 0 and d[1] == pytest.approx(0.0, abs=1e-4)
    assert d[2] == pytest.approx(2.5 * float((corners[1] - corners[0]).norm()), rel=1e-4)
    far, at = torch.tensor([10.0, 10.0]), corners[0]
    windows = torch.stack([far.expand(10, 2), torch.cat([far.expand(4, 2), at.expand(6, 2)])])
    assert first_reach(kp, far.numpy(), windows, reach=20.0).tolist() == [10, 4]
    assert first_reach(kp, at.numpy(), windows, reach=20.0).tolist() == [0, 0]  # touching already
    assert np.all(first_reach(kp, far.numpy(), windows, reach=1e4).numpy() == 0)


def test_contact_gate_keeps_the_block_where_it_is_until_the_agent_can_reach_it(tiny_dataset):
    """A plan whose targets stay away from the block predicts the block unmoved; a plan that
    comes near it keeps the model's prediction from the hop it arrives in; only near the goal."""
    from test_control import control_policy

    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.control import ControlConfig
    from lerobot_orbit.planning.subgoals import SubgoalConfig

    subgoals = SubgoalConfig(align_steps=10, align_every_hop=True, align_contact_reach=20.0)
    control = ControlConfig(rounds=1, refine_rounds=0, subgoals=subgoals)
    policy = control_policy(tiny_dataset, planner=PlannerConfig(mode="control", control=control))
    frame = off_goal(policy, 5.0)
    z = policy.encode(frame)[0]
    goal = policy.goal_for(frame)[0]
    gate = policy.contact_gate(z, goal, frame["observation.state"][0], 2, 20.0, every_hop=True)
    block = torch.as_tensor(policy.block_pixels(z, goal)[0]).reshape(8, 2)[0].float()
    away = torch.tensor([100.0, 100.0])
    windows = torch.stack(
        [away.expand(10, 2), torch.cat([away.expand(6, 2), block.expand(4, 2)]), block.expand(10, 2)]
    )
    pred = torch.randn(3, 2, z.shape[0])  # (N, hops, D): every hop's prediction
    out = gate(pred, windows)
    dims = list(policy.encoder.BLOCK_DIMS)
    for n, hop in ((0, 0), (0, 1), (1, 0)):  # before the targets come near: the block stays
        torch.testing.assert_close(out[n, hop, dims], z[dims])
    for n, hop in ((1, 1), (2, 0), (2, 1)):  # from the hop they arrive in: the model's
        torch.testing.assert_close(out[n, hop], pred[n, hop])
    agent = [d for d in range(z.shape[0]) if d not in dims]
    torch.testing.assert_close(out[..., agent], pred[..., agent])  # the agent is the model's
    last_hop = policy.contact_gate(z, goal, frame["observation.state"][0], 2, 20.0, every_hop=False)
    torch.testing.assert_close(last_hop(pred[:, -1], windows), out[:, -1])  # the last hop alone (N, D)
    members = control_policy(tiny_dataset, planner=PlannerConfig(mode="control", control=control), ensemble=3)
    members.load_state_dict(policy.state_dict(), strict=False)  # the same encoder and statistics
    each = members.contact_gate(z, goal, frame["observation.state"][0], 2, 20.0, every_hop=True)
    stacked = pred[:, None].expand(3, 3, 2, z.shape[0])  # (N, members, hops, D)
    torch.testing.assert_close(each(stacked, windows), out[:, None].expand_as(stacked))

    def adjusted(shift_px: float) -> bool:
        policy.reset()
        seen = []
        original = policy.row_request
        policy.row_request = lambda *a, **k: seen.append(original(*a, **k)) or seen[-1]
        policy.select_action(off_goal(policy, shift_px))
        policy.row_request = original
        return seen[-1].adjust is not None

    assert adjusted(5.0) and not adjusted(100.0)


def test_alignment_replans_sooner_only_near_the_goal(tiny_dataset):
    from test_control import control_policy

    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.control import ControlConfig
    from lerobot_orbit.planning.subgoals import SubgoalConfig

    control = ControlConfig(rounds=1, refine_rounds=0, subgoals=SubgoalConfig(align_action_steps=2))
    policy = control_policy(
        tiny_dataset, planner=PlannerConfig(mode="control", n_action_steps=5, control=control)
    )

    def chunk_steps(shift_px: float) -> int:
        policy.reset()
        return policy.predict_action_chunk(off_goal(policy, shift_px)).shape[1]

    assert chunk_steps(5.0) == 2  # near: 2 steps of the plan, then a new decision
    assert chunk_steps(100.0) == 5  # far: planner.n_action_steps


def test_a_checkpoint_with_a_bank_loads_with_subgoals_turned_off(tiny_dataset, tmp_path):
    from test_control import control_policy

    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.control import ControlConfig
    from lerobot_orbit.planning.subgoals import SubgoalConfig
    from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy

    planner = PlannerConfig(mode="control", control=ControlConfig(subgoals=SubgoalConfig(states=32)))
    control_policy(tiny_dataset, planner=planner).save_pretrained(tmp_path)
    policy = OrbitWMPolicy.from_pretrained(str(tmp_path))
    assert policy.subgoal_bank.shape[0] == 32 and int((policy.subgoal_episode >= 0).sum()) > 0
    policy.config.planner.control.subgoals.states = 0  # as --policy.planner.control.subgoals.states=0 does
    off = OrbitWMPolicy.from_pretrained(str(tmp_path), config=policy.config)
    assert off.subgoal_bank.shape[0] == 32  # the checkpoint's bank, loaded
    goal = off.goal_for({"observation.state": torch.zeros(1, 2)})[0]
    assert off.subgoal(off.predictor.embed(off.subgoal_bank[:1])[0], goal, horizon=25) is None  # off


def rotate(points: torch.Tensor, theta: float) -> torch.Tensor:
    c, s = math.cos(theta), math.sin(theta)
    return points @ torch.tensor([[c, -s], [s, c]]).T


def test_block_frame_windows_meet_the_block_as_they_met_the_recorded_one():
    from lerobot_orbit.planning.banks import block_frame_windows

    gen = torch.Generator().manual_seed(0)
    m, t = 50, 10
    blocks = torch.randn(m, 8, 2, generator=gen) * 40 + 60  # recorded blocks, rel to their agents
    bank = torch.cumsum(torch.randn(m, t, 2, generator=gen) * 5, dim=1)  # windows rel to their agents
    context = torch.cat([blocks.reshape(m, -1), torch.zeros(m, 16)], 1)
    j, theta, shift = 17, 0.9, torch.tensor([250.0, 240.0])
    block_now = rotate(blocks[j], theta) + shift  # window j's block, turned and moved on the table
    agent = shift + torch.tensor([1.0, -1.0])  # where window j's recorded agent lands, nearly
    moved = block_frame_windows(bank, context, block_now, agent, k=3)
    assert moved.shape == (3, t, 2)
    # The nearest is window j, and in the block's frame it is the recorded window, contact for contact.
    expected = rotate(bank[j], theta) + shift - agent
    torch.testing.assert_close(moved[0], expected, atol=1e-3, rtol=0)
    relative_now = (moved[0] + agent)[:, None] - block_now[None]
    relative_then = bank[j][:, None] - blocks[j][None]
    torch.testing.assert_close(relative_now.norm(dim=-1), relative_then.norm(dim=-1), atol=1e-3, rtol=0)


def test_block_frame_bank_is_used_only_near_the_goal(tiny_dataset, monkeypatch):
    from test_control import control_policy

    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.control import ControlConfig

    planner = PlannerConfig(mode="control", control=ControlConfig(rounds=1, refine_rounds=0, block_frame=8))
    policy = control_policy(tiny_dataset, planner=planner)
    assert bool(policy.window_bank_context.abs().sum())  # the keypoint bank carries its context
    calls = []
    original = policy.block_frame_bank

    def spy(*args):
        calls.append(original(*args))
        return calls[-1]

    monkeypatch.setattr(policy, "block_frame_bank", spy)

    def decide(shift_px: float) -> int:
        policy.reset()
        calls.clear()
        policy.select_action(off_goal(policy, shift_px))
        return len(calls)

    assert decide(100.0) == 0  # far from the goal: the bank as recorded, re-anchored at the agent
    assert decide(5.0) == 1 and calls[0].shape[0] == 8  # near: the 8 windows carried onto the block


def test_push_point_stands_clear_of_the_block_behind_the_side_that_must_move():
    """The contact for a block off the target: pushed towards the move it needs, by a fair share
    of it, and the agent's stand behind it is clear of the whole T, for any pose off the target."""
    import numpy as np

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


def test_alignment_pulls_to_the_push_point_and_scores_push_windows_when_asked(tiny_dataset):
    from test_control import control_policy

    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.control import ControlConfig
    from lerobot_orbit.planning.costs import keypoint_cost
    from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy

    policy = control_policy(tiny_dataset, planner=PlannerConfig(mode="control", control=ControlConfig()))
    goal = policy.goal_for({"observation.state": torch.zeros(1, 2)})[0]
    frame = off_goal(policy, 6.0)  # the block 6 px too far along +x and +y
    point = policy.push_point(policy.encode(frame)[0], goal)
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
    windows = policy.push_windows(
        policy.encode(frame)[0], goal, frame["observation.state"][0], 15, 3, torch.Generator()
    )
    assert windows.shape == (3, 15, 2)  # from the agent at 100, 100, at most 45 px a step
    assert float((windows[:, 0] - frame["observation.state"][0]).norm(dim=-1).max()) <= 45.0 + 1e-3
    # Both on, a decision near the goal scores the push windows with the rounds (their count on
    # top of the rounds' 8 x 32 candidates) and pulls to the push point.
    sg = policy.config.planner.control.subgoals
    assert sg.align_push_weight == 0.0 and sg.align_push_windows == 0  # off by default
    sg.align_push_weight, sg.align_push_windows = 1.0, 5
    seen = []
    search = OrbitWMPolicy.push_windows

    def spy(self, *args):
        seen.append(search(self, *args))
        return seen[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(OrbitWMPolicy, "push_windows", spy)
        policy.reset()
        action = policy.select_action(frame)
        policy.reset()
        policy.select_action(off_goal(policy, 100.0))  # far: no push windows
    assert action.shape == (1, 2) and len(seen) == 1 and seen[0].shape[0] == 5


def test_push_windows_executed_in_the_simulator_bring_the_block_nearer_the_goal_pose():
    """The data's pose pushes as windows from where the block and agent are: each starts next to
    the agent, and played in gym-pusht most of them move the block nearer the target pose."""
    import numpy as np

    from lerobot_orbit.envs.pusht.sim import GOAL_POSE, keypoints, make_env, push_windows, reset_request

    env, rng = make_env("state"), np.random.default_rng(0)
    start = np.array([120.0, 400.0, GOAL_POSE[0] + 12.0, GOAL_POSE[1] - 10.0, GOAL_POSE[2] + 0.15])
    env.reset(seed=0, options={"reset_to_state": reset_request(np.array([30.0, 30.0, *GOAL_POSE]))})
    goal_kp = keypoints(env).astype(np.float64)
    errors = []
    windows = None
    for i in range(4):
        env.reset(seed=0, options={"reset_to_state": reset_request(start)})
        block_kp = keypoints(env).astype(np.float64)
        before = np.linalg.norm((block_kp - goal_kp).reshape(8, 2), axis=1).mean()
        windows = push_windows(block_kp, goal_kp, start[:2], 60, 4, rng) if windows is None else windows
        assert np.linalg.norm(windows[i, 0] - start[:2]) <= 45.0 + 1e-6
        for action in windows[i]:
            env.step(action.astype(np.float32))
        errors.append(np.linalg.norm((keypoints(env) - goal_kp).reshape(8, 2), axis=1).mean() / before)
    env.close()
    assert sum(e < 0.9 for e in errors) >= 3, errors
