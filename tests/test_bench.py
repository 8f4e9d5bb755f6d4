"""The headline pipelines (`lerobot_orbit/bench`): stages skipped once done, refused when their
settings changed, timed; a tiny fixed-goal headline end to end through the real CLIs."""

import json
import sys
from dataclasses import replace

import pytest
from conftest import run_cli

from lerobot_orbit.bench.stages import StageFailed, Stages, StageSettingsChanged


def write_cmd(path, text: str) -> list[str]:
    return [sys.executable, "-c", f"open({str(path)!r}, 'a').write({text!r})"]


def test_a_stage_runs_once_is_skipped_when_done_and_refused_with_other_settings(tmp_path, capsys):
    target = tmp_path / "out.txt"
    stages = Stages(tmp_path / "run")
    assert stages.run("make", write_cmd(target, "a"), target) >= 0.0
    assert Stages(tmp_path / "run").run("make", write_cmd(target, "a"), target) is None  # a rerun skips
    assert target.read_text() == "a"  # ran once
    assert "skipped" in capsys.readouterr().out
    with pytest.raises(StageSettingsChanged, match="recorded"):
        Stages(tmp_path / "run").run("make", write_cmd(target, "b"), target)
    assert target.read_text() == "a" and list(Stages(tmp_path / "run").seconds()) == ["make"]
    with pytest.raises(StageFailed, match="see .*fail.log"):
        stages.run("fail", [sys.executable, "-c", "raise SystemExit(3)"], tmp_path / "never")
    assert "fail" not in Stages(tmp_path / "run").record  # a failed stage is not recorded as done


def test_control_models_name_their_orbit_flags_and_the_preset_lambda_is_the_preset_s():
    import yaml

    from lerobot_orbit.bench import state_control as sc

    preset = yaml.safe_load(sc.PRESET.read_text())
    assert preset["policy"]["orbit"]["lambda_"] == sc.PRESET_LAMBDA
    assert sc.orbit_flags("teacher") == ["--policy.orbit.mode=teacher"]
    assert sc.PRESET_LAMBDA == 1.0  # the shipped state model's (pretrained/orbit_wm_pusht_state)
    assert sc.orbit_flags("lambda_1") == ["--policy.orbit.mode=repaired"]
    assert sc.orbit_flags("lambda_16") == ["--policy.orbit.mode=repaired", "--policy.orbit.lambda_=16"]
    assert sc.orbit_flags("lambda_0") == ["--policy.orbit.mode=pooled", "--policy.orbit.lambda_=0"]
    for bad, message in [("lambda_x", "Unknown model 'lambda_x'"), ("orbit_mean", "needs a teacher")]:
        with pytest.raises(ValueError, match=message):
            sc.StateControlConfig(models=["teacher", bad]).validate()
    with pytest.raises(ValueError, match="got none"):
        sc.StateControlConfig(models=[]).validate()


