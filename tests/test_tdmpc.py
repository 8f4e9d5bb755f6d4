"""LeRobot's own TD-MPC trained through the orbit adapter (lerobot_orbit.models.tdmpc)."""

import json
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch
from conftest import run_cli, run_lerobot_eval
from lerobot.configs import NormalizationMode
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies.factory import make_pre_post_processors
from lerobot.policies.tdmpc.configuration_tdmpc import TDMPCConfig
from lerobot.policies.tdmpc.modeling_tdmpc import TDMPCPolicy
from lerobot.utils.feature_utils import dataset_to_policy_features

from lerobot_orbit.datasets.windows import ColumnWindowDataset
from lerobot_orbit.models.tdmpc import SIDECAR, VIEW_BAND, TDMPCOrbitConfig, attach, window_view_statistics
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig

TINY = {"latent_dim": 16, "mlp_dim": 64, "state_encoder_hidden_dim": 64, "q_ensemble_size": 2}
NORM = {
    "VISUAL": NormalizationMode.IDENTITY,
    "STATE": NormalizationMode.MIN_MAX,
    "ENV": NormalizationMode.MIN_MAX,
    "ACTION": NormalizationMode.MIN_MAX,
}


@pytest.fixture(scope="module")
def state_dataset(tmp_path_factory):
    """6 state-only PushT episodes (TD-MPC reads the state and the block keypoints)."""
    from lerobot_orbit.envs.pusht.collect import collect

    root = tmp_path_factory.mktemp("tdmpc") / "pusht_state"
    collect("local/pusht_state", root, num_episodes=6, seed=4, min_steps=60, max_steps=70, frames=False)
    return root


