"""Known library noise, condensed so a real warning or error stays readable.

- LeRobot's video-backend probe logs the whole failed `torchcodec` load (several chained
  tracebacks) when the system FFmpeg libraries are missing; the project decodes with `pyav`
  explicitly, so one line says so instead (the full text stays at DEBUG level).
- pygame (gym-pusht's renderer) warns that `pkg_resources` is deprecated on every import.

The CLIs also call `quiet_cli_noise`: the SVT-AV1 video encoder's per-episode `Svt[info]`
lines (`SVT_LOG=1` keeps its errors), FFmpeg's info lines (the mp4 muxer's "Starting second
pass", printed by FFmpeg's own callback once LeRobot restores it after each encode), the
`datasets` library's `Map`/`Filter` bars while LeRobot loads a dataset, and `transformers`'
"Loading weights" / "Writing model shards" bars; the project's own bars and warnings stay.
"""

import ctypes
import glob
import importlib
import logging
import os
import warnings

# FFmpeg's AV_LOG_ERROR: errors still print.
AV_LOG_ERROR = 16

TORCHCODEC_HINT = "'torchcodec' is installed but cannot be loaded"


class _CondenseTorchcodec(logging.Filter):
    said = False

    def filter(self, record: logging.LogRecord) -> bool:
        if TORCHCODEC_HINT not in str(record.msg):
            return True
        logging.getLogger(record.name).debug("%s", record.getMessage())
        if _CondenseTorchcodec.said:
            return False
        _CondenseTorchcodec.said = True
        record.msg, record.args = (
            "torchcodec cannot load (no system FFmpeg libraries); videos are decoded with pyav.",
            (),
        )
        return True


def quiet_library_noise() -> None:
    """Install the filters above (idempotent)."""
    log = logging.getLogger("lerobot.utils.import_utils")
    if not any(isinstance(f, _CondenseTorchcodec) for f in log.filters):
        log.addFilter(_CondenseTorchcodec())
    warnings.filterwarnings("ignore", message="pkg_resources is deprecated", category=UserWarning)


def quiet_cli_noise() -> None:
    """For the CLIs only (a library import must not change a user's process): see the docstring."""
    quiet_library_noise()
    os.environ.setdefault("SVT_LOG", "1")
    try:
        # the module (the package re-exports a class of the same name over it)
        datasets_tqdm = importlib.import_module("datasets.utils.tqdm")
        # LeRobot's `SuppressProgressBars` turns the bars back on when it exits (around every
        # episode a collection saves); the library's own override keeps them off, and the
        # warning it gives for each refused re-enable is dropped.
        datasets_tqdm.HF_DATASETS_DISABLE_PROGRESS_BARS = True
        warnings.filterwarnings("ignore", message="Cannot enable progress bars", category=UserWarning)
        datasets_tqdm.disable_progress_bars()
    except ImportError:
        pass
    try:
        from transformers.utils import logging as transformers_logging

        transformers_logging.disable_progress_bar()
    except ImportError:
        pass
    quiet_ffmpeg()


def quiet_ffmpeg() -> None:
    """FFmpeg's info lines off at their source: PyAV's level applies to its own callback only,
    and LeRobot restores FFmpeg's default callback after every encode, so the level is set in the
    libavutil that PyAV ships (`av_log_set_level`)."""
    try:
        import av.logging
    except ImportError:
        return
    av.logging.set_level(av.logging.ERROR)
    libs = os.path.join(os.path.dirname(av.__file__), os.pardir, "av.libs")
    for path in glob.glob(os.path.join(libs, "libavutil*.so*")):
        ctypes.CDLL(path).av_log_set_level(AV_LOG_ERROR)
