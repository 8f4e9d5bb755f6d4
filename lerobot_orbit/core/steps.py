"""Wall time of every step of a training loop, so a report can show the median and the slowest.

A loop asks `step_timer(name)` for a timer and calls its `lap()` once a step; the laps of every loop
run in this process are kept under its name (`LOOPS`), and `summaries()` reads them. A stall (one
step far slower than its neighbours) shows as `slowest_over_median`.
"""

import time

import numpy as np

# Each loop's step times in seconds, by loop name, for this process.
LOOPS: dict[str, list[float]] = {}


class StepTimer:
    """`lap()` records (and returns) the seconds since the previous lap, or since `restart()` or
    the timer's making."""

    def __init__(self, times: list[float]):
        self.times = times
        self.restart()

    def restart(self) -> None:
        self.last = time.perf_counter()

    def lap(self) -> float:
        now = time.perf_counter()
        self.times.append(now - self.last)
        self.last = now
        return self.times[-1]


def step_timer(loop: str) -> StepTimer:
    """A timer whose laps are kept under `loop` in `LOOPS`."""
    return StepTimer(LOOPS.setdefault(loop, []))


def summary(seconds: list[float]) -> dict[str, float | int]:
    """Steps, median and slowest step (s), the slowest's index and its ratio to the median."""
    if not seconds:
        raise ValueError("no steps were timed")
    t = np.asarray(seconds)
    median = float(np.median(t))
    return {
        "steps": len(t),
        "median_s": median,
        "slowest_s": float(t.max()),
        "slowest_step": int(t.argmax()),
        "slowest_over_median": float(t.max() / median) if median > 0 else float("inf"),
    }


def summaries() -> dict[str, dict]:
    """`summary` of every loop timed in this process that ran at least one step."""
    return {name: summary(t) for name, t in LOOPS.items() if t}
