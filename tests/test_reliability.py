"""Bad input gives a clear error naming the problem; interruption never corrupts what was written."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import BIN, REPO, run_cli
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_orbit.audit.experiments import load_protocol_data
from lerobot_orbit.audit.protocol import build_pairs
from lerobot_orbit.envs.pusht.collect import FEATURES
from lerobot_orbit.latents.cache import LatentCache, load_cache
from lerobot_orbit.models.predictor import PredictorConfig
from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy


def write_dataset(
    root: Path, episodes: list[int], nan_at: int | None = None, with_state: bool = True
) -> Path:
    feats = {k: v for k, v in FEATURES.items() if k != "observation.image"}
    if not with_state:
        feats.pop("observation.state")
    ds = LeRobotDataset.create("local/bad", fps=10, features=feats, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    i = 0
    for length in episodes:
        for t in range(length):
            frame = {
                "observation.environment_state": rng.uniform(0, 512, 16).astype(np.float32),
                "action": rng.uniform(0, 512, 2).astype(np.float32),
                "next.reward": np.zeros(1, np.float32),
                "next.success": np.zeros(1, bool),
                "next.done": np.array([t == length - 1]),
                "task": "push",
            }
            if with_state:
                frame["observation.state"] = rng.uniform(0, 512, 2).astype(np.float32)
            if nan_at == i:
                frame["action"][0] = np.nan
            ds.add_frame(frame)
            i += 1
        ds.save_episode()
    ds.finalize()
    return root


@pytest.fixture(scope="module")
def bad_datasets(tmp_path_factory):
    base = tmp_path_factory.mktemp("bad")
    return {
        "nan": write_dataset(base / "nan", [60, 60], nan_at=70),
        "no_state": write_dataset(base / "no_state", [60], with_state=False),
        "short": write_dataset(base / "short", [30, 30, 90]),
    }


@pytest.mark.parametrize(
    "case,args,message",
    [
        ("nan", ["lerobot-orbit-ablate", "--budget.n_train=10", "--budget.n_test=32"], "contains NaN or inf"),
        ("no_state", ["lerobot-orbit-train", "--steps=1"], "needs 'observation.state'"),
        ("short", ["lerobot-orbit-ablate", "--budget.n_train=10", "--budget.n_test=32"], "not enough pairs"),
        ("short", ["lerobot-orbit-encode", "--encoder.name=pixels"], "Unknown encoder 'pixels'"),
        (
            "short",
            [
                "lerobot-orbit-train",
                "--steps=1",
                "--policy.encoder.name=ijepa",
                "--policy.encoder.camera_key=observation.imag",
            ],
            "error: camera 'observation.imag' is not an image feature",
        ),
    ],
)
@pytest.mark.slow
def test_bad_dataset_input_is_named(bad_datasets, tmp_path, case, args, message):
    root = bad_datasets[case]
    out = [] if args[0] == "lerobot-orbit-encode" else ["--output_dir=" + str(tmp_path / "out")]
    extra = (
        [f"--cache_dir={tmp_path / 'cache'}"]
        if args[0] != "lerobot-orbit-train"
        else ["--num_workers=0", "--policy.device=cpu", "--batch_size=4"]
    )
    proc = run_cli(
        args[0],
        "--dataset.repo_id=local/bad",
        f"--dataset.root={root}",
        *args[1:],
        *out,
        *extra,
        check=False,
        timeout=300,
    )
    assert proc.returncode != 0
    assert message in proc.stderr + proc.stdout, (proc.stdout[-2000:], proc.stderr[-3000:])
    assert proc.stderr.strip().splitlines()[-1].startswith("error: ")  # a message, not a crash


def test_short_episodes_are_skipped_with_a_count(caplog):
    episode = np.array([0] * 30 + [1] * 90)
    last = np.array([29] * 30 + [119] * 90)
    pairs, _ = build_pairs(
        torch.zeros(120, 3), torch.zeros(120, 2), torch.zeros(120, 2), episode, last, 40, [0, 39]
    )
    assert set(pairs.episode.tolist()) == {1} and len(pairs) == 50
    cache = LatentCache.in_memory(
        torch.zeros(120, 3), torch.as_tensor(episode), torch.arange(120), torch.as_tensor(last)
    )

    class Fake:
        hf_dataset = None

    import lerobot_orbit.audit.experiments as ab

    original = ab.read_columns
    ab.read_columns = lambda ds, keys: {
        "action": np.zeros((120, 2), np.float32),
        "observation.state": np.zeros((120, 2), np.float32),
    }
    try:
        with caplog.at_level("WARNING"):
            load_protocol_data(Fake(), cache, 40, [0, 39], 1)
    finally:
        ab.read_columns = original
    assert "1 episode(s) are not longer than Delta" in caplog.text


def test_last_checkpoint_link_moves_in_one_rename(tmp_path, monkeypatch):
    from lerobot_orbit.integration import update_last_checkpoint

    for step in ("000005", "000010"):
        (tmp_path / step).mkdir()
    update_last_checkpoint(tmp_path / "000005")
    assert (tmp_path / "last").resolve().name == "000005"

    def killed(*args):  # the process dies where LeRobot's own version has no link at all
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        update_last_checkpoint(tmp_path / "000010")
    assert (tmp_path / "last").resolve().name == "000005"
    monkeypatch.undo()
    update_last_checkpoint(tmp_path / "000010")  # a leftover temporary link is replaced
    assert (tmp_path / "last").resolve().name == "000010"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000005", "000010", "last"]


def test_lerobot_train_loop_uses_the_atomic_last_link():
    import lerobot.scripts.lerobot_train as lerobot_train

    from lerobot_orbit.integration import install_atomic_last_link, update_last_checkpoint

    install_atomic_last_link()
    assert lerobot_train.update_last_checkpoint is update_last_checkpoint


@pytest.mark.slow
def test_killed_training_keeps_last_checkpoint_and_resumes(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    cmd = [
        str(BIN / "lerobot-orbit-train"),
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        "--steps=100000",
        "--save_freq=5",
        "--batch_size=8",
        "--num_workers=0",
        "--policy.device=cpu",
        "--policy.predictor.hidden_dim=32",
        f"--output_dir={out}",
        "--log_freq=5",
    ]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None and not (out / "checkpoints" / "000015").exists():
        time.sleep(0.5)
    assert proc.poll() is None, f"training ended on its own (exit {proc.returncode}) before step 15"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    link = out / "checkpoints" / "last"
    assert link.is_symlink(), f"no checkpoints/last after the kill: {sorted(os.listdir(link.parent))}"
    last = link.resolve()
    step = int(last.name)
    assert step >= 10
    OrbitWMPolicy.from_pretrained(str(last / "pretrained_model"))  # intact
    run_cli(
        "lerobot-orbit-train",
        f"--config_path={last / 'pretrained_model' / 'train_config.json'}",
        "--resume=true",
        f"--steps={step + 5}",
        timeout=300,
    )
    assert int((out / "checkpoints" / "last").resolve().name) == step + 5


@pytest.mark.slow
def test_killed_cache_build_is_detected_and_rebuilt(tmp_path):
    script = textwrap.dedent(f"""
        import time, numpy as np
        from lerobot_orbit.latents.cache import get_or_build
        def build():
            time.sleep(60)
            return np.zeros((4, 2), np.float32), {{}}
        get_or_build({str(tmp_path)!r}, {{"k": 1}}, build)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    time.sleep(4)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    from lerobot_orbit.latents.cache import fingerprint_key, get_or_build

    folder = tmp_path / fingerprint_key({"k": 1})
    with pytest.raises(ValueError, match="not a finished latent cache"):
        load_cache(folder)

    def build():
        return np.ones((4, 2), np.float32), {
            "episode_index": np.zeros(4, np.int64),
            "frame_index": np.arange(4),
            "episode_last": np.full(4, 3),
        }

    cache, hit = get_or_build(tmp_path, {"k": 1}, build)  # the lock of the dead process was released
    assert not hit and float(cache.latents.sum()) == 8.0


