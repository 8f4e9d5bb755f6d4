"""Known library noise, condensed so a real warning or error stays readable.

- LeRobot's video-backend probe logs the whole failed `torchcodec` load (several chained
  tracebacks) when the system FFmpeg libraries are missing; the project decodes with `pyav`
  explicitly, so one line says so instead (the full text stays at DEBUG level).
- pygame (gym-pusht's renderer) warns that `pkg_resources` is deprecated on every import.

The CLIs also call `quiet_cli_noise`: the SVT-AV1 video encoder's per-episode `Svt[info]`
lines (`SVT_LOG=1` keeps its errors), FFmpeg's info lines, and the `datasets` library's
`Map`/`Filter` bars while LeRobot loads a dataset; the project's own bars and warnings stay.
"""

import logging
import os
import warnings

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
        from datasets.utils.logging import disable_progress_bar

        disable_progress_bar()
    except ImportError:
        pass
    try:  # FFmpeg's own info lines ("[mp4 @ 0x...] Starting second pass ...")
        import av.logging

        av.logging.set_level(av.logging.ERROR)
    except ImportError:
        pass