def make(root, orbit: OrbitConfig | None, seed: int = 0):
    """(policy, preprocessor, batches) for a tiny TD-MPC on the state dataset."""
    torch.manual_seed(seed)
    meta = LeRobotDataset("local/pusht_state", root=root).meta
    feats = dataset_to_policy_features(meta.features)
    cfg = TDMPCConfig(device="cpu", normalization_mapping=dict(NORM), **TINY)
    cfg.output_features = {k: f for k, f in feats.items() if k == "action"}
    cfg.input_features = {k: f for k, f in feats.items() if k != "action"}
    policy = TDMPCPolicy(cfg)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ds = ColumnWindowDataset(
        LeRobotDataset("local/pusht_state", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    )
    g = torch.Generator().manual_seed(seed)
    batches = [pre(ds.get_batch(torch.randint(0, len(ds), (64,), generator=g))) for _ in range(8)]
    world = None
    if orbit is not None:
        means, stds = window_view_statistics(root, "local/pusht_state", cfg.horizon, orbit)
        world = attach(policy, orbit, meta.stats, means, stds)
    return policy, batches, world


def train(policy, batches, steps: int) -> list[dict]:
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    infos = []
    torch.set_grad_enabled(True)  # an earlier in-process CLI run may have turned it off
    for step in range(steps):
        loss, info = policy.forward(dict(batches[step % len(batches)]))
        opt.zero_grad()
        loss.backward()
        opt.step()
        policy.update()
        infos.append(info)
    return infos


def test_one_view_is_exactly_the_stock_loss(state_dataset):
    stock, batches, _ = make(state_dataset, None)
    wrapped, _, _ = make(state_dataset, OrbitConfig(mode="teacher", views=["abs"]))
    wrapped.load_state_dict(stock.state_dict())
    a, _ = TDMPCPolicy.forward(stock, dict(batches[0]))
    b, _ = wrapped.forward(dict(batches[0]))
    assert torch.equal(a, b)


def test_abs_view_is_what_stock_reads_and_rel_executes_back(state_dataset):
    policy, batches, world = make(state_dataset, OrbitConfig(lambda_=16.0))
    batch = batches[0]
    assert torch.equal(world.view_actions(batch, "abs"), batch["action"])
    rel = world.view_actions(batch, "rel")
    assert not torch.allclose(rel, batch["action"], atol=1e-2)  # another writing of the same actions
    # rel has the moments of abs, in its own input band VIEW_BAND above abs's range
    assert abs(float(rel.mean() - batch["action"].mean()) - VIEW_BAND) < 0.5
    assert float(rel.min()) > float(batch["action"].max())
    raw_abs = world.action_scale.raw(batch["action"][:, 0])
    executed = world.execute(rel[:, 0], world.raw_state(batch), "rel")
    torch.testing.assert_close(executed, raw_abs, atol=1e-3, rtol=0)
    # The canonical rollout is stock TD-MPC's: its consistency equals the stock loss's term.
    _, info = TDMPCPolicy.forward(policy, dict(batch))
    own = world.task_loss(world.predict(batch, "abs"), world.target(batch), batch)
    assert abs(float(own.detach()) - info["consistency_loss"]) < 1e-6


def test_rel_anchor_step_writes_each_action_against_its_own_state(state_dataset):
    _, batches, world = make(state_dataset, TDMPCOrbitConfig(lambda_=16.0, rel_anchor="step"))
    batch = batches[0]
    h = batch["action"].shape[1]
    raw_abs = world.action_scale.raw(batch["action"])
    state = world.step_states(batch, h)
    moved = world.from_model_input(world.view_actions(batch, "rel"), "rel")  # raw rel actions
    torch.testing.assert_close(moved, raw_abs - state[..., :2], atol=1e-3, rtol=0)
    with pytest.raises(TypeError, match="rel_anchor"):  # TD-MPC's field, not the shared group's
        OrbitConfig(rel_anchor="step")


@pytest.mark.slow
def test_lambda_16_brings_the_rollouts_together(state_dataset):
    """Same seed, same batches: lambda 16 ends with less disagreement than lambda 0 (pooled)."""
    ends = {}
    for lam, mode in ((0.0, "pooled"), (16.0, "repaired")):
        policy, batches, _ = make(state_dataset, OrbitConfig(lambda_=lam, mode=mode))
        infos = train(policy, batches, 60)
        ends[lam] = sum(i["orbit_disagreement"] for i in infos[-10:]) / 10
        assert all("reward_loss" in i and "pi_loss" in i for i in infos)  # TD-MPC's own terms kept
    assert ends[16.0] < 0.5 * ends[0.0], ends


@pytest.mark.slow
def test_counterfactual_supervision_adds_the_replayed_consistency(state_dataset):
    """--orbit.counterfactual=pusht adds TD-MPC's consistency on the swapped commands' rollout
    against their replay in gym-pusht (a stock TD-MPC can take it too), and trained with it the
    model predicts those commands better than stock trained from the same start."""
    stock, batches, plain = make(state_dataset, OrbitConfig(mode="teacher", views=["abs"]))
    orbit = TDMPCOrbitConfig(mode="teacher", views=["abs"], counterfactual="pusht")
    supervised, _, world = make(state_dataset, orbit)
    supervised.load_state_dict(stock.state_dict())
    a, _ = stock.forward(dict(batches[0]))
    b, info = supervised.forward(dict(batches[0]))
    cf = info["orbit_counterfactual"]
    with torch.no_grad():
        swapped = world.swapped_actions(batches[0])
        replayed = world.replay_targets(batches[0], "pusht")(swapped)
        by_hand = world.task_loss(world.rollout(batches[0], "abs", swapped), replayed, batches[0])
    assert cf > 0 and abs(cf - float(by_hand)) < 1e-6 * cf
    coeff = supervised.config.consistency_coeff
    assert abs(float((b - a).detach()) - coeff * cf) < 1e-5 * float(b.detach())
    weighted, _, _ = make(state_dataset, replace(orbit, counterfactual_weight=4.0))
    weighted.load_state_dict(stock.state_dict())
    c, _ = weighted.forward(dict(batches[0]))
    assert abs(float((c - a).detach()) - 4.0 * coeff * cf) < 1e-5 * float(c.detach())
    train(stock, batches, 120)
    train(supervised, batches, 120)
    with torch.no_grad():
        errors = [sum(float(w.counterfactual_loss(b, "pusht")) for b in batches) for w in (plain, world)]
    assert errors[1] < 0.9 * errors[0], errors  # 0.81 here; 0.98 after 40 steps


def test_disagreement_and_counterfactual_are_checked():
    expected = "disagreement='ratio'; expected one of \\['auto', 'cosine', 'sq'\\]"
    for bad in ("ratio", "effect"):  # effect: tried for TD-MPC and dropped (docs/log/)
        with pytest.raises(ValueError, match=expected.replace("ratio", bad)):
            TDMPCOrbitConfig(disagreement=bad).validate()
    with pytest.raises(ValueError, match="counterfactual='aloha' needs .*replay.*pusht"):
        TDMPCOrbitConfig(counterfactual="aloha").validate()
    with pytest.raises(ValueError, match="counterfactual_weight must be >= 0"):
        TDMPCOrbitConfig(counterfactual="pusht", counterfactual_weight=-1.0).validate()
    with pytest.raises(ValueError, match="set --orbit.counterfactual=pusht as well"):
        TDMPCOrbitConfig(counterfactual_weight=16.0).validate()


@pytest.mark.slow
def test_cli_checkpoint_is_a_plain_tdmpc(state_dataset, tmp_path, monkeypatch):
    from lerobot_orbit.cli import train as train_cli

    out = tmp_path / "run"
    args = [
        "--policy.type=tdmpc",
        "--orbit.lambda=16",
        "--dataset.repo_id=local/pusht_state",
        f"--dataset.root={state_dataset}",
        f"--output_dir={out}",
        "--steps=4",
        "--batch_size=16",
        "--save_freq=4",
        "--policy.device=cpu",  # no --policy.push_to_hub=false: with --orbit.* flags it is the default
        *[f"--policy.{k}={v}" for k, v in TINY.items()],
    ]
    monkeypatch.setattr(sys, "argv", ["lerobot-orbit-train"])
    train_cli.main(args)
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((ckpt / "config.json").read_text())["type"] == "tdmpc"
    sidecar = json.loads((ckpt / SIDECAR).read_text())
    assert sidecar["orbit"]["lambda_"] == 16.0 and set(sidecar["view_mean"]) >= {"abs", "rel"}
    assert sidecar["view_band"] == VIEW_BAND
    loaded = TDMPCPolicy.from_pretrained(str(ckpt)).eval()
    assert set(loaded.state_dict()) == set(TDMPCPolicy(loaded.config).state_dict())
    pre, _ = make_pre_post_processors(loaded.config, pretrained_path=str(ckpt))
    ds = LeRobotDataset("local/pusht_state", root=state_dataset)
    obs = {
        k: v[None] for k, v in ds[10].items() if k in ("observation.state", "observation.environment_state")
    }
    actions = []
    for _ in range(2):
        again = TDMPCPolicy.from_pretrained(str(ckpt)).eval()
        again.config.n_gaussian_samples, again.config.cem_iterations = 32, 2
        torch.manual_seed(0)
        actions.append(again.select_action(pre(dict(obs))))
    assert torch.equal(actions[0], actions[1])
    # Stock lerobot-eval runs it in gym-pusht like any tdmpc checkpoint.
    info = run_lerobot_eval(ckpt, tmp_path / "eval", steps=6)
    assert 0.0 <= info["avg_max_reward"] <= 1.0


@pytest.mark.slow
def test_audit_reports_per_hop_agreement(state_dataset, tmp_path, monkeypatch):
    """lerobot-orbit-audit on a stock TD-MPC checkpoint: per-hop numbers for both views."""
    from lerobot_orbit.cli import audit

    policy, _, _ = make(state_dataset, None)
    ckpt = tmp_path / "stock"
    policy.save_pretrained(ckpt)
    meta = LeRobotDataset("local/pusht_state", root=state_dataset).meta
    for pipeline in make_pre_post_processors(policy.config, dataset_stats=meta.stats):
        pipeline.save_pretrained(ckpt)
    cfg = audit.AuditConfig(
        policy_path=ckpt,
        output_dir=tmp_path / "audit",
        n_test=64,
        episodes="all",
        env="pusht",
        value=True,
        scene=True,
        scene_steps=20,
    )
    cfg.dataset.repo_id, cfg.dataset.root = "local/pusht_state", str(state_dataset)
    results = audit.run(cfg)
    m = results["model"]
    h = policy.config.horizon
    assert len(m["agreement_mean"]) == h and len(m["rank_rel"]) == h
    assert all(w <= a + 1e-6 for w, a in zip(m["agreement_worst"], m["agreement_mean"], strict=True))
    # The simulator's replay under the swapped commands: the world moves, and the calibration is
    # the model's move over the world's.
    assert min(m["true_action_effect"]) > 0
    for model, world, calib in zip(
        m["action_effect"], m["true_action_effect"], m["effect_calibration"], strict=True
    ):
        assert calib == pytest.approx(model / world)
    assert len(m["counterfactual_error"]) == h and min(m["counterfactual_error"]) > 0
    report = (tmp_path / "audit" / "report.md").read_text()
    assert report.startswith("# TD-MPC audit") and "V rank corr in episode" in report
    assert results["value"]["frames"] == LeRobotDataset("local/pusht_state", root=state_dataset).num_frames
    scene = results["scene"]
    assert len(scene["block_px"]) == h and len(scene["still_agent_px"]) == h
    assert scene["windows_fit"] > 0 and scene["windows_test"] > 0 and scene["encoded_block_px"] > 0
    assert scene["still_agent_px"][-1] > scene["still_agent_px"][0] > 0  # the agent moves on
    assert "block px (still)" in report


def test_value_audit_scores_the_heads_against_the_discounted_return(state_dataset):
    """The return each frame's V is scored against: the episode's discounted rewards, the last
    held for ever; a V head that outputs that return exactly has zero error and correlation 1."""
    from lerobot_orbit.audit.tdmpc import value_metrics

    policy, _, _ = make(state_dataset, None)
    data = LeRobotDataset("local/pusht_state", root=state_dataset)
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=data.meta.stats)
    frames = data.hf_dataset.with_format("numpy")[:]
    reward, episode = np.asarray(frames["next.reward"], dtype=np.float64), np.asarray(frames["episode_index"])
    gamma = policy.config.discount
    expected = np.empty_like(reward)
    for e in np.unique(episode):
        r = reward[episode == e]
        tail = gamma ** np.arange(len(r), 0, -1) * r[-1] / (1 - gamma)  # from frame t: gamma^(T-t) r_T/(1-g)
        expected[episode == e] = [
            np.sum(gamma ** np.arange(len(r) - t) * r[t:]) + tail[t] for t in range(len(r))
        ]
    m = value_metrics(data, policy, pre, seed=0, episodes="all")
    assert m["frames"] == len(reward) and m["episodes"] == len(np.unique(episode))
    assert m["return_mean"] == pytest.approx(expected.mean())
    # A V head that is the return: feed the table's own return through V by replacing the head.
    lookup = torch.as_tensor(expected, dtype=torch.float32)
    calls = iter(range(0, len(reward), 4096))
    policy.model.V = lambda z: lookup[next(calls) :][: len(z)]
    exact = value_metrics(data, policy, pre, seed=0, episodes="all")
    assert exact["v_mae"] == pytest.approx(0.0, abs=1e-5) and exact["v_corr"] == pytest.approx(1.0)
    assert exact["v_rank_corr"] == pytest.approx(1.0)


