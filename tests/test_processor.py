import pytest
import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.configs.types import FeatureType
from lerobot.lerobot_types import TransitionKey
from lerobot.processor import DataProcessorPipeline
from lerobot.processor.converters import batch_to_transition, create_transition, transition_to_batch
from torch.testing import assert_close

from lerobot_orbit.core.processor import OrbitAbsoluteActionsStep, OrbitActionViewsStep, attach_anchor
from lerobot_orbit.core.views import to_view


def batch(b=4, t=16, a=2, s=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "observation.state": torch.rand(b, 2, s, generator=g) * 500,
        "action": torch.rand(b, t, a, generator=g) * 500,
        "index": torch.arange(b),
    }


def test_views_survive_lerobot_converters():
    step = OrbitActionViewsStep()
    pipe = DataProcessorPipeline([step], to_transition=batch_to_transition, to_output=transition_to_batch)
    b = batch()
    out = pipe(b)
    assert_close(out["action.abs"], b["action"])
    assert_close(out["action.rel"], b["action"] - b["observation.state"][:, :1])
    assert_close(out["index"], b["index"])


def test_step_does_not_mutate_and_copies_transition():
    b = batch()
    before = {k: v.clone() for k, v in b.items()}
    transition = batch_to_transition(b)
    out = OrbitActionViewsStep()(transition)
    assert out is not transition
    assert TransitionKey.COMPLEMENTARY_DATA not in transition or "action.rel" not in (
        transition[TransitionKey.COMPLEMENTARY_DATA] or {}
    )
    for k in b:
        assert_close(b[k], before[k])


def test_save_load_round_trip(tmp_path):
    step = OrbitActionViewsStep(views=["abs", "rel"], stored="abs", exclude_dims=[1], action_to_state=[0, 1])
    conv = {"to_transition": batch_to_transition, "to_output": transition_to_batch}
    pipe = DataProcessorPipeline([step], name="orbit_test", **conv)
    pipe.save_pretrained(tmp_path)
    loaded = DataProcessorPipeline.from_pretrained(tmp_path, config_filename="orbit_test.json", **conv)
    assert isinstance(loaded.steps[0], OrbitActionViewsStep)
    assert loaded.steps[0].get_config() == step.get_config()
    b = batch(b=3)
    assert_close(loaded(b)["action.rel"], pipe(b)["action.rel"])
    assert_close(loaded(b)["action.rel"][..., 1], b["action"][..., 1])  # excluded dim stays absolute


def test_transform_features_declares_views():
    feats = {PipelineFeatureType.ACTION: {"action": PolicyFeature(FeatureType.ACTION, (2,))}}
    out = OrbitActionViewsStep().transform_features(feats)
    assert set(out[PipelineFeatureType.ACTION]) == {"action", "action.abs", "action.rel"}


@pytest.mark.parametrize(
    "obs,action,match",
    [
        ({}, torch.rand(2, 16, 2), "needs 'observation.state'"),
        ({"observation.state": torch.rand(3, 2)}, torch.rand(2, 16, 2), "batch size mismatch"),
        ({"observation.state": torch.rand(2, 2)}, torch.rand(2, 16, 3), "wider than observation.state"),
        ({"observation.state": torch.rand(2, 2)}, torch.full((2, 16, 2), float("inf")), "NaN or inf"),
        ({"observation.state": torch.ones(2, 2, dtype=torch.int64)}, torch.rand(2, 16, 2), "floating point"),
    ],
)
def test_bad_input_names_the_problem(obs, action, match):
    with pytest.raises((KeyError, ValueError, TypeError), match=match):
        OrbitActionViewsStep()(create_transition(observation=obs, action=action))


def test_inverse_uses_the_planning_time_state_for_a_whole_chunk():
    """A chunk planned at t stays anchored at s_t even when executed over later ticks."""
    s_plan = torch.tensor([[100.0, 200.0]])
    chunk_abs = torch.tensor([[[110.0, 210.0], [120.0, 220.0], [130.0, 230.0]]])
    chunk_rel = to_view(chunk_abs, s_plan, "rel")
    step = OrbitAbsoluteActionsStep(view="rel")
    executed = []
    for tick in range(3):  # the robot moves while the chunk executes; the anchor must not follow it
        transition = create_transition(
            observation={"observation.state": s_plan + 7.0 * tick}, action=chunk_rel[:, tick]
        )
        executed.append(step(attach_anchor(transition, s_plan))[TransitionKey.ACTION])
    assert_close(torch.stack(executed, 1), chunk_abs)


def test_inverse_without_anchor_is_an_error():
    t = create_transition(observation={"observation.state": torch.rand(1, 2)}, action=torch.rand(1, 2))
    with pytest.raises(KeyError, match="anchor_state"):
        OrbitAbsoluteActionsStep(view="rel")(t)
