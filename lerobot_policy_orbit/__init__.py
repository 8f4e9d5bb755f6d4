"""Entry module that stock LeRobot imports through `register_third_party_plugins`.

LeRobot imports every installed distribution whose name starts with `lerobot_policy_` as a
module of the same name; importing the policy configuration registers `orbit_wm` with
`PreTrainedConfig` and the processor steps with `ProcessorStepRegistry`. Under stock
`lerobot-train` the import also rewrites `--orbit.*` flags (see
`lerobot_orbit.integration.hook_stock_lerobot_train`), which is why `lerobot-train
--orbit.lambda=16 ...` works once the package is installed. It also pins gym-pusht's coverage to
one order of the block's shapes (`lerobot_orbit/envs/pusht/coverage.py`), so a seeded
`lerobot-eval` episode reports the same max reward on every run, and registers the env type
`pusht_camera`: gym-pusht through a perturbed camera (`lerobot_orbit/envs/pusht/perturb.py`).
"""

from lerobot_orbit.core.processor import OrbitAbsoluteActionsStep, OrbitActionViewsStep  # noqa: F401
from lerobot_orbit.integration import hook_stock_lerobot_train
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig  # noqa: F401

hook_stock_lerobot_train()

try:  # stock lerobot-eval on gym-pusht: the same coverage on every run of an episode
    from lerobot_orbit.envs.pusht.coverage import pin_coverage_order
    from lerobot_orbit.envs.pusht.perturb import PushtCameraEnv  # noqa: F401  (--env.type=pusht_camera)

    pin_coverage_order()
except ImportError:  # gym-pusht is not installed: nothing to pin
    pass