def test_audit_reads_another_dataset_in_the_checkpoints_units(state_dataset, tmp_path):
    """A held-out collection has statistics of its own; the audit's world model converts raw and
    normalised actions and states with the checkpoint's, as its preprocessor does."""
    import copy

    from lerobot_orbit.audit.tdmpc import load_tdmpc

    policy, _, _ = make(state_dataset, None)
    ckpt = tmp_path / "stock"
    policy.save_pretrained(ckpt)
    data = LeRobotDataset("local/pusht_state", root=state_dataset)
    trained = copy.deepcopy(data.meta.stats)
    for pipeline in make_pre_post_processors(policy.config, dataset_stats=trained):
        pipeline.save_pretrained(ckpt)
    for key in ("action", "observation.state"):  # another collection: a wider range
        data.meta.stats[key]["min"] = np.asarray(data.meta.stats[key]["min"]) - 40.0
        data.meta.stats[key]["max"] = np.asarray(data.meta.stats[key]["max"]) + 40.0
    _, pre, _, world = load_tdmpc(ckpt, data)
    np.testing.assert_allclose(world.action_min.numpy(), np.asarray(trained["action"]["min"]), rtol=1e-6)
    raw = torch.as_tensor(np.asarray(trained["action"]["max"]), dtype=torch.float32)[None]
    normalised = pre({"action": raw, "observation.state": torch.zeros(1, 2)})["action"]
    torch.testing.assert_close(world.action_scale.normalise(raw), normalised)
    torch.testing.assert_close(world.action_scale.raw(normalised), raw)


