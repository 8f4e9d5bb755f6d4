"""lerobot-orbit: orbit-consistent action-conditioned world models for LeRobot.

Importing the package registers the `orbit_wm` policy config and the processor steps
(`orbit_action_views`, `orbit_absolute_actions`), so a saved pipeline loads with
`DataProcessorPipeline.from_pretrained` in any script that imports `lerobot_orbit`.
"""

__version__ = "0.1.0"

from lerobot_orbit.core.console import quiet_library_noise  # noqa: E402

quiet_library_noise()

from lerobot_orbit.core.processor import OrbitAbsoluteActionsStep, OrbitActionViewsStep  # noqa: E402
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig, OrbitWMConfig  # noqa: E402

__all__ = ["OrbitAbsoluteActionsStep", "OrbitActionViewsStep", "OrbitConfig", "OrbitWMConfig"]