@pytest.mark.slow
@pytest.mark.timeout(1500)  # a dozen CLI starts; about 160 s on 2 idle cores
def test_fixed_goal_headline_runs_end_to_end_and_resumes(tmp_path):
    out = tmp_path / "fixed_goal"
    budget = [
        f"--out={out}",
        "--episodes=2",
        "--steps=10",
        "--tail_steps=5",
        "--batch_size=32",
        "--models=[lambda_16]",
        "--policy=[predictor.hidden_dim=32,planner.control.rounds=1,planner.control.refine_rounds=1]",
        "--planner=[n_action_steps=3]",
        "--eval_episodes=2",
        "--eval_batch_size=2",
        "--eval_steps=10",
        "--goal25_episodes=4",
        "--goal25_pairs=2",
        "--pose_episodes=5",
        "--pose_steps=2",
        "--pose_batch_size=8",
    ]
    run_cli("lerobot-orbit-bench", "fixed_goal", *budget, timeout=1400)
    results = json.loads((out / "results.json").read_text())
    stages = list(results["stage_seconds"])
    assert stages[:4] == [
        "collect_pusht_ctrl_scripted",
        "collect_pusht_ctrl_pose",
        "merge_pusht_ctrl_mix",
        "collect_pusht_goal25_eval",
    ]
    assert {"train_lambda_16", "tail_lambda_16", "lerobot_eval_lambda_16_rel", "goal25_seed1"} <= set(stages)
    assert {"pretrain_pose", "camera_lambda_16", "lerobot_eval_lambda_16_pixels_rel"} <= set(stages)
    camera = json.loads((out / "camera" / "lambda_16" / "config.json").read_text())
    assert set(camera["input_features"]) == {"observation.image", "observation.state"}
    assert camera["encoder"]["name"] == "pose" and camera["encoder"]["refine"] is True
    recorded = json.loads((out / "stages.json").read_text())
    for stage in ("lerobot_eval_lambda_16_abs", "lerobot_eval_lambda_16_pixels_rel"):
        assert "--policy.planner.n_action_steps=3" in recorded[stage]["settings"]  # --planner reaches it
    assert not any("n_action_steps" in a for a in recorded["train_lambda_16"]["settings"])
    pixels = results["lerobot_eval"]["lambda_16_pixels"]["lambda_16_pixels_rel"]
    assert pixels["episodes"] == 2 and "delta_success_ci" in pixels["vs_lambda_16_rel"]
    merged = json.loads((out / "data" / "pusht_ctrl_mix" / "meta" / "info.json").read_text())
    assert merged["total_episodes"] == 4  # LeRobot's merge_datasets of both collections
    rel = results["lerobot_eval"]["lambda_16"]["lambda_16_rel"]
    assert rel["episodes"] == 2 and "delta_success_ci" in rel["vs_lambda_16_abs"]
    assert set(results["goal25"]["seed0"]["lambda_16"]) == {"abs", "rel"}
    assert "Paired rel - abs" in (out / "report.md").read_text()
    assert "Paired pixels - state, rel" in (out / "report.md").read_text()
    again = run_cli("lerobot-orbit-bench", "fixed_goal", *budget)  # resumes: every stage skipped
    assert again.stdout.count("skipped") == len(stages)
    changed = run_cli(
        "lerobot-orbit-bench", "fixed_goal", *budget[:2], "--steps=11", *budget[3:], check=False
    )
    assert changed.returncode != 0
    assert "train_lambda_16" in changed.stderr and "their own --out" in changed.stderr


