"""core/console.py: library noise off in the CLIs at its source, the project's own output kept."""

import subprocess
import sys

import pytest

SCRIPT = """
import sys, logging
import av, av.logging, numpy as np
if sys.argv[1] == "quiet":
    from lerobot_orbit.core.console import quiet_cli_noise
    quiet_cli_noise()
av.logging.restore_default_callback()  # as LeRobot does after each encode
with av.open(sys.argv[2], "w", options={"movflags": "faststart"}) as out:
    stream = out.add_stream("mpeg4", 10)
    stream.width = stream.height = 32
    stream.pix_fmt = "yuv420p"
    frame = av.VideoFrame.from_ndarray(np.zeros((32, 32, 3), np.uint8), format="rgb24")
    for packet in [*stream.encode(frame), *stream.encode()]:
        out.mux(packet)
from transformers import ResNetConfig, ResNetModel
ResNetModel(ResNetConfig(hidden_sizes=[4], depths=[1], embedding_size=4)).save_pretrained(sys.argv[3])
ResNetModel.from_pretrained(sys.argv[3])
print("done")
"""


def run(mode: str, tmp_path) -> str:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, mode, str(tmp_path / f"{mode}.mp4"), str(tmp_path / mode)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip().endswith("done")
    return out.stderr


@pytest.mark.slow
def test_the_muxers_and_weight_loaders_lines_are_off_in_the_clis(tmp_path):
    loud, quiet = run("loud", tmp_path), run("quiet", tmp_path)
    assert "Starting second pass" in loud and "Loading weights" in loud  # what a CLI would print
    assert "Starting second pass" not in quiet and "Loading weights" not in quiet
    assert "Writing model shards" not in quiet


def spin_count(argv0: str, env: dict) -> str:
    code = f"import sys; sys.argv[0] = {argv0!r}; import lerobot_orbit, os"
    code += "; print(os.environ.get('GOMP_SPINCOUNT'))"
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout


def test_the_project_scripts_set_the_thread_policy_and_a_library_import_does_not():
    import os

    env = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    assert spin_count("/venv/bin/lerobot-orbit-train", env).strip() == "1000"
    assert spin_count("my_script.py", env).strip() == "None"  # a user's process is left as it is
    assert spin_count("/venv/bin/lerobot-orbit-train", {**env, "GOMP_SPINCOUNT": "5"}).strip() == "5"


DATASETS_BARS = """
import sys
from datasets import Dataset
from lerobot.utils.utils import SuppressProgressBars
if sys.argv[1] == "quiet":
    from lerobot_orbit.core.console import quiet_cli_noise
    quiet_cli_noise()
with SuppressProgressBars():  # LeRobot wraps its parquet writes in it, once an episode
    pass
Dataset.from_dict({"x": list(range(50))}).map(lambda r: r)
print("done")
"""


@pytest.mark.slow
def test_the_datasets_bars_stay_off_after_lerobot_turns_them_back_on():
    def stderr(mode):
        out = subprocess.run(
            [sys.executable, "-c", DATASETS_BARS, mode], capture_output=True, text=True, check=True
        )
        assert out.stdout.strip().endswith("done")
        return out.stderr

    assert "Map" in stderr("loud")
    quiet = stderr("quiet")
    assert "Map" not in quiet and "Cannot enable progress bars" not in quiet
