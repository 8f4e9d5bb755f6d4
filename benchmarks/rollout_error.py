"""Where a PushT keypoint model's 25-step error sits, and whether two models share it.

Draws `--starts` steps of a state-only PushT collection (seeded; each with its previous step and
the checkpoints' horizon ahead in the same episode: 5 hops of 5 steps for the control preset),
rolls each checkpoint out over the dataset's own actions with the true previous frame for the
velocity, and prints in pixels of block-keypoint distance:
- the error at the horizon in both notations (mean, median, quantiles);
- the starts whose `abs` error passes `--big` px (the success test's 20 px by default): their
  share, the block's true and predicted motion, the error after each hop, and the error of one
  hop from the true state at each hop (no feedback), against the other starts';
- the starts whose block comes within `--wall` px of the arena's walls (at the start or a hop's
  end, true trajectory): their share and error, against the starts clear of them;
- for the first two checkpoints: how far apart their predictions are, the error of their mean,
  and the median cosine between their error vectors (1: the same error).
Figures only.

    .venv/bin/python benchmarks/rollout_error.py --root <collection> --repo_id local/<name> \\
        --checkpoints <state checkpoint> [<another>] [--starts 300] [--seed 123]
"""

import argparse

import numpy as np
import torch
import torch.nn.functional as F

from lerobot_orbit.datasets.reading import open_dataset, read_columns
from lerobot_orbit.envs.pusht.closed_loop import SUCCESS_XY_PX
from lerobot_orbit.latents.encoders import KeypointEncoder
from lerobot_orbit.models.frames import wall_distances
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint

KEYS = ("observation.state", "observation.environment_state")


class Model:
    """A keypoint checkpoint's rollouts and block keypoints in pixels."""

    def __init__(self, path: str, cols: dict):
        self.policy, self.cols = load_orbit_checkpoint(path), cols
        self.world, self.name = self.policy.world, path
        self.hop, self.hops = self.policy.config.window_points, self.policy.config.hops
        if not self.world.pixel_cost or not set(self.policy.encoder.input_keys) <= set(KEYS):
            raise SystemExit(f"{path}: needs a keypoint checkpoint (state input), not a camera copy.")

    def block(self, z: torch.Tensor) -> torch.Tensor:
        enc = self.policy.encoder
        px = enc.to_pixels(self.policy.predictor.unembed(z[:, : enc.latent_dim]))
        return px[:, list(enc.BLOCK_DIMS)].reshape(len(px), -1, 2)

    def encode(self, rows: np.ndarray) -> torch.Tensor:
        return self.world.encode({k: torch.from_numpy(self.cols[k][rows]).float() for k in KEYS})

    def rollout(self, rows: np.ndarray, notation: str, hops: int) -> torch.Tensor:
        """Block keypoints after each of `hops` hops from `rows`: (N, hops, K, 2)."""
        z_in = self.world.model_input(self.encode(rows), self.encode(rows - 1))
        steps = hops * self.hop
        actions = torch.from_numpy(np.stack([self.cols["action"][t : t + steps] for t in rows])).float()
        state = torch.from_numpy(self.cols["observation.state"][rows]).float()
        preds = self.world.outcome(z_in, actions, state, notation, hops, every_hop=True)
        return torch.stack([self.block(preds[:, h]) for h in range(hops)], dim=1)


def distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean keypoint distance (N,) between keypoint sets (N, K, 2)."""
    return (a - b).norm(dim=-1).mean(-1)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--root", required=True)
    parser.add_argument("--repo_id", required=True)
    parser.add_argument("--checkpoints", nargs="+", required=True)
    parser.add_argument("--starts", type=int, default=300)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--big", type=float, default=SUCCESS_XY_PX)
    parser.add_argument("--wall", type=float, default=10.0)
    args = parser.parse_args()
    torch.set_grad_enabled(False)
    ds = open_dataset(args.repo_id, args.root)
    cols = read_columns(ds, [*KEYS, "action", "episode_index"])
    ep = cols["episode_index"].reshape(-1)
    models = [Model(p, cols) for p in args.checkpoints]
    first = models[0]
    if any((m.hop, m.hops) != (first.hop, first.hops) for m in models):
        raise SystemExit("--checkpoints must share window_points and hops, to be compared step for step.")
    hop, steps = first.hop, first.hop * first.hops
    starts = [t for t in range(1, len(ep) - steps) if ep[t - 1] == ep[t] == ep[t + steps]]
    if len(starts) < args.starts:
        raise SystemExit(
            f"{args.root} holds {len(starts)} starts with {steps} steps ahead; pass fewer --starts."
        )
    rows = np.sort(np.random.default_rng(args.seed).choice(starts, args.starts, replace=False))
    truth = torch.stack([first.block(first.encode(rows + hop * (h + 1))) for h in range(first.hops)], 1)
    moved = distance(truth[:, -1], first.block(first.encode(rows)))
    print(
        f"{len(rows)} starts of {args.root} (seed {args.seed}); "
        f"the block moves {moved.mean():.1f} px in {steps} steps"
    )
    track = torch.cat([first.block(first.encode(rows))[:, None], truth], 1)
    wall = wall_distances(torch.view_as_complex(track.contiguous()), KeypointEncoder.ARENA).amin((-1, -2, -3))
    near = wall < args.wall
    ends = {}
    for m in models:
        print(f"\n{m.name}")
        for notation in ("abs", "rel"):
            hops = m.rollout(rows, notation, m.hops)
            ends[m.name, notation] = hops[:, -1]
            err = distance(hops[:, -1], truth[:, -1])
            q = torch.quantile(err, torch.tensor([0.5, 0.75, 0.9, 0.95])).tolist()
            print(
                f"  {notation}: {steps}-step error {err.mean():.1f} px, "
                f"p50 / p75 / p90 / p95 {' / '.join(f'{x:.1f}' for x in q)}"
            )
            if notation != "abs":
                continue
            big = err > args.big
            start = m.block(m.encode(rows))
            print(
                f"  abs: {float(big.float().mean()):.2f} of starts err more than {args.big:g} px; "
                f"the block moves {moved[big].mean():.1f} px there "
                f"(predicted {distance(hops[big, -1], start[big]).mean():.1f}), "
                f"{moved[~big].mean():.1f} elsewhere"
            )
            print(
                f"  abs: {float(near.float().mean()):.2f} of starts bring the block within {args.wall:g} px "
                f"of a wall; they err {err[near].mean():.1f} px, the rest {err[~near].mean():.1f}; "
                f"{float(near[big].float().mean()):.2f} of the starts erring more than {args.big:g} px"
            )
            for h in range(hops.shape[1]):
                e = distance(hops[:, h], truth[:, h])
                one = distance(m.rollout(rows + hop * h, "abs", 1)[:, 0], truth[:, h])
                print(
                    f"    after {hop * (h + 1)} steps: {e[big].mean():.1f} px on those, "
                    f"{e[~big].mean():.1f} elsewhere; one hop from the true state: "
                    f"{one[big].mean():.2f} / {one[~big].mean():.2f}"
                )
    if len(models) > 1:
        a, b = models[0].name, models[1].name
        print(f"\nthe first two checkpoints, {steps} steps")
        for notation in ("abs", "rel"):
            pa, pb, t = ends[a, notation], ends[b, notation], truth[:, -1]
            cos = F.cosine_similarity((pa - t).flatten(1), (pb - t).flatten(1), dim=-1)
            print(
                f"  {notation}: errors {distance(pa, t).mean():.1f} / {distance(pb, t).mean():.1f} px, "
                f"apart {distance(pa, pb).mean():.1f} px, "
                f"their mean's error {distance((pa + pb) / 2, t).mean():.1f} px, "
                f"error cosine median {cos.median():.2f}"
            )


if __name__ == "__main__":
    main()
