"""The camera model against a real camera's perturbations: the block's reading, then closed loop.

For every perturbation of `PERTURBATIONS` (`lerobot_orbit/envs/pusht/perturb.py`) and the clean
frame beside them:
- the pose encoder's reading of the block on held-out frames (rows of a state-only collection the
  encoder never trained on, each frame drawn from its recorded state as gym-pusht draws it, then
  perturbed): the mean keypoint error in workspace pixels, its 90th percentile and the mean
  angle error, the head alone and refined by render and compare, as the camera model reads;
- with `--episodes N` (0: skipped), stock `lerobot-eval --env.type=pusht_camera` in both
  notations on N episodes of `--seed`, its success and avg_max_reward with 95% intervals and the
  paired difference against the clean row (resumable stages under `--out`).
Figures only; nothing is chosen here.

    .venv/bin/python benchmarks/camera_perturbations.py --checkpoint pretrained/orbit_wm_pusht_pixels \\
        --root <state-only collection> --repo_id local/<name> [--rows 150] [--episodes 100] --out DIR
"""

import argparse
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from lerobot_orbit.bench import stock_eval
from lerobot_orbit.bench.stages import Stages, cli
from lerobot_orbit.datasets.reading import open_dataset, read_columns
from lerobot_orbit.envs.pusht.perturb import CameraPerturbation, perturb
from lerobot_orbit.envs.pusht.render import FrameRenderer
from lerobot_orbit.envs.pusht.sim import pose_from_keypoints
from lerobot_orbit.latents.encoders import EncoderConfig, make_encoder

# name -> CameraPerturbation fields; levels of 255, pixels of the 96-px frame.
PERTURBATIONS: dict[str, dict] = {
    "clean": {},
    "shift 1 px": {"shift_x": 1},
    "shift 2 px": {"shift_x": 2},
    "shift 3 px": {"shift_x": 3},
    "shift 2 px right, 2 px down": {"shift_x": 2, "shift_y": 2},
    "turn 1°": {"rotate_deg": 1},
    "turn 2°": {"rotate_deg": 2},
    "zoom 2%": {"scale": 1.02},
    "brightness +40": {"brightness": 40},
    "brightness -40": {"brightness": -40},
    "contrast 0.6": {"contrast": 0.6},
    "contrast 1.4": {"contrast": 1.4},
    "tint red +30": {"cast": [30, 0, 0]},
    "tint blue -30": {"cast": [0, 0, -30]},
    "cast: red held, others -25": {"cast": [0, -25, -25]},
    "cast: blue held, others +25": {"cast": [25, 25, 0]},
    "noise σ10": {"noise_std": 10},
    "JPEG 50": {"jpeg_quality": 50},
    "blur σ1": {"blur_sigma": 1.0},
    "brightness -25, red cast, noise σ8": {"brightness": -25, "cast": [30, 0, 0], "noise_std": 8},
}


def held_out_rows(repo_id: str, root: Path, rows: int, seed: int) -> dict[str, np.ndarray]:
    cols = read_columns(open_dataset(repo_id, root), ["observation.state", "observation.environment_state"])
    pick = np.sort(np.random.default_rng(seed).choice(len(cols["observation.state"]), rows, replace=False))
    return {
        k: cols[k][pick].astype(np.float64) for k in ("observation.state", "observation.environment_state")
    }


def angle_error(read: np.ndarray, truth: np.ndarray) -> np.ndarray:
    d = np.array(
        [pose_from_keypoints(r)[2] - pose_from_keypoints(t)[2] for r, t in zip(read, truth, strict=True)]
    )
    return np.abs((d + np.pi) % (2 * np.pi) - np.pi)


# how the block is read: the pose head alone, then refined by render and compare with the frame
# registered to the simulator's camera for nothing, its pose, its light, or both (the levers alone)
READINGS: dict[str, dict] = {
    "head": {"refine": False},
    "refined": {"refine": True},
    "geometry": {"refine": True, "register": "geometry"},
    "light": {"refine": True, "register": "light"},
    "both": {"refine": True, "register": "both"},
}


def errors(read: np.ndarray, truth: np.ndarray) -> dict:
    px = np.linalg.norm((read - truth).reshape(len(read), 8, 2), axis=2).mean(1)
    return {
        "mean_px": round(float(px.mean()), 2),
        "p90_px": round(float(np.percentile(px, 90)), 2),
        "angle_rad": round(float(angle_error(read, truth).mean()), 4),
    }


