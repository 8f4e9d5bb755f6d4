"""Pre- and post-processors of `orbit_wm`.

Pre: rename -> add batch dim -> device -> orbit_action_views (adds `action.abs`, `action.rel`).
The model standardises each view itself, so no normaliser is needed on the way in; the planner
returns absolute targets, so the way out only moves actions to the CPU.
"""

from typing import Any

import torch
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    RenameObservationsProcessorStep,
)
from lerobot.processor.factory import make_policy_processor_pipelines

from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig
from lerobot_orbit.processor import OrbitActionViewsStep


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
        views=list(orbit.views), stored=orbit.stored, exclude_dims=list(orbit.exclude_dims),
        action_to_state=orbit.action_to_state,
    )
    return make_policy_processor_pipelines(
        input_steps=[
            RenameObservationsProcessorStep(rename_map={}),
            AddBatchDimensionProcessorStep(),
            DeviceProcessorStep(device=config.device),
            views,
        ],
        output_steps=[DeviceProcessorStep(device="cpu")],
    )
