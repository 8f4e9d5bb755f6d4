"""The suite's console scripts started from a warm interpreter (`run_cli` in conftest.py).

A console script of this project spends 7-10 s importing torch, transformers and LeRobot before it
reads its first flag, and the suite starts dozens of them: forking them from a warm interpreter cut
the suite's CPU time by a quarter (docs/performance.md). Each pytest worker therefore keeps one
server process (this file run as a script) that imports those libraries once, and forks it for
every CLI a test starts. The child runs the
console script's own entry point with the same argv, environment, working directory and standard
streams a subprocess would get, then shuts its interpreter down normally (threads joined, atexit
run), so its exit status, stdout and stderr are the script's.

What a fork does not give a fresh process, and how the suite keeps it covered:
- The server never imports this project, its LeRobot plugin or gym-pusht, and never calls a
  LeRobot `main`: the child imports them as a fresh process would, so plugin discovery, the
  `--orbit.*` hook in stock `lerobot-train` and policy registration are exercised as they are.
- Environment variables read at import time (OMP_NUM_THREADS, HF_HUB_OFFLINE, GOMP_SPINCOUNT) are
  the server's: a call whose environment differs from the one the server started with (bar
  pytest's PYTEST_CURRENT_TEST) replaces the server by one started with the call's.
- Every child shares the server's str hash seed, where fresh processes each draw one: a test that
  compares two runs for determinism passes `fresh=True` to `run_cli`, so a result that depended on
  hash order would still differ.
- LeRobot's DataLoader workers fork the same way from a process that has imported pyarrow (whose
  allocator runs one background thread), which is what the server holds.

`ORBIT_TEST_WARM_CLI=0` runs every CLI of the suite as a plain subprocess.
"""

import importlib.metadata
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import traceback
import warnings
from pathlib import Path

# What every console script of the suite imports before it reads a flag, none of it this project.
PRELOAD = (
    "torch",
    "torchvision",
    "transformers",
    "gymnasium",
    "lerobot.scripts.lerobot_train",
    "lerobot.scripts.lerobot_eval",
)
OWN = ("lerobot_orbit", "lerobot_policy_orbit", "gym_pusht", "gym_aloha")


def child(request: dict) -> int:
    """In the forked child: become the console script `request["name"]` and run it."""
    os.setpgid(0, 0)  # its own process group, so a timeout kills the CLI and what it started
    os.environ.clear()
    os.environ.update(request["env"])
    os.chdir(request["cwd"])
    null = os.open(os.devnull, os.O_RDONLY)
    out = os.open(request["stdout"], os.O_WRONLY | os.O_TRUNC)
    err = os.open(request["stderr"], os.O_WRONLY | os.O_TRUNC)
    for fd, target in ((0, null), (1, out), (2, err)):
        os.dup2(target, fd)
    script = request["script"]
    sys.argv = [script, *request["args"]]
    sys.path[0] = str(Path(script).parent)  # a console script's first path entry: its folder
    try:
        entry = next(
            e for e in importlib.metadata.entry_points(group="console_scripts") if e.name == request["name"]
        )
        code = entry.load()()
    except SystemExit as stop:
        code = stop.code
    except BaseException:
        traceback.print_exc()
        code = 1
    if code is None:
        return 0
    if not isinstance(code, int):
        print(code, file=sys.stderr)
        return 1
    return code


def serve() -> int | None:
    """The server's loop: one JSON request a line on stdin, a fork each; the child's pid, then its
    exit status, a line each on stdout. Returns the child's exit status in the child."""
    for name in PRELOAD:
        __import__(name)
    assert not any(m.split(".")[0] in OWN for m in sys.modules), "the server must not import the project"
    channel_in, channel_out = os.fdopen(os.dup(0), "r"), os.fdopen(os.dup(1), "w")
    print(json.dumps({"ready": os.getpid()}), file=channel_out, flush=True)
    for line in channel_in:
        request = json.loads(line)
        with warnings.catch_warnings():  # the child gets the warning filters of a fresh process
            warnings.simplefilter("ignore", DeprecationWarning)  # "multi-threaded": see the docstring
            pid = os.fork()
        if pid == 0:
            channel_in.close()
            channel_out.close()
            return child(request)
        print(json.dumps({"pid": pid}), file=channel_out, flush=True)
        _, status = os.waitpid(pid, 0)
        print(json.dumps({"returncode": os.waitstatus_to_exitcode(status)}), file=channel_out, flush=True)
    return None


class WarmCLI:
    """The pytest worker's side: one server, started on first use with the worker's environment."""

    def __init__(self, python: Path, cwd: Path, env: dict[str, str]):
        self.env, self.cwd = dict(env), cwd
        self.proc = subprocess.Popen(
            [str(python), __file__],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=self.env,
            cwd=cwd,
        )
        ready = self.proc.stdout.readline()
        if not ready:
            raise RuntimeError(f"the warm CLI server did not start ({self.proc.wait()})")

    def serves(self, env: dict[str, str]) -> bool:
        return self.proc.poll() is None and _read_at_import(env) == _read_at_import(self.env)

    def run(
        self, script: Path, args: list[str], env: dict[str, str], timeout: float
    ) -> subprocess.CompletedProcess:
        with tempfile.TemporaryDirectory() as tmp:
            out, err = Path(tmp) / "stdout", Path(tmp) / "stderr"
            out.touch()
            err.touch()
            request = {"name": script.name, "script": str(script), "args": list(args), "env": dict(env)}
            request.update(cwd=str(self.cwd), stdout=str(out), stderr=str(err))
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
            pid = json.loads(self.proc.stdout.readline())["pid"]
            expired = threading.Event()
            timer = threading.Timer(timeout, lambda: (expired.set(), _kill_group(pid)))
            timer.daemon = True
            timer.start()
            try:
                returncode = json.loads(self.proc.stdout.readline())["returncode"]
            finally:
                timer.cancel()
            cmd = [str(script), *args]
            stdout, stderr = (p.read_text(errors="replace") for p in (out, err))
            if expired.is_set():
                raise subprocess.TimeoutExpired(cmd, timeout, stdout, stderr)
            return subprocess.CompletedProcess(cmd, returncode, stdout, stderr)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(timeout=30)


def _read_at_import(env: dict[str, str]) -> dict[str, str]:
    """The environment as a library could have read it at import: all of it but pytest's
    per-test PYTEST_CURRENT_TEST, which the child gets from its request like the rest."""
    return {k: v for k, v in env.items() if k != "PYTEST_CURRENT_TEST"}


def _kill_group(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


if __name__ == "__main__":
    sys.exit(serve())
