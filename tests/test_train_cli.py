"""lerobot-orbit-train and stock lerobot-train, run as a user would, with a tiny budget."""

import contextlib
import re
import signal
import socket
import subprocess

import psutil
import pytest
import torch
from conftest import BIN, REPO, cli_env, run_cli
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_pre_post_processors

from lerobot_orbit.datasets.reading import open_dataset
from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy

COMMON = [
    "--steps=120",
    "--batch_size=64",
    "--num_workers=0",
    "--log_freq=20",
    "--save_freq=120",
    "--policy.device=cpu",
    "--policy.predictor.hidden_dim=256",
    "--seed=0",
]


def losses(log: str) -> list[float]:
    return [float(x) for x in re.findall(r" loss:([0-9.]+)", log)]


def agreement(ckpt, root) -> float:
    policy = OrbitWMPolicy.from_pretrained(str(ckpt)).eval()
    ds = open_dataset("local/pusht_tiny", root)
    ds = open_dataset(
        "local/pusht_tiny", root, delta_timestamps=resolve_delta_timestamps(policy.config, ds.meta)
    )
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=256, shuffle=False)))
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=ds.meta.stats)
    b = pre(batch)
    z, _, valid = policy.training_latents(b)
    with torch.no_grad():
        pa = policy.predict(z[valid], b["action.abs"][valid], "abs")
        pr = policy.predict(z[valid], b["action.rel"][valid], "rel")
    return float(torch.nn.functional.cosine_similarity(pa, pr).mean())


@pytest.fixture(scope="module")
def trained(tiny_dataset, tmp_path_factory):
    out = {}
    for lam in ("0", "16"):
        d = tmp_path_factory.mktemp(f"train_l{lam}") / "run"
        mode = "pooled" if lam == "0" else "repaired"
        proc = run_cli(
            "lerobot-orbit-train",
            "--dataset.repo_id=local/pusht_tiny",
            f"--dataset.root={tiny_dataset}",
            f"--orbit.lambda={lam}",
            f"--orbit.mode={mode}",
            f"--output_dir={d}",
            *COMMON,
        )
        out[lam] = (d, proc.stdout + proc.stderr)
    return out


@pytest.mark.slow
def test_loss_falls_and_checkpoint_reloads(trained, tiny_dataset):
    for lam, (d, log) in trained.items():
        values = losses(log)
        assert len(values) >= 3, log[-2000:]
        assert values[-1] < values[0], (lam, values)
        ckpt = d / "checkpoints" / "last" / "pretrained_model"
        policy = OrbitWMPolicy.from_pretrained(str(ckpt))
        assert policy.config.orbit.lambda_ == float(lam)
        assert policy.config.push_to_hub is False


@pytest.mark.slow
def test_lambda_16_agrees_more_than_lambda_0(trained, tiny_dataset):
    ckpt = {lam: d / "checkpoints" / "last" / "pretrained_model" for lam, (d, _) in trained.items()}
    a0, a16 = agreement(ckpt["0"], tiny_dataset), agreement(ckpt["16"], tiny_dataset)
    assert a16 > a0, (a0, a16)
    assert a16 > 0.95