def test_tdmpc_headline_passes_its_budget_to_the_right_stages(tmp_path, monkeypatch):
    """`lerobot-orbit-bench tdmpc`: the horizon and the hop decay reach both trainings, λ=16 only
    its own, the MPPI budget and env seeds reach stock lerobot-eval and TDMPCAgent's rows alike, and
    the report pairs each row with hold on those seeds. The CLIs are replaced by writers of their
    outputs (the real ones are tested in test_tdmpc*.py)."""
    from lerobot_orbit.bench import tdmpc_control as tc

    commands: dict[str, list[str]] = {}
    audit = {
        "model": {},
        "value": {
            **{
                k: 0.5
                for k in ("reward_mae", "reward_corr", "return_mean", "v_mean", "v_corr", "v_rank_corr")
            },
            **{k: 0.5 for k in ("frames", "v_mae", "q_mae", "q_corr")},
        },
        "scene": {
            **{k: [1.0] * 7 for k in ("agent_px", "block_px", "still_agent_px", "still_block_px")},
            "encoded_agent_px": 1.0,
            "encoded_block_px": 1.0,
        },
    }
    episodes = 3

    def fake_run(self, name, cmd, done):
        commands[name] = cmd
        done.parent.mkdir(parents=True, exist_ok=True)
        if name.startswith("audit"):
            done.write_text(json.dumps(audit))
        elif name.startswith("goal25"):
            done.write_text(
                json.dumps({"goal25": {"stock": {"abs": {"success": 0.0, "success_ci": [0, 0]}}}})
            )
        elif name.startswith("lerobot_eval"):
            metrics = {"successes": [False] * episodes, "max_rewards": [0.5] * episodes}
            done.write_text(json.dumps({"per_task": [{"metrics": metrics}]}))
        elif name.startswith("collect"):
            done.mkdir(parents=True, exist_ok=True)
        else:
            done.write_text("")
        self.record[name] = {"settings": cmd, "seconds": 0.0}

    rows_run = []

    def fake_row(ckpt, data_root, view, seeds, steps, planner):
        rows_run.append((ckpt, view))
        assert planner == {"samples": 16, "iterations": 2, "horizon": 3} and steps == 40
        reward = [0.2] * len(seeds) if ckpt is None else [0.9] * len(seeds)
        return {
            "successes": [False] * len(seeds),
            "max_reward": reward,
            "decision_ms": 1.0,
            "avg_block_moved_px": 0.0 if ckpt is None else 4.0,
        }

    monkeypatch.setattr(tc.Stages, "run", fake_run)
    monkeypatch.setattr(tc, "agent_row", fake_row)
    monkeypatch.setattr(tc, "ProcessPoolExecutor", _InlinePool)
    data = tmp_path / "mix"
    (data / "meta").mkdir(parents=True)
    (data / "meta" / "info.json").write_text("{}")
    cfg = tc.TDMPCControlConfig(
        out=str(tmp_path / "out"),
        data_root=str(data),
        steps=10,
        horizon=7,
        temporal_decay=0.8,
        mppi_samples=16,
        mppi_iterations=2,
        mppi_horizon=3,
        eval_episodes=episodes,
        eval_seed=5,
        eval_steps=40,
    )
    results = tc.run_tdmpc_control(cfg)
    for name in ("train_stock", "train_lambda_16"):
        assert (
            "--policy.horizon=7" in commands[name] and "--policy.temporal_decay_coeff=0.8" in commands[name]
        )
        assert f"--dataset.root={data}" in commands[name]
    assert "--orbit.lambda=16" in commands["train_lambda_16"]
    assert not any(a.startswith("--orbit") for a in commands["train_stock"])
    assert any(a.startswith("--reference_path=") for a in commands["audit_lambda_16"])
    assert {"--value=true", "--scene=true"} <= set(commands["audit_stock"])
    stock_eval_cmd = commands["lerobot_eval_stock"]
    assert {"--policy.n_gaussian_samples=16", "--policy.cem_iterations=2", "--seed=5"} <= set(stock_eval_cmd)
    assert "--policy.horizon=3" in stock_eval_cmd
    assert "--eval.n_episodes=3" in stock_eval_cmd
    rows = results["fixed_goal_mppi"]
    assert set(rows) == {
        "stock (lerobot-eval, abs)",
        "lambda_16 (lerobot-eval, abs)",
        "hold (TDMPCAgent)",
        "stock_abs (TDMPCAgent)",
        "stock_rel (TDMPCAgent)",
        "lambda_16_abs (TDMPCAgent)",
        "lambda_16_rel (TDMPCAgent)",
    }
    assert rows["stock (lerobot-eval, abs)"]["vs_hold"]["delta_max_reward"] == pytest.approx(0.3)
    assert rows["lambda_16_rel (TDMPCAgent)"]["vs_hold"]["delta_max_reward"] == pytest.approx(0.7)
    saved = json.loads((tmp_path / "out" / "stages.json").read_text())
    assert saved["mppi_agents"]["settings"]["seeds"] == [5, 6, 7]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "TD-MPC's MPPI on the fixed goal" in report and "block px (still)" in report
    assert "V rank corr in episode" in report and rows["stock_abs (TDMPCAgent)"]["block_moved_px"] == 4.0
    assert len(rows_run) == 5
    again = tc.run_tdmpc_control(cfg)  # a rerun resumes: the agents' rows are not played again
    assert len(rows_run) == 5 and again["fixed_goal_mppi"] == results["fixed_goal_mppi"]
    with pytest.raises(ValueError, match="--temporal_decay"):
        tc.TDMPCControlConfig(temporal_decay=0.0).validate()
    # the counterfactual-supervised model: λ=16's flags plus the simulator's replay, its own run
    cf = tc.run_tdmpc_control(replace(cfg, out=str(tmp_path / "cf"), models=["lambda_16_cf"]))
    flags = commands["train_lambda_16_cf"]
    assert {"--orbit.lambda=16", "--orbit.counterfactual=pusht", "--orbit.counterfactual_weight=16"} <= set(
        flags
    )
    assert f"--output_dir={tmp_path / 'cf' / 'train' / 'lambda_16_cf'}" in flags
    assert "lambda_16_cf_rel (TDMPCAgent)" in cf["fixed_goal_mppi"]
    with pytest.raises(ValueError, match="--models"):
        tc.TDMPCControlConfig(models=["lambda_16_counterfactual"]).validate()


class _InlinePool:
    """ProcessPoolExecutor's interface, run in this process."""

    def __init__(self, workers):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, fn, *args):
        from concurrent.futures import Future

        future = Future()
        future.set_result(fn(*args))
        return future
