"""Closed-loop control pieces: the guarded planner, state-only data, the control preset."""

import json

import pytest
import torch
from conftest import REPO, run_cli, run_lerobot_eval
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_orbit.envs.pusht.collect import collect
from lerobot_orbit.models.predictor import PredictorConfig
from lerobot_orbit.planning import PlannerConfig, PlanRequest, make_planner
from lerobot_orbit.planning.config import AlignConfig, ControlConfig
from lerobot_orbit.planning.control import end_on, hold_after
from lerobot_orbit.planning.planner import sample_smooth


def plan_control(outcome, cost, state, cfg, steps, remaining, bank=None, generator=None) -> dict:
    """One decision of the control planner on a toy world, through its `PlanRequest`."""
    request = PlanRequest(
        torch.zeros(2),
        torch.zeros(2),
        state,
        torch.arange(steps),
        state.shape[-1],
        generator or torch.Generator().manual_seed(cfg.seed),
        bank,
        outcome=outcome,
        cost=cost,
        steps=steps,
        remaining=remaining,
    )
    return make_planner(cfg).plan(request)


def toy_world(window: torch.Tensor) -> torch.Tensor:
    """True outcome of an (N, T, 2) window: where its last target is."""
    return window[:, -1]


def exploitable_model(z, window, view):
    """Right on smooth windows near the start; far off the data, a spurious shortcut to the goal.

    Windows with a step larger than 100 units between consecutive targets (nothing in the data
    moves like that) are predicted to land on the goal, wherever they really end.
    """
    pred = window[:, -1].clone()
    jumpy = (window.diff(dim=1).norm(dim=-1) > 100).any(dim=1)
    pred[jumpy] = torch.tensor([400.0, 400.0])
    return pred


def test_free_search_is_fooled_and_the_guarded_planner_is_not():
    start, goal = torch.tensor([100.0, 100.0]), torch.tensor([400.0, 400.0])
    steps = 10
    cost = lambda p: (p - goal).norm(dim=-1)  # noqa: E731
    # Free search: 256 smooth random splines over the whole workspace, the model's best executed.
    gen = torch.Generator().manual_seed(0)
    free = sample_smooth(256, torch.arange(steps), start, 0.0, 512.0, 4, gen)
    chosen = free[cost(exploitable_model(None, free, "abs")).argmin()]
    free_real = float(cost(toy_world(chosen[None])))
    # Guarded: the data manifold (local wanders) and small smooth refinements only.
    cfg = PlannerConfig(
        num_candidates=32, mode="control", control=ControlConfig(rounds=8, refine_rounds=4, wander_reach=60.0)
    )
    outcome = lambda z, w: exploitable_model(z, w, "abs")  # noqa: E731
    res = plan_control(outcome, cost, start, cfg, steps, steps)
    guarded_real = float(cost(toy_world(res["window_abs"][None])))
    guarded_gap = guarded_real - float(res["cost"])
    free_gap = free_real - float(cost(exploitable_model(None, chosen[None], "abs")))
    assert free_gap > 100, free_gap  # the free search executes a jump the model got wrong
    assert abs(guarded_gap) < 1e-3, guarded_gap  # on the manifold, predicted cost is the real cost
    assert guarded_real < float(cost(start[None])) - 100  # and it still makes progress


def test_end_on_reaches_the_goal_by_the_deadline_and_holds():
    w = torch.zeros(3, 10, 2)
    goal = torch.tensor([5.0, -5.0])
    out = end_on(w, goal, remaining=6, ramp=3)
    torch.testing.assert_close(out[:, 5:], goal.expand(3, 5, 2))
    torch.testing.assert_close(out[:, :3], w[:, :3])
    held = hold_after(torch.arange(10.0)[None, :, None].expand(1, 10, 2), 4)
    assert held[0, :, 0].tolist() == [0, 1, 2, 3, 3, 3, 3, 3, 3, 3]
    assert torch.equal(w, torch.zeros(3, 10, 2))  # inputs untouched


