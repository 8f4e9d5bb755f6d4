"""The error types for bad input a user can fix, and the one switch that shows their traceback."""

import os

DEBUG_ENV = "LEROBOT_ORBIT_DEBUG"  # =1: the CLIs re-raise with the full traceback


class OrbitInputError(ValueError):
    """Bad input (a flag, a dataset feature): the CLIs print it as `error: ...`, with no traceback."""


class DamagedInputError(OrbitInputError):
    """A file on disk (dataset, cache, checkpoint) is truncated or corrupt; the message names it."""

    def __init__(self, path, problem: str, remedy: str):
        self.path = path
        super().__init__(f"{path}: {problem}. {remedy}")


def debug_enabled() -> bool:
    return os.environ.get(DEBUG_ENV, "") not in ("", "0", "false")


def first_line(e: BaseException, limit: int = 300) -> str:
    """The first line of an exception's message, shortened: what a library error says, in brief."""
    text = str(e).strip().splitlines()
    line = text[0] if text else type(e).__name__
    return line if len(line) <= limit else line[: limit - 3] + "..."
