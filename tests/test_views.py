import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.testing import assert_close

from lerobot_orbit.core.views import from_view, make_views, to_view, window_indices


def test_rel_is_abs_minus_state_on_mapped_dims():
    actions = torch.tensor([[[10.0, 20.0, 1.0], [12.0, 25.0, 0.0]]])  # (1, 2, 3): x, y, gripper
    state = torch.tensor([[4.0, 5.0, 0.5]])
    rel = to_view(actions, state, "rel", exclude_dims=[2])
    assert_close(rel, torch.tensor([[[6.0, 15.0, 1.0], [8.0, 20.0, 0.0]]]))


def test_explicit_mapping_for_wider_action():
    actions = torch.tensor([[1.0, 2.0, 3.0]])
    state = torch.tensor([[10.0, 20.0]])
    rel = to_view(actions, state, "rel", action_to_state=[0, 1, 0])
    assert_close(rel, torch.tensor([[-9.0, -18.0, -7.0]]))
    with pytest.raises(ValueError, match="wider than observation.state"):
        to_view(actions, state, "rel")


def test_stored_rel_derives_abs():
    state = torch.tensor([[3.0, 4.0]])
    rel = torch.tensor([[[1.0, 1.0], [2.0, 2.0]]])
    views = make_views(rel, state, stored="rel")
    assert_close(views["abs"], torch.tensor([[[4.0, 5.0], [5.0, 6.0]]]))
    assert_close(views["rel"], rel)


def test_make_views_does_not_mutate_inputs():
    actions, state = torch.randn(4, 16, 2), torch.randn(4, 2)
    a0, s0 = actions.clone(), state.clone()
    views = make_views(actions, state)
    assert_close(actions, a0)
    assert_close(state, s0)
    views["abs"] += 1
    assert_close(actions, a0)


@pytest.mark.parametrize(
    "actions,state,match",
    [
        (torch.randn(3, 16, 2), torch.randn(2, 2), "batch size mismatch"),
        (torch.full((2, 16, 2), float("nan")), torch.randn(2, 2), "NaN or inf"),
        (torch.randn(2, 16, 2), torch.tensor([[1.0, float("inf")], [0.0, 0.0]]), "NaN or inf"),
        (torch.ones(2, 16, 2, dtype=torch.long), torch.randn(2, 2), "floating point"),
    ],
)
def test_bad_input_errors(actions, state, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make_views(actions, state)


def test_unknown_view():
    with pytest.raises(ValueError, match="Unknown view"):
        make_views(torch.randn(1, 2), torch.randn(1, 2), views=["abs", "delta"])


def test_window_indices_match_paper_at_10fps():
    assert window_indices(40, 16) == [0, 3, 5, 8, 10, 13, 16, 18, 21, 23, 26, 29, 31, 34, 36, 39]
    assert len(window_indices(200, 16)) == 16 and window_indices(200, 16)[-1] == 199


@settings(max_examples=60, deadline=None)
@given(
    b=st.integers(1, 5),
    t=st.integers(1, 6),
    a=st.integers(1, 5),
    extra=st.integers(0, 3),
    data=st.data(),
)
def test_abs_rel_abs_round_trip(b, t, a, extra, data):
    mask_dims = data.draw(st.lists(st.integers(0, a - 1), unique=True, max_size=a))
    g = torch.Generator().manual_seed(data.draw(st.integers(0, 10_000)))
    actions = torch.randn(b, t, a, generator=g) * 100
    state = torch.randn(b, a + extra, generator=g) * 100
    rel = to_view(actions, state, "rel", exclude_dims=mask_dims)
    back = from_view(rel, state, "rel", exclude_dims=mask_dims)
    assert_close(back, actions, rtol=1e-5, atol=1e-3)
    for d in mask_dims:  # excluded dims are untouched
        assert_close(rel[..., d], actions[..., d])
