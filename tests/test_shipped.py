"""The models in pretrained/: whole folders stock LeRobot loads and `lerobot-eval` runs, their cards
made from their own eval_info.json, and the preset and the planner's defaults the shipped model's."""

import json
from dataclasses import asdict
from pathlib import Path

import pytest
import yaml
from conftest import REPO, run_lerobot_eval

from lerobot_orbit.bench import card
from lerobot_orbit.planning.config import ControlConfig
from lerobot_orbit.report import shipped

STATE_INPUTS = {"observation.environment_state", "observation.state"}
PIXEL_INPUTS = {"observation.image", "observation.state"}
INPUTS = {
    "orbit_wm_pusht_state": STATE_INPUTS,
    "orbit_wm_pusht_teacher": STATE_INPUTS,
    "orbit_wm_pusht_pixels": PIXEL_INPUTS,
}
MODEL_OF = {
    "orbit_wm_pusht_state": "state",
    "orbit_wm_pusht_teacher": "teacher",
    "orbit_wm_pusht_pixels": "pixels",
}


def folder(name: str) -> Path:
    return shipped.SHIPPED_DIR / name


def test_every_shipped_model_is_here_and_all_fit_in_25_mb():
    assert set(shipped.SHIPPED) == set(INPUTS)
    sizes = {}
    for name in shipped.SHIPPED:
        for required in (
            "config.json",
            "model.safetensors",
            "train_config.json",
            "eval_info.json",
            "README.md",
        ):
            assert (folder(name) / required).is_file(), (name, required)
        sizes[name] = sum(f.stat().st_size for f in folder(name).rglob("*") if f.is_file())
    assert sum(sizes.values()) <= 25 * 2**20, sizes


@pytest.mark.parametrize("name", list(INPUTS))
def test_shipped_model_loads_with_stock_lerobot_and_reads_what_its_card_says(name):
    from lerobot.policies.factory import get_policy_class

    policy = get_policy_class("orbit_wm").from_pretrained(str(folder(name)))
    assert set(policy.config.input_features) == INPUTS[name]
    if name == "orbit_wm_pusht_pixels":
        assert tuple(policy.config.input_features["observation.image"].shape) == (3, 96, 96)
        assert policy.config.encoder.name == "pose"
        # the pose encoder inside the folder, named relative to it, resolved on load
        assert (
            json.loads((folder(name) / "config.json").read_text())["encoder"]["name_or_path"]
            == "pose_encoder"
        )
        assert Path(policy.config.encoder.name_or_path) == (folder(name) / "pose_encoder").resolve()
    teacher = name == "orbit_wm_pusht_teacher"
    assert policy.config.orbit.mode == ("teacher" if teacher else "repaired")


@pytest.mark.parametrize("name", list(INPUTS))
def test_card_is_the_one_its_eval_info_makes(name):
    """The card's figures are not written by hand: made again from the folder's own files, it is
    the same text."""
    cfg = json.loads((folder(name) / "config.json").read_text())
    train_cfg = json.loads((folder(name) / "train_config.json").read_text())
    figures = shipped.shipped_figures(folder(name))
    assert set(figures) == {"abs", "rel"}
    perturbed = folder(name) / card.PERTURBATIONS_FILE
    perturbations = json.loads(perturbed.read_text()) if perturbed.is_file() else None
    encoder = folder(name) / "pose_encoder" / "orbit_encoder.json"
    training = card.training_lines(
        cfg, train_cfg, json.loads(encoder.read_text()) if encoder.is_file() else None
    )
    text = card.card(name, card.MODELS[MODEL_OF[name]], figures, 0, training, perturbations)
    assert (folder(name) / "README.md").read_text() == text
    assert text.startswith("---\nlicense:") and "pipeline_tag: robotics" in text


def test_the_teacher_collapses_in_rel_and_the_shipped_models_do_not():
    teacher = shipped.shipped_figures(folder("orbit_wm_pusht_teacher"))
    assert teacher["rel"]["success"] < 0.1 < teacher["abs"]["success"]
    for name in ("orbit_wm_pusht_state", "orbit_wm_pusht_pixels"):
        figures = shipped.shipped_figures(folder(name))
        assert min(f["success"] for f in figures.values()) > 0.5, (name, figures)


def leaves(tree: dict, prefix: tuple = ()):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from leaves(value, (*prefix, key))
        else:
            yield (*prefix, key), value


def test_the_preset_trains_the_shipped_state_model_and_the_defaults_are_its_planner():
    preset = yaml.safe_load((REPO / "configs" / "train_control_pusht.yaml").read_text())["policy"]
    for name in ("orbit_wm_pusht_state", "orbit_wm_pusht_teacher"):
        config = json.loads((folder(name) / "config.json").read_text())
        for path, value in leaves(preset):
            if path == ("orbit", "mode") and name == "orbit_wm_pusht_teacher":
                value = "teacher"
            got = config
            for key in path:
                got = got[key]
            assert got == value, (name, path, got, value)
        # what the preset leaves out is the planner's defaults: the shipped control settings
        assert config["planner"]["control"] == asdict(ControlConfig())


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, obs",
    [
        ("orbit_wm_pusht_state", ("environment_state_agent_pos",)),
        (
            "orbit_wm_pusht_pixels",
            ("pixels_agent_pos", "--env.observation_height=96", "--env.observation_width=96"),
        ),
    ],
)
def test_shipped_model_runs_a_real_gym_pusht_episode_in_stock_lerobot_eval(name, obs, tmp_path):
    """A few steps of gym-pusht through stock lerobot-eval: select_action in both notations."""
    for notation in ("abs", "rel"):
        overall = run_lerobot_eval(
            folder(name), tmp_path / notation, 7, 1, obs[0], *obs[1:], f"--policy.planner.notation={notation}"
        )
        assert overall["n_episodes"] == 1 and 0.0 <= overall["avg_max_reward"] <= 1.0


def test_the_readme_shows_the_shipped_table_its_cards_make():
    assert shipped.table() in (REPO / "README.md").read_text()
