"""Atomic writes: a file or a folder that is either the old one or the complete new one.

Every result, cache, sidecar, checkpoint and dataset the project writes goes through these, so an
interrupted run or a failing writer never leaves a half-written file where a good one stood.
"""

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: Path, write: Callable[[Any], None], mode: str = "wb") -> None:
    """Write through `write(fileobj)` to a temporary file in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_json(path: Path, obj: Any, indent: int = 2, sort_keys: bool = True) -> None:
    atomic_write(path, lambda f: json.dump(obj, f, indent=indent, sort_keys=sort_keys), mode="w")


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda f: f.write(text), mode="w")


def replace_dir(new: Path, target: Path) -> None:
    """Move the finished folder `new` to `target`; an existing `target` is removed only after the
    move succeeded (until then it is kept as `<target>.old`)."""
    new, target = Path(new), Path(target)
    old = target.with_name(target.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if target.exists():
        target.rename(old)
    new.rename(target)
    shutil.rmtree(old, ignore_errors=True)
