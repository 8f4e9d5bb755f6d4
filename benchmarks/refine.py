"""How far the pose encoder reads the block off the camera, with and without render and compare.

Reads rows of a state-only PushT collection the pose encoder never trained on (of its own
collection, the episodes `orbit_encoder.json` holds out; of another, any), draws each row's frame, and
compares three readings of the block's 8 keypoints with the recorded ones: the pose head's, the
head's refined by `PoseRefiner` (`--encoder.refine=true`), and, as the refiner's own floor, the
recorded pose perturbed by the head's typical error and refined. Prints the mean, median, 90th
percentile and worst keypoint error in workspace pixels, over every row drawn and over the rows
whose block is within 40 px of gym-pusht's goal pose (where the fixed goal is decided), the frames
drawn a reading and the milliseconds a reading on one core. Then it reads whole held-out
episodes as a policy does (the step before each decision and the decision, every 5 steps) twice:
each frame refined alone, and tracked (`encoder.observe`: each search also starts from the last
refined pose), and prints the keypoint error and the error of the block's velocity (the change
between a decision's two readings, which the model reads), over all decisions and the still
block's. Figures only.

    .venv/bin/python benchmarks/refine.py --encoder <pose encoder folder> \\
        --root <state-only collection> --repo_id local/<name> [--rows 300] [--episodes 12]
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from lerobot_orbit.datasets.reading import open_dataset, read_columns
from lerobot_orbit.envs.pusht.refine import PoseRefiner, keypoints_of
from lerobot_orbit.envs.pusht.render import FrameRenderer
from lerobot_orbit.envs.pusht.sim import GOAL_POSE, pose_from_keypoints
from lerobot_orbit.latents.encoders import ENCODER_SETTINGS, EncoderConfig, make_encoder


def errors(read: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Mean keypoint distance (px) of each row: (N, 16) readings against (N, 16) recorded."""
    return np.linalg.norm((read - truth).reshape(len(read), 8, 2), axis=2).mean(1)


def summary(e: np.ndarray) -> dict[str, float]:
    return {
        "mean": round(float(e.mean()), 2),
        "median": round(float(np.median(e)), 2),
        "p90": round(float(np.percentile(e, 90)), 2),
        "max": round(float(e.max()), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--encoder", type=Path, required=True)
    parser.add_argument("--root", type=Path, required=True)
    parser.add_argument("--repo_id", required=True)
    parser.add_argument("--rows", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=12, help="episodes read as a stream")
    args = parser.parse_args()
    torch.set_num_threads(1)

    settings = json.loads((args.encoder / ENCODER_SETTINGS).read_text())
    cols = read_columns(
        open_dataset(args.repo_id, args.root),
        ["observation.state", "observation.environment_state", "episode_index"],
    )
    episode = cols["episode_index"].reshape(-1)
    if settings.get("dataset", {}).get("repo_id") == args.repo_id:  # the encoder's own collection
        candidates = np.flatnonzero(np.isin(episode, settings["heldout_episodes"]))
    else:
        candidates = np.arange(len(episode))
    rows = np.sort(
        np.random.default_rng(args.seed).choice(candidates, min(args.rows, len(candidates)), replace=False)
    )
    agent = cols["observation.state"][rows].astype(np.float64)
    truth = cols["observation.environment_state"][rows].astype(np.float64)

    encoder = make_encoder(EncoderConfig(name="pose", name_or_path=str(args.encoder)))
    renderer, refiner = FrameRenderer(96), PoseRefiner(96)
    frames = np.stack([renderer.from_keypoints(a, k) for a, k in zip(agent, truth, strict=True)])
    batch = {
        "observation.image": torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0,
        "observation.state": torch.from_numpy(agent).float(),
    }
    head = encoder(batch)[:, :16].double().numpy() * encoder.SCALE + encoder.CENTER

    start = time.perf_counter()
    refined = np.stack([refiner.keypoints(f, a, k) for f, a, k in zip(frames, agent, head, strict=True)])
    ms = 1e3 * (time.perf_counter() - start) / len(rows)
    renders = refiner.renders / len(rows)

    rng = np.random.default_rng(args.seed + 1)
    head_error = errors(head, truth)
    floor = []
    for f, a, k in zip(frames, agent, truth, strict=True):  # the truth moved by the head's median error
        pose = pose_from_keypoints(k)
        step = np.median(head_error) * rng.normal(size=3) / np.sqrt(2) * np.array([1.0, 1.0, 1.0 / 60.0])
        floor.append(keypoints_of(refiner(f, a, pose + step)))
    floor = np.stack(floor)

    near = (
        np.linalg.norm(
            np.stack([pose_from_keypoints(k)[:2] for k in truth]) - np.array(GOAL_POSE[:2]), axis=1
        )
        < 40
    )
    report = {
        "rows": len(rows),
        "rows_near_goal": int(near.sum()),
        "frames_drawn_a_reading": round(renders, 1),
    }
    report["ms_a_reading"] = round(ms, 1)
    for name, read in (("head", head), ("head_refined", refined), ("truth_perturbed_refined", floor)):
        e = errors(read, truth)
        report[name] = summary(e)
        if near.any():
            report[f"{name}_near_goal"] = summary(e[near])
    report["stream"] = stream(args, cols, candidates, renderer)
    print(json.dumps(report, indent=2))


def stream(args, cols: dict, candidates: np.ndarray, renderer: FrameRenderer) -> dict:
    """Whole episodes read as a policy reads them: each frame alone, and tracked."""
    episode = cols["episode_index"].reshape(-1)
    names = np.unique(episode[candidates])
    chosen = np.random.default_rng(args.seed + 2).choice(names, min(args.episodes, len(names)), replace=False)
    encoder = make_encoder(EncoderConfig(name="pose", name_or_path=str(args.encoder), refine=True))
    out: dict[str, dict] = {}
    for mode in ("alone", "tracked"):
        position, velocity, still = [], [], []
        for name in chosen:
            rows = np.flatnonzero(episode == name)
            encoder.reset_stream()
            for t in range(4, len(rows), 5):  # the step before a decision, then the decision
                pair = []
                for row in rows[t - 1 : t + 1]:
                    agent = cols["observation.state"][row].astype(np.float64)
                    truth = cols["observation.environment_state"][row].astype(np.float64)
                    frame = renderer.from_keypoints(agent, truth)
                    batch = {
                        "observation.image": torch.from_numpy(frame).permute(2, 0, 1)[None].float() / 255.0,
                        "observation.state": torch.from_numpy(agent)[None].float(),
                    }
                    read = encoder.observe(batch) if mode == "tracked" else encoder(batch)
                    pair.append((read[0, :16].double().numpy() * encoder.SCALE + encoder.CENTER, truth))
                (r0, k0), (r1, k1) = pair
                position.append(errors(r1[None], k1[None])[0])
                velocity.append(errors((r1 - r0)[None], (k1 - k0)[None])[0])
                still.append(errors(k1[None], k0[None])[0] < 0.05)
        renders = sum(r.renders for r in encoder._refiners.values())
        for r in encoder._refiners.values():
            r.renders = 0
        position, velocity, still = map(np.asarray, (position, velocity, still))
        out[mode] = {
            "decisions": len(position),
            "frames_drawn_a_reading": round(renders / (2 * len(position)), 1),
            "keypoint_px": summary(position),
            "velocity_px": summary(velocity),
            "velocity_px_still_block": summary(velocity[still]) if still.any() else None,
            "still_share": round(float(still.mean()), 3),
        }
    return out


if __name__ == "__main__":
    main()