def test_audit_action_effect_exposes_a_model_that_ignores_its_actions(state_dataset):
    """Agreement alone is fooled by a dynamics that ignores its action input; the action effect
    (the rollout's move when the window's displacements are swapped for another's) is not."""
    from lerobot_orbit.audit.tdmpc import rollout_metrics

    policy, batches, world = make(state_dataset, OrbitConfig(lambda_=16.0))
    policy.eval()
    live, _ = rollout_metrics(world, batches[0], ["abs", "rel"])
    assert min(live["action_effect"]) > 0 and max(live["agreement_worst"]) < 0.999
    assert all(f > 0 for f in live["disagreement_fraction"])
    with torch.no_grad():  # the action columns of the dynamics' first layer
        policy.model._dynamics[0].weight[:, -batches[0]["action"].shape[-1] :] = 0
    dead, _ = rollout_metrics(world, batches[0], ["abs", "rel"])
    assert min(dead["agreement_worst"]) > 0.999999  # "perfect" agreement, for nothing
    assert max(dead["action_effect"]) == 0.0
    assert all(np.isnan(f) for f in dead["disagreement_fraction"])


@pytest.mark.slow
def test_replay_targets_are_the_target_encoders_latents_of_what_the_simulator_does(state_dataset):
    """Replaying a window's own commands lands where the data went, in the model's latent space;
    the swapped commands land elsewhere."""
    _, batches, world = make(state_dataset, OrbitConfig(lambda_=16.0))
    batch = batches[0]
    full = ~batch["action_is_pad"].any(1) & ~batch["observation.state_is_pad"].any(1)
    targets = world.replay_targets(batch, "pusht")
    with torch.no_grad():
        recorded = world.target(batch)[full]
        own, swapped = targets(batch["action"])[full], targets(world.swapped_actions(batch))[full]
    spread = (recorded - recorded.mean(0)).pow(2).mean()
    assert full.sum() >= 32
    assert (own - recorded).pow(2).mean() < 0.05 * spread
    assert (swapped - recorded).pow(2).mean() > 2 * (own - recorded).pow(2).mean()