def test_state_only_collection_writes_a_frame_free_dataset(tmp_path):
    root = tmp_path / "ctrl"
    stats = collect(
        "local/ctrl", root, num_episodes=2, seed=1, min_steps=60, max_steps=60, frames=False, wander_prob=0.5
    )
    ds = LeRobotDataset("local/ctrl", root=root)
    assert ds.num_episodes == 2 and ds.num_frames == sum(s.frames for s in stats)
    assert not ds.meta.camera_keys and "observation.image" not in ds.meta.features
    item = ds[10]
    assert item["observation.environment_state"].shape == (16,) and item["action"].shape == (2,)


@pytest.mark.slow
def test_control_preset_trains_and_runs_in_lerobot_eval(tiny_dataset, tmp_path):
    run = tmp_path / "run"
    run_cli(
        "lerobot-orbit-train",
        f"--config_path={REPO / 'configs' / 'train_control_pusht.yaml'}",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        f"--output_dir={run}",
        "--steps=20",
        "--batch_size=64",
        "--save_freq=20",
        "--policy.predictor.hidden_dim=32",
    )
    ckpt = run / "checkpoints" / "last" / "pretrained_model"
    from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy

    policy = OrbitWMPolicy.from_pretrained(str(ckpt))
    assert policy.config.latent_space == "standardised" and policy.config.planner.mode == "control"
    assert policy.predictor.frame is not None  # the preset reads the scene in the block's frame
    assert int(policy.window_bank_count) > 0
    run_lerobot_eval(ckpt, tmp_path / "eval", steps=10, episodes=2)
    # The same planner in both places: two episodes on the same env seeds, lerobot-eval's vector
    # env planning both rows side by side and plan-eval one at a time with each row's random
    # stream (its fixed_goal episode i runs on env seed 1000 x --seed + i), the same coverage.
    # A 20-step model barely moves the block in 40 steps, so this checks the plumbing; that a row
    # decides alone as it does in the batch is test_batch_rows_are_searched_in_lockstep_...'s.
    steps = 40
    stock = run_lerobot_eval(ckpt, tmp_path / "eval1", steps, 2, "environment_state_agent_pos", "--seed=0")
    again = run_lerobot_eval(
        ckpt, tmp_path / "eval2", steps, 2, "environment_state_agent_pos", "--seed=0", fresh=True
    )
    per_task = [
        [
            {k: v for k, v in task["metrics"].items() if k != "video_paths"}
            for task in json.loads(next((tmp_path / d).rglob("eval_info.json")).read_text())["per_task"]
        ]
        for d in ("eval1", "eval2")
    ]
    same = all(stock[k] == again[k] for k in ("pc_success", "avg_max_reward", "avg_sum_reward"))
    assert per_task[0] == per_task[1] and same  # the same command twice: the same episodes, to the bit
    run_cli(
        "lerobot-orbit-plan-eval",
        f"--checkpoints.lambda_16={ckpt}",
        "--protocols=[fixed_goal]",
        "--notations=[abs]",
        "--episodes=2",
        "--batch_size=2",
        f"--max_steps={steps}",
        "--seed=0",
        f"--output_dir={tmp_path / 'plan'}",
    )
    ours = json.loads((tmp_path / "plan" / "results.json").read_text())["fixed_goal"]["lambda_16"]["abs"]
    episodes = ours["per_episode"]
    assert [e["seed"] for e in episodes] == [0, 1] and stock["n_episodes"] == 2  # --seed=0: env seeds 0, 1
    # gym-pusht's reward is the coverage over the success threshold, clipped at 1.
    info = json.loads(next((tmp_path / "eval1").rglob("eval_info.json")).read_text())
    got = info["per_task"][0]["metrics"]["max_rewards"]  # in episode order: env seeds 0, 1
    assert got == pytest.approx([min(e["max_coverage"] / 0.95, 1.0) for e in episodes], abs=1e-6)
    assert episodes[0]["max_coverage"] != episodes[1]["max_coverage"]  # two different episodes
    assert stock["pc_success"] == 100.0 * sum(e["success"] for e in episodes) / 2


def control_policy(root, **overrides):
    """A tiny control-style orbit_wm (standardised keypoints, velocity, 3 hops of 5 steps)."""
    from lerobot.policies.factory import make_policy

    from lerobot_orbit.datasets.reading import open_dataset
    from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig, OrbitWMConfig

    fields = dict(
        device="cpu",
        predictor=PredictorConfig(hidden_dim=32),
        latent_space="standardised",
        velocity=True,
        horizon_s=0.5,
        window_points=5,
        hops=3,
        orbit=OrbitConfig(task="mse"),
    )
    cfg = OrbitWMConfig(**{**fields, **overrides})
    return make_policy(cfg, ds_meta=open_dataset("local/pusht_tiny", root).meta).eval()


