"""`lerobot-orbit-train`: LeRobot's own training loop with an `orbit` flag group.

    lerobot-orbit-train --dataset.repo_id=local/pusht_orbit --dataset.root=outputs/data/pusht_orbit \\
        --orbit.lambda=16 --steps=2000 --batch_size=256 --output_dir=outputs/train/repaired

Everything `lerobot-train` accepts still works. This entry point rewrites and checks the
arguments (`lerobot_orbit.integration.build_argv`: `--orbit.*` flags, offline defaults, TD-MPC's
orbit settings), installs the same hooks stock `lerobot-train` gets from the plugin, then calls
`lerobot.scripts.lerobot_train.train`.
"""

import logging
import sys
from collections.abc import Sequence

from lerobot_orbit.integration import (
    TDMPC_ORBIT,
    build_argv,
    install_array_sampler,
    install_column_reader,
    install_tdmpc_orbit,
)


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


if __name__ == "__main__":
    main()
