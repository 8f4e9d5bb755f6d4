"""Pre- and post-processors of `orbit_wm`.

Pre: rename -> add batch dim -> device -> orbit_action_views (adds `action.abs`, `action.rel`)
-> normaliser. Post: unnormaliser -> cpu. The model standardises each view itself and the
planner returns absolute targets, so the (un)normaliser runs with the IDENTITY mapping of the
config; it is kept so LeRobot's resume and `--policy.path` overrides find the steps they expect.
"""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from lerobot_orbit.core.processor import OrbitActionViewsStep
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig


def make_orbit_wm_pre_post_processors(
    config: OrbitWMConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """The processor pair LeRobot's factory resolves for `--policy.type=orbit_wm`."""
    orbit = config.orbit
    views = OrbitActionViewsStep(
        views=list(orbit.views),
        stored=orbit.stored,
        exclude_dims=list(orbit.exclude_dims),
        action_to_state=orbit.action_to_state,
    )
    s = make_default_policy_processor_steps(config, dataset_stats)
    return make_policy_processor_pipelines(
        input_steps=[s.rename_observations, s.add_batch_dim, s.to_device, views, s.normalize],
        output_steps=[s.unnormalize, s.to_cpu],
    )