def test_multi_hop_outcome_anchors_each_hop_at_its_own_start(tiny_dataset):
    from lerobot_orbit.core.views import to_view

    policy = control_policy(tiny_dataset)
    assert int(policy.window_bank_count) > 0
    assert policy.window_bank.shape[1] == 15  # planning windows span every hop
    z = torch.randn(4, 36)
    windows = torch.rand(4, 15, 2) * 512
    state = torch.rand(4, 2) * 512
    with torch.no_grad():
        got = policy.world.outcome(z, windows, state, "rel", hops=2)
        first = policy.predict(z, to_view(windows[:, :5], state, "rel"), "rel")
        want = policy.predict(first, to_view(windows[:, 5:10], policy.world.state_of(first), "rel"), "rel")
        full = policy.world.outcome(z, windows, state, "rel")
    torch.testing.assert_close(got, want)
    assert not torch.allclose(full, got)  # the default rolls out all three hops


def test_view_token_tells_the_predictor_the_notation():
    from lerobot_orbit.models.predictor import OrbitPredictor

    torch.manual_seed(0)
    m = OrbitPredictor(18, 2, 5, ["abs", "rel"], 32, 2, space="standardised", view_token=True)
    z, w = torch.randn(4, 18), torch.randn(2, 4, 5, 2)
    both = m.forward_views(z, w, ["abs", "rel"])
    torch.testing.assert_close(both[0], m(z, w[0], "abs"))
    torch.testing.assert_close(both[1], m(z, w[1], "rel"))
    # The same standardised window read as another view gives another prediction.
    m.view_mean.zero_()
    m.view_std.fill_(1.0)
    assert not torch.allclose(m(z, w[0], "abs"), m(z, w[0], "rel"))


def test_refinement_around_elites_never_loses_the_best_proposal():
    """Refinement rounds (around the best k so far) only ever lower the chosen window's cost."""
    from dataclasses import replace

    torch.manual_seed(0)
    goal = torch.tensor([400.0, 300.0])
    bank = torch.randn(64, 25, 2).cumsum(1) * 5

    def decide(cfg):
        out = plan_control(
            lambda z, w: w[:, -1] + 0.01 * w.sum(1),
            lambda p: (p - goal).norm(dim=-1),
            torch.tensor([100.0, 100.0]),
            cfg,
            25,
            20,
            bank,
            torch.Generator().manual_seed(0),
        )
        return float(out["cost"])

    base = PlannerConfig(mode="control", control=ControlConfig(rounds=4, refine_rounds=0))
    proposals_only = decide(base)
    for k in (1, 4):
        assert (
            decide(replace(base, control=replace(base.control, refine_rounds=6, refine_elites=k)))
            <= proposals_only
        )


def test_fixed_goal_cost_is_zero_at_the_goal_pose_and_grows_with_pose_error():
    """The block's cost, read at the fixed goal pose the simulator renders, and at poses off it."""
    import math

    import numpy as np

    from lerobot_orbit.envs.pusht.sim import agent_xy, keypoints, make_env, reset_request
    from lerobot_orbit.latents.encoders import KeypointEncoder
    from lerobot_orbit.planning.costs import keypoint_cost

    encoder, env = KeypointEncoder(), make_env("state")

    def latent(x, y, theta, agent=(60.0, 60.0)):
        env.reset(seed=0, options={"reset_to_state": reset_request(np.array([*agent, x, y, theta]))})
        frames = {
            "observation.environment_state": torch.from_numpy(keypoints(env))[None].float(),
            "observation.state": torch.from_numpy(agent_xy(env))[None].float(),
        }
        return encoder(frames)

    goal = latent(256.0, 256.0, math.pi / 4)[0]
    cost = keypoint_cost(encoder, lambda z: z, goal, agent_weight=0.0)
    assert float(cost(goal[None])) == pytest.approx(0.0, abs=1e-3)
    shifted = [float(cost(latent(256.0 + d, 256.0, math.pi / 4))) for d in (2.0, 8.0, 32.0)]
    turned = [float(cost(latent(256.0, 256.0, math.pi / 4 + a))) for a in (0.02, 0.1, 0.4)]
    assert 0 < shifted[0] < shifted[1] < shifted[2] and 0 < turned[0] < turned[1] < turned[2]
    assert shifted[1] == pytest.approx(8.0, rel=0.05)  # a translation moves every keypoint by it
    # The agent does not count for the fixed goal; the approach term prefers it at the block.
    far, near = (
        latent(100.0, 100.0, 0.0, agent=(450.0, 450.0)),
        latent(100.0, 100.0, 0.0, agent=(160.0, 100.0)),
    )
    assert float(cost(far)) == pytest.approx(float(cost(near)), abs=1e-3)
    approach = keypoint_cost(encoder, lambda z: z, goal, agent_weight=0.0, approach_weight=0.1)
    assert float(approach(near)) < float(approach(far))
    env.close()


