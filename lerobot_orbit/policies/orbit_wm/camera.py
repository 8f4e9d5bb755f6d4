"""A keypoint-trained orbit_wm checkpoint made to read the camera instead of the simulator's state.

    python -m lerobot_orbit.policies.orbit_wm.camera --policy_path=<keypoint checkpoint> \\
        --encoder_path=<pose encoder folder> --output_dir=<new checkpoint folder>

The pose encoder (`lerobot-orbit-pretrain --train.objective=pose`) gives the keypoint encoder's
latent, in its layout and units, with the block's keypoints read off the camera frame
(`latents/encoders.py: CameraKeypointEncoder`). So a world model trained on recorded keypoints
can plan from the camera with its weights unchanged: the new checkpoint is the same predictor
with `--policy.encoder.name=pose`, and its input features are `observation.image` and
`observation.state` only. By default the pose encoder's reading is refined by render and
compare (`--encoder.refine=true`, `envs/pusht/refine.py`): the head reads the block to a few
pixels, the refinement to under one, which the fixed goal's close in needs. The pose encoder is
copied into the new checkpoint (`pose_encoder/`, named relative to the folder), so the folder is
whole: stock `lerobot-eval --policy.path=<folder>` reads it wherever the folder is moved. Training used the
simulator's state (the model's keypoints, the pose head's supervision); acting reads the camera
and the agent's position. The other camera path
trains the model on the pose encoder's own latents (`lerobot-orbit-encode --encoder.name=pose`,
docs/pixels.md).
"""

import argparse
import json
import shutil
import tempfile
from pathlib import Path

from lerobot_orbit.core.errors import OrbitInputError
from lerobot_orbit.latents.encoders import DRAWN_CAMERA, EncoderConfig, make_encoder
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint

STATE_FEATURE = "observation.environment_state"
# The pose encoder's folder inside a camera checkpoint (`encoder.name_or_path`, relative to it).
ENCODER_DIR = "pose_encoder"
FILES_WITH_FEATURES = ("config.json", "policy_preprocessor.json", "train_config.json")


def camera_features(features: dict, camera: dict) -> dict:
    """A feature map {key: {type, shape}} with the block's keypoints replaced by the camera."""
    out = {k: v for k, v in features.items() if k != STATE_FEATURE}
    return {DRAWN_CAMERA: camera, **out} if STATE_FEATURE in features else features


def rewrite(node, camera: dict, encoder: dict):
    """Every `input_features` / `features` map in a JSON tree read through `camera_features`, and
    every orbit_wm `encoder` group set to `encoder`."""
    if isinstance(node, list):
        return [rewrite(v, camera, encoder) for v in node]
    if not isinstance(node, dict):
        return node
    out = {}
    for key, value in node.items():
        if key in ("input_features", "features") and isinstance(value, dict):
            out[key] = camera_features(value, camera)
        elif key == "encoder" and isinstance(value, dict) and "name" in value:
            out[key] = {**value, **encoder}
        else:
            out[key] = rewrite(value, camera, encoder)
    return out


def check_inputs(policy_path: Path, encoder_path: Path, refine: bool = True) -> tuple[dict, dict]:
    """(the camera feature, the encoder group) for a keypoint checkpoint and a pose encoder."""
    policy = load_orbit_checkpoint(policy_path, "--policy_path")
    if policy.config.encoder.name != "keypoints":
        raise OrbitInputError(
            f"--policy_path={policy_path} reads {policy.config.encoder.name!r} latents; only a model "
            "trained on the keypoint encoder (simulator state) can read them from the camera."
        )
    make_encoder(EncoderConfig(name="pose", name_or_path=str(encoder_path)))  # a pose encoder, or an error
    # The frames a pose encoder trains on are drawn at 96 x 96, gym-pusht's own camera size
    # (lerobot-eval: --env.observation_height=96 --env.observation_width=96).
    camera = {"type": "VISUAL", "shape": [3, 96, 96]}
    group = {
        "name": "pose",
        "name_or_path": ENCODER_DIR,
        "camera_key": DRAWN_CAMERA,
        "refine": refine,
    }
    return camera, group


def read_camera(
    policy_path: Path, encoder_path: Path, output_dir: Path, overwrite: bool = False, refine: bool = True
) -> Path:
    """Write the camera-reading checkpoint to `output_dir` (atomically: a failed write leaves
    nothing there) and return it; refuses an existing folder unless `overwrite`."""
    policy_path, encoder_path, output_dir = Path(policy_path), Path(encoder_path), Path(output_dir)
    if output_dir.exists() and not overwrite:
        raise FileExistsError(f"--output_dir={output_dir} exists; pass --overwrite to replace it.")
    camera, group = check_inputs(policy_path, encoder_path, refine)
    output_dir.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=output_dir.parent) as tmp:
        staged = Path(tmp) / "checkpoint"
        shutil.copytree(policy_path, staged)
        # the encoder's weights and settings; its training's offline wandb runs stay behind
        shutil.copytree(encoder_path, staged / ENCODER_DIR, ignore=shutil.ignore_patterns("wandb"))
        for name in FILES_WITH_FEATURES:
            file = staged / name
            if file.is_file():
                file.write_text(json.dumps(rewrite(json.loads(file.read_text()), camera, group), indent=4))
        load_orbit_checkpoint(staged, "--output_dir")  # it must load as it will be used
        if output_dir.exists():
            shutil.rmtree(output_dir)
        staged.rename(output_dir)
    return output_dir


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--policy_path", type=Path, required=True, help="an orbit_wm keypoint checkpoint")
    parser.add_argument("--encoder_path", type=Path, required=True, help="a pose-trained encoder folder")
    parser.add_argument("--output_dir", type=Path, required=True)
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument(
        "--refine",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="refine the pose encoder's reading by render and compare (envs/pusht/refine.py)",
    )
    args = parser.parse_args(argv)
    try:
        print(read_camera(args.policy_path, args.encoder_path, args.output_dir, args.overwrite, args.refine))
    except (OrbitInputError, FileExistsError, FileNotFoundError, ValueError) as e:
        raise SystemExit(f"error: {e}") from e


if __name__ == "__main__":
    main()