@pytest.mark.slow
def test_stock_lerobot_train_discovers_the_plugin(tiny_dataset, tmp_path):
    proc = run_cli(
        "lerobot-train",
        "--policy.type=orbit_wm",
        "--policy.orbit.lambda_=4",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        "--dataset.video_backend=pyav",
        f"--output_dir={tmp_path / 'run'}",
        "--steps=3",
        "--batch_size=16",
        "--num_workers=0",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--save_freq=3",
    )
    assert "End of training" in proc.stdout + proc.stderr
    assert (tmp_path / "run" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch_or_dump_stacks(args: list[str], timeout: int) -> str:
    """`accelerate launch ...`; past `timeout` the launcher and its ranks (torchrun starts each in a
    session of its own) get SIGABRT, which faulthandler turns into each one's Python stacks, and
    the test fails with them."""
    env = {**cli_env(), "PYTHONFAULTHANDLER": "1"}
    proc = subprocess.Popen(
        [str(BIN / "accelerate"), "launch", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=REPO,
    )
    try:
        log, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        launcher = psutil.Process(proc.pid)
        for p in [*launcher.children(recursive=True), launcher]:  # one at a time: stacks unmixed
            with contextlib.suppress(psutil.NoSuchProcess):
                p.send_signal(signal.SIGABRT)
                if psutil.wait_procs([p], timeout=10)[1]:
                    p.kill()
        log, _ = proc.communicate()
        pytest.fail(f"accelerate launch hung for {timeout} s; the stacks of its processes:\n{log[-20000:]}")
    assert proc.returncode == 0, log[-5000:]
    return log


@pytest.mark.slow
def test_accelerate_launch_trains_with_two_cpu_processes(tiny_dataset, tmp_path):
    """LeRobot's multi-process path: two gloo ranks on CPU, one checkpoint that reloads."""
    run = tmp_path / "run"
    log = launch_or_dump_stacks(
        [
            "--multi_gpu",
            "--num_processes=2",
            "--num_machines=1",
            # accelerate's default rendezvous port (29500) is shared by every launch on the machine
            f"--main_process_port={free_port()}",
            "--mixed_precision=no",
            "--dynamo_backend=no",
            "-m",
            "lerobot_orbit.cli.train",
            "--dataset.repo_id=local/pusht_tiny",
            f"--dataset.root={tiny_dataset}",
            f"--output_dir={run}",
            "--steps=30",
            "--batch_size=32",
            "--num_workers=0",
            "--log_freq=10",
            "--save_freq=30",
            "--policy.device=cpu",
            "--policy.predictor.hidden_dim=128",
            "--seed=0",
        ],
        timeout=300,
    )
    assert "Effective batch size: 32 x 2 = 64" in log, log[-3000:]
    values = losses(log)
    assert len(values) == 3 and values[-1] < values[0], values
    policy = OrbitWMPolicy.from_pretrained(str(run / "checkpoints" / "last" / "pretrained_model"))
    assert policy.config.orbit.lambda_ == 16.0


def test_end_training_keeps_a_multi_process_group_to_the_exit(tmp_path):
    """A multi-process run's group outlives `train()` (its destructor can deadlock on the GIL with
    a gloo worker, see `keep_process_group_to_exit`); a one-process run is left as it was."""
    import types

    import torch.distributed as dist
    from accelerate import Accelerator

    from lerobot_orbit.cli import train as cli

    cli.keep_process_group_to_exit()
    cli.keep_process_group_to_exit()  # installed once
    assert Accelerator.end_training._keeps_group
    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    group = dist.distributed_c10d._get_default_group()
    destroyed = []
    state = types.SimpleNamespace(destroy_process_group=lambda: destroyed.append(True))
    try:
        Accelerator.end_training(types.SimpleNamespace(num_processes=1, trackers=[], state=state))
        assert cli._KEPT_GROUP == [] and destroyed == [True]
        cli.leave_multi_process_run()  # nothing kept: returns
        Accelerator.end_training(types.SimpleNamespace(num_processes=2, trackers=[], state=state))
        assert cli._KEPT_GROUP == [group] and destroyed == [True, True]
    finally:
        cli._KEPT_GROUP.clear()
        dist.destroy_process_group()


@pytest.mark.parametrize(
    "flag,message",
    [
        ("--orbit.lambda=-1", "--orbit.lambda must be a number >= 0, got -1.0"),
        ("--orbit.lambda=abc", "--orbit.lambda: Couldn't parse 'abc' into a float"),
        ("--orbit.views=[abs,delta]", "Unknown view(s) ['delta'] in --orbit.views"),
        ("--orbit.mode=median", "Unknown --orbit.mode='median'"),
        ("--orbit.mode=orbit_mean", "--orbit.mode=orbit_mean needs --orbit.teacher_path"),
    ],
)
@pytest.mark.slow
def test_invalid_orbit_flags_fail_before_work(tiny_dataset, tmp_path, flag, message):
    proc = run_cli(
        "lerobot-orbit-train",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        flag,
        f"--output_dir={tmp_path / 'run'}",
        check=False,
        timeout=60,
    )
    assert proc.returncode != 0
    assert message in proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_missing_dataset_root_names_the_path(tmp_path):
    missing = tmp_path / "nowhere"
    proc = run_cli(
        "lerobot-orbit-train",
        "--dataset.repo_id=local/x",
        f"--dataset.root={missing}",
        check=False,
        timeout=60,
    )
    assert proc.returncode != 0 and f"--dataset.root={missing}" in proc.stderr
