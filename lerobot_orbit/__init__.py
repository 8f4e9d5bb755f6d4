"""lerobot-orbit: orbit-consistent action-conditioned world models for LeRobot.

Importing the package registers the `orbit_wm` policy config and the processor steps
(`orbit_action_views`, `orbit_absolute_actions`), so a saved pipeline loads with
`DataProcessorPipeline.from_pretrained` in any script that imports `lerobot_orbit`.
"""

__version__ = "0.1.0"

import os  # noqa: E402
import sys  # noqa: E402

# The thread policy of the project's own command lines (docs/performance.md): OpenMP's idle threads
# spin for 1,000 iterations, not libgomp's default 300,000, before they sleep. Alone the speed is
# the same; beside another job on the same cores the default's spinning threads take the cores
# from the other job's working ones (`benchmarks/threads.py`). It has to be set before torch
# starts its OpenMP pool, so here, for the `lerobot-orbit-*` scripts only: a library import leaves
# a user's process as it is, and a value the user set wins.
if os.path.basename(sys.argv[0] if sys.argv else "").startswith("lerobot-orbit-"):
    os.environ.setdefault("GOMP_SPINCOUNT", "1000")

from lerobot_orbit.core.console import quiet_library_noise  # noqa: E402

quiet_library_noise()

from lerobot_orbit.core.processor import OrbitAbsoluteActionsStep, OrbitActionViewsStep  # noqa: E402
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig, OrbitWMConfig  # noqa: E402

__all__ = ["OrbitAbsoluteActionsStep", "OrbitActionViewsStep", "OrbitConfig", "OrbitWMConfig"]
