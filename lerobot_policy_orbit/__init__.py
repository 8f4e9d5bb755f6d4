"""Entry module that stock LeRobot imports through `register_third_party_plugins`.

LeRobot imports every installed distribution whose name starts with `lerobot_policy_` as a
module of the same name; importing the policy configuration registers `orbit_wm` with
`PreTrainedConfig` and the processor steps with `ProcessorStepRegistry`.
"""

from lerobot_orbit.core.processor import OrbitAbsoluteActionsStep, OrbitActionViewsStep  # noqa: F401
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig  # noqa: F401