def test_replay_needs_a_simulator_and_the_block_state(state_dataset):
    from lerobot_orbit.core.errors import OrbitInputError

    _, batches, world = make(state_dataset, OrbitConfig(lambda_=16.0))
    with pytest.raises(ValueError, match="no environment adapter 'gym_x'.*known: .*pusht"):
        world.replay_targets(batches[0], "gym_x")
    no_block = {k: v for k, v in batches[0].items() if k != "observation.environment_state"}
    with pytest.raises(OrbitInputError, match="observation.environment_state"):
        world.replay_targets(no_block, "pusht")


def test_mppi_acts_in_gym_pusht_in_both_notations(state_dataset):
    """TD-MPC's planner through the agent: abs goes through the postprocessor, rel executes
    each planned action against the state its plan started from (held over the action repeat)."""
    from lerobot_orbit.envs.pusht.sim import agent_xy, make_env
    from lerobot_orbit.envs.pusht.tdmpc_agent import TDMPCAgent

    policy, _, world = make(state_dataset, OrbitConfig(lambda_=16.0))
    policy.eval()
    meta = LeRobotDataset("local/pusht_state", root=state_dataset).meta
    pre, post = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    env = make_env("environment_state_agent_pos", max_episode_steps=20)
    for view in ("abs", "rel"):
        agent = TDMPCAgent(policy, pre, post, world, view, samples=16, iterations=2, elites=4)
        obs, _ = env.reset(seed=3)
        agent.reset()
        targets, starts = [], []
        for _ in range(4):
            starts.append(agent_xy(env).copy())
            targets.append(agent.act(env, obs))
            obs, *_ = env.step(targets[-1])
        assert all(t.shape == (2,) and t.dtype == np.float32 and np.isfinite(t).all() for t in targets)
        assert len(agent.decision_ms) == 2  # n_action_repeats = 2: one plan per two steps
        # The repeated action is the same target: in rel it stays anchored at the plan's start
        # state although the agent moved in between (a per-step anchor would shift it).
        assert np.array_equal(targets[0], targets[1]) and np.array_equal(targets[2], targets[3])
        assert not np.allclose(starts[0], starts[1]) or view == "abs"
    env.close()


