"""LeRobot processor steps for action views and their inverse for execution.

`OrbitActionViewsStep` (registry name `orbit_action_views`) adds `action.abs` and `action.rel`
to a transition. LeRobot's batch converters keep only a fixed set of top-level keys, so the
views travel as complementary data, which `transition_to_batch` merges back into the batch the
policy's `forward` receives.

`OrbitAbsoluteActionsStep` (registry name `orbit_absolute_actions`) turns a chunk written in a
view back into absolute targets using the state the chunk was planned from, carried with the
chunk as `action.anchor_state`. It never reads a state cached at a later tick, which is the
re-anchoring drift documented in `lerobot/rollout/inference/sync.py`.
"""

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import EnvTransition, TransitionKey
from lerobot.processor.pipeline import ProcessorStep, ProcessorStepRegistry
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_orbit.core.views import VIEWS, check_view_names, from_view, make_views, view_key

ANCHOR_KEY = "action.anchor_state"


def first_frame_state(state):
    """(B, S) state at the window's first frame from (B, S) or (B, n_obs, S)."""
    return state[:, 0] if state.ndim == 3 else state


@dataclass(kw_only=True)
class ViewGeometry:
    """How actions and states line up, shared by both steps.

    Attributes:
        exclude_dims: action dimensions that stay absolute in every view (a gripper).
        action_to_state: state index for each action dimension when the widths or orders differ.
    """

    exclude_dims: list[int] = field(default_factory=list)
    action_to_state: list[int] | None = None

    def geometry_config(self) -> dict[str, Any]:
        return {
            "exclude_dims": list(self.exclude_dims),
            "action_to_state": None if self.action_to_state is None else list(self.action_to_state),
        }


@ProcessorStepRegistry.register("orbit_action_views")
@dataclass
class OrbitActionViewsStep(ViewGeometry, ProcessorStep):
    """Adds one key per view (`action.<view>`) to the complementary data of a transition.

    Attributes:
        views: views to add, e.g. ["abs", "rel"].
        stored: how the dataset writes `action` ("abs", or "rel" for datasets of deltas).
        (and `ViewGeometry`'s exclude_dims, action_to_state)
    """

    views: list[str] = field(default_factory=lambda: list(VIEWS))
    stored: str = "abs"

    def __post_init__(self) -> None:
        check_view_names(self.views, flag="views")
        check_view_names([self.stored], flag="stored")

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        action = transition.get(TransitionKey.ACTION)
        if action is None:  # inference: no action window to re-write
            return transition
        observation = transition.get(TransitionKey.OBSERVATION) or {}
        if OBS_STATE not in observation:
            raise KeyError(
                f"orbit_action_views needs '{OBS_STATE}' to write the '{ACTION}' window relative to the "
                f"state; the observation has keys {sorted(observation)}."
            )
        state = first_frame_state(observation[OBS_STATE])
        views = make_views(action, state, self.views, self.stored, self.exclude_dims, self.action_to_state)
        new_transition = transition.copy()
        complementary = dict(new_transition.get(TransitionKey.COMPLEMENTARY_DATA) or {})
        complementary.update({view_key(v): t for v, t in views.items()})
        new_transition[TransitionKey.COMPLEMENTARY_DATA] = complementary
        return new_transition

    def get_config(self) -> dict[str, Any]:
        return {"views": list(self.views), "stored": self.stored, **self.geometry_config()}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        actions = dict(features.get(PipelineFeatureType.ACTION, {}))
        if ACTION in actions:
            for v in self.views:
                actions[view_key(v)] = actions[ACTION]
        return {**features, PipelineFeatureType.ACTION: actions}


@ProcessorStepRegistry.register("orbit_absolute_actions")
@dataclass
class OrbitAbsoluteActionsStep(ViewGeometry, ProcessorStep):
    """Converts an action chunk written in `view` into absolute targets for execution.

    The anchor is the state at planning time, read from complementary data `action.anchor_state`
    (B, S). A chunk without its anchor is an error rather than a silent re-anchoring.
    """

    view: str = "rel"

    def __post_init__(self) -> None:
        check_view_names([self.view], flag="view")

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        action = transition.get(TransitionKey.ACTION)
        if action is None or self.view == "abs":
            return transition
        complementary = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        if ANCHOR_KEY not in complementary:
            raise KeyError(
                f"orbit_absolute_actions needs '{ANCHOR_KEY}', the state the chunk was planned from; "
                "attach it when the chunk is produced (see lerobot_orbit.core.processor.attach_anchor)."
            )
        anchor = complementary[ANCHOR_KEY]
        new_transition = transition.copy()
        new_transition[TransitionKey.ACTION] = from_view(
            action, first_frame_state(anchor), self.view, self.exclude_dims, self.action_to_state
        )
        return new_transition

    def get_config(self) -> dict[str, Any]:
        return {"view": self.view, **self.geometry_config()}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def attach_anchor(transition: EnvTransition, state) -> EnvTransition:
    """Return a copy of `transition` carrying `state` (B, S) as the anchor of its action chunk."""
    new_transition = transition.copy()
    complementary = dict(new_transition.get(TransitionKey.COMPLEMENTARY_DATA) or {})
    complementary[ANCHOR_KEY] = state.clone()
    new_transition[TransitionKey.COMPLEMENTARY_DATA] = complementary
    return new_transition
