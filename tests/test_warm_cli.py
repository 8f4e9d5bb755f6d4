"""The suite's warm CLI starter (tests/warm_cli.py) behaves as a plain subprocess does."""

import os
import subprocess

import pytest
from conftest import _warm, run_cli

pytestmark = pytest.mark.skipif(
    os.environ.get("ORBIT_TEST_WARM_CLI", "1") == "0", reason="ORBIT_TEST_WARM_CLI=0: every CLI runs cold"
)


@pytest.mark.slow
def test_a_forked_cli_answers_as_a_fresh_process_does(tmp_path):
    existing = tmp_path / "exists"
    existing.mkdir()
    args = [f"--root={existing}", "--num_episodes=1"]  # refused: the folder exists
    warm = run_cli("lerobot-orbit-collect", *args, check=False)
    fresh = run_cli("lerobot-orbit-collect", *args, check=False, fresh=True)
    assert warm.returncode == fresh.returncode != 0
    assert warm.stderr.strip().splitlines()[-1] == fresh.stderr.strip().splitlines()[-1]
    assert str(existing) in warm.stderr.strip().splitlines()[-1]
    # argv[0] is the console script's own path, as the usage line shows
    assert run_cli("lerobot-orbit-collect", "--help").stdout.startswith("usage: lerobot-orbit-collect ")


@pytest.mark.slow
def test_another_environment_gets_a_server_started_with_it(monkeypatch):
    run_cli("lerobot-orbit-collect", "--help")
    first = _warm[0].proc
    monkeypatch.setenv("OMP_NUM_THREADS", "1" if os.environ.get("OMP_NUM_THREADS") != "1" else "2")
    run_cli("lerobot-orbit-collect", "--help")  # read at import: the old server cannot serve it
    assert _warm[0].proc.pid != first.pid and first.poll() is not None
    assert _warm[0].env["OMP_NUM_THREADS"] == os.environ["OMP_NUM_THREADS"]


@pytest.mark.slow
def test_a_timeout_kills_the_cli_and_what_it_started(tmp_path):
    with pytest.raises(subprocess.TimeoutExpired):
        run_cli("lerobot-orbit-collect", f"--root={tmp_path / 'd'}", "--num_episodes=100000", timeout=3)
    assert _warm[0].proc.poll() is None  # the server lives on for the next test
    assert children_of(_warm[0].proc.pid) == []
    assert run_cli("lerobot-orbit-collect", "--help").returncode == 0


def children_of(pid: int) -> list[str]:
    found = []
    for entry in os.listdir("/proc"):
        try:
            if entry.isdigit() and open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()[1] == str(
                pid
            ):
                found.append(entry)
        except (FileNotFoundError, ProcessLookupError):
            pass
    return found
