"""Shared fixtures: a tiny PushT LeRobot dataset made by the project's own collector; the order
the suite's files are handed to pytest-xdist's workers in."""

import atexit
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

# Under pytest-xdist (`make test`) every worker's torch, and every CLI a test starts, gets an
# equal share of the cores: two workers of two threads each on two cores would oversubscribe
# them. Set before anything imports torch; a value the user set wins.
if os.environ.get("PYTEST_XDIST_WORKER_COUNT"):
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    share = max(1, cores // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    os.environ.setdefault("OMP_NUM_THREADS", str(share))
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
logging.getLogger("lerobot").setLevel(logging.WARNING)

# The seconds each test file took in a full run (`make test-durations` rewrites it). `make test`
# hands files to the workers longest first (`--no-loadscope-reorder` keeps this order), so a long
# file does not start last and leave one worker running it alone; a file not listed yet goes first.
DURATIONS = Path(__file__).with_name("durations.json")


def pytest_addoption(parser):
    parser.addoption(
        "--record-durations",
        action="store_true",
        help=f"write each test file's seconds (setup, call, teardown) to {DURATIONS.name}",
    )


def file_of(nodeid: str) -> str:
    return nodeid.split("::")[0]


def pytest_collection_modifyitems(config, items):
    """Longest file first, each file's tests in their own order (every worker sorts alike)."""
    seconds = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
    unknown = max(seconds.values(), default=0.0) + 1.0
    first_seen: dict[str, int] = {}
    for i, item in enumerate(items):
        first_seen.setdefault(file_of(item.nodeid), i)
    items.sort(key=lambda it: (-seconds.get(file_of(it.nodeid), unknown), first_seen[file_of(it.nodeid)]))


_file_seconds: dict[str, float] = {}


def pytest_runtest_logreport(report):
    name = file_of(report.nodeid)
    _file_seconds[name] = _file_seconds.get(name, 0.0) + report.duration


def pytest_sessionfinish(session, exitstatus):
    """With --record-durations, on the controller (or a run without workers): merge this run's
    file seconds into DURATIONS, atomically."""
    from lerobot_orbit.core.io import atomic_write_json

    if not session.config.getoption("record_durations") or hasattr(session.config, "workerinput"):
        return
    if exitstatus != 0:
        print(f"\n{DURATIONS.name} not written: the run failed")
        return
    old = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
    merged = {**old, **{f: round(s, 1) for f, s in _file_seconds.items()}}
    longest_first = dict(sorted(merged.items(), key=lambda kv: -kv[1]))
    atomic_write_json(DURATIONS, longest_first, indent=1, sort_keys=False)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """8 scripted episodes of 100-120 steps, images stored as PNG (fast to decode in tests)."""
    from lerobot_orbit.envs.pusht.collect import collect

    root = tmp_path_factory.mktemp("data") / "pusht_tiny"
    collect("local/pusht_tiny", root, num_episodes=8, seed=0, min_steps=100, max_steps=120, use_videos=False)
    return root


@pytest.fixture(autouse=True)
def autograd_left_on():
    """A test (or a CLI's `main` it calls in-process) must not leave autograd off for the tests
    that run after it on the same worker."""
    yield
    torch = sys.modules.get("torch")
    if torch is not None and not torch.is_grad_enabled():
        torch.set_grad_enabled(True)
        pytest.fail("this test left autograd disabled for the tests after it (torch.set_grad_enabled)")


def save_tiny_resnet(out: Path) -> Path:
    """A randomly initialised two-stage ResNet (8, 16 channels; a 32-d spatial-softmax latent)
    saved in `out` as lerobot-orbit-pretrain saves an encoder."""
    import json

    import torch
    from transformers import ResNetModel

    from lerobot_orbit.latents.encoders import ENCODER_SETTINGS
    from lerobot_orbit.latents.pretrain import resnet_config

    torch.manual_seed(0)
    ResNetModel(resnet_config((8, 16))).save_pretrained(out)
    settings = {"camera_key": "observation.image", "image_size": 96, "pooling": "spatial_softmax"}
    (out / ENCODER_SETTINGS).write_text(json.dumps(settings))
    return out


_warm: list = []  # this worker's warm CLI server (tests/warm_cli.py), started on first use
atexit.register(lambda: [server.close() for server in _warm])


def cli_env() -> dict[str, str]:
    """The environment a CLI started by a test runs in: offline, unbuffered."""
    return {**os.environ, "WANDB_MODE": "offline", "HF_HUB_OFFLINE": "1", "PYTHONUNBUFFERED": "1"}


def run_cli(
    name: str, *args: str, timeout: int = 600, check: bool = True, fresh: bool = False
) -> subprocess.CompletedProcess:
    """Run an installed console script as a user would, returning the finished process: forked
    from this worker's warm interpreter (tests/warm_cli.py says what that keeps and what not), or
    with `fresh` (and under ORBIT_TEST_WARM_CLI=0) as a plain subprocess."""
    env = cli_env()
    if not fresh and os.environ.get("ORBIT_TEST_WARM_CLI", "1") != "0":
        from warm_cli import WarmCLI

        if not (_warm and _warm[0].serves(env)):  # none yet, or started with another environment
            if _warm:
                _warm.pop().close()
            _warm.append(WarmCLI(sys.executable, REPO, env))
        return _checked(name, _warm[0].run(BIN / name, list(args), env, timeout), check)
    proc = subprocess.run(
        [str(BIN / name), *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=REPO
    )
    return _checked(name, proc, check)


def _checked(name: str, proc: subprocess.CompletedProcess, check: bool) -> subprocess.CompletedProcess:
    if check and proc.returncode != 0:
        raise AssertionError(
            f"{name} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
        )
    return proc


def run_lerobot_eval(
    ckpt: Path,
    out: Path,
    steps: int,
    episodes: int = 1,
    obs_type: str = "environment_state_agent_pos",
    *extra: str,
    fresh: bool = False,
) -> dict:
    """Stock `lerobot-eval` on gym-pusht with a checkpoint, as a user runs it (synchronous vector
    env: LeRobot 0.6.1's async envs cannot start gym_pusht); returns eval_info.json's `overall`."""
    import json

    proc = run_cli(
        "lerobot-eval",
        f"--policy.path={ckpt}",
        "--env.type=pusht",
        f"--env.obs_type={obs_type}",
        f"--eval.n_episodes={episodes}",
        f"--eval.batch_size={episodes}",  # batched: every row of the vector env planned at once
        "--eval.use_async_envs=false",
        "--policy.device=cpu",
        f"--env.episode_length={steps}",
        f"--output_dir={out}",
        *extra,
        fresh=fresh,
    )
    info = json.loads(next(Path(out).rglob("eval_info.json")).read_text())["overall"]
    assert info["n_episodes"] == episodes, proc.stdout[-2000:]
    return info