def reading_errors(
    encoder_dir: Path, rows: dict, perturbation: CameraPerturbation, seed: int, readings=tuple(READINGS)
) -> dict:
    """The block's reading error on the perturbed frames, for each of `readings`, each frame read
    alone (no stream to start from), in batches of 25 as a vector env hands them over."""
    agent, truth = rows["observation.state"], rows["observation.environment_state"]
    renderer = FrameRenderer(96)
    rng = np.random.default_rng(seed)
    frames = np.stack(
        [perturb(renderer.from_keypoints(a, k), perturbation, rng) for a, k in zip(agent, truth, strict=True)]
    )
    renderer.close()
    out = {}
    for name in readings:
        encoder = make_encoder(EncoderConfig(name="pose", name_or_path=str(encoder_dir), **READINGS[name]))
        read = []
        for i in range(0, len(frames), 25):
            batch = {
                "observation.image": torch.from_numpy(frames[i : i + 25]).permute(0, 3, 1, 2).float() / 255.0,
                "observation.state": torch.from_numpy(agent[i : i + 25]).float(),
            }
            read.append(encoder(batch)[:, :16].double().numpy() * encoder.SCALE + encoder.CENTER)
        out[name] = errors(np.concatenate(read), truth)
    return out


def perturbation_flags(fields: dict) -> list[str]:
    return [
        f"--env.perturbation.{k}={json.dumps(v) if isinstance(v, list) else v}" for k, v in fields.items()
    ]


def closed_loop(stages: Stages, args, name: str, fields: dict, notation: str) -> Path:
    slug = "".join(c if c.isalnum() else "_" for c in name).strip("_")
    tag = f"{slug}_{notation}{'_' + args.register if args.register else ''}"
    out = args.out / "lerobot_eval" / tag
    flags = [f"--policy.path={args.checkpoint}", "--env.type=pusht_camera", "--env.obs_type=pixels_agent_pos"]
    flags += ["--env.observation_height=96", "--env.observation_width=96", *perturbation_flags(fields)]
    flags += [f"--eval.n_episodes={args.episodes}", f"--eval.batch_size={min(args.episodes, 50)}"]
    flags += ["--eval.use_async_envs=false", f"--seed={args.seed}", f"--policy.planner.notation={notation}"]
    if args.register:
        flags.append(f"--policy.encoder.register={args.register}")
    stages.run(f"lerobot_eval_{tag}", cli("lerobot-eval", *flags, f"--output_dir={out}"), out)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--checkpoint", type=Path, default=Path("pretrained/orbit_wm_pusht_pixels"))
    parser.add_argument(
        "--root", type=Path, required=True, help="a state-only collection the encoder never saw"
    )
    parser.add_argument("--repo_id", required=True)
    parser.add_argument("--rows", type=int, default=150)
    parser.add_argument("--episodes", type=int, default=0, help="stock lerobot-eval episodes a row (0: skip)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", nargs="*", help="perturbation names to run (default: all)")
    parser.add_argument(
        "--readings", nargs="*", default=list(READINGS), help=f"how the block is read, of {list(READINGS)}"
    )
    parser.add_argument("--notations", nargs="*", default=["abs", "rel"], help="the closed loop's notations")
    parser.add_argument(
        "--register",
        default=None,
        help="closed loop: the camera model's --policy.encoder.register (default: the checkpoint's)",
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/camera_perturbations"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    encoder_dir = args.checkpoint / "pose_encoder"
    rows = held_out_rows(args.repo_id, args.root, args.rows, args.seed)
    stages, results = Stages(args.out), {}
    names = args.only or list(PERTURBATIONS)
    for name in names:
        fields = PERTURBATIONS[name]
        p = CameraPerturbation(**fields)
        results[name] = {
            "perturbation": asdict(p),
            "reading": reading_errors(encoder_dir, rows, p, args.seed, args.readings),
        }
        print(name, json.dumps(results[name]["reading"]), flush=True)
    if args.episodes:
        runs = {
            (n, v): stock_eval.load_run(closed_loop(stages, args, n, PERTURBATIONS[n], v))
            for n in names
            for v in args.notations
        }
        for n in names:
            for v in args.notations:
                row = {**stock_eval.summarise(runs[(n, v)]), "register": args.register or "as shipped"}
                if n != "clean" and ("clean", v) in runs:
                    row["vs_clean"] = stock_eval.paired(runs[(n, v)], runs[("clean", v)])
                results[n][v] = row
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2))
    print(f"wrote {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