@pytest.fixture(scope="module")
def orbit_checkpoint(tiny_dataset, tmp_path_factory) -> Path:
    from lerobot.policies.factory import make_policy

    from lerobot_orbit.datasets.reading import open_dataset
    from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig

    path = tmp_path_factory.mktemp("ckpt") / "orbit"
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    make_policy(
        OrbitWMConfig(device="cpu", predictor=PredictorConfig(hidden_dim=32)), ds_meta=ds.meta
    ).save_pretrained(path)
    return path


@pytest.mark.parametrize(
    "flags,message",
    [
        (["--notations=[abs,delta]"], "Unknown view(s) ['delta'] in --notations"),
        (["--planner.select.sampler=grid"], "Unknown planner sampler 'grid'"),
        (["--episodes=0"], "--episodes must be >= 1, got 0"),
        (["--protocols=[goal50]"], "unknown --protocols ['goal50']"),
        (["--checkpoints.teacher=NOWHERE"], "no checkpoint at --checkpoints.teacher=NOWHERE"),
        (["--checkpoints.teacher=ACT"], "--checkpoints.teacher=ACT is a 'act' policy"),
        (
            ["--planner.num_candidates=3", "--planner.select.cem_elites=4"],
            "1 <= cem_elites <= num_candidates",
        ),
        (["--planner.bogus=1"], "--planner.bogus: no such planner field"),
        (["--protocols=[goal25]", "--dataset.root=NOWHERE"], "--dataset.root=NOWHERE"),
    ],
)
def test_plan_eval_bad_flags_fail_before_any_episode(orbit_checkpoint, tmp_path, flags, message):
    from lerobot_orbit.cli import plan_eval

    act = tmp_path / "act"
    act.mkdir()
    (act / "config.json").write_text('{"type": "act"}')
    paths = {"NOWHERE": str(tmp_path / "nowhere"), "ACT": str(act)}

    def fill(text: str) -> str:
        for key, value in paths.items():
            text = text.replace(key, value)
        return text

    out = tmp_path / "out"
    argv = [f"--checkpoints.lambda_16={orbit_checkpoint}", "--episodes=1", *map(fill, flags)]
    with pytest.raises(SystemExit) as err:
        plan_eval.main([*argv, f"--output_dir={out}"])
    assert fill(message) in str(err.value)
    assert not out.exists()
