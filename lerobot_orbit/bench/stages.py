"""A headline as resumable stages: each a command a user would run, skipped once done, refused
when its settings changed, timed.

`Stages(out)` keeps `out/stages.json`: for every stage its command (or a Python step's settings)
and its wall time. A stage whose output exists and whose recorded command is the one asked for
is skipped; one whose recorded command differs is refused before anything runs, since its output
would answer another question (give the new settings their own `--out`, or remove that stage's
output). Each stage's output goes to `out/logs/<stage>.log`; the console gets one line a stage.
"""

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from lerobot_orbit.core.io import atomic_write_json, atomic_write_text

BIN = Path(sys.executable).parent


class StageSettingsChanged(ValueError):
    """A finished stage was asked to run again with other settings."""


class StageFailed(RuntimeError):
    """A stage's command exited non-zero."""


def cli(name: str, *flags: str) -> list[str]:
    """An installed console script of this environment (`lerobot-orbit-train`, `lerobot-eval`)."""
    return [str(BIN / name), *flags]


class Stages:
    """The stages of one headline under `out` (see the module docstring)."""

    def __init__(self, out: Path):
        self.out, self.logs = Path(out), Path(out) / "logs"
        self.record_file = self.out / "stages.json"
        self.record: dict[str, dict] = (
            json.loads(self.record_file.read_text()) if self.record_file.is_file() else {}
        )

    def check(self, name: str, settings: list[str] | dict) -> None:
        """Refuse a finished stage asked for with other settings."""
        done = self.record.get(name)
        if done is not None and done["settings"] != settings:
            raise StageSettingsChanged(
                f"stage {name!r} in {self.out} ran with other settings:\n  recorded: {done['settings']}\n"
                f"  asked:    {settings}\nGive these settings their own --out, or remove {self.out} "
                "to start again."
            )

    def run(self, name: str, cmd: list[str], done: Path) -> float | None:
        """Run `cmd` unless `done` exists from the same command; its wall time, None if skipped."""
        return self.step(name, cmd, done, lambda log: self._subprocess(name, cmd, log))

    def step(self, name: str, settings: list[str] | dict, done: Path, fn: Callable) -> float | None:
        """Run `fn(log_file)` unless `done` exists from the same settings; record its wall time."""
        self.check(name, settings)
        if Path(done).exists() and name in self.record:
            print(f"[{name}] done before ({self.record[name]['seconds']} s), skipped", flush=True)
            return None
        print(f"[{name}] ...", flush=True)
        self.logs.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        with open(self.logs / f"{name}.log", "w") as log:
            fn(log)
        seconds = round(time.perf_counter() - start, 1)
        self.record[name] = {"settings": settings, "seconds": seconds}
        atomic_write_json(self.record_file, self.record, sort_keys=False)
        print(f"[{name}] {seconds} s", flush=True)
        return seconds

    def _subprocess(self, name: str, cmd: list[str], log) -> None:
        log.write(" ".join(cmd) + "\n")
        log.flush()
        proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT)
        if proc.returncode:
            raise StageFailed(
                f"stage {name!r} failed (exit {proc.returncode}); see {self.logs / f'{name}.log'}"
            )

    def seconds(self) -> dict[str, float]:
        """Every recorded stage's wall time, in the order they first ran."""
        return {name: r["seconds"] for name, r in self.record.items()}


def write_report(out: Path, results: dict, lines: list[str]) -> None:
    """`results.json`, and `report.md`: `lines`, then each goal25 draw's success table."""
    lines = list(lines)
    for draw, rows in results["goal25"].items():
        lines += [
            "",
            f"## goal25, plan-eval {draw}",
            "",
            "| model | notation | success | 95% CI |",
            "|---|---|---|---|",
        ]
        for model, by_notation in rows.items():
            for notation, row in by_notation.items():
                lo, hi = row["success_ci"]
                lines.append(f"| {model} | {notation} | {row['success']:.2f} | [{lo:.2f}, {hi:.2f}] |")
    atomic_write_json(out / "results.json", results, sort_keys=False)
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
