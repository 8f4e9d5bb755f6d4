"""Shared fixtures: a tiny PushT LeRobot dataset made by the project's own collector."""

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
logging.getLogger("lerobot").setLevel(logging.WARNING)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """8 scripted episodes of 100-120 steps, images stored as PNG (fast to decode in tests)."""
    from lerobot_orbit.envs.pusht.collect import collect

    root = tmp_path_factory.mktemp("data") / "pusht_tiny"
    collect("local/pusht_tiny", root, num_episodes=8, seed=0, min_steps=100, max_steps=120, use_videos=False)
    return root


def run_cli(name: str, *args: str, timeout: int = 600, check: bool = True) -> subprocess.CompletedProcess:
    """Run an installed console script as a user would, returning the finished process."""
    env = {**os.environ, "WANDB_MODE": "offline", "HF_HUB_OFFLINE": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run(
        [str(BIN / name), *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=REPO
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"{name} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
        )
    return proc
