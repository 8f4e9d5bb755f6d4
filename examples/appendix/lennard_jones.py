"""Lennard-Jones cluster: the same symmetry, two encoders, opposite verdicts.

Data: 27 Lennard-Jones particles (epsilon = sigma = 1) started on a 3 x 3 x 3 cubic lattice and
equilibrated by Metropolis Monte Carlo inside a soft spherical wall, at a temperature drawn from
[0.15, 0.45] (label 0, cold: the lattice mostly survives) or [0.45, 0.75] (label 1, warm). The
task is the label. Transformations, K = 16: a uniform random rotation, a random relabelling of
the particles and Gaussian jitter of `sigma` on every coordinate (view 0: no rotation or
relabelling, jitter only). Two encoders of the same configurations:
- `rdf`: a smoothed histogram of the 351 pair distances (invariant to rotations and relabelling);
- `flatten`: the centred coordinates in particle order (not aligned with the symmetry).
A teacher classifier is trained on view 0; the student is distilled on every view to the
teacher's orbit-mean probabilities. Make/break (Definition 1): per-sample accuracy change and
change in the mean pairwise total variation of the class probabilities over the orbit.

    python examples/appendix/lennard_jones.py --n 900 --seeds 0 1 2
"""

import argparse
import json
import time
from pathlib import Path

import torch

from lerobot_orbit.audit.symmetry import (
    class_probs,
    distill_orbit_mean,
    fit_classifier,
    make_break,
    split_rows,
    summarise_seeds,
    tv_dispersion,
)
from lerobot_orbit.core.io import atomic_write_json

N_PART, K, EPSILON = 27, 16, 0.02
BINS = torch.linspace(0.8, 3.6, 40, dtype=torch.float64)


def lattice() -> torch.Tensor:
    g = torch.arange(3, dtype=torch.float64) * 1.12
    return torch.cartesian_prod(g, g, g) - 1.12


