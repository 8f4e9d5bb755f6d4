"""ablate -> audit -> plan-eval -> lerobot-eval on the tiny dataset, as subprocesses with tiny budgets."""

import json

import pytest
from conftest import REPO, run_cli, run_lerobot_eval

TINY = [f"--config_path={REPO / 'configs' / 'ablate_test.yaml'}"]  # the tiny test budget


@pytest.fixture(scope="module")
def ablated(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("ablate")
    cache = tmp_path_factory.mktemp("cache")
    args = [
        f"--dataset.root={tiny_dataset}",
        "--dataset.repo_id=local/pusht_tiny",
        f"--cache_dir={cache}",
        *TINY,
    ]
    run_cli("lerobot-orbit-ablate", *args, f"--output_dir={out / 'a'}", "--wandb.enable=true")
    # the second in a fresh process: the comparison also covers what a fork shares (hash seed)
    run_cli("lerobot-orbit-ablate", *args, f"--output_dir={out / 'b'}", "--sweeps=[]", fresh=True)
    return out, cache


def load(path):
    return json.loads(path.read_text())


@pytest.mark.slow
def test_results_json_shape_and_report(ablated):
    out, _ = ablated
    res = load(out / "a" / "results.json")
    for model in ("teacher", "orbit_mean", "lambda_0", "lambda_1", "lambda_4", "lambda_16"):
        m = res["models"][model]
        for metric in (
            "rank_canon",
            "rank_heldout",
            "collapse",
            "r10_canon",
            "r10_heldout",
            "cos_mean",
            "cos_worst",
            "select_canon",
            "select_heldout",
        ):
            assert set(m[metric]) == {"mean", "std"}, (model, metric)
        assert len(m["rollout"]["mean"]["mean"]) == 1
    assert res["seeds"] == [0, 1] and "device" in res and "torch" in res["versions"]
    assert res["certificate"]["abs_rel"]["verdict"] == "bijective"
    # every grid cell's training time, and the median / slowest a stall would show in
    times = [t for per_seed in res["cell_s"].values() for t in per_seed]
    assert set(res["cell_s"]) == set(res["models"]) and all(len(v) == 2 for v in res["cell_s"].values())
    assert all(t > 0 for t in times) and res["cells"]["cells"] == len(times)
    assert res["cells"]["slowest_s"] == max(times) and res["cells"]["slowest_over_median"] >= 1
    assert res["certificate"]["abs_rel"]["r2_joint"] > 0.99 > res["certificate"]["abs_rel"]["r2_action_only"]
    assert res["certificate"]["window_mean"]["verdict"] == "rejected"
    report = (out / "a" / "report.md").read_text()
    assert "keypoint" in report and "| Teacher |" in report
    for fig in res["figures"]:
        assert (out / "a" / fig).stat().st_size > 1000
    assert list((out / "a" / "wandb").glob("offline-run-*"))


def assert_same_results(a, b, path: str = "") -> None:
    """The same structure, ranks and counts exactly; floats to float32 round-off. Two processes
    need not agree in the last bits: the BLAS kernels may take another code path with another
    memory alignment (seen once: a cosine off by 2e-7, every rank identical)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            assert_same_results(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_results(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-5, abs=1e-6), path
    else:
        assert a == b, path


@pytest.mark.slow
def test_same_seed_gives_identical_results(ablated):
    out, _ = ablated
    a, b = load(out / "a" / "results.json"), load(out / "b" / "results.json")
    assert_same_results(a["per_seed"], b["per_seed"])
    seed0, seed1 = a["per_seed"]["teacher"]
    assert seed0 != seed1  # different seeds, different splits


@pytest.mark.slow
def test_audit_a_checkpoint_against_the_teacher(ablated, tiny_dataset, tmp_path):
    out, cache = ablated
    ck = out / "a" / "checkpoints"
    run_cli(
        "lerobot-orbit-audit",
        f"--policy_path={ck / 'lambda_16'}",
        f"--reference_path={ck / 'teacher'}",
        f"--dataset.root={tiny_dataset}",
        "--dataset.repo_id=local/pusht_tiny",
        f"--cache_dir={cache}",
        f"--output_dir={tmp_path}",
        "--n_test=64",
        "--rollout_hops=1",
        "--episodes=all",
    )
    res = load(tmp_path / "results.json")
    mb = res["make_break"]["model"]
    # The repaired model disperses less across views than the teacher, with the interval to show it.
    assert mb["delta_dispersion_ci"][1] < 0, mb
    expected = "MAKE" if mb["delta_metric_ci"][0] >= -mb["epsilon"] else "BREAK"
    assert mb["verdict"] == expected, mb
    assert res["models"]["model"]["cos_mean"]["mean"] > 0.9, res["models"]["model"]
    report = (tmp_path / "report.md").read_text()
    assert "## Orbit dispersion of the audited model" in report and "## Make/break" in report


@pytest.mark.slow
def test_audit_refuses_another_policy_type(tmp_path, tiny_dataset):
    (tmp_path / "config.json").write_text(json.dumps({"type": "act"}))
    proc = run_cli(
        "lerobot-orbit-audit",
        f"--policy_path={tmp_path}",
        f"--dataset.root={tiny_dataset}",
        check=False,
        timeout=120,
    )
    assert proc.returncode != 0 and "'act' policy" in proc.stderr


@pytest.mark.slow
def test_plan_eval_smoke_and_determinism(ablated, tiny_dataset, tmp_path):
    out, _ = ablated
    ck = out / "a" / "checkpoints"
    args = [
        f"--checkpoints.teacher={ck / 'teacher'}",
        f"--checkpoints.lambda_16={ck / 'lambda_16'}",
        f"--dataset.root={tiny_dataset}",
        "--dataset.repo_id=local/pusht_tiny",
        "--episodes=2",
        "--max_steps=20",
        "--goal_budget=10",
    ]
    run_cli("lerobot-orbit-plan-eval", *args, f"--output_dir={tmp_path / 'x'}", "--videos=1")
    run_cli("lerobot-orbit-plan-eval", *args, f"--output_dir={tmp_path / 'y'}", fresh=True)
    x, y = load(tmp_path / "x" / "results.json"), load(tmp_path / "y" / "results.json")
    for protocol in ("fixed_goal", "goal25"):
        for model in ("teacher", "lambda_16"):
            for notation in ("abs", "rel"):
                row = x[protocol][model][notation]
                assert {"success", "success_ci", "decision_ms", "episodes"} <= set(row)
                assert row["decision_ms"] > 0
    assert x["goal25"]["replay"]["abs"]["episodes"] == 2 and "random" in x["fixed_goal"]
    assert x["goal25"]["hold"]["abs"]["episodes"] == 2 and "hold" in x["fixed_goal"]

    def strip(r):  # decision times differ run to run; outcomes, to the bit, must not
        return {
            p: {
                m: {n: {k: v for k, v in row.items() if k != "decision_ms"} for n, row in d.items()}
                for m, d in r[p].items()
            }
            for p in ("fixed_goal", "goal25")
        }

    assert strip(x) == strip(y)  # same seed: the same actions (hashed per episode), the same outcome
    assert all("actions_sha256" in e for e in x["fixed_goal"]["lambda_16"]["rel"]["per_episode"])
    assert list((tmp_path / "x" / "videos").glob("*.gif"))


@pytest.mark.slow
def test_stock_lerobot_eval_runs_the_planner(ablated, tmp_path):
    out, _ = ablated
    info = run_lerobot_eval(out / "a" / "checkpoints" / "lambda_16", tmp_path, steps=20)
    assert 0.0 <= info["avg_max_reward"] <= 1.0 and info["pc_success"] in (0.0, 100.0)
