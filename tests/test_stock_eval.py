"""bench/stock_eval.py: per-episode figures read from lerobot-eval's eval_info.json."""

import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_orbit.bench.stock_eval import load_run, paired, report, summarise, table
from lerobot_orbit.core.errors import OrbitInputError


def eval_info(path: Path, tasks: list[tuple[list[bool], list[float]]]) -> Path:
    per_task = [
        {"task_group": "pusht", "task_id": i, "metrics": {"successes": s, "max_rewards": r}}
        for i, (s, r) in enumerate(tasks)
    ]
    path.write_text(json.dumps({"per_task": per_task}))
    return path


def test_runs_are_read_whole_and_paired_episode_by_episode(tmp_path):
    a = load_run(eval_info(tmp_path / "a.json", [([True, False], [1.0, 0.5]), ([False], [0.2])]))
    b = load_run(eval_info(tmp_path / "b.json", [([True, True, False], [1.0, 1.0, 0.9])]))
    np.testing.assert_array_equal(a["success"], [1.0, 0.0, 0.0])  # every task's episodes, in order
    summary = summarise(b)
    assert summary["episodes"] == 3 and summary["success"] == pytest.approx(2 / 3)
    assert summary["share_max_reward_0.9"] == pytest.approx(1.0)
    lo, hi = summary["success_ci"]
    assert 0.0 <= lo <= 2 / 3 <= hi <= 1.0
    d = paired(b, a)
    assert d["delta_success"] == pytest.approx(1 / 3)
    assert d["delta_max_reward"] == pytest.approx((0.0 + 0.5 + 0.7) / 3)
    assert (d["success_both"], d["success_only_this"], d["success_only_baseline"]) == (1, 1, 0)


def test_bad_runs_are_refused_with_what_to_pass(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"overall": {"pc_success": 50.0}}))
    with pytest.raises(OrbitInputError, match="eval_info.json"):
        load_run(bad)
    with pytest.raises(OrbitInputError, match="no such file"):
        load_run(tmp_path / "missing" / "eval_info.json")
    with pytest.raises(OrbitInputError, match="no such file"):  # a folder that holds no run
        load_run(tmp_path)


def test_a_shorter_run_pairs_with_the_longer_ones_first_episodes(tmp_path):
    """Two runs of one --seed play the same episodes first: 1 episode against 2 pairs episode 0."""
    a = load_run(eval_info(tmp_path / "a.json", [([True], [1.0])]))
    b = load_run(eval_info(tmp_path / "b.json", [([False, True], [0.4, 1.0])]))
    d = paired(a, b)
    assert d["episodes"] == 1 and d["delta_success"] == 1.0 and d["delta_max_reward"] == pytest.approx(0.6)


def test_a_run_is_read_from_its_output_dir_too(tmp_path):
    run = tmp_path / "eval_abs"
    run.mkdir()
    eval_info(run / "eval_info.json", [([True, False], [1.0, 0.3])])
    from_dir = load_run(run)
    np.testing.assert_array_equal(from_dir["success"], [1.0, 0.0])
    np.testing.assert_array_equal(from_dir["max_reward"], load_run(run / "eval_info.json")["max_reward"])


def test_report_pairs_every_run_with_the_baseline_and_tables_them(tmp_path):
    a = load_run(eval_info(tmp_path / "a.json", [([True, False], [1.0, 0.5])]))
    b = load_run(eval_info(tmp_path / "b.json", [([True, True], [1.0, 1.0])]))
    figures = report({"abs": a, "rel": b}, "abs")
    assert "vs_abs" not in figures["abs"] and figures["rel"]["vs_abs"]["delta_success"] == pytest.approx(0.5)
    assert "| rel | 100.0% |" in table(figures) and "| abs | 50.0% |" in table(figures)
    with pytest.raises(OrbitInputError, match="baseline 'mid'"):
        report({"abs": a}, "mid")
