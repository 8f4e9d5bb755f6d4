"""LeRobot's TD-MPC planned by the project's control planner (TDMPCWorldModel's planning verbs,
TDMPCControlAgent, lerobot-orbit-plan-eval on a tdmpc checkpoint)."""

import json
import sys

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies.factory import make_pre_post_processors
from test_tdmpc import TINY, make

from lerobot_orbit.core.views import to_view
from lerobot_orbit.envs.pusht.closed_loop import goal25_episode
from lerobot_orbit.envs.pusht.sim import make_env, state_from_frame
from lerobot_orbit.envs.pusht.tdmpc_agent import TDMPCControlAgent
from lerobot_orbit.models.tdmpc import TDMPCOrbitConfig
from lerobot_orbit.planning.config import ControlConfig, PlannerConfig
from lerobot_orbit.planning.request import ControlPlanner

PLANNER = PlannerConfig(mode="control", n_action_steps=5, control=ControlConfig(rounds=2, refine_rounds=1))


@pytest.fixture(scope="module")
def state_dataset(tmp_path_factory):
    from lerobot_orbit.envs.pusht.collect import collect

    root = tmp_path_factory.mktemp("tdmpc_plan") / "pusht_state"
    collect("local/pusht_state", root, num_episodes=6, seed=4, min_steps=60, max_steps=70, frames=False)
    return root


def test_outcome_rolls_the_latent_dynamics_over_the_window_in_its_notation(state_dataset):
    policy, _, world = make(state_dataset, TDMPCOrbitConfig(lambda_=16.0))
    policy.eval()
    g = torch.Generator().manual_seed(0)
    z = torch.randn(3, TINY["latent_dim"], generator=g)
    windows = torch.rand(3, 7, 2, generator=g) * 512
    anchor = torch.rand(3, 2, generator=g) * 512
    for view in ("abs", "rel"):
        expected = z
        actions = world.to_model_input(to_view(windows, anchor, view), view)
        with torch.no_grad():
            for t in range(7):
                expected = policy.model.latent_dynamics(expected, actions[:, t])
        torch.testing.assert_close(world.outcome(z, windows, anchor, view), expected)
    # rel reads the window against the anchor: another anchor is another prediction
    assert not torch.allclose(
        world.outcome(z, windows, anchor, "rel"), world.outcome(z, windows, anchor + 40, "rel")
    )
    torch.testing.assert_close(
        world.outcome(z, windows, anchor, "abs"), world.outcome(z, windows, anchor + 40, "abs")
    )
    with pytest.raises(ValueError, match="hops=1"):
        world.outcome(z, windows, anchor, "abs", hops=2)


class AgentAtLastTarget:
    """A stand-in world model: the latent is the agent's xy, a window ends where its last target is."""

    def encode(self, observation):
        return observation["observation.state"].float()

    def outcome(self, z, windows_abs, anchor, notation):
        return windows_abs[:, -1]

    def cost(self, goal):
        return lambda p: (p - goal).pow(2).sum(-1)


class Keys:
    input_features = {"observation.state": None}


class Policy:
    config = Keys()


def test_the_control_planner_steers_by_the_models_outcome_and_cost():
    """The agent hands the planner the world model's outcome and cost: with a model that says a
    window ends at its last target, the plan heads for the goal."""
    agent = TDMPCControlAgent(Policy(), lambda obs: obs, AgentAtLastTarget(), "rel", PLANNER, horizon=10)
    assert isinstance(agent.planner, ControlPlanner)
    goal = torch.tensor([[400.0, 100.0]])
    agent.reset({"observation.state": goal}, goal_steps=25)
    start = torch.tensor([100.0, 400.0])
    request = agent.request({"observation.state": start[None]})
    decision = agent.planner.plan(request)
    end = decision["window_abs"][-1]
    assert (end - goal[0]).norm() < 0.25 * (start - goal[0]).norm()
    assert request.goal_agent is not None and request.remaining == 10


@pytest.mark.slow
def test_control_agent_plays_a_goal25_episode_alike_twice(state_dataset):
    policy, _, world = make(state_dataset, TDMPCOrbitConfig(lambda_=16.0))
    policy.eval()
    meta = LeRobotDataset("local/pusht_state", root=state_dataset).meta
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    ds = LeRobotDataset("local/pusht_state", root=state_dataset)
    rows = {k: ds[t] for k, t in (("start", 5), ("goal", 30))}
    keys = ("observation.state", "observation.environment_state")
    goal_frames = {k: rows["goal"][k][None] for k in keys}
    start_state = state_from_frame(*(rows["start"][k].numpy() for k in keys))
    goal_state = state_from_frame(*(rows["goal"][k].numpy() for k in keys))
    env = make_env("environment_state_agent_pos", max_episode_steps=30)
    for view in ("abs", "rel"):
        agent = TDMPCControlAgent(policy, pre, world, view, PLANNER, horizon=25)
        runs = [goal25_episode(agent, env, start_state, goal_state, goal_frames, None, 10) for _ in range(2)]
        assert runs[0]["actions_sha256"] == runs[1]["actions_sha256"]
        assert len(agent.decision_ms) == 4  # 10 steps, a decision every 5
        assert np.isfinite(runs[0]["realised_cost"])
    env.close()


@pytest.mark.slow
def test_plan_eval_runs_a_tdmpc_checkpoint_in_both_protocols(state_dataset, tmp_path, monkeypatch):
    from lerobot_orbit.cli import plan_eval
    from lerobot_orbit.cli import train as train_cli
    from lerobot_orbit.cli.common import parse

    out = tmp_path / "run"
    monkeypatch.setattr(sys, "argv", ["lerobot-orbit-train"])
    train_cli.main(
        [
            "--policy.type=tdmpc",
            "--orbit.lambda=16",
            "--dataset.repo_id=local/pusht_state",
            f"--dataset.root={state_dataset}",
            "--dataset.episodes=[0,1,2,3]",
            f"--output_dir={out}",
            "--steps=2",
            "--batch_size=16",
            "--save_freq=2",
            "--policy.device=cpu",
            *[f"--policy.{k}={v}" for k, v in TINY.items()],
        ]
    )
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    cfg = parse(
        plan_eval.PlanEvalConfig,
        [
            "--dataset.repo_id=local/pusht_state",
            f"--dataset.root={state_dataset}",
            f"--output_dir={tmp_path / 'eval'}",
            "--episodes=2",
            "--max_steps=10",
            "--goal_budget=10",
            "--tdmpc_horizon=10",
        ],
    )
    cfg.checkpoints = {"tdmpc_l16": str(ckpt)}
    cfg.planner = {"control.rounds": "2", "control.refine_rounds": "1"}
    results = plan_eval.run(cfg)
    for protocol in ("goal25", "fixed_goal"):
        for notation in ("abs", "rel"):
            row = results[protocol]["tdmpc_l16"][notation]
            assert row["episodes"] == len(row["per_episode"]) == 2 and row["decision_ms"] > 0
            if protocol == "goal25":
                error = row["model_error"]
                assert (
                    1 <= error["goal_rank"] <= 2
                    and error["replay_cost"] >= 0
                    and error["horizon_steps"] == 25
                )
    saved = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert saved["meta"]["config"]["tdmpc_horizon"] == 10