def test_coverage_from_keypoints_matches_the_simulators_success_test():
    """The planner's coverage of the goal's area, read off keypoints, against gym-pusht's own
    (shapely) coverage at the goal pose and at poses off it."""
    import math

    import numpy as np

    from lerobot_orbit.envs.pusht.sim import keypoints, make_env, reset_request
    from lerobot_orbit.latents.encoders import KeypointEncoder
    from lerobot_orbit.planning.costs import coverage

    env, rng, parts = make_env("state"), np.random.default_rng(0), KeypointEncoder.BLOCK_PARTS

    def settle(x, y, theta):
        env.reset(seed=0, options={"reset_to_state": reset_request(np.array([30.0, 30.0, x, y, theta]))})
        _, _, _, _, info = env.step(np.array([30.0, 30.0], dtype=np.float32))  # info carries coverage
        return torch.from_numpy(keypoints(env)).reshape(1, 8, 2).double(), float(info["coverage"])

    goal, at_goal = settle(256.0, 256.0, math.pi / 4)
    assert at_goal == pytest.approx(1.0)
    assert float(coverage(goal, goal[0], parts)) == pytest.approx(1.0, abs=1e-5)
    ours, theirs = [], []
    for _ in range(12):
        kp, cov = settle(*(256.0 + rng.normal(0, 10, 2)), math.pi / 4 + rng.normal(0, 0.2))
        ours.append(float(coverage(kp, goal[0], parts)))
        theirs.append(cov)
    assert np.abs(np.array(ours) - np.array(theirs)).max() < 0.02
    assert min(theirs) < 0.8  # the poses were off enough for the test to tell
    far, _ = settle(100.0, 400.0, 0.0)
    assert float(coverage(far, goal[0], parts)) == 0.0
    env.close()


def test_alignment_coverage_term_is_zero_at_the_goal_and_grows_with_pose_error():
    import math

    from lerobot_orbit.latents.encoders import KeypointEncoder
    from lerobot_orbit.planning.costs import keypoint_cost

    encoder = KeypointEncoder()
    corners = [[-60, 0], [60, 0], [60, 30], [-60, 30], [-15, 30], [15, 30], [15, 120], [-15, 120]]
    local = torch.tensor(corners, dtype=torch.float32)  # the T's keypoints in its body frame

    def latent(dx: float, dtheta: float) -> torch.Tensor:
        c, s = math.cos(math.pi / 4 + dtheta), math.sin(math.pi / 4 + dtheta)
        kp = local @ torch.tensor([[c, s], [-s, c]]) + torch.tensor([256.0 + dx, 256.0])
        return (torch.cat([kp.flatten(), torch.tensor([60.0, 60.0])]) - encoder.CENTER) / encoder.SCALE

    goal = latent(0.0, 0.0)
    plain = keypoint_cost(encoder, lambda z: z, goal, agent_weight=0.0)
    covered = keypoint_cost(encoder, lambda z: z, goal, agent_weight=0.0, coverage_weight=1.0)
    assert float(covered(goal[None])) == pytest.approx(0.0, abs=1e-4)
    extra = [float(covered(latent(d, 0.0)[None]) - plain(latent(d, 0.0)[None])) for d in (1.0, 4.0, 16.0)]
    assert 0 < extra[0] < extra[1] < extra[2] <= 100.0
    turned = [float(covered(latent(0.0, a)[None]) - plain(latent(0.0, a)[None])) for a in (0.02, 0.1, 0.4)]
    assert 0 < turned[0] < turned[1] < turned[2]