@pytest.mark.slow
def test_stock_lerobot_train_spelling(state_dataset, tmp_path):
    """`lerobot-train --policy.type=tdmpc --orbit.lambda=16`: the plugin takes the orbit flags."""
    out = tmp_path / "stock_spelling"
    proc = run_cli(
        "lerobot-train",
        "--policy.type=tdmpc",
        "--orbit.lambda=16",
        "--dataset.repo_id=local/pusht_state",
        f"--dataset.root={state_dataset}",
        f"--output_dir={out}",
        "--steps=2",
        "--batch_size=8",
        "--save_freq=2",
        "--num_workers=0",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        *[f"--policy.{k}={v}" for k, v in TINY.items()],
    )
    assert "TD-MPC trains with Eq. (repair)" in proc.stdout + proc.stderr
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((ckpt / SIDECAR).read_text())["orbit"]["mode"] == "repaired"
    assert json.loads((ckpt / "config.json").read_text())["type"] == "tdmpc"


def test_audit_table_gives_abs_consistency_against_the_reference():
    from lerobot_orbit.report.tables import tdmpc_audit_table

    hops = {k: [0.5, 0.4] for k in ("agreement_mean", "agreement_worst", "rank_abs", "rank_rel")}
    models = {
        "stock": {**hops, "consistency_abs": 0.002, "consistency_rel": 0.003},
        "repaired": {**hops, "consistency_abs": {"mean": 0.001}, "consistency_rel": 0.003},
    }
    text = tdmpc_audit_table(models, reference="stock")
    assert "consistency abs (x stock)" in text
    assert "0.00200 (1.00x)" in text and "0.00100 (0.50x)" in text
    assert "(x stock)" not in tdmpc_audit_table(models)


@pytest.mark.slow
def test_orbit_flags_train_a_tdmpc_that_reads_the_camera(tiny_dataset, tmp_path):
    """A dataset with frames: TD-MPC reads its camera, so the orbit run must serve it (it once got
    the frame-free column reader and stopped on KeyError 'observation.image')."""
    out = tmp_path / "run"
    run_cli(
        "lerobot-train",
        "--policy.type=tdmpc",
        "--orbit.lambda=16",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        f"--output_dir={out}",
        "--steps=2",
        "--batch_size=4",
        "--save_freq=2",
        "--policy.device=cpu",
        *[f"--policy.{k}={v}" for k, v in TINY.items()],
    )
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "tdmpc" and "observation.image" in config["input_features"]
    assert json.loads((ckpt / SIDECAR).read_text())["orbit"]["lambda_"] == 16.0


def test_tdmpc_orbit_fields_are_refused_for_orbit_wm_and_read_for_tdmpc():
    from lerobot_orbit.integration import TDMPC_ORBIT, build_argv

    with pytest.raises(
        SystemExit, match="--orbit.rel_anchor: TD-MPC's orbit settings .* need --policy.type=tdmpc"
    ):
        build_argv(["--orbit.rel_anchor=step"])
    args = build_argv(["--policy.type=tdmpc", "--orbit.rel_anchor=step", "--orbit.lambda=0.5"])
    assert not any(a.startswith("--policy.orbit.") for a in args)  # the checkpoint stays a plain tdmpc
    assert isinstance(TDMPC_ORBIT[0], TDMPCOrbitConfig)
    assert (TDMPC_ORBIT[0].rel_anchor, TDMPC_ORBIT[0].lambda_) == ("step", 0.5)
    TDMPC_ORBIT.clear()
