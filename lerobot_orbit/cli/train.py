"""`lerobot-orbit-train`: LeRobot's own training loop with an `orbit` flag group.

    lerobot-orbit-train --dataset.repo_id=local/pusht_orbit --dataset.root=outputs/data/pusht_orbit \\
        --orbit.lambda=16 --steps=2000 --batch_size=256 --output_dir=outputs/train/repaired

Everything `lerobot-train` accepts still works. This entry point rewrites and checks the
arguments (`lerobot_orbit.integration.build_argv`: `--orbit.*` flags, offline defaults, TD-MPC's
orbit settings), installs the same hooks stock `lerobot-train` gets from the plugin, then calls
`lerobot.scripts.lerobot_train.train`.
"""

import logging
import os
import sys
from collections.abc import Sequence

from lerobot_orbit.integration import (
    TDMPC_ORBIT,
    build_argv,
    flag_value,
    install_array_sampler,
    install_atomic_last_link,
    install_column_reader,
    install_step_timer,
    install_tdmpc_orbit,
    write_step_times,
)

# The process group of a multi-process run, held from LeRobot's `end_training` to the exit.
_KEPT_GROUP: list = []


def keep_process_group_to_exit() -> None:
    """Make `Accelerator.end_training` leave the process group's teardown to the process's exit.

    In a multi-process CPU run (gloo) `end_training` unregisters the group, and the group's C++
    object then dies with the DDP model's reducer, when `train()` returns. Its destructor joins the
    gloo worker threads while holding the GIL; a worker that is still freeing the last barrier's
    work (tensors with Python objects) waits for the GIL, and the rank hangs for good (a native
    stack of such a rank: `~ProcessGroupGloo` -> `std::thread::join` in the main thread,
    `~AsyncBarrierWork` -> `decref_pyobject` -> `take_gil` in `pt_gloo_runloop`). Holding a
    reference keeps the destructor from running; `leave_multi_process_run` then ends the process
    without it.
    """
    from accelerate import Accelerator

    original = Accelerator.end_training
    if getattr(original, "_keeps_group", False):
        return

    def end_training(self) -> None:
        import torch.distributed as dist

        if self.num_processes > 1 and dist.is_available() and dist.is_initialized():
            _KEPT_GROUP.append(dist.distributed_c10d._get_default_group())
        original(self)

    end_training._keeps_group = True
    Accelerator.end_training = end_training


def leave_multi_process_run() -> None:
    """After a multi-process `train()` returned: flush what was written, close a wandb run, and
    leave without the interpreter's teardown, which would run the group's destructor (above)."""
    if not _KEPT_GROUP:
        return
    wandb = sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish()
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def main(argv: Sequence[str] | None = None) -> None:
    args = build_argv(sys.argv[1:] if argv is None else argv)
    from lerobot.scripts.lerobot_train import train
    from lerobot.utils.import_utils import register_third_party_plugins

    import lerobot_policy_orbit  # noqa: F401  (registers orbit_wm even without plugin discovery)
    from lerobot_orbit.core.console import quiet_cli_noise
    from lerobot_orbit.core.errors import OrbitInputError, debug_enabled

    quiet_cli_noise()
    import torch

    torch.set_grad_enabled(True)  # a caller (another CLI run in the same process) may have disabled it
    register_third_party_plugins()
    install_column_reader()
    install_array_sampler()
    install_step_timer()
    install_atomic_last_link()
    keep_process_group_to_exit()
    if TDMPC_ORBIT:
        install_tdmpc_orbit()
    logging.getLogger(__name__).info("lerobot-train %s", " ".join(args))
    sys.argv = [sys.argv[0], *args]
    try:
        train()
    except (OrbitInputError, FileExistsError) as e:  # bad or damaged input, an existing output_dir
        if debug_enabled():
            raise
        logging.getLogger(__name__).debug("traceback of the error below", exc_info=True)
        raise SystemExit(f"error: {e}") from e
    write_step_times(flag_value(args, "output_dir"))
    leave_multi_process_run()


if __name__ == "__main__":
    main()