def energy_of(i: int, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    """LJ energy of particle i at `pos` (B, 3) with the others in x (B, N, 3), plus the wall."""
    d2 = (x - pos[:, None]).pow(2).sum(-1)
    d2[:, i] = float("inf")
    inv6 = d2.clamp_min(0.5).pow(-3)
    wall = (pos.norm(dim=-1) - 2.6).clamp_min(0).pow(2) * 50
    return (4 * (inv6**2 - inv6)).sum(-1) + wall


def monte_carlo(temps: torch.Tensor, sweeps: int, g: torch.Generator) -> torch.Tensor:
    """Configurations (B, 27, 3) after `sweeps` Metropolis sweeps at temperatures (B,)."""
    x = lattice().expand(len(temps), N_PART, 3).clone()
    for _ in range(sweeps):
        for i in range(N_PART):
            trial = x[:, i] + 0.12 * torch.randn(len(temps), 3, generator=g, dtype=x.dtype)
            delta = energy_of(i, x, trial) - energy_of(i, x, x[:, i])
            accept = torch.rand(len(temps), generator=g, dtype=x.dtype) < torch.exp(-delta / temps)
            x[accept, i] = trial[accept]
    return x - x.mean(1, keepdim=True)


def random_rotations(n: int, g: torch.Generator) -> torch.Tensor:
    q, r = torch.linalg.qr(torch.randn(n, 3, 3, generator=g, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r, dim1=-2, dim2=-1))[:, None]
    det = torch.linalg.det(q)
    q[det < 0, :, 0] *= -1  # proper rotations only
    return q


def orbit(x: torch.Tensor, sigma: float, g: torch.Generator) -> torch.Tensor:
    """(K, B, 27, 3): view 0 jittered only, views 1..K-1 rotated, relabelled and jittered."""
    views = [x]
    for _ in range(K - 1):
        perm = torch.argsort(torch.rand(len(x), N_PART, generator=g), -1)
        moved = torch.gather(x, 1, perm[..., None].expand(-1, -1, 3)) @ random_rotations(len(x), g)
        views.append(moved)
    out = torch.stack(views)
    return out + sigma * torch.randn(out.shape, generator=g, dtype=out.dtype)


def rdf(x: torch.Tensor) -> torch.Tensor:
    """Smoothed pair-distance histogram (..., 40), one view at a time to bound memory."""
    i, j = torch.triu_indices(N_PART, N_PART, offset=1)
    out = []
    for view in x.reshape(-1, *x.shape[-3:]):
        d = (view[:, i] - view[:, j]).norm(dim=-1).float()
        out.append(torch.exp(-0.5 * ((d[..., None] - BINS.float()) / 0.07) ** 2).mean(-2).double())
    return torch.stack(out).reshape(*x.shape[:-2], len(BINS))


def flatten(x: torch.Tensor) -> torch.Tensor:
    return x.flatten(-2)


def run_seed(n: int, seed: int, sweeps: int, steps: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    labels = (torch.rand(n, generator=g) < 0.5).long()
    temps = 0.15 + 0.3 * torch.rand(n, generator=g, dtype=torch.float64) + 0.3 * labels
    configs = monte_carlo(temps, sweeps, g)
    train, test = split_rows(n, n // 3, seed)
    rows = {}
    for name, encode, sigma in (("rdf", rdf, 0.01), ("rdf", rdf, 0.03), ("flatten", flatten, 0.01)):
        views = orbit(configs, sigma, g)
        feats = encode(views)
        teacher = fit_classifier(feats[0, train], labels=labels[train], steps=steps, seed=seed)
        student = distill_orbit_mean(teacher, feats[:, train], 2, seed=seed, steps=steps)
        p_t, p_s = class_probs(teacher, feats[:, test]), class_probs(student, feats[:, test])
        right_t = (p_t[0].argmax(-1) == labels[test]).double()
        right_s = (p_s[0].argmax(-1) == labels[test]).double()
        tv_t, tv_s = tv_dispersion(p_t), tv_dispersion(p_s)
        mb = make_break((right_s - right_t).numpy(), (tv_s - tv_t).numpy(), EPSILON, seed=seed)
        rows[f"{name}_sigma{sigma}"] = {
            "acc_base": float(right_t.mean()),
            "acc_student": float(right_s.mean()),
            "tv_base": float(tv_t.mean()),
            "tv_student": float(tv_s.mean()),
            "verdict": mb["verdict"],
            "delta_metric_ci": mb["delta_metric_ci"],
            "delta_dispersion_ci": mb["delta_dispersion_ci"],
        }
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=900, help="configurations (train + test)")
    parser.add_argument("--sweeps", type=int, default=30, help="Monte Carlo sweeps per configuration")
    parser.add_argument("--steps", type=int, default=400, help="optimiser steps per classifier")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path("outputs/appendix/lennard_jones"))
    args = parser.parse_args()
    torch.set_num_threads(min(2, torch.get_num_threads()))
    start = time.perf_counter()
    per_seed = [run_seed(args.n, s, args.sweeps, args.steps) for s in args.seeds]
    encoders = {key: summarise_seeds([r[key] for r in per_seed]) for key in per_seed[0]}
    for summary in encoders.values():
        verdicts = summary["verdict"]
        summary["verdict"] = verdicts[0] if len(set(verdicts)) == 1 else "mixed"
    result = {
        "system": "lennard_jones",
        "family": "SE(3) x S_n",
        "seeds": args.seeds,
        "n": args.n,
        "K": K,
        "epsilon": EPSILON,
        "wall_s": time.perf_counter() - start,
        "encoders": encoders,
    }
    atomic_write_json(args.out / "results.json", result)
    print(
        json.dumps(
            {k: (v["acc_base"]["mean"], v["acc_student"]["mean"], v["verdict"]) for k, v in encoders.items()}
        )
    )


if __name__ == "__main__":
    main()