@pytest.mark.parametrize("every_hop", [False, True])
def test_batch_rows_are_searched_in_lockstep_with_the_decisions_each_row_makes_alone(tiny_dataset, every_hop):
    """A vector env's rows planned side by side (one model pass per round for all rows) choose
    what each row chooses planned alone with its own random stream (seed + row), also when the
    row near the goal scores every hop and the others their last."""
    from dataclasses import replace

    align = AlignConfig(steps=10, every_hop=every_hop)
    control = ControlConfig(rounds=2, refine_rounds=2, align=align)
    policy = control_policy(tiny_dataset, planner=PlannerConfig(mode="control", control=control))
    raw_goal = policy.predictor.unembed(policy.goal_for({"observation.state": torch.zeros(1, 2)})[0])
    shifts = torch.tensor([100.0, 5.0, -60.0])  # row 1 is near the goal: its cost is read closer in
    raw = raw_goal.expand(3, -1).clone()
    raw[:, :16] += shifts[:, None] / policy.encoder.SCALE
    pixels = policy.encoder.to_pixels(raw)
    frames = {
        "observation.environment_state": pixels[:, :16],
        "observation.state": torch.tensor([[100.0, 100.0], [300.0, 200.0], [400.0, 420.0]]),
    }

    def decide(lockstep: bool, rows: slice = slice(None), seed: int = 0) -> torch.Tensor:
        planner = policy.config.planner
        policy.config.planner = replace(
            planner, seed=seed, control=replace(planner.control, lockstep=lockstep)
        )
        policy.reset()
        chunk = policy.predict_action_chunk({k: v[rows] for k, v in frames.items()})
        policy.config.planner = planner
        return chunk

    together, apart = decide(True), decide(False)
    torch.testing.assert_close(together, apart, atol=1e-3, rtol=0)
    torch.testing.assert_close(together[0:1], decide(True, slice(0, 1)), atol=1e-3, rtol=0)
    torch.testing.assert_close(together[2:3], decide(True, slice(2, 3), seed=2), atol=1e-3, rtol=0)
    policy.reset()
    policy.use_row_stream(2)  # plan-eval --batch_size: row 2's stream for an episode planned alone
    alone = policy.predict_action_chunk({k: v[2:3] for k, v in frames.items()})
    torch.testing.assert_close(together[2:3], alone, atol=1e-3, rtol=0)
    assert not torch.allclose(together[0], together[2])  # rows at other states choose other windows


@pytest.mark.slow
def test_decision_time_benchmark_replays_each_episode_and_tells_when_a_replay_differs(tiny_dataset):
    """bench/decision_time.py takes each decision at its fastest over repeats only where every
    repeat played the same decisions, and counts the episodes that did."""
    from lerobot_orbit.bench.decision_time import RecordingAgent, measure

    control = ControlConfig(rounds=2, refine_rounds=1)
    policy = control_policy(tiny_dataset, planner=PlannerConfig(mode="control", control=control))
    agents = {"a": RecordingAgent(policy, "abs"), "b": RecordingAgent(policy, "rel")}
    with torch.no_grad():
        figures = measure(agents, episodes=1, seed=0, repeat=2)
    for name in agents:
        assert figures[name]["decisions"] > 0 and figures[name]["decision_ms"] > 0
        assert figures[name]["episodes_identical_on_every_repeat"] == 1
    assert figures["a"]["ratio_to_first"] == 1.0
    # A planner drawing a new random stream on every replay plays other decisions: counted.
    reset, streams = agents["a"].reset, iter(range(1, 100))
    agents["a"].reset = lambda goal, goal_steps=0, row=0: reset(goal, goal_steps, next(streams))
    with torch.no_grad():
        assert (
            measure({"a": agents["a"]}, episodes=1, seed=0, repeat=2)["a"][
                "episodes_identical_on_every_repeat"
            ]
            == 0
        )
